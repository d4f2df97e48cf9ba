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
  return Unary(this, ctx, "ReportExecution", [&](const Caller& caller) {
    if (req->plan_id().empty()) InvalidArgument("plan_id: empty");
    // A cell token bound to a cell name reports for that cell only (issue 19): not another cell's executions.
    if (!caller.cell.empty() && !req->cell().empty() && req->cell() != caller.cell) {
      Fail(StatusCode::PERMISSION_DENIED, "cell: '" + EscapeForLog(req->cell()) + "', but token " + caller.token_id +
                                              " is bound to cell '" + caller.cell + "'");
    }
    for (int i = 0; i < req->operations_size(); ++i) {
      if (req->operations(i).outcome() == v1::OUTCOME_UNSPECIFIED) {
        InvalidArgument("operations[" + std::to_string(i) + "].outcome: unspecified");
      }
    }
    v1::ExecutionReport report = *req;
    if (report.cell().empty()) report.set_cell(caller.cell);
    report.clear_created_at();
    *resp = library_.executions().Add(std::move(report));
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ListExecutions(grpc::CallbackServerContext* ctx,
                                                           const v1::ListExecutionsRequest* req,
                                                           v1::ListExecutionsResponse* resp) {
  return Unary(this, ctx, "ListExecutions", [&](const Caller&) {
    // "" = every plan's reports (service.proto).
    for (auto& r : req->plan_id().empty() ? library_.executions().ListAll()
                                          : library_.executions().ListForPlan(req->plan_id())) {
      *resp->add_executions() = std::move(r);
    }
  });
}

}  // namespace skill::server
