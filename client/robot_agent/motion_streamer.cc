#include "client/robot_agent/motion_streamer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <memory>
#include <mutex>
#include <thread>

#include "client/robot_agent/log.h"
#include "client/skill_client.h"

namespace skill::robot_agent {
namespace {

using Clock = std::chrono::steady_clock;

double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

void SleepFor(double seconds) { std::this_thread::sleep_for(std::chrono::duration<double>(seconds)); }

}  // namespace

// The state of one motion across its streams (the first and every resumed one).
struct MotionStreamer::Run {
  const std::string& motion;
  learning::Elbow elbow;
  const JointStream& stream;
  OperationTracker* tracker;
  BatchScheduler scheduler;
  MotionOutcome out;
  Clock::time_point t0 = Clock::now();
  bool resume = false;     // the next stream resumes a held motion
  std::string last_error;  // the last stream's or GetState's failure

  double now() const { return Since(t0); }

  // A state report: feeds the scheduler and the tracker; sets `*done` when the motion ended.
  void Observe(const sv1::ControllerState& st, std::optional<MotionOutcome>* done) {
    out.last = st;
    const bool ours = st.motion() == motion;
    if (ours) {
      scheduler.OnState(st.last_received_seq(), st.last_executed_seq(), st.buffer_capacity(), now());
      // A gap (a batch lost before it) or a batch that did not fit: go on at once from where the controller is.
      if (scheduler.OnRefusals(st.refused_batches(), st.last_received_seq(), st.last_executed_seq())) {
        Log().warn("a batch was refused ({}); going on from seq {}", st.last_refusal(), st.last_received_seq() + 1);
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
  }

  // The batch opening a stream names the motion, its elbow and whether it resumes.
  void Open(sv1::SetpointBatch* batch) const {
    batch->set_motion(motion);
    batch->set_elbow(ToProto(elbow));
    batch->set_resume(resume);
  }

  MotionOutcome Finished(MotionOutcome done) const {
    done.rewinds = out.rewinds;
    done.resumes = out.resumes;
    return done;
  }
};

MotionStreamer::MotionStreamer(sv1::Controller::StubInterface& controller, StreamerParams params,
                               Interruption interruption)
    : ctl_(controller), params_(params), interruption_(std::move(interruption)) {}

bool MotionStreamer::interrupted() const { return interruption_.requested && interruption_.requested(); }

std::string MotionStreamer::why() const { return interruption_.why ? interruption_.why() : "interrupted"; }

void MotionStreamer::StopAndWaitHeld(const std::string& motion, OperationTracker* tracker,
                                     sv1::ControllerState* last) {
  sv1::StopRequest req;
  req.set_emergency(false);
  sv1::ControllerState st;
  auto ctx = ControllerContext(kStopDeadline);
  const grpc::Status status = ctl_.Stop(ctx.get(), req, &st);
  if (!status.ok()) {
    Log().error("controller Stop: {} (the controller holds on the lost stream)", client::FormatStatus(status));
    return;
  }
  const auto start = Clock::now();
  while (Since(start) < params_.stop_rest_timeout_s) {
    try {
      st = GetState(ctl_);
    } catch (const ControllerError& e) {
      Log().error("{}", e.what());
      return;
    }
    *last = st;
    if (tracker != nullptr && st.motion() == motion) {
      tracker->Observe(st.last_executed_seq(), st.gripper().holding(), st.gripper().closed(), st.time());
    }
    if (st.mode() != sv1::MODE_RUNNING && st.rate_scale() <= 0.0 && AtRest(st, params_.still)) {
      Log().info("held after {:.3f} s: {}", Since(start), ModeText(st));
      return;
    }
    SleepFor(params_.stop_poll_s);
  }
  Log().warn("the arm did not come to rest within {:g} s of Stop: {}", params_.stop_rest_timeout_s, ModeText(st));
}

MotionStreamer::StreamEnd MotionStreamer::StreamOnce(Run& run, std::optional<MotionOutcome>* done) {
  grpc::ClientContext ctx;
  std::unique_ptr<grpc::ClientReaderWriterInterface<sv1::SetpointBatch, sv1::ControllerState>> rw = ctl_.Stream(&ctx);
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
  const JointStream& stream = run.stream;
  const auto report_wait = std::chrono::duration<double>(params_.report_wait_s);
  bool first = true;
  StreamEnd end = StreamEnd::kDone;
  while (!*done) {
    if (interrupted()) {
      end = StreamEnd::kInterrupted;
      break;
    }
    std::deque<sv1::ControllerState> got;
    bool now_closed = false;
    {
      std::unique_lock<std::mutex> lock(mu);
      cv.wait_for(lock, report_wait, [&] { return !inbox.empty() || closed; });
      got.swap(inbox);
      now_closed = closed;
    }
    for (const sv1::ControllerState& st : got) {
      if (!*done) run.Observe(st, done);
    }
    if (*done) break;
    if (now_closed) {
      end = StreamEnd::kBroken;
      break;
    }
    bool broken = false;
    while (auto b = run.scheduler.Next(run.now())) {
      sv1::SetpointBatch batch;
      if (first) run.Open(&batch);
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
      run.scheduler.MarkSent(*b, run.now());
      first = false;
    }
    // A resume after every setpoint was received: open the stream with an empty end batch.
    if (!broken && first && run.resume && run.scheduler.all_sent()) {
      sv1::SetpointBatch batch;
      run.Open(&batch);
      batch.set_end(true);
      if (!rw->Write(batch)) broken = true;
      first = false;
    }
    if (broken) {
      end = StreamEnd::kBroken;
      break;
    }
  }
  if (end == StreamEnd::kInterrupted) StopAndWaitHeld(run.motion, run.tracker, &run.out.last);
  rw->WritesDone();
  ctx.TryCancel();
  reader.join();
  const grpc::Status status = rw->Finish();
  if (!status.ok() && status.error_code() != grpc::StatusCode::CANCELLED) run.last_error = client::FormatStatus(status);
  run.out.rewinds = run.scheduler.rewinds();
  return end;
}

bool MotionStreamer::Reconnect(Run& run, std::optional<MotionOutcome>* done) {
  Log().warn("the setpoint stream broke ({}); reconnecting for up to {:.1f} s",
             run.last_error.empty() ? "closed by the controller" : run.last_error, params_.reconnect_timeout_s);
  const auto lost_at = Clock::now();
  double backoff = params_.reconnect_backoff_first_s;
  for (;;) {
    if (interrupted()) {
      StopAndWaitHeld(run.motion, run.tracker, &run.out.last);
      *done = run.out;
      (*done)->end = MotionEnd::kAborted;
      (*done)->message = why();
      return false;
    }
    if (Since(lost_at) > params_.reconnect_timeout_s) {
      *done = run.out;
      (*done)->end = MotionEnd::kLost;
      (*done)->message = "lost the controller: not resumable within " + std::to_string(params_.reconnect_timeout_s) +
                         " s (" + (run.last_error.empty() ? ModeText(run.out.last) : run.last_error) + ")";
      return false;
    }
    sv1::ControllerState st;
    auto gctx = ControllerContext(kReconnectProbeDeadline);
    const grpc::Status s = ctl_.GetState(gctx.get(), sv1::GetStateRequest(), &st);
    if (!s.ok()) {
      run.last_error = "GetState: " + client::FormatStatus(s);
      SleepFor(backoff);
      backoff = std::min(params_.reconnect_backoff_max_s, backoff * 2.0);
      continue;
    }
    std::optional<MotionOutcome> finished;
    run.Observe(st, &finished);
    if (finished) {
      *done = run.Finished(*finished);
      return false;
    }
    if (st.motion() == run.motion && st.mode() == sv1::MODE_HOLD) {
      run.scheduler.RestartAfter(st.last_received_seq(), st.last_executed_seq());
      run.resume = true;
      ++run.out.resumes;
      Log().info("resuming motion '{}' from seq {} ({})", run.motion, st.last_received_seq() + 1, ModeText(st));
      return true;
    }
    if (st.motion() == run.motion && st.mode() == sv1::MODE_RUNNING) {
      // It has not noticed the lost stream yet (it holds within 3 cycles), or another stream is ours.
      SleepFor(params_.reconnect_running_wait_s);
    } else if (st.mode() == sv1::MODE_IDLE && st.motion() != run.motion && run.scheduler.last_received() == 0) {
      run.scheduler.RestartAfter(0, 0);  // the motion never opened: start it afresh
      run.resume = false;
      return true;
    } else {
      *done = run.out;
      (*done)->end = MotionEnd::kLost;
      (*done)->message = "cannot resume: the controller is in " + ModeText(st);
      return false;
    }
  }
}

MotionOutcome MotionStreamer::Stream(const std::string& motion, learning::Elbow elbow, const JointStream& stream,
                                     const sv1::ControllerState& initial, OperationTracker* tracker) {
  FlowParams flow;
  flow.rate_hz = stream.rate_hz;
  flow.lookahead_s = params_.lookahead_s;
  flow.batch_size =
      std::max<std::size_t>(1, static_cast<std::size_t>(std::llround(params_.batch_period_s * stream.rate_hz)));
  flow.capacity = std::max<std::uint32_t>(1, initial.buffer_capacity());
  Run run{motion, elbow, stream, tracker, BatchScheduler(stream.size(), flow), MotionOutcome{}, Clock::now(), false, {}};
  run.out.last = initial;
  for (;;) {
    std::optional<MotionOutcome> done;
    const StreamEnd end = StreamOnce(run, &done);
    if (end == StreamEnd::kInterrupted) {
      run.out.end = MotionEnd::kAborted;
      run.out.message = why();
      return run.out;
    }
    if (done) return run.Finished(*done);
    std::optional<MotionOutcome> ended;
    if (!Reconnect(run, &ended)) return *ended;
  }
}

}  // namespace skill::robot_agent
