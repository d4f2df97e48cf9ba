// The SCARA controller (issue 5): takes a stream of joint setpoints, checks every one on arrival, and
// executes them on a CellWorld one control period at a time, with a path clock that can hold the arm on
// its path and a watchdog on the stream. No gRPC here: scara-sim (sim/scara_sim/) adapts it to the
// scara.v1.Controller service, and the tests drive Tick() directly.
//
// Units: rad for J1, J2, R; m for Z (the tool point's height); s for times; the base frame of sim/cell.h.
//
// Semantics.
// - A motion is opened by the first batch of a stream (Open): a name, its elbow branch, and whether it
//   resumes the held motion of that name. Its setpoints are numbered 1, 2, 3, ... and t seconds from the
//   motion's start, exactly one control period (1 / rate_hz) apart.
// - Checks on arrival (Push), on the whole batch before any of it is buffered, in this order per setpoint:
//     finite t, positions and velocities              -> FAULT_NAN
//     seq = previous + 1, t = previous t + 1 / rate    -> FAULT_SEQUENCE (within 1e-6 s)
//     the tool point's distance from the J1 axis in [the inner radius at |J2| = j2_max, l1 + l2]
//                                                      -> FAULT_UNREACHABLE (so J2 past its range reports here)
//     J1, Z, R inside their ranges                     -> FAULT_JOINT_LIMIT
//     J2's sign on the motion's branch (learning::Elbow: kRight J2 >= 0, kLeft J2 <= 0; J2 = 0 is on both)
//                                                      -> FAULT_WRONG_ELBOW
//     a new motion's first setpoint within options.start_tolerance of the measured joints
//                                                      -> FAULT_START_MISMATCH
//     the finite-difference speed (q_i - q_i-1) rate and acceleration (v_i - v_i-1) rate between
//     consecutive setpoints, and |velocity| of each setpoint, within the limits times (1 + margin); a motion
//     starts and (with `end`) ends at rest                -> FAULT_SPEED_LIMIT
//   A batch whose first seq is not last_received_seq + 1, or that does not fit in the buffer, is refused
//   (PushCode::kRefused): not buffered, no fault; the state's last_received_seq says where to go on.
// - A fault stops the arm by the same decelerating hold as below and enters MODE_FAULT with a message
//   naming the seq, t, joint and value; only Reset leaves it.
// - Execution: a path clock s advances by rate_scale * period every tick; the commanded position is the
//   buffered setpoints interpolated at s by cubic Hermite with their velocities (times rate_scale for the
//   commanded velocity). A setpoint is executed (its gripper command issued, last_executed_seq) when s
//   reaches its t. Holding ramps rate_scale linearly to 0 in braking_time_s * rate_scale (so the arm stays
//   exactly on the path and stops within a path time of rate_scale^2 braking_time_s / 2); resuming ramps it
//   back to 1 at the same rate.
// - The watchdog: until the motion's end is received, rate_scale only grows while the buffered lookahead
//   beyond s covers the braking distance from the next rate_scale plus watchdog_margin_cycles periods;
//   when it does not, the arm brakes (MODE_HOLD, HOLD_REASON_STARVED once it had been moving), so it stops
//   at or before the last buffered setpoint, never beyond and never with a jump. It resumes by itself once
//   the lookahead covers a full-speed stop plus resume_hysteresis_s. A new motion waits at its first
//   setpoint (MODE_RUNNING, rate_scale 0) until a full-speed stop's lookahead is buffered or its end
//   arrives, then starts at rate_scale 1 (it starts at rest, so its timing is kept exactly).
// - StreamLost (the stream ended or broke before the motion's end): HOLD_REASON_STREAM_LOST from the next
//   tick on (stream_lost_cycle, hold_cycle). A resume stream (Open with resume, the same motion) continues
//   from last_received_seq + 1 on the same path. Stop(false): HOLD_REASON_STOP, resumable likewise.
//   Stop(true): MODE_ESTOP, the commanded position frozen at once (kinematically an immediate stop).
// - Reset: from HOLD, FAULT or ESTOP (once the arm has stopped) or IDLE to IDLE; the buffer and the motion
//   are dropped and the commanded position becomes the measured one.
// - The world's collisions() growing, or an injected collision, faults with FAULT_COLLISION; a measured
//   joint farther than options.tracking_tolerance from the commanded one faults with FAULT_TRACKING.
// - Lateness: Tick(lateness_s) records how late the loop ran that tick against its schedule; p50/p99/max
//   over the current motion (from its Open) are in the state.
//
// Thread safety: every public method may be called from any thread; one mutex guards the controller and
// its world (Tick holds it while the world steps).
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "robot/scara.h"
#include "sim/cell.h"
#include "sim/cell_world.h"

