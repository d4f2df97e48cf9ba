// The controller's commands (Stop, Reset, the gripper, a scene), its control cycle (Advance, Tick: the path
// clock, holds, the watchdog, tracking and collision faults) and its state. The setpoint intake (a motion's
// opening and every batch checked on arrival) is in controller_setpoints.cc.
#include "sim/controller.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/error.h"
#include "sim/controller_internal.h"

namespace skill::sim {
namespace {

using namespace controller_internal;

}  // namespace

const char* ControllerModeName(ControllerMode mode) {
  switch (mode) {
    case ControllerMode::kIdle: return "IDLE";
    case ControllerMode::kRunning: return "RUNNING";
    case ControllerMode::kHold: return "HOLD";
    case ControllerMode::kFault: return "FAULT";
    case ControllerMode::kEstop: return "ESTOP";
  }
  return "unknown";
}

const char* HoldReasonName(HoldReason reason) {
  switch (reason) {
    case HoldReason::kNone: return "none";
    case HoldReason::kStreamLost: return "stream lost";
    case HoldReason::kStarved: return "starved";
    case HoldReason::kStop: return "stop";
  }
  return "unknown";
}

const char* FaultCodeName(FaultCode code) {
  switch (code) {
    case FaultCode::kNone: return "none";
    case FaultCode::kUnreachable: return "unreachable";
    case FaultCode::kWrongElbow: return "wrong elbow";
    case FaultCode::kNan: return "nan";
    case FaultCode::kCollision: return "collision";
    case FaultCode::kJointLimit: return "joint limit";
    case FaultCode::kSpeedLimit: return "speed limit";
    case FaultCode::kSequence: return "sequence";
    case FaultCode::kStartMismatch: return "start mismatch";
    case FaultCode::kTracking: return "tracking";
  }
  return "unknown";
}

void ControllerOptions::CheckInvariants() const {
  auto positive = [](double v, const char* field) {
    SKILL_THROW_UNLESS(std::isfinite(v) && v > 0.0, "ControllerOptions." << field << " must be finite and > 0, got " << v);
  };
  auto nonneg = [](double v, const char* field) {
    SKILL_THROW_UNLESS(std::isfinite(v) && v >= 0.0, "ControllerOptions." << field << " must be finite and >= 0, got " << v);
  };
  positive(rate_hz, "rate_hz");
  SKILL_THROW_UNLESS(buffer_capacity > 0, "ControllerOptions.buffer_capacity must be > 0, got " << buffer_capacity);
  positive(braking_time_s, "braking_time_s");
  nonneg(speed_margin, "speed_margin");
  nonneg(accel_margin, "accel_margin");
  SKILL_THROW_UNLESS(watchdog_margin_cycles >= 1,
                     "ControllerOptions.watchdog_margin_cycles must be >= 1, got " << watchdog_margin_cycles);
  nonneg(resume_hysteresis_s, "resume_hysteresis_s");
  for (Joint j : kJoints) {
    positive(start_tolerance[j], (std::string("start_tolerance.") + learning::JointName(j)).c_str());
    positive(tracking_tolerance[j], (std::string("tracking_tolerance.") + learning::JointName(j)).c_str());
  }
  positive(lateness_bin_s, "lateness_bin_s");
  SKILL_THROW_UNLESS(std::isfinite(lateness_range_s) && lateness_range_s >= lateness_bin_s &&
                         lateness_range_s / lateness_bin_s <= 1e7,
                     "ControllerOptions.lateness_range_s must be finite, >= lateness_bin_s and at most 1e7 bins, got "
                         << lateness_range_s);
}

JointState HomeJoints() { return JointState{0.0, 0.0, 0.15, 0.0}; }

Controller::Controller(std::unique_ptr<CellWorld> world, const CellScene& scene, const learning::ScaraLimits& limits,
                       const ControllerOptions& options)
    : world_(std::move(world)), limits_(limits), options_(options) {
  SKILL_THROW_UNLESS(world_ != nullptr, "Controller: the world must not be null");
  limits_.CheckInvariants();
  options_.CheckInvariants();
  period_ = 1.0 / options_.rate_hz;
  ring_.resize(options_.buffer_capacity);
  lateness_bins_.assign(static_cast<std::size_t>(std::ceil(options_.lateness_range_s / options_.lateness_bin_s)), 0);
  world_->Load(scene, HomeJoints());
  commanded_ = world_->measured_position();
  seen_collisions_ = world_->collisions();
}

bool Controller::Moving() const { return rate_scale_ > 0.0; }

ControllerMode Controller::ModeLocked() const {
  if (estop_) return ControllerMode::kEstop;
  if (fault_ != FaultCode::kNone) return ControllerMode::kFault;
  if (!has_motion_ || done_) return ControllerMode::kIdle;
  if (sticky_hold_ != HoldReason::kNone || starved_) return ControllerMode::kHold;
  return ControllerMode::kRunning;
}

void Controller::Fault(FaultCode code, const std::string& message) {
  if (fault_ != FaultCode::kNone || estop_) return;  // the first fault is the one to report
  BeginHold();
  fault_ = code;
  fault_message_ = message;
}

void Controller::BeginHold() {
  if (sticky_hold_ == HoldReason::kNone && !starved_) hold_cycle_ = cycle_;
}

void Controller::ClearMotion() {
  has_motion_ = false;
  end_received_ = false;
  done_ = false;
  head_ = 0;
  count_ = 0;
  last_received_seq_ = 0;
  last_executed_seq_ = 0;
  last_fd_velocity_ = {};
  has_previous_ = false;
  s_ = 0.0;
  rate_scale_ = 0.0;
  started_ = false;
  sticky_hold_ = HoldReason::kNone;
  starved_ = false;
  hold_cycle_ = 0;
  commanded_velocity_ = {};
}

void Controller::Stop(bool emergency) {
  std::lock_guard<std::mutex> lock(mu_);
  if (emergency) {
    estop_ = true;
    rate_scale_ = 0.0;
    commanded_velocity_ = {};
    return;
  }
  if (!has_motion_ || done_ || estop_ || fault_ != FaultCode::kNone) return;
  if (sticky_hold_ == HoldReason::kNone) {
    BeginHold();
    sticky_hold_ = HoldReason::kStop;
  }
}

ControlResult Controller::Reset() {
  std::lock_guard<std::mutex> lock(mu_);
  const ControllerMode mode = ModeLocked();
  if (mode == ControllerMode::kRunning) {
    return Result(ControlCode::kFailedPrecondition, "Reset: motion '" + motion_ + "' is RUNNING: Stop it first");
  }
  if (Moving() && !estop_) {
    char buf[64];
    std::snprintf(buf, sizeof(buf), "%.2f", rate_scale_);
    return Result(ControlCode::kFailedPrecondition,
                  std::string("Reset: the arm is still braking (rate scale ") + buf + "): retry when it has stopped");
  }
  ClearMotion();
  estop_ = false;
  fault_ = FaultCode::kNone;
  fault_message_.clear();
  injected_collision_.clear();
  stream_lost_cycle_ = 0;
  commanded_ = world_->measured_position();
  seen_collisions_ = world_->collisions();
  return {};
}

ControlResult Controller::SetGripper(bool close) {
  std::lock_guard<std::mutex> lock(mu_);
  const ControllerMode mode = ModeLocked();
  if (mode == ControllerMode::kRunning || mode == ControllerMode::kFault || mode == ControllerMode::kEstop) {
    return Result(ControlCode::kFailedPrecondition,
                  std::string("SetGripper: not while ") + ControllerModeName(mode) + " (only IDLE or HOLD)");
  }
  close_gripper_ = close;
  return {};
}

void Controller::InjectCollision(const std::string& what) {
  std::lock_guard<std::mutex> lock(mu_);
  injected_collision_ = what.empty() ? "an obstacle hit the arm" : what;
}

ControlResult Controller::LoadScene(const CellScene& scene) {
  std::lock_guard<std::mutex> lock(mu_);
  if (stream_open_) return Result(ControlCode::kFailedPrecondition, "LoadScenario: a setpoint stream is open");
  if (Moving() && !estop_) return Result(ControlCode::kFailedPrecondition, "LoadScenario: the arm is moving");
  try {
    world_->Load(scene, HomeJoints());
  } catch (const learning::LearningError& e) {
    return Result(ControlCode::kInvalidArgument, std::string("scene: ") + e.what());
  }
  ClearMotion();
  estop_ = false;
  fault_ = FaultCode::kNone;
  fault_message_.clear();
  injected_collision_.clear();
  stream_lost_cycle_ = 0;
  close_gripper_ = false;
  commanded_ = world_->measured_position();
  seen_collisions_ = world_->collisions();
  return {};
}

void Controller::Advance() {
  if (!has_motion_ || done_ || (count_ == 0 && !has_previous_)) {
    commanded_velocity_ = {};
    return;
  }
  const double dc = period_ / options_.braking_time_s;
  const double margin = options_.watchdog_margin_cycles * period_;
  auto need = [&](double c) { return 0.5 * c * c * options_.braking_time_s; };
  const double last_t = count_ > 0 ? ring_[(head_ + count_ - 1) % ring_.size()].t : previous_.t;
  const double lookahead = last_t - s_;
  const bool holding = fault_ != FaultCode::kNone || sticky_hold_ != HoldReason::kNone;
  const bool was_started = started_;
  if (holding) {
    rate_scale_ = std::max(0.0, rate_scale_ - dc);
  } else if (!started_ && (end_received_ || lookahead >= need(1.0) + margin)) {
    // A motion starts at rest (checked on arrival), so its path clock may start at full pace.
    rate_scale_ = 1.0;
  } else if (end_received_) {
    starved_ = false;
    hold_cycle_ = 0;
    rate_scale_ = std::min(1.0, rate_scale_ + dc);
  } else {
    if (starved_ && lookahead >= need(1.0) + margin + options_.resume_hysteresis_s) {
      starved_ = false;
      hold_cycle_ = 0;
    }
    if (starved_) {
      rate_scale_ = std::max(0.0, rate_scale_ - dc);
    } else {
      const double up = std::min(1.0, rate_scale_ + dc);
      if (lookahead - up * period_ >= need(up) + margin) {
        rate_scale_ = up;
      } else if (lookahead - rate_scale_ * period_ >= need(rate_scale_) + margin) {
        // keep the pace
      } else {
        if (rate_scale_ > 0.0) {
          BeginHold();
          starved_ = true;
        }
        rate_scale_ = std::max(0.0, rate_scale_ - dc);
      }
    }
  }
  started_ = started_ || rate_scale_ > 0.0;
  // The tick that starts a motion commands its first setpoint; each later one advances the path clock.
  if (was_started) s_ = std::min(s_ + rate_scale_ * period_, last_t);
  while (count_ > 0 && ring_[head_].t <= s_ + 1e-9) {
    previous_ = ring_[head_];
    has_previous_ = true;
    head_ = (head_ + 1) % ring_.size();
    --count_;
    last_executed_seq_ = previous_.seq;
    if (previous_.gripper == GripperCommand::kClose) close_gripper_ = true;
    if (previous_.gripper == GripperCommand::kOpen) close_gripper_ = false;
  }
  if (count_ == 0) {
    commanded_ = previous_.position;
    commanded_velocity_ = {};
    if (end_received_) {
      done_ = true;
      rate_scale_ = 0.0;
      sticky_hold_ = HoldReason::kNone;
      hold_cycle_ = 0;
    }
    return;
  }
  // Cubic Hermite between the last executed setpoint and the next one.
  const Setpoint& a = previous_;
  const Setpoint& b = ring_[head_];
  const double h = b.t - a.t;
  const double u = std::clamp((s_ - a.t) / h, 0.0, 1.0);
  const double u2 = u * u, u3 = u2 * u;
  const double h00 = 2 * u3 - 3 * u2 + 1, h10 = u3 - 2 * u2 + u, h01 = -2 * u3 + 3 * u2, h11 = u3 - u2;
  const double d00 = 6 * u2 - 6 * u, d10 = 3 * u2 - 4 * u + 1, d01 = -6 * u2 + 6 * u, d11 = 3 * u2 - 2 * u;
  for (Joint j : kJoints) {
    commanded_[j] = h00 * a.position[j] + h10 * h * a.velocity[j] + h01 * b.position[j] + h11 * h * b.velocity[j];
    const double ds = (d00 * a.position[j] + d10 * h * a.velocity[j] + d01 * b.position[j] + d11 * h * b.velocity[j]) / h;
    commanded_velocity_[j] = ds * rate_scale_;
  }
}

void Controller::RecordLateness(double lateness_s) {
  const std::size_t bin =
      std::min(lateness_bins_.size() - 1, static_cast<std::size_t>(std::max(0.0, lateness_s) / options_.lateness_bin_s));
  ++lateness_bins_[bin];
  ++lateness_cycles_;
  lateness_max_ = std::max(lateness_max_, lateness_s);
}

void Controller::Tick(double lateness_s) {
  std::lock_guard<std::mutex> lock(mu_);
  ++cycle_;
  if (lateness_s >= 0.0 && has_motion_ && !done_) RecordLateness(lateness_s);
  if (!injected_collision_.empty()) {
    Fault(FaultCode::kCollision, "cycle " + std::to_string(cycle_) + ": injected collision: " + injected_collision_);
    injected_collision_.clear();
  }
  if (estop_) {
    commanded_velocity_ = {};
  } else {
    Advance();
  }
  try {
    world_->Step(commanded_, commanded_velocity_, close_gripper_, period_);
  } catch (const learning::LearningError& e) {
    Fault(FaultCode::kTracking, "cycle " + std::to_string(cycle_) + ": the world failed to step: " + e.what());
    commanded_velocity_ = {};
    rate_scale_ = 0.0;
    return;
  }
  if (world_->collisions() > seen_collisions_) {
    seen_collisions_ = world_->collisions();
    Fault(FaultCode::kCollision, "cycle " + std::to_string(cycle_) + ": " + world_->last_collision());
  }
  if (!estop_) {
    const JointState measured = world_->measured_position();
    for (Joint j : kJoints) {
      const double error = measured[j] - commanded_[j];
      if (std::abs(error) > options_.tracking_tolerance[j]) {
        Fault(FaultCode::kTracking, "cycle " + std::to_string(cycle_) + ": " + learning::JointName(j) + " measured " +
                                        Value(j, measured[j]) + ", commanded " + Value(j, commanded_[j]) +
                                        ": tracking error " + Value(j, std::abs(error)) + " exceeds " +
                                        Value(j, options_.tracking_tolerance[j]));
        break;
      }
    }
  }
}

ControllerState Controller::State() const {
  std::lock_guard<std::mutex> lock(mu_);
  ControllerState s;
  s.mode = ModeLocked();
  s.fault = fault_;
  s.fault_message = fault_message_;
  if (s.mode == ControllerMode::kHold) {
    s.hold_reason = sticky_hold_ != HoldReason::kNone ? sticky_hold_ : HoldReason::kStarved;
  }
  s.motion = motion_;
  s.elbow = elbow_;
  s.last_received_seq = last_received_seq_;
  s.last_executed_seq = last_executed_seq_;
  s.buffer_depth = static_cast<std::uint32_t>(count_);
  s.buffer_capacity = static_cast<std::uint32_t>(ring_.size());
  s.rate_hz = options_.rate_hz;
  s.cycle = cycle_;
  s.time = static_cast<double>(cycle_) * period_;
  s.motion_time = s_;
  s.rate_scale = rate_scale_;
  s.measured_position = world_->measured_position();
  s.measured_velocity = world_->measured_velocity();
  s.commanded_position = commanded_;
  s.commanded_velocity = commanded_velocity_;
  s.tool = ForwardKinematics(s.measured_position, limits_);
  s.gripper_opening_m = world_->gripper_opening();
  s.gripper_closed = close_gripper_ && world_->gripper_settled();
  s.gripper_holding = world_->gripper_holding();
  s.motion_done = done_;
  s.hold_cycle = (s.mode == ControllerMode::kHold || s.mode == ControllerMode::kFault) ? hold_cycle_ : 0;
  s.stream_lost_cycle = stream_lost_cycle_;
  s.lateness.cycles = lateness_cycles_;
  s.lateness.max_s = lateness_max_;
  if (lateness_cycles_ > 0) {
    auto percentile = [&](double q) {
      const double rank = q * static_cast<double>(lateness_cycles_);
      std::uint64_t seen = 0;
      for (std::size_t i = 0; i < lateness_bins_.size(); ++i) {
        seen += lateness_bins_[i];
        if (static_cast<double>(seen) >= rank) {
          return std::min(lateness_max_, (static_cast<double>(i) + 0.5) * options_.lateness_bin_s);
        }
      }
      return lateness_max_;
    };
    s.lateness.p50_s = percentile(0.50);
    s.lateness.p99_s = percentile(0.99);
  }
  s.refused_batches = refused_batches_;
  s.last_refusal = last_refusal_;
  s.stream_open = stream_open_;
  return s;
}

void Controller::WithWorld(const std::function<void(const CellWorld&)>& read) const {
  std::lock_guard<std::mutex> lock(mu_);
  read(*world_);
}

}  // namespace skill::sim
