// What robot-agent tells: the run's summary on stdout (text or JSON), its exit code, and the execution report
// to the skill server (ReportExecution), one outcome per operation.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "client/robot_agent/flow.h"
#include "client/skill_client.h"

namespace skill::robot_agent {

/// Exit codes (the README's): 0 every executed operation succeeded; 1 bad input or a refused plan; 2 a usage
/// error (cli/conventions.h), or a server or controller error; 3 some operation failed; 130 interrupted.
inline constexpr int kExitOk = 0;
inline constexpr int kExitInput = 1;
inline constexpr int kExitRpc = 2;
inline constexpr int kExitFailed = 3;
inline constexpr int kExitInterrupted = 130;

/// The deadline of ReportExecution.
inline constexpr std::chrono::seconds kReportDeadline{10};

struct RunSummary {
  std::string plan_id;             ///< the (first) plan's id
  std::vector<std::string> plans;  ///< every plan executed: the first, then one per later round
  std::vector<OperationResult> operations;
  double lateness_p99_ms = 0.0;
  double slowdown = 1.0;
  std::uint64_t rewinds = 0, resumes = 0;
  int recoveries = 0;
  int recaptures = 0;              ///< rounds that captured again for operations whose goals were not found
};

v1::Outcome ToProto(Outcome o);

/// The summary on stdout: JSON ({plan_id, operations[{operation, outcome, reason, seconds}], lateness_p99_ms,
/// slowdown, rewinds, resumes, plans, recoveries, recaptures}) or text.
void PrintSummary(const RunSummary& s, bool json);

/// 130 if an operation was aborted, else 3 if one failed, else 0.
int ExitCode(const std::vector<OperationResult>& ops);

/// Stores `s` (its plan_id and operations) as an execution report of `cell`, with a context a signal does not
/// cancel. Returns false (after saying why) if the report could not be stored.
bool SendReport(client::Session& session, const std::string& cell, const RunSummary& s);

}  // namespace skill::robot_agent
