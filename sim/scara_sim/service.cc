#include "sim/scara_sim/service.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "sim/cell.h"
#include "sim/photo_scenes.h"
#include "sim/scara_sim/call_log.h"

namespace skill::sim {

namespace v1 = ::scara::v1;
using Clock = std::chrono::steady_clock;
using grpc::Status;
using grpc::StatusCode;

namespace {

// How often an open stream gets the state without asking, and how often the ticker looks.
constexpr auto kStatePeriod = std::chrono::milliseconds(20);
constexpr auto kTickerPeriod = std::chrono::milliseconds(2);

v1::Joints ToProto(const learning::JointState& q) {
  v1::Joints j;
  j.set_j1(q.j1);
  j.set_j2(q.j2);
  j.set_z(q.z);
  j.set_r(q.r);
  return j;
}

learning::JointState FromProto(const v1::Joints& j) { return {j.j1(), j.j2(), j.z(), j.r()}; }

v1::Mode ToProto(ControllerMode m) {
  switch (m) {
    case ControllerMode::kIdle: return v1::MODE_IDLE;
    case ControllerMode::kRunning: return v1::MODE_RUNNING;
    case ControllerMode::kHold: return v1::MODE_HOLD;
    case ControllerMode::kFault: return v1::MODE_FAULT;
    case ControllerMode::kEstop: return v1::MODE_ESTOP;
  }
  return v1::MODE_UNSPECIFIED;
}

v1::HoldReason ToProto(HoldReason r) {
  switch (r) {
    case HoldReason::kNone: return v1::HOLD_REASON_UNSPECIFIED;
    case HoldReason::kStreamLost: return v1::HOLD_REASON_STREAM_LOST;
    case HoldReason::kStarved: return v1::HOLD_REASON_STARVED;
    case HoldReason::kStop: return v1::HOLD_REASON_STOP;
  }
  return v1::HOLD_REASON_UNSPECIFIED;
}

std::string Quote(const std::string& s) { return "\"" + s + "\""; }

}  // namespace

void ToProto(const ControllerState& s, v1::ControllerState* out) {
  out->set_mode(ToProto(s.mode));
  out->set_fault(static_cast<v1::FaultCode>(static_cast<int>(s.fault)));
  out->set_fault_message(s.fault_message);
  out->set_hold_reason(ToProto(s.hold_reason));
  out->set_motion(s.motion);
  out->set_last_received_seq(s.last_received_seq);
  out->set_last_executed_seq(s.last_executed_seq);
  out->set_buffer_depth(s.buffer_depth);
  out->set_buffer_capacity(s.buffer_capacity);
  out->set_rate_hz(s.rate_hz);
  out->set_cycle(s.cycle);
  out->set_time(s.time);
  out->set_motion_time(s.motion_time);
  *out->mutable_measured_position() = ToProto(s.measured_position);
  *out->mutable_measured_velocity() = ToProto(s.measured_velocity);
  *out->mutable_commanded_position() = ToProto(s.commanded_position);
  *out->mutable_commanded_velocity() = ToProto(s.commanded_velocity);
  out->set_tool_x(s.tool.x);
  out->set_tool_y(s.tool.y);
  out->set_tool_z(s.tool.z);
  out->set_tool_yaw(s.tool.yaw);
  out->mutable_gripper()->set_opening_m(s.gripper_opening_m);
  out->mutable_gripper()->set_closed(s.gripper_closed);
  out->mutable_gripper()->set_holding(s.gripper_holding);
  out->set_motion_done(s.motion_done);
  out->set_hold_cycle(s.hold_cycle);
  out->set_stream_lost_cycle(s.stream_lost_cycle);
  out->mutable_lateness()->set_cycles(s.lateness.cycles);
  out->mutable_lateness()->set_p50_ms(1e3 * s.lateness.p50_s);
  out->mutable_lateness()->set_p99_ms(1e3 * s.lateness.p99_s);
  out->mutable_lateness()->set_max_ms(1e3 * s.lateness.max_s);
  out->set_rate_scale(s.rate_scale);
  out->set_refused_batches(s.refused_batches);
  out->set_last_refusal(s.last_refusal);
}

// ---- The setpoint stream ----------------------------------------------------------------------------------

// One stream at a time (SimShared::active). Every callback and the ticker's Poll run under SimShared::mu.
// Reads one batch at a time: a delayed batch or a stall holds back the next read (a late batch cannot be
// overtaken on one stream), and the ticker resumes reading when it is due.
class StreamReactor final : public grpc::ServerBidiReactor<v1::SetpointBatch, v1::ControllerState> {
 public:
  StreamReactor(SimShared& shared, grpc::CallbackServerContext* ctx)
      : shared_(shared), log_(*shared.log, "Stream", ctx) {
    std::lock_guard<std::recursive_mutex> lock(shared_.mu);
    if (shared_.active != nullptr) {
      EndStream(Status(StatusCode::FAILED_PRECONDITION,
                       "another setpoint stream is open (motion '" + shared_.controller.State().motion +
                           "'): one stream at a time"),
                /*lost=*/false);
      return;
    }
    shared_.active = this;
    owner_ = true;
    ContinueReading();
  }

