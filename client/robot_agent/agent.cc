#include "client/robot_agent/agent.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <map>

#include "client/robot_agent/log.h"
#include "client/robot_agent/round.h"
#include "client/trajectory_io.h"

namespace skill::robot_agent {
namespace {

/// The controller's rate and the agent's may differ by this much (Hz) and still be one rate.
constexpr double kRateMatch_Hz = 1e-9;
constexpr std::size_t kHostNameCapacity = 256;

std::string CellName(const std::string& given) {
  if (!given.empty()) return given;
  char host[kHostNameCapacity] = {};
  return ::gethostname(host, sizeof host - 1) == 0 ? host : "cell";
}

Interruption SessionInterruption(const client::Session& session) {
  return Interruption{[&session] { return session.interrupted(); },
                      [&session] { return "interrupted by " + client::SignalName(session.signal_number()); }};
}

std::string List(const std::vector<int>& ops) {
  std::string s;
  for (int op : ops) s += " " + std::to_string(op);
  return s;
}

}  // namespace

AgentEnv::AgentEnv(client::Session& session_, std::unique_ptr<sv1::Controller::StubInterface> controller,
                   const AgentOptions& options)
    : session(session_),
      ctl(std::move(controller)),
      streamer(*ctl, options.streaming, SessionInterruption(session_)),
      cell(CellName(options.cell)) {}

bool Recoverable(const std::string& recover, sv1::FaultCode fault) {
  if (recover == "jams") return fault == sv1::FAULT_TRACKING;
  if (recover == "faults") return fault != sv1::FAULT_NONE;
  return false;
}

int Run(const AgentOptions& o, client::Session& session, std::unique_ptr<sv1::Controller::StubInterface> controller) {
  AgentEnv env(session, std::move(controller), o);

  // The controller first: it must be ready before anything is planned.
  sv1::ControllerState state = GetState(*env.ctl);
  if (state.mode() != sv1::MODE_IDLE) {
    if (!o.reset) {
      throw ControllerError("the controller is in " + ModeText(state) + ", not MODE_IDLE: give --reset to reset it");
    }
    sv1::ControllerState after;
    auto ctx = ControllerContext(kResetDeadline);
    CheckController(env.ctl->Reset(ctx.get(), sv1::ResetRequest(), &after), "Reset");
    state = GetState(*env.ctl);
  }
  env.rate = o.rate_hz > 0.0 ? o.rate_hz : state.rate_hz();
  if (!(env.rate > 0.0)) {
    throw ControllerError("the controller reports no control rate (rate_hz " + std::to_string(state.rate_hz()) + ")");
  }
  if (!o.dry_run && std::abs(env.rate - state.rate_hz()) > kRateMatch_Hz) {
    throw client::InputError("--rate " + std::to_string(env.rate) + " Hz: the controller runs at " +
                             std::to_string(state.rate_hz()) + " Hz and refuses setpoints at another period");
  }

  // Rounds: the whole task; then, each from a new capture, the operations a fault --recover goes on after left
  // unattempted, and those whose goals the last capture did not show (at most o.recaptures more captures).
  RunSummary merged;
  int code = kExitOk;
  RoundScope scope;
  std::map<int, int> captures;  // task operation -> captures that did not show its goals
  for (int round_number = 1;; ++round_number) {
    const RoundResult round = RunRound(o, env, scope);
    if (round.dry_run) return round.code;
    if (round_number == 1) merged.plan_id = round.summary.plan_id;
    if (!round.summary.plan_id.empty()) merged.plans.push_back(round.summary.plan_id);
    for (const OperationResult& r : round.summary.operations) {
      auto same = std::find_if(merged.operations.begin(), merged.operations.end(),
                               [&](const OperationResult& m) { return m.operation == r.operation; });
      if (same == merged.operations.end()) {
        merged.operations.push_back(r);
      } else {
        *same = r;
      }
    }
    merged.lateness_p99_ms = std::max(merged.lateness_p99_ms, round.summary.lateness_p99_ms);
    merged.slowdown = std::max(merged.slowdown, round.summary.slowdown);
    merged.rewinds += round.summary.rewinds;
    merged.resumes += round.summary.resumes;
    if (round.code != kExitOk && round.code != kExitFailed && code == kExitOk) code = round.code;
    if (session.interrupted()) break;

    const bool recover = round.end == MotionEnd::kFault && !round.not_attempted.empty() &&
                         Recoverable(o.recover, round.fault);
    if (round.end != MotionEnd::kCompleted && !recover) break;  // a fault not recovered from, a lost controller
    std::vector<int> unfound;  // those to capture again for
    for (int op : round.unfound) {
      if (++captures[op] <= o.recaptures) unfound.push_back(op);
    }
    if (!recover && unfound.empty()) break;

    RoundScope next;
    if (recover) {
      Log().info("recovering (--recover {}): letting go, lifting, then operations{} from a new capture", o.recover,
                 List(round.not_attempted));
      const std::string why = Recover(o, env, round.elbow, round.summary.plan_id + "/recover");
      if (!why.empty()) {
        Log().error("could not recover: {}", why);
        break;
      }
      ++merged.recoveries;
      next.only = round.not_attempted;
      next.again = "after recovery";
    } else {
      next.again = "in a fresh capture";
    }
    if (!unfound.empty()) {
      Log().info("capturing again for operations{}: the last capture did not show their goals", List(unfound));
      ++merged.recaptures;
      next.only.insert(next.only.end(), unfound.begin(), unfound.end());
      std::sort(next.only.begin(), next.only.end());
      next.only.erase(std::unique(next.only.begin(), next.only.end()), next.only.end());
    }
    scope = next;
  }
  std::sort(merged.operations.begin(), merged.operations.end(),
            [](const OperationResult& a, const OperationResult& b) { return a.operation < b.operation; });
  PrintSummary(merged, o.json);
  if (code == kExitOk) code = ExitCode(merged.operations);
  return code;
}

}  // namespace skill::robot_agent
