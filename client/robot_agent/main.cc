// robot-agent: the client beside the arm (issue 5). Captures the scene with the controller's camera, has the
// skill server plan the task in it, checks the plan and turns it into joint setpoints (execution.h), streams
// them to the controller with flow control (flow.h), resumes after a lost connection, stops on SIGINT/SIGTERM,
// and reports the outcome per operation to the skill server.
//
// Exit codes: 0 every executed operation succeeded; 1 bad input or a refused plan; 2 a usage error (cli/conventions.h),
// or a server or controller error; 3 some operation failed; 130 interrupted.
#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <grpcpp/grpcpp.h>
#include <nlohmann/json.hpp>

#include "cli/conventions.h"
#include "client/robot_agent/execution.h"
#include "client/robot_agent/flow.h"
#include "client/robot_agent/plan.h"
#include "client/skill_client.h"
#include "client/trajectory_io.h"
#include "core/error.h"
#include "scara/v1/controller.grpc.pb.h"

namespace skill::robot_agent {
namespace {

namespace sv1 = scara::v1;
using Clock = std::chrono::steady_clock;

constexpr int kExitOk = 0;
constexpr int kExitInput = 1;
constexpr int kExitRpc = 2;
constexpr int kExitFailed = 3;
constexpr int kExitInterrupted = 130;

struct AgentOptions {
  client::ConnectionFlags server;
  std::string controller;
  std::string task, skill, calibration, cell;
  std::string elbow;  // "", "left", "right"
  double rate_hz = 0.0;
  double dt = 0.02;
  double gripper_dwell_s = 0.35;
  double ease_s = 0.3;
  double lookahead_s = 0.5;
  double reconnect_timeout_s = 10.0;
  double max_slowdown = 5.0;
  double limit_fraction = 1.0;
  bool reset = false;
  bool json = false;
  bool dry_run = false;
  std::string recover = "jams";  // "none", "jams", "faults"
};

// ---- signals: a sigwait thread, no RPCs in a handler ----------------------------------------------------------

std::atomic<bool> g_interrupted{false};
std::atomic<int> g_signal{0};
std::mutex g_call_mutex;
std::weak_ptr<grpc::ClientContext> g_server_call;  // the skill-server call in flight, cancelled by a signal

void WatchSignals(sigset_t set) {
  for (;;) {
    int sig = 0;
    if (sigwait(&set, &sig) != 0) continue;
    if (g_interrupted.exchange(true)) {
      std::fprintf(stderr, "robot-agent: second signal: exiting at once (the controller holds on the lost stream)\n");
      std::_Exit(kExitInterrupted);
    }
    g_signal = sig;
    std::fprintf(stderr, "robot-agent: %s: stopping (a second signal exits at once)\n",
                 sig == SIGINT ? "SIGINT" : "SIGTERM");
    std::shared_ptr<grpc::ClientContext> call;
    {
      std::lock_guard<std::mutex> lock(g_call_mutex);
      call = g_server_call.lock();
    }
    if (call) call->TryCancel();
  }
}

std::string SignalName() { return g_signal.load() == SIGTERM ? "SIGTERM" : "SIGINT"; }

class Interrupted : public std::runtime_error {
 public:
  Interrupted() : std::runtime_error("interrupted") {}
};

void ThrowIfInterrupted() {
  if (g_interrupted) throw Interrupted();
}

double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

// ---- calls ------------------------------------------------------------------------------------------------------

std::shared_ptr<grpc::ClientContext> ServerCall(const client::Connection& c, std::chrono::milliseconds deadline) {
  ThrowIfInterrupted();
  auto ctx = std::make_shared<grpc::ClientContext>();
  if (!c.token.empty()) ctx->AddMetadata("authorization", "Bearer " + c.token);
  ctx->set_deadline(std::chrono::system_clock::now() + deadline);
  std::lock_guard<std::mutex> lock(g_call_mutex);
  g_server_call = ctx;
  return ctx;
}

std::unique_ptr<grpc::ClientContext> ControllerCall(std::chrono::milliseconds deadline) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + deadline);
  return ctx;
}

// A controller call's failure, kept apart from the skill server's in messages.
class ControllerError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

void CheckController(const grpc::Status& status, const char* call) {
  if (!status.ok()) throw ControllerError(std::string("controller ") + call + ": " + client::FormatStatus(status));
}

sv1::ControllerState GetState(sv1::Controller::Stub& ctl) {
  sv1::ControllerState st;
  auto ctx = ControllerCall(std::chrono::seconds(5));
  CheckController(ctl.GetState(ctx.get(), sv1::GetStateRequest(), &st), "GetState");
  return st;
}

learning::JointState FromJoints(const sv1::Joints& j) { return learning::JointState{j.j1(), j.j2(), j.z(), j.r()}; }

void ToJoints(const learning::JointState& q, sv1::Joints* out) {
  out->set_j1(q.j1);
  out->set_j2(q.j2);
  out->set_z(q.z);
  out->set_r(q.r);
}

std::string ModeText(const sv1::ControllerState& st) {
  std::string s = sv1::Mode_Name(st.mode());
  if (st.mode() == sv1::MODE_HOLD) s += " (" + sv1::HoldReason_Name(st.hold_reason()) + ")";
  if (st.mode() == sv1::MODE_FAULT) s += " (" + sv1::FaultCode_Name(st.fault()) + ": " + st.fault_message() + ")";
  if (!st.motion().empty()) s += ", motion '" + st.motion() + "'";
  return s;
}

