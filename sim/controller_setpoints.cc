// The controller's setpoint intake: a motion's opening (new, resumed, on which elbow branch) and every batch
// checked on arrival (sequence, times, finite values, reach, joint ranges, the elbow branch, speeds and
// accelerations, the first setpoint against the arm), buffered or refused with a precise message; the stream's
// loss. The control cycle that executes the buffer is in controller.cc.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/error.h"
#include "sim/controller.h"
#include "sim/controller_internal.h"

namespace skill::sim {
namespace {

using namespace controller_internal;

}  // namespace

ControlResult Controller::Open(const std::string& motion, learning::Elbow elbow, bool resume) {
  std::lock_guard<std::mutex> lock(mu_);
  if (stream_open_) return Result(ControlCode::kFailedPrecondition, "a setpoint stream is already open (motion '" + motion_ + "')");
  if (motion.empty()) return Result(ControlCode::kInvalidArgument, "motion: the first batch must name the motion");
  if (estop_) return Result(ControlCode::kFailedPrecondition, "the controller is in ESTOP: Reset first");
  if (fault_ != FaultCode::kNone) {
    return Result(ControlCode::kFailedPrecondition, "the controller is in FAULT (" + fault_message_ + "): Reset first");
  }
  const ControllerMode mode = ModeLocked();
  if (resume) {
    if (!has_motion_ || done_ || motion != motion_) {
      return Result(ControlCode::kFailedPrecondition,
                    "resume: no unfinished motion named '" + motion + "' (current motion '" + motion_ + "', " +
                        (done_ ? "done" : ControllerModeName(mode)) + ")");
    }
    if (elbow != elbow_) {
      return Result(ControlCode::kInvalidArgument, std::string("elbow: resume of '") + motion + "' on " +
                                                       learning::ElbowName(elbow) + ", but the motion is on " +
                                                       learning::ElbowName(elbow_));
    }
    if (end_received_) {
      return Result(ControlCode::kFailedPrecondition, "resume: motion '" + motion + "' was received to its end (seq " +
                                                          std::to_string(last_received_seq_) + ")");
    }
    stream_open_ = true;
    sticky_hold_ = HoldReason::kNone;
    if (!starved_) hold_cycle_ = 0;
    return {};
  }
  if (mode != ControllerMode::kIdle) {
    return Result(ControlCode::kFailedPrecondition, std::string("motion '") + motion_ + "' is " +
                                                        ControllerModeName(mode) +
                                                        ": resume it (resume = true) or Reset before a new motion");
  }
  ClearMotion();
  has_motion_ = true;
  motion_ = motion;
  elbow_ = elbow;
  stream_open_ = true;
  stream_lost_cycle_ = 0;
  refused_batches_ = 0;
  refusing_ = false;
  last_refusal_.clear();
  std::fill(lateness_bins_.begin(), lateness_bins_.end(), 0);
  lateness_cycles_ = 0;
  lateness_max_ = 0.0;
  return {};
}

bool Controller::CheckSetpoint(const Setpoint& sp, const Setpoint* previous, const JointState& previous_fd_velocity,
                               JointState* fd_velocity, FaultCode* code, std::string* message) const {
  std::ostringstream m;
  auto fail = [&](FaultCode c) {
    *code = c;
    *message = m.str();
    return false;
  };
  if (!std::isfinite(sp.t)) {
    m << "seq " << sp.seq << ": t is " << sp.t;
    return fail(FaultCode::kNan);
  }
  for (Joint j : kJoints) {
    if (!std::isfinite(sp.position[j])) {
      m << Where(sp) << ": " << learning::JointName(j) << " position is " << sp.position[j];
      return fail(FaultCode::kNan);
    }
    if (!std::isfinite(sp.velocity[j])) {
      m << Where(sp) << ": " << learning::JointName(j) << " velocity is " << sp.velocity[j];
      return fail(FaultCode::kNan);
    }
  }
  if (previous != nullptr) {
    if (sp.seq != previous->seq + 1) {
      m << Where(sp) << ": follows seq " << previous->seq << " in the batch (expected seq " << previous->seq + 1 << ")";
      return fail(FaultCode::kSequence);
    }
    if (std::abs(sp.t - previous->t - period_) > kTimeStepTolerance) {
      char buf[160];
      std::snprintf(buf, sizeof(buf), ": t - previous t = %.7f s, expected one period %.7f s (+-1e-6)",
                    sp.t - previous->t, period_);
      m << Where(sp) << buf;
      return fail(FaultCode::kSequence);
    }
  }
  const learning::ToolPose tool = ForwardKinematics(sp.position, limits_);
  const double d = std::hypot(tool.x, tool.y);
  const double l1 = limits_.link1_m, l2 = limits_.link2_m;
  const double inner = std::sqrt(std::max(0.0, l1 * l1 + l2 * l2 + 2 * l1 * l2 * std::cos(limits_.j2_max_rad)));
  const double outer = limits_.max_reach_m();
  if (d < inner - 1e-9 || d > outer + 1e-9) {
    char buf[200];
    std::snprintf(buf, sizeof(buf),
                  ": the tool point (%.4f, %.4f) m is %.4f m from the J1 axis, outside the reachable annulus "
                  "[%.4f, %.4f] m (J2 = %.2f deg)",
                  tool.x, tool.y, d, inner, outer, sp.position.j2 * kRadToDeg);
    m << Where(sp) << buf;
    return fail(FaultCode::kUnreachable);
  }
  for (Joint j : kJoints) {
    const double v = sp.position[j];
    if (v < limits_.lower(j) || v > limits_.upper(j)) {
      m << Where(sp) << ": " << learning::JointName(j) << " = " << Value(j, v) << " outside [" << limits_.lower(j)
        << ", " << limits_.upper(j) << "] " << (IsAngle(j) ? "rad" : "m");
      return fail(FaultCode::kJointLimit);
    }
  }
  const bool on_branch =
      elbow_ == learning::Elbow::kRight ? sp.position.j2 >= -kElbowSlack : sp.position.j2 <= kElbowSlack;
  if (!on_branch) {
    m << Where(sp) << ": J2 = " << Value(Joint::kJ2, sp.position.j2) << " is on the "
      << learning::ElbowName(elbow_ == learning::Elbow::kRight ? learning::Elbow::kLeft : learning::Elbow::kRight)
      << " elbow branch, but motion '" << motion_ << "' is on the " << learning::ElbowName(elbow_) << " branch (J2 "
      << (elbow_ == learning::Elbow::kRight ? ">= 0" : "<= 0") << ")";
    return fail(FaultCode::kWrongElbow);
  }
  if (previous == nullptr) {
    const JointState measured = world_->measured_position();
    for (Joint j : kJoints) {
      const double dev = sp.position[j] - measured[j];
      if (std::abs(dev) > options_.start_tolerance[j]) {
        m << Where(sp) << ": the first setpoint's " << learning::JointName(j) << " = " << Value(j, sp.position[j])
          << " is " << Value(j, std::abs(dev)) << " from the measured " << Value(j, measured[j])
          << ", more than the start tolerance " << Value(j, options_.start_tolerance[j]);
        return fail(FaultCode::kStartMismatch);
      }
    }
  }
  for (Joint j : kJoints) {
    const double vmax = limits_.max_velocity[j] * (1.0 + options_.speed_margin);
    const double amax = limits_.max_acceleration[j] * (1.0 + options_.accel_margin);
    if (std::abs(sp.velocity[j]) > vmax) {
      m << Where(sp) << ": " << learning::JointName(j) << " velocity " << Value(j, sp.velocity[j], "/s")
        << " exceeds the limit " << Value(j, limits_.max_velocity[j], "/s") << " (+" << 100 * options_.speed_margin
        << "%)";
      return fail(FaultCode::kSpeedLimit);
    }
    const double fd = previous == nullptr ? 0.0 : (sp.position[j] - previous->position[j]) * options_.rate_hz;
    (*fd_velocity)[j] = fd;
    if (std::abs(fd) > vmax) {
      m << Where(sp) << ": " << learning::JointName(j) << " speed " << Value(j, fd, "/s") << " since seq "
        << sp.seq - 1 << " exceeds the limit " << Value(j, limits_.max_velocity[j], "/s") << " (+"
        << 100 * options_.speed_margin << "%)";
      return fail(FaultCode::kSpeedLimit);
    }
    const double acc = (fd - previous_fd_velocity[j]) * options_.rate_hz;
    if (std::abs(acc) > amax) {
      m << Where(sp) << ": " << learning::JointName(j) << " acceleration " << Value(j, acc, "/s^2")
        << " exceeds the limit " << Value(j, limits_.max_acceleration[j], "/s^2") << " (+"
        << 100 * options_.accel_margin << "%)";
      return fail(FaultCode::kSpeedLimit);
    }
  }
  return true;
}

ControlResult Controller::Push(const std::vector<Setpoint>& batch, bool end) {
  std::lock_guard<std::mutex> lock(mu_);
  if (!stream_open_) return Result(ControlCode::kFailedPrecondition, "no setpoint stream is open");
  if (estop_) return Result(ControlCode::kFailedPrecondition, "the controller is in ESTOP: Reset first");
  if (fault_ != FaultCode::kNone) {
    return Result(ControlCode::kFailedPrecondition, "the controller is in FAULT (" + fault_message_ + "): Reset first");
  }
  if (!has_motion_) return Result(ControlCode::kFailedPrecondition, "motion '" + motion_ + "' was reset: open a new stream");
  // A batch that repeats setpoints already received (the agent went back after a refusal that raced with them,
  // or resent a batch it thought lost): those are acknowledged and skipped, the rest (if any) goes on. Refusing
  // a repeat would make the agent go back again, to a place the controller is already past: a loop.
  // After the end only the end batch itself may come again (a new motion's setpoints on the same stream are a
  // mistake, refused below).
  std::vector<Setpoint> rest;
  if (end_received_ && end && !batch.empty() && batch.back().seq == last_received_seq_) return {};
  if (!end_received_ && !batch.empty() && batch.front().seq <= last_received_seq_ && last_received_seq_ > 0) {
    for (const Setpoint& sp : batch) {
      if (sp.seq > last_received_seq_) rest.push_back(sp);
    }
    if (rest.empty()) return {};
    return PushLocked(rest, end);
  }
  return PushLocked(batch, end);
}

ControlResult Controller::PushLocked(const std::vector<Setpoint>& batch, bool end) {
  if (end_received_) {
    if (batch.empty()) return {};
    return Result(ControlCode::kFailedPrecondition, "motion '" + motion_ + "' already ended at seq " +
                                                        std::to_string(last_received_seq_) +
                                                        ": open a new stream for a new motion");
  }
  // The end of a motion: the arm comes to rest after its last setpoint.
  auto check_end = [&](const Setpoint& last, const JointState& fd) -> bool {
    for (Joint j : kJoints) {
      const double acc = fd[j] * options_.rate_hz;
      if (std::abs(acc) > limits_.max_acceleration[j] * (1.0 + options_.accel_margin)) {
        std::ostringstream m;
        m << Where(last) << ": the motion ends at " << learning::JointName(j) << " speed " << Value(j, fd[j], "/s")
          << ": stopping in one period needs " << Value(j, std::abs(acc), "/s^2") << ", over the limit "
          << Value(j, limits_.max_acceleration[j], "/s^2");
        Fault(FaultCode::kSpeedLimit, m.str());
        return false;
      }
    }
    return true;
  };
  if (batch.empty()) {
    if (!end) return {};
    if (last_received_seq_ == 0) {
      return Result(ControlCode::kInvalidArgument, "end: motion '" + motion_ + "' has no setpoints");
    }
    if (!check_end(last_received_, last_fd_velocity_)) return Result(ControlCode::kFaulted, fault_message_);
    end_received_ = true;
    return {};
  }
  // A gap (or a batch that does not fit) is refused once: the batches the agent sent after it are not
  // buffered either but are not counted as refusals, until one goes on from last_received_seq + 1 (the agent
  // goes back once per refusal: one exchange per gap).
  if (batch.front().seq != last_received_seq_ + 1) {
    const std::string why = "batch starts at seq " + std::to_string(batch.front().seq) + ", expected " +
                            std::to_string(last_received_seq_ + 1) + " (last received " +
                            std::to_string(last_received_seq_) + "): not buffered";
    if (refusing_) return Result(ControlCode::kRefused, why + " (after the refusal: " + last_refusal_ + ")");
    ++refused_batches_;
    refusing_ = true;
    last_refusal_ = why;
    return Result(ControlCode::kRefused, last_refusal_);
  }
  if (count_ + batch.size() > ring_.size()) {
    ++refused_batches_;
    refusing_ = true;
    last_refusal_ = "batch of " + std::to_string(batch.size()) + " setpoints (from seq " +
                    std::to_string(batch.front().seq) + ") does not fit: " + std::to_string(count_) + " of " +
                    std::to_string(ring_.size()) + " buffered: not buffered";
    return Result(ControlCode::kRefused, last_refusal_);
  }
  const Setpoint* previous = last_received_seq_ > 0 ? &last_received_ : nullptr;
  JointState previous_fd = last_fd_velocity_;
  JointState fd;
  for (const Setpoint& sp : batch) {
    FaultCode code = FaultCode::kNone;
    std::string message;
    if (!CheckSetpoint(sp, previous, previous_fd, &fd, &code, &message)) {
      Fault(code, message);
      return Result(ControlCode::kFaulted, message);
    }
    previous = &sp;
    previous_fd = fd;
  }
  if (end && !check_end(batch.back(), previous_fd)) return Result(ControlCode::kFaulted, fault_message_);
  if (last_received_seq_ == 0) s_ = batch.front().t;
  for (const Setpoint& sp : batch) {
    ring_[(head_ + count_) % ring_.size()] = sp;
    ++count_;
  }
  last_received_ = batch.back();
  last_received_seq_ = last_received_.seq;
  last_fd_velocity_ = previous_fd;
  end_received_ = end;
  refusing_ = false;
  return {};
}

bool Controller::AwaitingSetpoints() const {
  std::lock_guard<std::mutex> lock(mu_);
  if (!stream_open_ || !has_motion_ || done_ || end_received_ || estop_ || fault_ != FaultCode::kNone ||
      sticky_hold_ != HoldReason::kNone) {
    return false;
  }
  if (count_ == 0 && !has_previous_) return true;  // opened, nothing received yet
  // What the watchdog needs to run on at full pace (Advance): a full stop's braking distance and its margin.
  const double last_t = count_ > 0 ? ring_[(head_ + count_ - 1) % ring_.size()].t : previous_.t;
  const double need = 0.5 * options_.braking_time_s + (options_.watchdog_margin_cycles + 1) * period_ +
                      options_.resume_hysteresis_s;
  return last_t - s_ < need;
}

void Controller::StreamLost() {
  std::lock_guard<std::mutex> lock(mu_);
  if (!stream_open_) return;
  stream_open_ = false;
  if (!has_motion_ || done_ || end_received_ || estop_ || fault_ != FaultCode::kNone) return;
  stream_lost_cycle_ = cycle_;
  if (sticky_hold_ == HoldReason::kNone) {
    BeginHold();
    sticky_hold_ = HoldReason::kStreamLost;
  }
}

}  // namespace skill::sim
