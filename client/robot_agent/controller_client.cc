#include "client/robot_agent/controller_client.h"

#include <cmath>

#include "client/skill_client.h"

namespace skill::robot_agent {

std::unique_ptr<grpc::ClientContext> ControllerContext(std::chrono::milliseconds deadline) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + deadline);
  return ctx;
}

void CheckController(const grpc::Status& status, const char* call) {
  if (!status.ok()) throw ControllerError(std::string("controller ") + call + ": " + client::FormatStatus(status));
}

sv1::ControllerState GetState(sv1::Controller::StubInterface& ctl) {
  sv1::ControllerState st;
  auto ctx = ControllerContext(kGetStateDeadline);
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

sv1::GripperCommand ToProto(GripperCommand g) {
  switch (g) {
    case GripperCommand::kOpen: return sv1::GRIPPER_COMMAND_OPEN;
    case GripperCommand::kClose: return sv1::GRIPPER_COMMAND_CLOSE;
    case GripperCommand::kNone: break;
  }
  return sv1::GRIPPER_COMMAND_UNSPECIFIED;
}

sv1::Elbow ToProto(learning::Elbow elbow) {
  return elbow == learning::Elbow::kLeft ? sv1::ELBOW_LEFT : sv1::ELBOW_RIGHT;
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

bool AtRest(const sv1::ControllerState& st, const StillnessThresholds& still) {
  const sv1::Joints& v = st.measured_velocity();
  return std::abs(v.j1()) < still.rotary_rad_s && std::abs(v.j2()) < still.rotary_rad_s &&
         std::abs(v.z()) < still.z_m_s && std::abs(v.r()) < still.rotary_rad_s;
}

}  // namespace skill::robot_agent
