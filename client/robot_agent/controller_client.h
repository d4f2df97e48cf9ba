// robot-agent's side of scara.v1.Controller: a call's context and deadline, its failure as a ControllerError,
// and the conversions between the controller's messages and the agent's values (joints, gripper, elbow).
#pragma once

#include <chrono>
#include <memory>
#include <stdexcept>
#include <string>

#include <grpcpp/grpcpp.h>

#include "client/robot_agent/plan.h"
#include "robot/scara.h"
#include "scara/v1/controller.grpc.pb.h"

namespace skill::robot_agent {

namespace sv1 = scara::v1;

/// Deadlines of the controller's unary calls.
inline constexpr std::chrono::seconds kGetStateDeadline{5};
inline constexpr std::chrono::seconds kResetDeadline{5};
inline constexpr std::chrono::seconds kStopDeadline{2};
inline constexpr std::chrono::seconds kCaptureDeadline{10};
/// A GetState while reconnecting after a lost stream: short, so that the reconnect loop keeps its pace.
inline constexpr std::chrono::seconds kReconnectProbeDeadline{1};

/// A controller call's failure, kept apart from the skill server's in messages.
class ControllerError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A context for one controller call with a deadline `deadline` from now.
std::unique_ptr<grpc::ClientContext> ControllerContext(std::chrono::milliseconds deadline);

/// Throws ControllerError("controller CALL: CODE: message") unless `status` is OK.
void CheckController(const grpc::Status& status, const char* call);

/// The controller's state now; throws ControllerError if the call fails.
sv1::ControllerState GetState(sv1::Controller::StubInterface& ctl);

learning::JointState FromJoints(const sv1::Joints& j);
void ToJoints(const learning::JointState& q, sv1::Joints* out);
sv1::GripperCommand ToProto(GripperCommand g);
sv1::Elbow ToProto(learning::Elbow elbow);

/// "MODE_HOLD (HOLD_REASON_STOP), motion 'p/op1'": the mode, why it holds or faulted, and its motion.
std::string ModeText(const sv1::ControllerState& st);

/// The fault of a controller in MODE_FAULT or MODE_ESTOP, for an operation's reason.
std::string FaultText(const sv1::ControllerState& st);

/// Joint speeds under which the arm counts as at rest (rad/s for J1, J2 and R; m/s for Z).
struct StillnessThresholds {
  double rotary_rad_s = 1e-3;
  double z_m_s = 1e-4;
};

/// True when every measured joint speed of `st` is under `still`'s.
bool AtRest(const sv1::ControllerState& st, const StillnessThresholds& still = {});

}  // namespace skill::robot_agent