namespace skill::sim {

enum class ControllerMode { kIdle, kRunning, kHold, kFault, kEstop };
/// "IDLE", "RUNNING", "HOLD", "FAULT", "ESTOP".
const char* ControllerModeName(ControllerMode mode);

enum class HoldReason { kNone, kStreamLost, kStarved, kStop };
/// "none", "stream lost", "starved", "stop".
const char* HoldReasonName(HoldReason reason);

/// The fault codes, numbered as scara.v1.FaultCode (the small ones are the HITBOT SDK's).
enum class FaultCode {
  kNone = 0,
  kUnreachable = 4,
  kWrongElbow = 7,
  kNan = 101,
  kCollision = 102,
  kJointLimit = 103,
  kSpeedLimit = 104,
  kSequence = 105,
  kStartMismatch = 106,
  kTracking = 107,
};
/// "none", "unreachable", ..., "tracking".
const char* FaultCodeName(FaultCode code);

enum class GripperCommand { kKeep, kOpen, kClose };

/// One control cycle's target (see scara.v1.Setpoint).
struct Setpoint {
  std::uint64_t seq = 0;
  double t = 0.0;  ///< s from the motion's start
  learning::JointState position;
  learning::JointState velocity;
  GripperCommand gripper = GripperCommand::kKeep;
};

/// The controller's options.
struct ControllerOptions {
  double rate_hz = 500.0;               ///< control rate
  std::uint32_t buffer_capacity = 2000;  ///< setpoints buffered at most
  double braking_time_s = 0.3;          ///< rate_scale 1 -> 0 (and back) in this long
  /// Setpoints may exceed a speed limit by this fraction and an acceleration limit by accel_margin (finite
  /// differences of a stream resampled at the rate from a plan at its limits overshoot slightly).
  double speed_margin = 0.05;
  double accel_margin = 0.10;
  /// The watchdog keeps this many periods of lookahead beyond the braking distance.
  int watchdog_margin_cycles = 3;
  /// After starving, the arm resumes once the lookahead exceeds a full stop's need by this much, s.
  double resume_hysteresis_s = 0.05;
  /// A motion's first setpoint must lie this close to the measured joints (rad, rad, m, rad).
  learning::JointState start_tolerance = learning::MotionTolerances().start;
  /// Measured minus commanded joints beyond this faults with FAULT_TRACKING (rad, rad, m, rad).
  learning::JointState tracking_tolerance{3.0 * learning::kScaraRadPerDeg, 3.0 * learning::kScaraRadPerDeg, 0.01,
                                          5.0 * learning::kScaraRadPerDeg};
  /// Lateness histogram resolution and range, s (later samples go to the last bin; max stays exact).
  double lateness_bin_s = 10e-6;
  double lateness_range_s = 0.1;