  void OnReadDone(bool ok) override {
    std::lock_guard<std::recursive_mutex> lock(shared_.mu);
    reading_ = false;
    if (finishing_) return;
    if (!ok) {
      read_closed_ = true;
      Send();  // the final state
      EndStream(Status::OK, /*lost=*/true);
      return;
    }
    ++batches_;
    StreamFaults& f = shared_.faults;
    if (f.drop_batches > 0) {
      --f.drop_batches;
      ++dropped_;
      shared_.log->warn("fault injection: dropped batch {} (from seq {})", batches_,
                        in_.setpoints_size() > 0 ? in_.setpoints(0).seq() : 0);
      ContinueReading();
      return;
    }
    if (f.delay_batches > 0) {
      --f.delay_batches;
      ++delayed_;
      pending_ = in_;
      has_pending_ = true;
      pending_at_ = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(f.delay_s));
      return;  // the ticker processes it when due, then reads on
    }
    if (f.stall_s > 0.0) {
      resume_read_at_ = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(f.stall_s));
      shared_.log->warn("fault injection: stalling the stream for {:.3f} s", f.stall_s);
      f.stall_s = 0.0;
    }
    Process(in_);
    ContinueReading();
  }

  void OnWriteDone(bool ok) override {
    std::lock_guard<std::recursive_mutex> lock(shared_.mu);
    writing_ = false;
    if (!ok && !finishing_) {
      EndStream(Status(StatusCode::CANCELLED, "the client went away"), /*lost=*/true);
      return;
    }
    if (finishing_) {
      DoFinish();
      return;
    }
    if (dirty_) Send();
  }

  void OnCancel() override {
    std::lock_guard<std::recursive_mutex> lock(shared_.mu);
    EndStream(Status(StatusCode::CANCELLED, "cancelled by the client"), /*lost=*/true);
  }

  void OnDone() override {
    {
      std::lock_guard<std::recursive_mutex> lock(shared_.mu);
      if (owner_ && shared_.active == this) shared_.active = nullptr;
      std::ostringstream detail;
      detail << "motion=" << Quote(motion_) << " batches=" << batches_ << " setpoints=" << setpoints_
             << " refused=" << refused_ << " dropped=" << dropped_ << " delayed=" << delayed_;
      log_.Done(final_status_, detail.str());
    }
    delete this;
  }

  // The ticker, every few ms under SimShared::mu.
  void Poll(Clock::time_point now) {
    if (finishing_) return;
    if (has_pending_ && now >= pending_at_) {
      has_pending_ = false;
      Process(pending_);
      ContinueReading();
    }
    if (!reading_ && !has_pending_ && !read_closed_ && !finishing_) ContinueReading();
    if (!finishing_ && now - last_sent_ >= kStatePeriod) Send();
  }

 private:
  void ContinueReading() {
    if (finishing_ || reading_ || read_closed_ || has_pending_) return;
    if (Clock::now() < resume_read_at_) return;  // stalled: the ticker reads on later
    reading_ = true;
    StartRead(&in_);
  }

  void Send() {
    if (finishing_) return;
    if (writing_) {
      dirty_ = true;
      return;
    }
    dirty_ = false;
    out_.Clear();
    ToProto(shared_.controller.State(), &out_);
    writing_ = true;
    last_sent_ = Clock::now();
    StartWrite(&out_);
  }

  void Process(const v1::SetpointBatch& batch) {
    Controller& c = shared_.controller;
    if (!opened_) {
      const ControllerState state = c.State();
      if (batch.motion().empty()) {
        EndStream(Status(StatusCode::INVALID_ARGUMENT, "motion: empty in the stream's first batch"), false);
        return;
      }
      learning::Elbow elbow = learning::Elbow::kRight;
      switch (batch.elbow()) {
        case v1::ELBOW_LEFT: elbow = learning::Elbow::kLeft; break;
        case v1::ELBOW_RIGHT: elbow = learning::Elbow::kRight; break;
        case v1::ELBOW_UNSPECIFIED:
          if (!batch.resume()) {
            EndStream(Status(StatusCode::INVALID_ARGUMENT,
                             "elbow: ELBOW_UNSPECIFIED in the first batch of new motion '" + batch.motion() +
                                 "' (set ELBOW_LEFT or ELBOW_RIGHT)"),
                      false);
            return;
          }
          elbow = state.elbow;
          break;
        default:
          EndStream(Status(StatusCode::INVALID_ARGUMENT, "elbow: unknown value " + std::to_string(batch.elbow())),
                    false);
          return;
      }
      const ControlResult open = c.Open(batch.motion(), elbow, batch.resume());
      if (!open.ok()) {
        EndStream(ToStatus(open), false);
        return;
      }
      opened_ = true;
      motion_ = batch.motion();
      shared_.log->info("stream opened: motion={} elbow={} resume={}", Quote(motion_), learning::ElbowName(elbow),
                        batch.resume());
    } else if (!batch.motion().empty() && batch.motion() != motion_) {
      EndStream(Status(StatusCode::INVALID_ARGUMENT, "motion: '" + batch.motion() + "' in a later batch of the stream of '" +
                                                         motion_ + "' (name it in the first batch only)"),
                true);
      return;
    }
    std::vector<Setpoint> setpoints;
    setpoints.reserve(static_cast<std::size_t>(batch.setpoints_size()));
    for (int i = 0; i < batch.setpoints_size(); ++i) {
      const v1::Setpoint& in = batch.setpoints(i);
      Setpoint sp;
      sp.seq = in.seq();
      sp.t = in.t();
      sp.position = FromProto(in.position());
      sp.velocity = FromProto(in.velocity());
      switch (in.gripper()) {
        case v1::GRIPPER_COMMAND_UNSPECIFIED: sp.gripper = GripperCommand::kKeep; break;
        case v1::GRIPPER_COMMAND_OPEN: sp.gripper = GripperCommand::kOpen; break;
        case v1::GRIPPER_COMMAND_CLOSE: sp.gripper = GripperCommand::kClose; break;
        default:
          EndStream(Status(StatusCode::INVALID_ARGUMENT, "setpoints[" + std::to_string(i) + "] (seq " +
                                                             std::to_string(in.seq()) + ").gripper: unknown value " +
                                                             std::to_string(in.gripper())),
                    true);
          return;
      }
      setpoints.push_back(sp);
    }
    const ControlResult r = c.Push(setpoints, batch.end());
    switch (r.code) {
      case ControlCode::kOk:
        setpoints_ += setpoints.size();
        if (batch.end()) ended_ = true;
        Send();
        return;
      case ControlCode::kRefused:
        ++refused_;
        shared_.log->warn("stream: motion={} refused a batch: {}", Quote(motion_), r.message);
        Send();
        return;
      case ControlCode::kFaulted:
        shared_.log->error("stream: motion={} FAULT: {}", Quote(motion_), r.message);
        Send();
        return;
      case ControlCode::kInvalidArgument:
      case ControlCode::kFailedPrecondition:
        EndStream(ToStatus(r), true);
        return;
    }
  }

  // Finishes the call once no write is in flight; `lost`: tell the controller the stream is gone.
  void EndStream(const Status& status, bool lost) {
    if (finishing_) return;
    finishing_ = true;
    final_status_ = status;
    if (lost && opened_) shared_.controller.StreamLost();
    if (!writing_) DoFinish();
  }

  void DoFinish() {
    if (finished_) return;
    finished_ = true;
    // Free the slot before the client can see the status: its next stream must not find this one open.
    if (owner_ && shared_.active == this) shared_.active = nullptr;
    Finish(final_status_);
  }

  SimShared& shared_;
  CallLog log_;
  bool owner_ = false;
  bool opened_ = false;
  bool ended_ = false;
  std::string motion_;
  v1::SetpointBatch in_;
  v1::SetpointBatch pending_;
  bool has_pending_ = false;
  Clock::time_point pending_at_{};
  Clock::time_point resume_read_at_{};
  v1::ControllerState out_;
  bool reading_ = false;
  bool read_closed_ = false;
  bool writing_ = false;
  bool dirty_ = false;
  bool finishing_ = false;
  bool finished_ = false;
  Status final_status_;
  Clock::time_point last_sent_{};
  std::uint64_t batches_ = 0, setpoints_ = 0, refused_ = 0, dropped_ = 0, delayed_ = 0;
};