std::string FaultText(const sv1::ControllerState& st) {
  if (st.mode() == sv1::MODE_ESTOP) return "emergency stop (MODE_ESTOP)";
  return sv1::FaultCode_Name(st.fault()) + ": " + st.fault_message();
}

// ---- streaming a motion -------------------------------------------------------------------------------------------

struct MotionOutcome {
  MotionEnd end = MotionEnd::kCompleted;
  std::string message;
  sv1::ControllerState last;
  std::uint64_t rewinds = 0;
  std::uint64_t resumes = 0;
};

sv1::GripperCommand ToProto(GripperCommand g) {
  switch (g) {
    case GripperCommand::kOpen: return sv1::GRIPPER_COMMAND_OPEN;
    case GripperCommand::kClose: return sv1::GRIPPER_COMMAND_CLOSE;
    case GripperCommand::kNone: break;
  }
  return sv1::GRIPPER_COMMAND_UNSPECIFIED;
}

// The controlled stop on a signal: Stop (not emergency), then wait until the arm is held.
void StopAndWaitHeld(sv1::Controller::Stub& ctl, const std::string& motion, OperationTracker* tracker,
                     sv1::ControllerState* last) {
  sv1::StopRequest req;
  req.set_emergency(false);
  sv1::ControllerState st;
  auto ctx = ControllerCall(std::chrono::seconds(2));
  const grpc::Status status = ctl.Stop(ctx.get(), req, &st);
  if (!status.ok()) {
    std::fprintf(stderr, "robot-agent: controller Stop: %s (the controller holds on the lost stream)\n",
                 client::FormatStatus(status).c_str());
    return;
  }
  const auto start = Clock::now();
  while (Seconds(start) < 5.0) {
    try {
      st = GetState(ctl);
    } catch (const ControllerError& e) {
      std::fprintf(stderr, "robot-agent: %s\n", e.what());
      return;
    }
    *last = st;
    if (tracker != nullptr && st.motion() == motion) {
      tracker->Observe(st.last_executed_seq(), st.gripper().holding(), st.gripper().closed(), st.time());
    }
    const bool still = std::abs(st.measured_velocity().j1()) < 1e-3 && std::abs(st.measured_velocity().j2()) < 1e-3 &&
                       std::abs(st.measured_velocity().z()) < 1e-4 && std::abs(st.measured_velocity().r()) < 1e-3;
    if (st.mode() != sv1::MODE_RUNNING && st.rate_scale() <= 0.0 && still) {
      std::fprintf(stderr, "robot-agent: held after %.3f s: %s\n", Seconds(start), ModeText(st).c_str());
      return;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::fprintf(stderr, "robot-agent: the arm did not come to rest within 5 s of Stop: %s\n", ModeText(st).c_str());
}

// Streams `stream` as motion `motion` (see the file comment of flow.h); returns how it ended.
MotionOutcome RunMotion(sv1::Controller::Stub& ctl, const std::string& motion, learning::Elbow elbow,
                        const JointStream& stream, const AgentOptions& o, const sv1::ControllerState& initial,
                        OperationTracker* tracker) {
  FlowParams params;
  params.rate_hz = stream.rate_hz;
  params.lookahead_s = o.lookahead_s;
  params.batch_size = std::max<std::size_t>(1, static_cast<std::size_t>(std::llround(0.02 * stream.rate_hz)));
  params.capacity = std::max<std::uint32_t>(1, initial.buffer_capacity());
  BatchScheduler scheduler(stream.size(), params);
  MotionOutcome out;
  out.last = initial;
  const auto t0 = Clock::now();
  bool resume = false;
  std::string last_error;

  auto observe = [&](const sv1::ControllerState& st, std::optional<MotionOutcome>* done) {
    out.last = st;
    const bool ours = st.motion() == motion;
    if (ours) {
      scheduler.OnState(st.last_received_seq(), st.last_executed_seq(), st.buffer_capacity(), Seconds(t0));
      // A gap (a batch lost before it) or a batch that did not fit: go on at once from where the controller is.
      if (scheduler.OnRefusals(st.refused_batches(), st.last_received_seq(), st.last_executed_seq())) {
        std::fprintf(stderr, "robot-agent: a batch was refused (%s); going on from seq %llu\n",
                     st.last_refusal().c_str(), static_cast<unsigned long long>(st.last_received_seq() + 1));
      }
      if (tracker != nullptr) {
        tracker->Observe(st.last_executed_seq(), st.gripper().holding(), st.gripper().closed(), st.time());
      }
    }
    if (st.mode() == sv1::MODE_FAULT || st.mode() == sv1::MODE_ESTOP) {
      *done = out;
      (*done)->end = MotionEnd::kFault;
      (*done)->message = FaultText(st);
    } else if (ours && st.motion_done()) {
      *done = out;
      (*done)->end = MotionEnd::kCompleted;
    } else if (ours && st.mode() == sv1::MODE_HOLD && st.hold_reason() == sv1::HOLD_REASON_STOP) {
      *done = out;
      (*done)->end = MotionEnd::kAborted;
      (*done)->message = "stopped at the controller (a controlled stop not asked for by this agent)";
    }
  };

  for (;;) {
    // ---- one stream -------------------------------------------------------------------------------------------
    grpc::ClientContext ctx;
    std::unique_ptr<grpc::ClientReaderWriter<sv1::SetpointBatch, sv1::ControllerState>> rw = ctl.Stream(&ctx);
    std::mutex mu;
    std::condition_variable cv;
    std::deque<sv1::ControllerState> inbox;
    bool closed = false;
    std::thread reader([&] {
      sv1::ControllerState st;
      while (rw->Read(&st)) {
        std::lock_guard<std::mutex> lock(mu);
        inbox.push_back(st);
        cv.notify_one();
      }
      std::lock_guard<std::mutex> lock(mu);
      closed = true;
      cv.notify_one();
    });
    std::optional<MotionOutcome> done;
    bool first = true;
    bool broken = false;
    bool interrupted = false;
    while (!done) {
      if (g_interrupted) {
        interrupted = true;
        break;
      }
      std::deque<sv1::ControllerState> got;
      bool now_closed = false;
      {
        std::unique_lock<std::mutex> lock(mu);
        cv.wait_for(lock, std::chrono::milliseconds(2), [&] { return !inbox.empty() || closed; });
        got.swap(inbox);
        now_closed = closed;
      }
      for (const sv1::ControllerState& st : got) {
        if (!done) observe(st, &done);
      }
      if (done) break;
      if (now_closed) {
        broken = true;
        break;
      }
      while (auto b = scheduler.Next(Seconds(t0))) {
        sv1::SetpointBatch batch;
        if (first) {
          batch.set_motion(motion);
          batch.set_elbow(elbow == learning::Elbow::kLeft ? sv1::ELBOW_LEFT : sv1::ELBOW_RIGHT);
          batch.set_resume(resume);
        }
        for (std::uint64_t seq = b->first; seq <= b->last; ++seq) {
          const StreamPoint& p = stream.points[seq - 1];
          sv1::Setpoint* sp = batch.add_setpoints();
          sp->set_seq(seq);
          sp->set_t(static_cast<double>(seq - 1) / stream.rate_hz);
          ToJoints(p.q, sp->mutable_position());
          ToJoints(p.qd, sp->mutable_velocity());
          sp->set_gripper(ToProto(p.gripper));
        }
        batch.set_end(b->last == stream.size());
        if (!rw->Write(batch)) {
          broken = true;
          break;
        }
        scheduler.MarkSent(*b, Seconds(t0));
        first = false;
      }
      // A resume after every setpoint was received: open the stream with an empty end batch.
      if (first && resume && scheduler.all_sent()) {
        sv1::SetpointBatch batch;
        batch.set_motion(motion);
        batch.set_elbow(elbow == learning::Elbow::kLeft ? sv1::ELBOW_LEFT : sv1::ELBOW_RIGHT);
        batch.set_resume(true);
        batch.set_end(true);
        if (!rw->Write(batch)) broken = true;
        first = false;
      }
      if (broken) break;
    }
    if (interrupted) StopAndWaitHeld(ctl, motion, tracker, &out.last);
    rw->WritesDone();
    ctx.TryCancel();
    reader.join();
    const grpc::Status status = rw->Finish();
    if (!status.ok() && status.error_code() != grpc::StatusCode::CANCELLED) last_error = client::FormatStatus(status);
    out.rewinds = scheduler.rewinds();
    if (interrupted) {
      out.end = MotionEnd::kAborted;
      out.message = "interrupted by " + SignalName();
      return out;
    }
    if (done) {
      done->rewinds = out.rewinds;
      done->resumes = out.resumes;
      return *done;
    }

    // ---- the stream broke: reach the controller again, and resume the held motion -------------------------
    std::fprintf(stderr, "robot-agent: the setpoint stream broke (%s); reconnecting for up to %.1f s\n",
                 last_error.empty() ? "closed by the controller" : last_error.c_str(), o.reconnect_timeout_s);
    const auto lost_at = Clock::now();
    double backoff = 0.05;
    bool reopen = false;
    while (!reopen) {
      if (g_interrupted) {
        StopAndWaitHeld(ctl, motion, tracker, &out.last);
        out.end = MotionEnd::kAborted;
        out.message = "interrupted by " + SignalName();
        return out;
      }
      if (Seconds(lost_at) > o.reconnect_timeout_s) {
        out.end = MotionEnd::kLost;
        out.message = "lost the controller: not resumable within " + std::to_string(o.reconnect_timeout_s) +
                      " s (" + (last_error.empty() ? ModeText(out.last) : last_error) + ")";
        return out;
      }
      sv1::ControllerState st;
      auto gctx = ControllerCall(std::chrono::seconds(1));
      const grpc::Status s = ctl.GetState(gctx.get(), sv1::GetStateRequest(), &st);
      if (!s.ok()) {
        last_error = "GetState: " + client::FormatStatus(s);
        std::this_thread::sleep_for(std::chrono::duration<double>(backoff));
        backoff = std::min(1.0, backoff * 2.0);
        continue;
      }
      std::optional<MotionOutcome> finished;
      observe(st, &finished);
      if (finished) {
        finished->rewinds = out.rewinds;
        finished->resumes = out.resumes;
        return *finished;
      }
      if (st.motion() == motion && st.mode() == sv1::MODE_HOLD) {
        scheduler.RestartAfter(st.last_received_seq(), st.last_executed_seq());
        resume = true;
        ++out.resumes;
        std::fprintf(stderr, "robot-agent: resuming motion '%s' from seq %llu (%s)\n", motion.c_str(),
                     static_cast<unsigned long long>(st.last_received_seq() + 1), ModeText(st).c_str());
        reopen = true;
      } else if (st.motion() == motion && st.mode() == sv1::MODE_RUNNING) {
        // It has not noticed the lost stream yet (it holds within 3 cycles), or another stream is ours.
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      } else if (st.mode() == sv1::MODE_IDLE && st.motion() != motion && scheduler.last_received() == 0) {
        scheduler.RestartAfter(0, 0);  // the motion never opened: start it afresh
        resume = false;
        reopen = true;
      } else {
        out.end = MotionEnd::kLost;
        out.message = "cannot resume: the controller is in " + ModeText(st);
        return out;
      }
    }
  }
}

// ---- report and output ----------------------------------------------------------------------------------------------

v1::Outcome ToProto(Outcome o) {
  switch (o) {
    case Outcome::kSucceeded: return v1::OUTCOME_SUCCEEDED;
    case Outcome::kFailed: return v1::OUTCOME_FAILED;
    case Outcome::kAborted: return v1::OUTCOME_ABORTED;
    case Outcome::kSkipped: return v1::OUTCOME_SKIPPED;
  }
  return v1::OUTCOME_UNSPECIFIED;
}

struct RunSummary {
  std::string plan_id;             // the (first) plan's id
  std::vector<std::string> plans;  // every plan executed: the first, then one per recovery
  std::vector<OperationResult> operations;
  double lateness_p99_ms = 0.0;
  double slowdown = 1.0;
  std::uint64_t rewinds = 0, resumes = 0;
  int recoveries = 0;
};

void Print(const RunSummary& s, bool json) {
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
    std::printf("%s\n", j.dump(2).c_str());
    return;
  }
  std::printf("plan %s:\n", s.plan_id.c_str());
  for (const OperationResult& r : s.operations) {
    std::printf("  operation %d: %-9s %6.2f s%s%s\n", r.operation, OutcomeName(r.outcome), r.seconds,
                r.reason.empty() ? "" : "  ", r.reason.c_str());
  }
  std::printf("  setpoint lateness p99 %.3f ms, slowdown %.2fx, %llu rewinds, %llu resumes, %d recoveries\n",
              s.lateness_p99_ms, s.slowdown, static_cast<unsigned long long>(s.rewinds),
              static_cast<unsigned long long>(s.resumes), s.recoveries);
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

// Returns false (after saying why) if the report could not be stored.
bool Report(v1::SkillService::Stub& server, const client::Connection& c, const std::string& cell,
            const RunSummary& s) {
  if (s.plan_id.empty()) {
    std::fprintf(stderr, "robot-agent: the plan was not stored (no plan id): no execution report\n");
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
  // The report goes out even after a signal: a fresh context the signal does not cancel.
  grpc::ClientContext ctx;
  if (!c.token.empty()) ctx.AddMetadata("authorization", "Bearer " + c.token);
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  v1::ExecutionReport stored;
  const grpc::Status status = server.ReportExecution(&ctx, report, &stored);
  if (!status.ok()) {
    std::fprintf(stderr, "robot-agent: ReportExecution: %s\n", client::FormatStatus(status).c_str());
    return false;
  }
  return true;
}

// ---- the run ----------------------------------------------------------------------------------------------------------

// What every round of a run shares: the connections and the controller's rate.
struct Env {
  client::Connection connection;
  std::unique_ptr<v1::SkillService::Stub> server;
  std::unique_ptr<sv1::Controller::Stub> ctl;
  std::string cell;
  double rate = 0.0;
};

// What one round (capture, plan, check, stream, report) did.
struct RoundResult {
  RunSummary summary;  // its plan and its operations, in the task's numbering
  int code = kExitOk;  // the round's exit code
  bool dry_run = false;
  MotionEnd end = MotionEnd::kCompleted;
  sv1::FaultCode fault = sv1::FAULT_NONE;  // the controller's fault, when the motion ended in one
  learning::Elbow elbow = learning::Elbow::kLeft;
  std::vector<int> not_attempted;  // task operations the fault left unattempted
};

// The fault kinds `--recover` goes on after: "jams" a tracking fault (a peg stuck in a hole's mouth, the arm
// unable to follow), "faults" every fault but an e-stop; "none" stops at the first.
bool Recoverable(const std::string& recover, sv1::FaultCode fault) {
  if (recover == "jams") return fault == sv1::FAULT_TRACKING;
  if (recover == "faults") return fault != sv1::FAULT_NONE;
  return false;
}

// One round. `only` empty: every operation, its goals found in a new capture by PlanTask; otherwise just
// these task operations, their goals found in a new capture (GeneralizeGoals) and planned as explicit goals.
RoundResult RunRound(const AgentOptions& o, Env& env, const std::vector<int>& only) {
  RoundResult round;
  const double rate = env.rate;
  // 1. Capture.
  sv1::CaptureResponse image;
  {
    auto ctx = ControllerCall(std::chrono::seconds(10));
    CheckController(env.ctl->Capture(ctx.get(), sv1::CaptureRequest(), &image), "Capture");
  }
  // 2. Plan.
  v1::PlanTaskRequest req;
  req.set_task(o.task);
  req.set_skill(o.skill);
  req.set_calibration(o.calibration);
  req.set_dt(o.dt);
  req.set_store(!o.dry_run);
  std::vector<int> task_operation;  // explicit plans: the task's number of the plan's operation k + 1
  std::vector<OperationResult> unfound;  // task numbering
  if (only.empty()) {
    req.set_image(image.png());
    req.set_skip_unfound(true);
  } else {
    v1::GeneralizeGoalsRequest greq;
    greq.set_task(o.task);
    greq.set_calibration(o.calibration);
    greq.set_image(image.png());
    v1::GeneralizedGoals goals;
    {
      auto ctx = ServerCall(env.connection, std::chrono::minutes(2));
      const grpc::Status status = env.server->GeneralizeGoals(ctx.get(), greq, &goals);
      if (!status.ok()) throw client::RpcError(status);
    }
    for (int op : only) {
      const v1::OperationGoals* g = nullptr;
      for (const v1::OperationGoals& candidate : goals.operations()) {
        if (static_cast<int>(candidate.operation()) == op) g = &candidate;
      }
      if (g == nullptr || !g->pick().found() || !g->place().found()) {
        const std::string why = g == nullptr ? "the task has no such operation"
                                : !g->pick().found() ? "pick not found: " + g->pick().rejection()
                                                     : "place not found: " + g->place().rejection();
        unfound.push_back(OperationResult{op, Outcome::kSkipped, "match rejected after recovery: " + why, 0.0});
        continue;
      }
      v1::ExplicitGoal* e = req.mutable_explicit_goals()->add_operations();
      *e->mutable_pick() = g->pick().point();
      *e->mutable_place() = g->place().point();
      const double pick_yaw = std::isfinite(g->pick_yaw_rad()) ? g->pick_yaw_rad() : 0.0;
      e->set_pick_yaw_rad(pick_yaw);
      e->set_gripper_rotation_rad(std::isfinite(g->place_yaw_rad()) ? g->place_yaw_rad() - pick_yaw
                                                                    : g->gripper_rotation_rad());
      task_operation.push_back(op);
    }
  }
  // The task's number of the plan's operation `k` (1-based).
  const auto to_task = [&](int k) {
    return task_operation.empty() || k < 1 || k > static_cast<int>(task_operation.size()) ? k : task_operation[k - 1];
  };
  // Reports `ops` (the plan's numbering) with the operations not found, sets the round's operations in the
  // task's numbering and its code.
  std::vector<OperationResult> skipped;  // the plan's numbering
  auto finish = [&](std::vector<OperationResult> ops, int code_if_ok) {
    ops.insert(ops.end(), skipped.begin(), skipped.end());
    std::sort(ops.begin(), ops.end(), [](const OperationResult& a, const OperationResult& b) {
      return a.operation < b.operation;
    });
    round.summary.operations = ops;
    const bool reported = o.dry_run || ops.empty() || Report(*env.server, env.connection, env.cell, round.summary);
    for (OperationResult& r : round.summary.operations) r.operation = to_task(r.operation);
    round.summary.operations.insert(round.summary.operations.end(), unfound.begin(), unfound.end());
    const int code = code_if_ok != kExitOk ? code_if_ok : ExitCode(round.summary.operations);
    round.code = code == kExitOk && !reported ? kExitRpc : code;
    return round;
  };
  if (!only.empty() && task_operation.empty()) {
    std::fprintf(stderr, "robot-agent: nothing left to execute: no remaining operation's goals were found\n");
    return finish({}, kExitOk);
  }
  v1::Plan proto;
  {
    auto ctx = ServerCall(env.connection, std::chrono::minutes(2));
    auto reader = env.server->PlanTask(ctx.get(), req);
    proto = ReadPlan(reader.get());
  }
  ThrowIfInterrupted();
  round.summary.plan_id = proto.id();
  for (const v1::OperationGoals& g : proto.goals().operations()) {
    if (g.pick().found() && g.place().found()) continue;
    OperationResult r;
    r.operation = static_cast<int>(g.operation());
    r.outcome = Outcome::kSkipped;
    r.reason = std::string("match rejected: ") + (g.pick().found() ? "place" : "pick") + " not found: " +
               (g.pick().found() ? g.place().rejection() : g.pick().rejection());
    skipped.push_back(r);
  }
  // Issue 14: operations the planner refused (a pick or place out of the arm's reach) are not in the points.
  for (const v1::OperationArmCheck& c : proto.arm_checks()) {
    if (c.planned()) continue;
    OperationResult r;
    r.operation = static_cast<int>(c.operation());
    r.outcome = Outcome::kFailed;
    r.reason = "refused before motion by the planner (" + proto.robot_model() + "): " +
               (c.violations().empty() ? std::string("infeasible") : c.violations(0));
    std::fprintf(stderr, "robot-agent: operation %d %s\n", r.operation, r.reason.c_str());
    skipped.push_back(r);
  }
  if (proto.points_size() == 0) {
    std::fprintf(stderr, "robot-agent: nothing to execute: every operation's goals were rejected\n");
    return finish({}, kExitFailed);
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
  // The elbows allowed: as given, else both (issue 14: each operation on the branch its checks pass on, the
  // arm's own first; a switch only at rest between operations).
  std::vector<learning::Elbow> elbows;
  if (o.elbow == "left") {
    elbows = {learning::Elbow::kLeft};
  } else if (o.elbow == "right") {
    elbows = {learning::Elbow::kRight};
  } else {
    elbows = {learning::Elbow::kRight, learning::Elbow::kLeft};
  }
  const TaskPlan plan = TaskPlanFromProto(proto);
  // Every operation prepared alone: one that cannot be done is refused with its reasons, the others run.
  std::vector<OperationExecution> prepared = PrepareOperations(plan, measured, eo, elbows);
  std::vector<OperationResult> refused;
  bool any = false;
  for (const OperationExecution& p : prepared) {
    if (p.feasible) {
      any = true;
      round.elbow = p.elbow;
      round.summary.slowdown = std::max(round.summary.slowdown, p.ex.slowdown);
      if (!p.ex.slowdown_note.empty()) {
        std::fprintf(stderr, "robot-agent: operation %d: %s\n", p.operation, p.ex.slowdown_note.c_str());
      }
      if (p.quarter != 0) {
        std::fprintf(stderr, "robot-agent: operation %d: the gripper works turned by %d deg (the same square grasp) "
                             "to keep R within its range\n", p.operation, p.quarter * 90);
      }
      continue;
    }
    std::fprintf(stderr, "robot-agent: refused operation %d of plan %s before any motion:\n", p.operation,
                 plan.id.c_str());
    for (const std::string& line : p.details) std::fprintf(stderr, "  %s\n", line.c_str());
    refused.push_back(OperationResult{p.operation, Outcome::kFailed, "refused before motion: " + p.refusal, 0.0});
  }
  if (!any) {
    finish(refused, kExitInput);
    return round;
  }

  if (o.dry_run) {
    round.dry_run = true;
    nlohmann::json j;
    j["plan_id"] = plan.id;
    j["rate_hz"] = rate;
    j["slowdown"] = round.summary.slowdown;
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
    } else {
      std::printf("dry run: plan %s checked at %.0f Hz, operation by operation\n", plan.id.c_str(), rate);
      for (const OperationExecution& p : prepared) {
        if (!p.feasible) {
          std::printf("  operation %d: REFUSED %s\n", p.operation, p.refusal.c_str());
          continue;
        }
        for (const PreparatoryMove& m : p.moves) {
          std::printf("  operation %d: move %s on the %s elbow: %llu setpoints, %.3f s\n", p.operation, m.name.c_str(),
                      learning::ElbowName(m.elbow), static_cast<unsigned long long>(m.stream.size()),
                      m.stream.duration());
        }
        std::printf("  operation %d: on the %s elbow, %llu setpoints, %.3f s%s\n", p.operation,
                    learning::ElbowName(p.elbow), static_cast<unsigned long long>(p.ex.task.size()),
                    p.ex.task.duration(), p.ex.slowdown_note.empty() ? "" : (", " + p.ex.slowdown_note).c_str());
      }
      for (const OperationResult& r : skipped) std::printf("  operation %d: SKIPPED %s\n", r.operation, r.reason.c_str());
    }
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
      const MotionOutcome m = RunMotion(*env.ctl, id + "/" + mv.name, mv.elbow, mv.stream, o, state, nullptr);
      state = m.last;
      if (m.end != MotionEnd::kCompleted) {
        std::fprintf(stderr, "robot-agent: operation %d: the move %s did not complete: %s\n", p.operation,
                     mv.name.c_str(), m.message.c_str());
        end = m.end;
        end_message = "the move " + mv.name + " before operation " + std::to_string(p.operation) + ": " + m.message;
        moved = false;
        break;
      }
      // The arm must have settled where the next motion starts (the controller checks it against its first setpoint).
      const learning::JointState target = mv.stream.points.back().q;
      const auto since = Clock::now();
      for (;;) {
        state = GetState(*env.ctl);
        const learning::JointState at = FromJoints(state.measured_position());
        bool there = state.mode() == sv1::MODE_IDLE;
        for (learning::Joint j : {learning::Joint::kJ1, learning::Joint::kJ2, learning::Joint::kZ, learning::Joint::kR}) {
          there = there && std::abs(at[j] - target[j]) <= 0.5 * eo.tolerances.start[j];
        }
        if (there) break;
        if (Seconds(since) > 2.0 || g_interrupted) {
          std::fprintf(stderr, "robot-agent: the arm did not settle after the move %s within 2 s: %s\n", mv.name.c_str(),
                       ModeText(state).c_str());
          end = g_interrupted ? MotionEnd::kAborted : MotionEnd::kFault;
          end_message = g_interrupted ? "interrupted by " + SignalName() : "did not settle after the move " + mv.name;
          moved = false;
          break;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
      if (!moved) break;
    }
    if (!moved) break;
    OperationTracker tracker(p.ex.operations, rate);
    const MotionOutcome m = RunMotion(*env.ctl, id, p.elbow, p.ex.task, o, state, &tracker);
    state = m.last;
    round.summary.lateness_p99_ms = std::max(round.summary.lateness_p99_ms, m.last.lateness().p99_ms());
    round.summary.rewinds += m.rewinds;
    round.summary.resumes += m.resumes;
    for (const OperationResult& r : tracker.Finish(m.end, m.message)) results.push_back(r);
    if (m.end != MotionEnd::kCompleted) {
      std::fprintf(stderr, "robot-agent: the motion ended: %s\n", m.message.c_str());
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
      if (r.outcome == Outcome::kSkipped) round.not_attempted.push_back(to_task(r.operation));
    }
  }
  return round;
}

// After a fault: reset the controller, open the gripper where the arm stands (letting go of what it held) and
// lift the tool straight up to the homes' height, clear of the cell. Returns "" or why it could not.
std::string Recover(const AgentOptions& o, Env& env, learning::Elbow elbow, const std::string& motion) {
  {
    sv1::ControllerState after;
    auto ctx = ControllerCall(std::chrono::seconds(5));
    const grpc::Status status = env.ctl->Reset(ctx.get(), sv1::ResetRequest(), &after);
    if (!status.ok()) return "Reset: " + client::FormatStatus(status);
  }
  const sv1::ControllerState state = GetState(*env.ctl);
  if (state.mode() != sv1::MODE_IDLE) return "the controller is in " + ModeText(state) + " after Reset";
  const learning::JointState from = FromJoints(state.measured_position());
  ExecutionOptions eo;
  eo.rate_hz = env.rate;
  learning::JointState up = from;
  constexpr double kClearZ = 0.15;  // the homes' height: above every peg and the base
  up.z = std::max(from.z, kClearZ);
  JointStream stream;
  stream.rate_hz = env.rate;
  const auto dwell = std::max<std::size_t>(1, static_cast<std::size_t>(std::llround(o.gripper_dwell_s * env.rate)));
  for (std::size_t k = 0; k < dwell; ++k) {
    stream.points.push_back(StreamPoint{from, learning::JointState{}, k == 0 ? GripperCommand::kOpen : GripperCommand::kNone, 0});
  }
  const JointStream lift = MinimumJerkMove(from, up, eo);
  stream.points.insert(stream.points.end(), lift.points.begin() + 1, lift.points.end());
  const MotionOutcome m = RunMotion(*env.ctl, motion, elbow, stream, o, state, nullptr);
  if (m.end != MotionEnd::kCompleted) return "the recovery motion: " + m.message;
  return "";
}

int Run(const AgentOptions& o) {
  Env env;
  env.connection = client::ResolveConnection(o.server);
  if (o.controller.find(':') == std::string::npos) {
    throw client::InputError("--controller: '" + o.controller + "' has no port, expected HOST:PORT");
  }
  env.server = v1::SkillService::NewStub(client::CreateChannel(env.connection));
  env.ctl = sv1::Controller::NewStub(grpc::CreateChannel(o.controller, grpc::InsecureChannelCredentials()));
  env.cell = o.cell;
  if (env.cell.empty()) {
    char host[256] = {};
    env.cell = ::gethostname(host, sizeof host - 1) == 0 ? host : "cell";
  }

  // The controller first: it must be ready before anything is planned.
  sv1::ControllerState state = GetState(*env.ctl);
  if (state.mode() != sv1::MODE_IDLE) {
    if (!o.reset) {
      throw ControllerError("the controller is in " + ModeText(state) + ", not MODE_IDLE: give --reset to reset it");
    }
    sv1::ControllerState after;
    auto ctx = ControllerCall(std::chrono::seconds(5));
    CheckController(env.ctl->Reset(ctx.get(), sv1::ResetRequest(), &after), "Reset");
    state = GetState(*env.ctl);
  }
  env.rate = o.rate_hz > 0.0 ? o.rate_hz : state.rate_hz();
  if (!(env.rate > 0.0)) {
    throw ControllerError("the controller reports no control rate (rate_hz " + std::to_string(state.rate_hz()) + ")");
  }
  if (!o.dry_run && std::abs(env.rate - state.rate_hz()) > 1e-9) {
    throw client::InputError("--rate " + std::to_string(env.rate) + " Hz: the controller runs at " +
                             std::to_string(state.rate_hz()) + " Hz and refuses setpoints at another period");
  }

  // Rounds: the whole task, then (after a fault --recover goes on after) the operations it left unattempted.
  RunSummary merged;
  int code = kExitOk;
  std::vector<int> only;
  for (int round_number = 1;; ++round_number) {
    const RoundResult round = RunRound(o, env, only);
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
    if (round.end != MotionEnd::kFault || round.not_attempted.empty() || !Recoverable(o.recover, round.fault) ||
        g_interrupted) {
      break;
    }
    std::fprintf(stderr, "robot-agent: recovering (--recover %s): letting go, lifting, then operations", o.recover.c_str());
    for (int op : round.not_attempted) std::fprintf(stderr, " %d", op);
    std::fprintf(stderr, " from a new capture\n");
    const std::string why = Recover(o, env, round.elbow, round.summary.plan_id + "/recover");
    if (!why.empty()) {
      std::fprintf(stderr, "robot-agent: could not recover: %s\n", why.c_str());
      break;
    }
    ++merged.recoveries;
    only = round.not_attempted;
  }
  std::sort(merged.operations.begin(), merged.operations.end(),
            [](const OperationResult& a, const OperationResult& b) { return a.operation < b.operation; });
  Print(merged, o.json);
  if (code == kExitOk) code = ExitCode(merged.operations);
  return code;
}

}  // namespace
}  // namespace skill::robot_agent

int main(int argc, char** argv) {
  using namespace skill::robot_agent;
  // Block the signals in every thread (gRPC's too, created later) and take them in one thread with sigwait.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  std::thread(WatchSignals, set).detach();

  AgentOptions o;
  CLI::App app{"robot-agent: capture the cell, plan the task on the skill server, check it, stream it to the "
               "SCARA controller, report the outcome"};
  skill::cli::Prepare(app, "robot-agent");
  app.add_option("--server", o.server.server,
                 "skill server HOST:PORT, or several replicas HOST:PORT,HOST:PORT,... (default: $SKILL_SERVER)");
  app.add_option("--token", o.server.token, "bearer token (default: $SKILL_TOKEN)");
  app.add_option("--token-file", o.server.token_file, "file whose first line is the bearer token");
  app.add_option("--controller", o.controller, "the arm's controller HOST:PORT (scara.v1.Controller)")->required();
  app.add_option("--task", o.task, "the task to execute")->required();
  app.add_option("--skill", o.skill, "the skill that moves between the goals")->required();
  app.add_option("--calibration", o.calibration, "the stored camera calibration (default: \"default\")");
  app.add_option("--cell", o.cell, "this cell's name in the execution report (default: the host name)");
  app.add_option("--elbow", o.elbow, "elbow branch (default: the one the arm is on)")
      ->check(CLI::IsMember({"left", "right"}));
  app.add_option("--rate", o.rate_hz, "setpoint rate, Hz (default: the controller's)");
  app.add_option("--gripper-dwell", o.gripper_dwell_s, "wait at each gripper event, s")->capture_default_str();
  app.add_option("--ease", o.ease_s, "re-time each stretch between gripper events to start and end at rest over "
                                     "this much of its plan time, s (0: off)")->capture_default_str();
  app.add_option("--lookahead", o.lookahead_s, "motion kept buffered ahead in the controller, s")->capture_default_str();
  app.add_option("--reconnect-timeout", o.reconnect_timeout_s, "give up resuming after a lost connection after, s")
      ->capture_default_str();
  app.add_option("--max-slowdown", o.max_slowdown, "refuse a plan needing more slow-down than this")
      ->capture_default_str();
  app.add_option("--limit-fraction", o.limit_fraction,
                 "keep joint speeds and accelerations within this fraction of the limits (slowing the plan down "
                 "where needed), in (0, 1]")
      ->capture_default_str()
      ->check(CLI::Range(0.01, 1.0));
  app.add_option("--dt", o.dt, "plan resolution, s")->capture_default_str();
  app.add_flag("--reset", o.reset, "reset a controller found in HOLD, FAULT or ESTOP before starting");
  app.add_flag("--json", o.json, "print the outcome as JSON");
  app.add_flag("--dry-run", o.dry_run, "capture, plan and check; print what would be streamed; no motion");
  app.add_option("--recover", o.recover, "after a fault: 'jams' (a tracking fault: a peg stuck in a hole's mouth), "
                                         "'faults' (any but an e-stop) or 'none': reset, let go, lift straight up "
                                         "and go on with the operations not yet attempted, from a new capture")
      ->check(CLI::IsMember({"none", "jams", "faults"}))
      ->capture_default_str();
  if (const std::optional<int> code = skill::cli::Parse(app, argc, argv)) return *code;
  try {
    return Run(o);
  } catch (const Interrupted&) {
    std::fprintf(stderr, "robot-agent: interrupted before any motion\n");
    return kExitInterrupted;
  } catch (const skill::client::InputError& e) {
    std::fprintf(stderr, "robot-agent: error: %s\n", e.what());
    return kExitInput;
  } catch (const PlanError& e) {
    std::fprintf(stderr, "robot-agent: error: %s\n", e.what());
    return kExitInput;
  } catch (const skill::client::RpcError& e) {
    if (g_interrupted && e.status().error_code() == grpc::StatusCode::CANCELLED) {
      std::fprintf(stderr, "robot-agent: interrupted before any motion\n");
      return kExitInterrupted;
    }
    std::fprintf(stderr, "robot-agent: skill server: %s\n", e.what());
    try {
      const std::string next = skill::client::NextStep(e.status(), skill::client::ResolveConnection(o.server));
      if (!next.empty()) std::fprintf(stderr, "robot-agent: hint: %s\n", next.c_str());
    } catch (const std::exception&) {
    }
    const auto code = e.status().error_code();
    return code == grpc::StatusCode::INVALID_ARGUMENT || code == grpc::StatusCode::NOT_FOUND ||
                   code == grpc::StatusCode::FAILED_PRECONDITION
               ? kExitInput
               : kExitRpc;
  } catch (const ControllerError& e) {
    std::fprintf(stderr, "robot-agent: %s\n", e.what());
    return kExitRpc;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "robot-agent: error: %s\n", e.what());
    return kExitRpc;
  }
}