  /// Throws LearningError naming the field unless every value is finite and positive (margins >= 0).
  void CheckInvariants() const;
};

/// The arm's home: the state it is put in by Load (and scara-sim's start): J1 = 0, J2 = 0 (the arm
/// stretched along +x, which belongs to both elbow branches), Z = 0.15 m, R = 0; the tool point at
/// (0.40, 0, 0.15), clear of every object and above the cell. A motion on either branch can start from it.
learning::JointState HomeJoints();

/// How late the control cycles ran, over the current (or last) motion.
struct Lateness {
  std::uint64_t cycles = 0;
  double p50_s = 0.0;
  double p99_s = 0.0;
  double max_s = 0.0;
};

/// The controller's state (see scara.v1.ControllerState).
struct ControllerState {
  ControllerMode mode = ControllerMode::kIdle;
  FaultCode fault = FaultCode::kNone;
  std::string fault_message;  ///< names the setpoint (seq, t), the joint and the value
  HoldReason hold_reason = HoldReason::kNone;
  std::string motion;
  learning::Elbow elbow = learning::Elbow::kRight;  ///< the motion's branch
  std::uint64_t last_received_seq = 0;
  std::uint64_t last_executed_seq = 0;
  std::uint32_t buffer_depth = 0;  ///< received, not yet executed
  std::uint32_t buffer_capacity = 0;
  double rate_hz = 0.0;
  std::uint64_t cycle = 0;   ///< ticks since the controller started
  double time = 0.0;         ///< s, cycle / rate
  double motion_time = 0.0;  ///< the path clock s of the current motion
  double rate_scale = 0.0;   ///< path speed, 0..1
  learning::JointState measured_position;
  learning::JointState measured_velocity;
  learning::JointState commanded_position;
  learning::JointState commanded_velocity;
  learning::ToolPose tool;  ///< forward kinematics of the measured joints
  double gripper_opening_m = 0.0;
  bool gripper_closed = false;   ///< commanded closed and settled
  bool gripper_holding = false;
  bool motion_done = false;
  std::uint64_t hold_cycle = 0;         ///< the cycle the current hold began (0 when not holding)
  std::uint64_t stream_lost_cycle = 0;  ///< the cycle at which the stream was noticed gone (0 if not)
  Lateness lateness;
  std::uint64_t refused_batches = 0;  ///< of the current motion
  std::string last_refusal;           ///< why the last refused batch was refused
  bool stream_open = false;
};

/// What a call did, for the service to map to a status.
enum class ControlCode {
  kOk,
  kInvalidArgument,     ///< a malformed request (names the field and the value)
  kFailedPrecondition,  ///< not in a state that allows it
  kRefused,             ///< Push: the batch was not buffered (seq gap, buffer full); no fault
  kFaulted,             ///< Push: the batch failed a check; the controller is now in FAULT
};

struct ControlResult {
  ControlCode code = ControlCode::kOk;
  std::string message;
  bool ok() const { return code == ControlCode::kOk; }
};

class Controller {
 public:
  /// Loads `scene` into `world` with the arm at HomeJoints(). Throws LearningError if the limits, the
  /// options or the scene are invalid, or `world` is null.
  Controller(std::unique_ptr<CellWorld> world, const CellScene& scene, const learning::ScaraLimits& limits = {},
             const ControllerOptions& options = {});