// ---- Shared state and the ticker --------------------------------------------------------------------------

SimShared::SimShared(Controller& c, std::shared_ptr<spdlog::logger> l) : controller(c), log(std::move(l)) {
  ticker_ = std::thread([this] {
    while (!stop_.load()) {
      {
        std::lock_guard<std::recursive_mutex> lock(mu);
        if (active != nullptr) active->Poll(Clock::now());
      }
      std::this_thread::sleep_for(kTickerPeriod);
    }
  });
}

SimShared::~SimShared() { StopTicker(); }

void SimShared::StopTicker() {
  stop_.store(true);
  if (ticker_.joinable()) ticker_.join();
}

const TopCamera& SimShared::camera() {
  std::lock_guard<std::mutex> lock(camera_mu_);
  if (!camera_) camera_ = std::make_unique<TopCamera>(SimulatedCameraCalibration(), look_);
  return *camera_;
}

CellScene SimShared::RandomLayout(std::uint64_t seed) const {
  return look_.style == SceneStyle::kPhoto ? PhotoRandomLayout(seed) : RandomScene(seed);
}

void SimShared::SetExposure(const CellScene& layout, std::uint64_t shot_seed) {
  if (look_.style != SceneStyle::kPhoto) return;
  PhotoFaultRanges ranges;
  ranges.camera_height_spread = 0.0;
  const PhotoShot shot = PhotoShotOf(layout, shot_seed, SimulatedCameraCalibration(), ranges);
  std::lock_guard<std::mutex> lock(exposure_mu_);
  exposure_lighting_ = shot.scene.lighting;
  exposure_faults_ = shot.faults;
}

