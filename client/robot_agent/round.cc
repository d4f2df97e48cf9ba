#include "client/robot_agent/round.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <thread>

#include <nlohmann/json.hpp>

#include "client/robot_agent/execution.h"
#include "client/robot_agent/log.h"
#include "client/robot_agent/plan.h"

namespace skill::robot_agent {
namespace {

using Clock = std::chrono::steady_clock;

/// After a preparatory move the arm must settle where the next motion starts (the controller checks it against
/// the first setpoint): within this fraction of the start tolerance, within kSettleTimeout_s.
constexpr double kSettleFraction = 0.5;
constexpr double kSettleTimeout_s = 2.0;
constexpr double kSettlePoll_s = 0.005;

double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

void ThrowIfInterrupted(const AgentEnv& env) {
  if (env.session.interrupted()) throw Interrupted();
}

std::string InterruptedText(const AgentEnv& env) {
  return "interrupted by " + client::SignalName(env.session.signal_number());
}

sv1::CaptureResponse Capture(AgentEnv& env) {
  sv1::CaptureResponse image;
  auto ctx = ControllerContext(kCaptureDeadline);
  CheckController(env.ctl->Capture(ctx.get(), sv1::CaptureRequest(), &image), "Capture");
  return image;
}

// The plan request of a round: the capture, every operation whose goals it shows (skip_unfound), and for a round
// after a recovery only the operations left to do, by the task's numbers (PlanTaskRequest.operations): the same
// path as the first plan, the server's goals and yaws (issue 16).
v1::PlanTaskRequest BuildPlanRequest(const AgentOptions& o, const RoundScope& scope, const sv1::CaptureResponse& image) {
  v1::PlanTaskRequest req;
  req.set_task(o.task);
  req.set_skill(o.skill);
  req.set_calibration(o.calibration);
  req.set_dt(o.dt);
  req.set_store(!o.dry_run);
  req.set_image(image.png());
  req.set_skip_unfound(true);
  for (int op : scope.only) req.add_operations(static_cast<std::uint32_t>(op));
  return req;
}

// "match rejected[ again]: pick|place not found: why" for an operation whose goals a capture did not show.
std::string Unfound(const RoundScope& scope, const v1::OperationGoals& g) {
  return "match rejected" + (scope.only.empty() ? std::string() : " " + scope.again) + ": " +
         (g.pick().found() ? "place" : "pick") + " not found: " +
         (g.pick().found() ? g.place().rejection() : g.pick().rejection());
}

// The operations the plan leaves out (the task's numbering): those of the round whose goals the capture did not
// show (`unfound`) and those the planner refused as beyond the arm (`refused`).
void PlanSkips(const v1::Plan& proto, const RoundScope& scope, std::vector<OperationResult>* unfound,
               std::vector<OperationResult>* refused) {
  for (const v1::OperationGoals& g : proto.header().goals().operations()) {
    if (g.pick().found() && g.place().found()) continue;
    const int op = static_cast<int>(g.operation());
    if (!scope.only.empty() && std::find(scope.only.begin(), scope.only.end(), op) == scope.only.end()) continue;
    unfound->push_back(OperationResult{op, Outcome::kSkipped, Unfound(scope, g), 0.0});
  }
  // Operations the planner refused (a pick or place out of the arm's reach) are not in the points.
  for (const v1::OperationArmCheck& c : proto.header().arm_checks()) {
    if (c.planned()) continue;
    OperationResult r;
    r.operation = static_cast<int>(c.operation());
    r.outcome = Outcome::kFailed;
    r.reason = "refused before motion by the planner (" + proto.header().robot_model() + "): " +
               (c.violations().empty() ? std::string("infeasible") : c.violations(0));
    Log().warn("operation {} {}", r.operation, r.reason);
    refused->push_back(r);
  }
}

std::vector<learning::Elbow> AllowedElbows(const std::string& elbow) {
  if (elbow == "left") return {learning::Elbow::kLeft};
  if (elbow == "right") return {learning::Elbow::kRight};
  // Both: each operation on the branch its checks pass on, the arm's own first; a switch only at rest between
  // operations.
  return {learning::Elbow::kRight, learning::Elbow::kLeft};
}

void PrintDryRun(const AgentOptions& o, const TaskPlan& plan, double rate, double slowdown,
                 const std::vector<OperationExecution>& prepared, const std::vector<OperationResult>& skipped) {
  nlohmann::json j;
  j["plan_id"] = plan.id;
  j["rate_hz"] = rate;
  j["slowdown"] = slowdown;
  j["operations"] = nlohmann::json::array();
  for (const OperationExecution& p : prepared) {
    nlohmann::json op{{"operation", p.operation}, {"feasible", p.feasible}};
    if (p.feasible) {
      op["elbow"] = learning::ElbowName(p.elbow);
      op["quarter_turns"] = p.quarter;
      op["slowdown"] = p.ex.slowdown;
      op["setpoints"] = p.ex.task.size();
      op["seconds"] = p.ex.task.duration();
      nlohmann::json moves = nlohmann::json::array();
      for (const PreparatoryMove& m : p.moves) {
        moves.push_back({{"move", m.name}, {"elbow", learning::ElbowName(m.elbow)}, {"seconds", m.stream.duration()}});
      }
      op["moves"] = moves;
    } else {
      op["refusal"] = p.refusal;
    }
    j["operations"].push_back(op);
  }
  for (const OperationResult& r : skipped) {
    j["skipped"].push_back({{"operation", r.operation}, {"reason", r.reason}});
  }
  if (o.json) {
    std::printf("%s\n", j.dump(2).c_str());
    return;
  }
  std::printf("dry run: plan %s checked at %.0f Hz, operation by operation\n", plan.id.c_str(), rate);
  for (const OperationExecution& p : prepared) {
    if (!p.feasible) {
      std::printf("  operation %d: REFUSED %s\n", p.operation, p.refusal.c_str());
      continue;
    }
    for (const PreparatoryMove& m : p.moves) {
      std::printf("  operation %d: move %s on the %s elbow: %llu setpoints, %.3f s\n", p.operation, m.name.c_str(),
                  learning::ElbowName(m.elbow), static_cast<unsigned long long>(m.stream.size()), m.stream.duration());
    }
    std::printf("  operation %d: on the %s elbow, %llu setpoints, %.3f s%s\n", p.operation,
                learning::ElbowName(p.elbow), static_cast<unsigned long long>(p.ex.task.size()), p.ex.task.duration(),
                p.ex.slowdown_note.empty() ? "" : (", " + p.ex.slowdown_note).c_str());
  }
  for (const OperationResult& r : skipped) std::printf("  operation %d: SKIPPED %s\n", r.operation, r.reason.c_str());
}

// Waits until the arm has settled at `target` after a preparatory move; false (with `why`) if it did not.
bool Settle(AgentEnv& env, const learning::JointState& target, const ExecutionOptions& eo, const std::string& move,
            sv1::ControllerState* state, MotionEnd* end, std::string* why) {
  const auto since = Clock::now();
  for (;;) {
    *state = GetState(*env.ctl);
    const learning::JointState at = FromJoints(state->measured_position());
    bool there = state->mode() == sv1::MODE_IDLE;
    for (learning::Joint j : {learning::Joint::kJ1, learning::Joint::kJ2, learning::Joint::kZ, learning::Joint::kR}) {
      there = there && std::abs(at[j] - target[j]) <= kSettleFraction * eo.tolerances.start[j];
    }
    if (there) return true;
    const bool interrupted = env.session.interrupted();
    if (Since(since) > kSettleTimeout_s || interrupted) {
      Log().warn("the arm did not settle after the move {} within {:g} s: {}", move, kSettleTimeout_s,
                 ModeText(*state));
      *end = interrupted ? MotionEnd::kAborted : MotionEnd::kFault;
      *why = interrupted ? InterruptedText(env) : "did not settle after the move " + move;
      return false;
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(kSettlePoll_s));
  }
}

}  // namespace

RoundResult RunRound(const AgentOptions& o, AgentEnv& env, const RoundScope& scope) {
  RoundResult round;
  const double rate = env.rate;
  // 1. Capture.
  const sv1::CaptureResponse image = Capture(env);
  // 2. Plan (a recovery: only the operations left, through the same call).
  const v1::PlanTaskRequest request = BuildPlanRequest(o, scope, image);
  // Reports `ops` with the operations the plan left out, sets the round's operations and its code.
  std::vector<OperationResult> skipped;
  std::vector<OperationResult> unplanned;  // no plan was made for them: in the round's summary, not reported
  auto finish = [&](std::vector<OperationResult> ops, int code_if_ok) {
    ops.insert(ops.end(), skipped.begin(), skipped.end());
    std::sort(ops.begin(), ops.end(), [](const OperationResult& a, const OperationResult& b) {
      return a.operation < b.operation;
    });
    round.summary.operations = ops;
    const bool reported = o.dry_run || ops.empty() || SendReport(env.session, env.cell, round.summary);
    round.summary.operations.insert(round.summary.operations.end(), unplanned.begin(), unplanned.end());
    const int code = code_if_ok != kExitOk ? code_if_ok : ExitCode(round.summary.operations);
    round.code = code == kExitOk && !reported ? kExitRpc : code;
  };
  v1::Plan proto;
  try {
    auto ctx = env.session.Context(kPlanDeadline);
    auto reader = env.session.stub().PlanTask(ctx.get(), request);
    proto = ReadPlan(reader.get());
  } catch (const client::RpcError& e) {
    // A recovery whose capture shows none of the operations left: each skipped with the server's reason.
    if (scope.only.empty() || e.status().error_code() != grpc::StatusCode::FAILED_PRECONDITION) throw;
    Log().warn("nothing left to execute: {}", e.status().error_message());
    for (int op : scope.only) {
      round.unfound.push_back(op);
      unplanned.push_back(OperationResult{op, Outcome::kSkipped,
                                        "match rejected " + scope.again + ": " + e.status().error_message(), 0.0});
    }
    finish({}, kExitOk);
    return round;
  }
  ThrowIfInterrupted(env);
  round.summary.plan_id = proto.header().plan_id();
  std::vector<OperationResult> unfound;
  PlanSkips(proto, scope, &unfound, &skipped);
  for (const OperationResult& r : unfound) round.unfound.push_back(r.operation);
  skipped.insert(skipped.end(), unfound.begin(), unfound.end());
  if (proto.columns().t_size() == 0) {
    Log().warn("nothing to execute: every operation's goals were rejected");
    finish({}, kExitFailed);
    return round;
  }

  // 3. Check, before any motion, against the arm's state now.
  sv1::ControllerState state = GetState(*env.ctl);
  const learning::JointState measured = FromJoints(state.measured_position());
  ExecutionOptions eo;
  eo.rate_hz = rate;
  eo.gripper_dwell_s = o.gripper_dwell_s;
  eo.ease_s = o.ease_s;
  eo.max_slowdown = o.max_slowdown;
  eo.limit_fraction = o.limit_fraction;
  const TaskPlan plan = TaskPlanFromProto(proto);
  // Every operation prepared alone: one that cannot be done is refused with its reasons, the others run.
  std::vector<OperationExecution> prepared = PrepareOperations(plan, measured, eo, AllowedElbows(o.elbow));
  std::vector<OperationResult> refused;
  bool any = false;
  for (const OperationExecution& p : prepared) {
    if (p.feasible) {
      any = true;
      round.elbow = p.elbow;
      round.summary.slowdown = std::max(round.summary.slowdown, p.ex.slowdown);
      if (!p.ex.slowdown_note.empty()) Log().info("operation {}: {}", p.operation, p.ex.slowdown_note);
      if (p.quarter != 0) {
        Log().info("operation {}: the gripper works turned by {} deg (the same square grasp) to keep R within its "
                   "range", p.operation, p.quarter * 90);
      }
      continue;
    }
    std::string lines;
    for (const std::string& line : p.details) lines += "\n  " + line;
    Log().warn("refused operation {} of plan {} before any motion:{}", p.operation, plan.id, lines);
    refused.push_back(OperationResult{p.operation, Outcome::kFailed, "refused before motion: " + p.refusal, 0.0});
  }
  if (!any) {
    finish(refused, kExitInput);
    return round;
  }
  if (o.dry_run) {
    round.dry_run = true;
    PrintDryRun(o, plan, rate, round.summary.slowdown, prepared, skipped);
    round.code = kExitOk;
    return round;
  }

  // 4. Stream, operation by operation: its moves (to its start, or a branch switch), then its own stream.
  std::vector<OperationResult> results = refused;
  MotionEnd end = MotionEnd::kCompleted;
  std::string end_message;
  std::size_t k = 0;
  for (; k < prepared.size(); ++k) {
    const OperationExecution& p = prepared[k];
    if (!p.feasible) continue;
    const std::string id = plan.id + "/op" + std::to_string(p.operation);
    bool moved = true;
    for (const PreparatoryMove& mv : p.moves) {
      const MotionOutcome m = env.streamer.Stream(id + "/" + mv.name, mv.elbow, mv.stream, state, nullptr);
      state = m.last;
      if (m.end != MotionEnd::kCompleted) {
        Log().warn("operation {}: the move {} did not complete: {}", p.operation, mv.name, m.message);
        end = m.end;
        end_message = "the move " + mv.name + " before operation " + std::to_string(p.operation) + ": " + m.message;
        moved = false;
        break;
      }
      if (!Settle(env, mv.stream.points.back().q, eo, mv.name, &state, &end, &end_message)) {
        moved = false;
        break;
      }
    }
    if (!moved) break;
    OperationTracker tracker(p.ex.operations, rate);
    const MotionOutcome m = env.streamer.Stream(id, p.elbow, p.ex.task, state, &tracker);
    state = m.last;
    round.summary.lateness_p99_ms = std::max(round.summary.lateness_p99_ms, m.last.lateness().p99_ms());
    round.summary.rewinds += m.rewinds;
    round.summary.resumes += m.resumes;
    for (const OperationResult& r : tracker.Finish(m.end, m.message)) results.push_back(r);
    if (m.end != MotionEnd::kCompleted) {
      Log().warn("the motion ended: {}", m.message);
      end = m.end;
      if (m.end == MotionEnd::kFault) round.fault = m.last.fault();
      ++k;
      break;
    }
    // The next operation starts from where this one ended.
    if (k + 1 < prepared.size()) state = GetState(*env.ctl);
  }
  // Operations not reached (a motion ended early): skipped, and left for a recovery.
  if (end != MotionEnd::kCompleted) {
    for (; k < prepared.size(); ++k) {
      if (!prepared[k].feasible) continue;
      const int op = prepared[k].operation;
      if (std::any_of(results.begin(), results.end(), [op](const OperationResult& r) { return r.operation == op; })) {
        continue;
      }
      results.push_back(OperationResult{prepared[k].operation,
                                        end == MotionEnd::kAborted ? Outcome::kAborted : Outcome::kSkipped,
                                        end_message.empty() ? "not attempted: an earlier operation's motion ended"
                                                            : "not attempted: " + end_message, 0.0});
    }
  }
  round.end = end;
  // 5. Report.
  finish(results, end == MotionEnd::kAborted ? kExitInterrupted : kExitOk);
  if (round.code == kExitOk && (end == MotionEnd::kFault || end == MotionEnd::kLost)) round.code = kExitFailed;
  if (end == MotionEnd::kFault) {
    for (const OperationResult& r : results) {
      if (r.outcome == Outcome::kSkipped) round.not_attempted.push_back(r.operation);
    }
  }
  return round;
}

std::string Recover(const AgentOptions& o, AgentEnv& env, learning::Elbow elbow, const std::string& motion) {
  {
    sv1::ControllerState after;
    auto ctx = ControllerContext(kResetDeadline);
    const grpc::Status status = env.ctl->Reset(ctx.get(), sv1::ResetRequest(), &after);
    if (!status.ok()) return "Reset: " + client::FormatStatus(status);
  }
  const sv1::ControllerState state = GetState(*env.ctl);
  if (state.mode() != sv1::MODE_IDLE) return "the controller is in " + ModeText(state) + " after Reset";
  const learning::JointState from = FromJoints(state.measured_position());
  ExecutionOptions eo;
  eo.rate_hz = env.rate;
  learning::JointState up = from;
  up.z = std::max(from.z, kRecoveryClearZ_m);
  JointStream stream;
  stream.rate_hz = env.rate;
  const auto dwell = std::max<std::size_t>(1, static_cast<std::size_t>(std::llround(o.gripper_dwell_s * env.rate)));
  for (std::size_t k = 0; k < dwell; ++k) {
    stream.points.push_back(StreamPoint{from, learning::JointState{}, k == 0 ? GripperCommand::kOpen : GripperCommand::kNone, 0});
  }
  const JointStream lift = MinimumJerkMove(from, up, eo);
  stream.points.insert(stream.points.end(), lift.points.begin() + 1, lift.points.end());
  const MotionOutcome m = env.streamer.Stream(motion, elbow, stream, state, nullptr);
  if (m.end != MotionEnd::kCompleted) return "the recovery motion: " + m.message;
  return "";
}

}  // namespace skill::robot_agent