  /// Opens a stream's motion: a new one named `motion` on `elbow` (from IDLE), or with `resume` the held
  /// motion of that name from last_received_seq + 1. kInvalidArgument for an empty name or, on resume, an
  /// elbow other than the motion's; kFailedPrecondition while another stream is open, in FAULT or ESTOP,
  /// for a new motion while one is running or held, or a resume without that held motion.
  ControlResult Open(const std::string& motion, learning::Elbow elbow, bool resume);
  /// Checks and buffers a batch (see the header comment); `end`: the motion's last setpoint is in it (or
  /// was in an earlier one, for an empty batch). kFailedPrecondition without an open stream or motion, in
  /// FAULT or ESTOP, or after the end; kInvalidArgument for an end without any setpoint.
  ControlResult Push(const std::vector<Setpoint>& batch, bool end);
  /// The stream ended or broke. Before the motion's end: HOLD_REASON_STREAM_LOST. No-op without a stream.
  void StreamLost();
  /// Controlled stop (HOLD_REASON_STOP, on the path) or, with `emergency`, ESTOP. A controlled stop without
  /// a motion in progress does nothing.
  void Stop(bool emergency);
  /// To IDLE (see the header comment). kFailedPrecondition while RUNNING or still braking.
  ControlResult Reset();
  /// Open or close the gripper; kFailedPrecondition while RUNNING.
  ControlResult SetGripper(bool close);
  /// A collision injected from outside (scenario fault injection): faults at the next tick.
  void InjectCollision(const std::string& what);
  /// Replaces the scene with the arm at HomeJoints(), the gripper open, as after Reset. kFailedPrecondition
  /// while RUNNING, braking or with a stream open; kInvalidArgument if the world refuses the scene.
  ControlResult LoadScene(const CellScene& scene);

  /// One control period. `lateness_s`: how late the loop ran this tick (< 0: not measured).
  void Tick(double lateness_s = -1.0);

  ControllerState State() const;
  /// Runs `read` on the world under the controller's lock (for the camera and the scenario's truth).
  void WithWorld(const std::function<void(const CellWorld&)>& read) const;

  double rate_hz() const { return options_.rate_hz; }
  double period() const { return period_; }
  const learning::ScaraLimits& limits() const { return limits_; }
  const ControllerOptions& options() const { return options_; }

 private:
  bool Moving() const;
  ControllerMode ModeLocked() const;
  void Fault(FaultCode code, const std::string& message);
  void BeginHold();
  void ClearMotion();
  // The check of one setpoint against its predecessor; fills `code` and `message` on failure.
  bool CheckSetpoint(const Setpoint& sp, const Setpoint* previous, const learning::JointState& previous_fd_velocity,
                     learning::JointState* fd_velocity, FaultCode* code, std::string* message) const;
  void Advance();
  void RecordLateness(double lateness_s);

  mutable std::mutex mu_;
  std::unique_ptr<CellWorld> world_;
  learning::ScaraLimits limits_;
  ControllerOptions options_;
  double period_ = 0.0;

  // The ring buffer of received, unexecuted setpoints.
  std::vector<Setpoint> ring_;
  std::size_t head_ = 0;
  std::size_t count_ = 0;

  std::uint64_t cycle_ = 0;
  bool stream_open_ = false;
  bool has_motion_ = false;
  std::string motion_;
  learning::Elbow elbow_ = learning::Elbow::kRight;
  bool end_received_ = false;
  bool done_ = false;
  std::uint64_t last_received_seq_ = 0;
  std::uint64_t last_executed_seq_ = 0;
  Setpoint last_received_;                 // valid when last_received_seq_ > 0
  learning::JointState last_fd_velocity_;  // (q_last - q_previous) * rate
  bool has_previous_ = false;              // previous_ (the last executed setpoint) is valid
  Setpoint previous_;
  double s_ = 0.0;
  double rate_scale_ = 0.0;
  bool started_ = false;  // the path clock has moved in this motion
  HoldReason sticky_hold_ = HoldReason::kNone;  // kStop or kStreamLost
  bool starved_ = false;
  bool estop_ = false;
  FaultCode fault_ = FaultCode::kNone;
  std::string fault_message_;
  std::uint64_t hold_cycle_ = 0;
  std::uint64_t stream_lost_cycle_ = 0;
  std::uint64_t refused_batches_ = 0;
  std::string last_refusal_;
  std::string injected_collision_;
  std::uint64_t seen_collisions_ = 0;

  learning::JointState commanded_;
  learning::JointState commanded_velocity_;
  bool close_gripper_ = false;

  std::vector<std::uint32_t> lateness_bins_;
  std::uint64_t lateness_cycles_ = 0;
  double lateness_max_ = 0.0;
};

}  // namespace skill::sim