std::shared_ptr<const std::string> SimShared::CapturePng(const CellScene& scene) {
  const TopCamera& c = camera();
  CellScene exposed = scene;
  CameraFaults faults;
  {
    std::lock_guard<std::mutex> lock(exposure_mu_);
    if (exposure_lighting_) {
      exposed.lighting = *exposure_lighting_;
      faults = exposure_faults_;
    }
  }
  // Everything the image depends on that changes while the simulator runs.
  std::vector<double> key = {exposed.base.x, exposed.base.y, exposed.base.yaw, exposed.geometry.clearance_m,
                             exposed.lighting.gain, exposed.lighting.gradient_per_m.x(),
                             exposed.lighting.gradient_per_m.y(), exposed.lighting.noise_sigma,
                             static_cast<double>(exposed.lighting.noise_seed), faults.blur_sigma_px,
                             static_cast<double>(faults.jpeg_quality)};
  for (const PegState& p : exposed.pegs) {
    key.insert(key.end(), {static_cast<double>(p.placement), p.pose.x, p.pose.y, p.pose.yaw,
                           static_cast<double>(p.hole), p.top_z});
  }
  if (faults.distractor) {
    const Distractor& d = *faults.distractor;
    key.insert(key.end(), {d.pose.x, d.pose.y, d.pose.yaw, d.side_m, d.height_m});
  }
  // To a micrometre and a microradian: a resting peg in the physics world drifts by far less between two
  // captures, and moves the image by far less than a thousandth of a pixel.
  for (double& v : key) v = std::round(v * 1e6);
  std::lock_guard<std::mutex> lock(capture_mu_);
  if (captured_png_ && key == captured_key_) return captured_png_;
  const cv::Mat image = c.Render(exposed, faults);
  std::vector<unsigned char> png;
  if (!cv::imencode(".png", image, png)) throw std::runtime_error("PNG encoding failed");
  captured_png_ = std::make_shared<const std::string>(png.begin(), png.end());
  captured_key_ = std::move(key);
  return captured_png_;
}

// ---- Controller -------------------------------------------------------------------------------------------

