// SkillServiceImpl: execution reports.
#include "server/service.h"

#include <string>

#include "core/error.h"
#include "server/call_reactors.h"
#include "server/conversions.h"
#include "server/request_fields.h"

namespace skill::server {

grpc::ServerUnaryReactor* SkillServiceImpl::ReportExecution(grpc::CallbackServerContext* ctx,
                                                            const v1::ExecutionReport* req, v1::ExecutionReport* resp) {
  return Unary(this, ctx, "ReportExecution", [&](const Caller&) {
    if (req->plan_id().empty()) InvalidArgument("plan_id: empty");
    for (int i = 0; i < req->operations_size(); ++i) {
      if (req->operations(i).outcome() == v1::OUTCOME_UNSPECIFIED) {
        InvalidArgument("operations[" + std::to_string(i) + "].outcome: unspecified");
      }
    }
    v1::ExecutionReport report = *req;
    report.clear_created_at();
    *resp = library_.executions().Add(std::move(report));
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ListExecutions(grpc::CallbackServerContext* ctx,
                                                           const v1::ListExecutionsRequest* req,
                                                           v1::ListExecutionsResponse* resp) {
  return Unary(this, ctx, "ListExecutions", [&](const Caller&) {
    if (req->plan_id().empty()) InvalidArgument("plan_id: empty (listing every execution is not supported yet)");
    for (auto& r : library_.executions().ListForPlan(req->plan_id())) *resp->add_executions() = std::move(r);
  });
}

}  // namespace skill::server
