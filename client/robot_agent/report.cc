#include "client/robot_agent/report.h"

#include <cstdio>

#include <nlohmann/json.hpp>

#include "client/robot_agent/log.h"

namespace skill::robot_agent {

v1::Outcome ToProto(Outcome o) {
  switch (o) {
    case Outcome::kSucceeded: return v1::OUTCOME_SUCCEEDED;
    case Outcome::kFailed: return v1::OUTCOME_FAILED;
    case Outcome::kAborted: return v1::OUTCOME_ABORTED;
    case Outcome::kSkipped: return v1::OUTCOME_SKIPPED;
  }
  return v1::OUTCOME_UNSPECIFIED;
}

void PrintSummary(const RunSummary& s, bool json) {
  if (json) {
    nlohmann::json j;
    j["plan_id"] = s.plan_id;
    j["operations"] = nlohmann::json::array();
    for (const OperationResult& r : s.operations) {
      j["operations"].push_back({{"operation", r.operation}, {"outcome", OutcomeName(r.outcome)},
                                 {"reason", r.reason}, {"seconds", r.seconds}});
    }
    j["lateness_p99_ms"] = s.lateness_p99_ms;
    j["slowdown"] = s.slowdown;
    j["rewinds"] = s.rewinds;
    j["resumes"] = s.resumes;
    j["plans"] = s.plans;
    j["recoveries"] = s.recoveries;
    j["recaptures"] = s.recaptures;
    std::printf("%s\n", j.dump(2).c_str());
    return;
  }
  std::printf("plan %s:\n", s.plan_id.c_str());
  for (const OperationResult& r : s.operations) {
    std::printf("  operation %d: %-9s %6.2f s%s%s\n", r.operation, OutcomeName(r.outcome), r.seconds,
                r.reason.empty() ? "" : "  ", r.reason.c_str());
  }
  std::printf("  setpoint lateness p99 %.3f ms, slowdown %.2fx, %llu rewinds, %llu resumes, %d recoveries, "
              "%d recaptures\n",
              s.lateness_p99_ms, s.slowdown, static_cast<unsigned long long>(s.rewinds),
              static_cast<unsigned long long>(s.resumes), s.recoveries, s.recaptures);
}

int ExitCode(const std::vector<OperationResult>& ops) {
  bool aborted = false, failed = false;
  for (const OperationResult& r : ops) {
    aborted = aborted || r.outcome == Outcome::kAborted;
    failed = failed || r.outcome == Outcome::kFailed;
  }
  if (aborted) return kExitInterrupted;
  return failed ? kExitFailed : kExitOk;
}

bool SendReport(client::Session& session, const std::string& cell, const RunSummary& s) {
  if (s.plan_id.empty()) {
    Log().error("the plan was not stored (no plan id): no execution report");
    return false;
  }
  v1::ExecutionReport report;
  report.set_plan_id(s.plan_id);
  report.set_cell(cell);
  for (const OperationResult& r : s.operations) {
    v1::OperationOutcome* o = report.add_operations();
    o->set_operation(static_cast<std::uint32_t>(r.operation));
    o->set_outcome(ToProto(r.outcome));
    o->set_reason(r.reason);
    o->set_seconds(r.seconds);
  }
  // The report goes out even after a signal: a context the signal does not cancel.
  const auto ctx = session.UncancelledContext(kReportDeadline);
  v1::ExecutionReport stored;
  const grpc::Status status = session.stub().ReportExecution(ctx.get(), report, &stored);
  if (!status.ok()) {
    Log().error("ReportExecution: {}", client::FormatStatus(status));
    return false;
  }
  return true;
}

}  // namespace skill::robot_agent