grpc::ServerBidiReactor<v1::SetpointBatch, v1::ControllerState>* ControllerServiceImpl::Stream(
    grpc::CallbackServerContext* ctx) {
  return new StreamReactor(shared_, ctx);
}

grpc::ServerUnaryReactor* ControllerServiceImpl::GetState(grpc::CallbackServerContext* ctx,
                                                          const v1::GetStateRequest*, v1::ControllerState* resp) {
  CallLog log(*shared_.log, "GetState", ctx);
  ToProto(shared_.controller.State(), resp);
  return Finish(ctx, log, Status::OK);
}

grpc::ServerUnaryReactor* ControllerServiceImpl::Stop(grpc::CallbackServerContext* ctx, const v1::StopRequest* req,
                                                      v1::ControllerState* resp) {
  CallLog log(*shared_.log, "Stop", ctx);
  shared_.controller.Stop(req->emergency());
  ToProto(shared_.controller.State(), resp);
  return Finish(ctx, log, Status::OK, req->emergency() ? "emergency=true" : "emergency=false");
}

grpc::ServerUnaryReactor* ControllerServiceImpl::Reset(grpc::CallbackServerContext* ctx, const v1::ResetRequest*,
                                                       v1::ControllerState* resp) {
  CallLog log(*shared_.log, "Reset", ctx);
  // A hold still braking finishes within the braking time: wait for it rather than refuse.
  const auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(
                                           2.0 * shared_.controller.options().braking_time_s + 0.5));
  ControlResult r = shared_.controller.Reset();
  while (!r.ok() && shared_.controller.State().mode != ControllerMode::kRunning && Clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    r = shared_.controller.Reset();
  }
  ToProto(shared_.controller.State(), resp);
  return Finish(ctx, log, ToStatus(r));
}

grpc::ServerUnaryReactor* ControllerServiceImpl::SetGripper(grpc::CallbackServerContext* ctx,
                                                            const v1::SetGripperRequest* req,
                                                            v1::ControllerState* resp) {
  CallLog log(*shared_.log, "SetGripper", ctx);
  if (req->command() != v1::GRIPPER_COMMAND_OPEN && req->command() != v1::GRIPPER_COMMAND_CLOSE) {
    return Finish(ctx, log,
                  Status(StatusCode::INVALID_ARGUMENT, "command: " + std::to_string(req->command()) +
                                                           " (GRIPPER_COMMAND_OPEN or GRIPPER_COMMAND_CLOSE)"));
  }
  const ControlResult r = shared_.controller.SetGripper(req->command() == v1::GRIPPER_COMMAND_CLOSE);
  ToProto(shared_.controller.State(), resp);
  return Finish(ctx, log, ToStatus(r), req->command() == v1::GRIPPER_COMMAND_CLOSE ? "command=close" : "command=open");
}

grpc::ServerUnaryReactor* ControllerServiceImpl::Capture(grpc::CallbackServerContext* ctx, const v1::CaptureRequest*,
                                                         v1::CaptureResponse* resp) {
  CallLog log(*shared_.log, "Capture", ctx);
  CellScene scene;
  double time = 0.0;
  shared_.controller.WithWorld([&](const CellWorld& world) { scene = world.scene(); });
  time = shared_.controller.State().time;
  std::string hidden;
  {
    std::lock_guard<std::recursive_mutex> lock(shared_.mu);
    CaptureFaults& f = shared_.capture_faults;
    if (f.hidden_captures > 0) {
      --f.hidden_captures;
      scene.pegs[static_cast<std::size_t>(f.hidden_peg)] = PegRemoved();
      hidden = " hidden_peg=" + std::to_string(f.hidden_peg);
    }
  }
  try {
    // The scene's own lighting and noise draw: the same world state gives the same bytes (reproducible runs).
    const std::shared_ptr<const std::string> png = shared_.CapturePng(scene);
    const TopCamera& camera = shared_.camera();
    resp->set_png(*png);
    resp->set_width(static_cast<std::uint32_t>(camera.width()));
    resp->set_height(static_cast<std::uint32_t>(camera.height()));
    resp->set_time(time);
    return Finish(ctx, log, Status::OK, "bytes=" + std::to_string(png->size()) + hidden);
  } catch (const std::exception& e) {
    return Finish(ctx, log, Status(StatusCode::INTERNAL, std::string("render: ") + e.what()));
  }
}

}  // namespace skill::sim
