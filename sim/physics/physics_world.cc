// The physics world's stepping: the PD loops on MuJoCo's joints at the controller's targets, the gripper's
// servo, contacts (collisions of the arm with the cell, the pads on the pegs) and the judge of a held, dropped or
// seated peg. The cell's MuJoCo model itself (MJCF: shapes, masses, the arm's chain) is built in cell_model.cc.
#include "sim/physics/physics_world.h"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <iomanip>
#include <locale>
#include <sstream>
#include <string>
#include <vector>

#include "core/angles.h"
#include "core/error.h"
#include "sim/physics/cell_model.h"

namespace skill::sim {
namespace {

using physics_model::CellMjcf;
using physics_model::CheckGripper;
using physics_model::CompileMjcf;
using physics_model::DataPtr;
using physics_model::ModelPtr;

using learning::Joint;
using learning::JointState;

using skill::core::kPi;
constexpr double kDeg = kPi / 180.0;
constexpr std::array<Joint, learning::kScaraJoints> kJoints{Joint::kJ1, Joint::kJ2, Joint::kZ, Joint::kR};

// The judge's tolerances (physics_world.h).
constexpr double kSeatedLateralSlack_m = 0.0005;
constexpr double kSeatedFloorTolerance_m = 0.003;
constexpr double kSeatedTilt_rad = 3.0 * kDeg;
constexpr double kLiftedAboveTable_m = 0.003;

// The gripper's state thresholds.
constexpr double kFingerStopped_m_per_s = 0.005;
constexpr double kGapReached_m = 0.001;
constexpr double kHoldingGap_m = 0.002;    // "short of closed": at least this much wider than closed_width_m
constexpr double kSqueezeFraction = 0.95;  // the loop saturated against an object
constexpr double kGraspNormalCos = 0.7;    // a pad contact whose normal is this close to the closing axis

std::string Position(const mjtNum* p) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(3) << "(" << p[0] << ", " << p[1] << ", " << p[2] << ")";
  return s.str();
}

class PhysicsWorld final : public CellWorld {
 public:
  PhysicsWorld(const learning::ScaraLimits& limits, const GripperParams& gripper, const PhysicsParams& params)
      : limits_(limits), gripper_(gripper), params_(params) {
    limits_.CheckInvariants();
    CheckGripper(gripper_);
    params_.CheckInvariants();
    Load(NominalScene(), JointState{0.0, 0.0, 0.15, 0.0});
  }

  const char* mode() const override { return "physics"; }

  void Load(const CellScene& scene, const JointState& joints) override {
    scene.CheckInvariants();
    for (int p = 0; p < kPegCount; ++p) {
      const PegPlacement placement = scene.pegs[p].placement;
      SKILL_THROW_UNLESS(placement == PegPlacement::kOnTable || placement == PegPlacement::kInHole,
                         "physics world: peg " << p << " (" << PegName(p) << ") is "
                                               << (placement == PegPlacement::kHeld ? "held" : "removed")
                                               << "; Load takes pegs on the table or in holes only");
    }
    for (Joint j : kJoints) {
      SKILL_THROW_UNLESS(std::isfinite(joints[j]) && joints[j] >= limits_.lower(j) && joints[j] <= limits_.upper(j),
                         "physics world: start joint " << learning::JointName(j) << " = " << joints[j]
                                                       << " is outside [" << limits_.lower(j) << ", "
                                                       << limits_.upper(j) << "]");
    }

    ModelPtr model = CompileMjcf(CellMjcf(scene, limits_, gripper_, params_));
    DataPtr data(mj_makeData(model.get()));
    Indices idx = FindIndices(model.get());
    Gains gains = ComputeGains(model.get(), idx);

    mj_resetData(model.get(), data.get());
    for (int j = 0; j < learning::kScaraJoints; ++j) data->qpos[idx.qadr[j]] = joints[kJoints[j]];
    for (int f = 0; f < 2; ++f) data->qpos[idx.finger_qadr[f]] = gripper_.open_width_m / 2.0;
    mj_forward(model.get(), data.get());
    for (int c = 0; c < data->ncon; ++c) {
      const mjContact& contact = data->contact[c];
      const GeomInfo& a = idx.geoms[contact.geom1];
      const GeomInfo& b = idx.geoms[contact.geom2];
      if (IsArm(a.part) == IsArm(b.part)) continue;
      const bool a_arm = IsArm(a.part);
      SKILL_THROW_UNLESS(false, "physics world: the arm would start inside an object: "
                                    << PartName(a_arm ? a : b) << " touches " << PartName(a_arm ? b : a) << " at "
                                    << Position(contact.pos) << " with the joints (" << joints.j1 << ", "
                                    << joints.j2 << ", " << joints.z << ", " << joints.r << ")");
    }

    model_ = std::move(model);
    data_ = std::move(data);
    idx_ = std::move(idx);
    gains_ = gains;
    scene_ = scene;
    command_ = joints;
    previous_command_ = joints;
    command_velocity_ = JointState{};
    command_acceleration_.fill(0.0);
    acceleration_.assign(model_->nv, 0.0);
    inertial_.assign(model_->nv, 0.0);
    close_command_ = false;
    servo_close_ = false;
    servo_pending_ = false;
    released_peg_ = -1;
    servo_switch_time_ = 0.0;
    servo_gap_ = gripper_.open_width_m;
    servo_rate_ = 0.0;
    collisions_ = 0;
    last_collision_.clear();
    touching_.clear();
    touching_before_.clear();
    touching_.reserve(64);
    touching_before_.reserve(64);
    for (int w : {mjWARN_BADQACC, mjWARN_BADQPOS, mjWARN_BADQVEL}) warnings_at_load_[w] = data_->warning[w].number;
    ScanContacts(/*count_onsets=*/false);
  }

  void Step(const JointState& position, const JointState& velocity, bool close_gripper, double dt) override {
    SKILL_THROW_UNLESS(std::isfinite(dt) && dt > 0.0, "physics world: Step dt must be finite and > 0, got " << dt);
    for (Joint j : kJoints) {
      SKILL_THROW_UNLESS(std::isfinite(position[j]) && std::isfinite(velocity[j]),
                         "physics world: commanded " << learning::JointName(j) << " position " << position[j]
                                                     << " or velocity " << velocity[j] << " is not finite");
    }
    // The commanded acceleration, from consecutive velocities, for the inertial feed-forward; bounded by twice
    // the arm's acceleration limits so that a velocity jump (a stop) is not an impulse.
    for (int j = 0; j < learning::kScaraJoints; ++j) {
      const Joint joint = kJoints[j];
      const double bound = 2.0 * limits_.max_acceleration[joint];
      command_acceleration_[j] = std::clamp((velocity[joint] - command_velocity_[joint]) / dt, -bound, bound);
    }
    previous_command_ = command_;
    command_ = position;
    command_velocity_ = velocity;
    if (close_gripper != close_command_) {
      close_command_ = close_gripper;
      // A command reverted within the servo's dead time never reaches the fingers.
      servo_pending_ = close_gripper != servo_close_;
      servo_switch_time_ = data_->time + gripper_.dead_time_s;
    }
    const long substeps = std::max(1L, std::lround(dt / params_.timestep_s));
    for (long k = 0; k < substeps; ++k) {
      mj_step1(model_.get(), data_.get());
      ScanContacts(/*count_onsets=*/true);
      UpdateServo();
      ApplyControl(static_cast<double>(k + 1) / static_cast<double>(substeps));
      mj_step2(model_.get(), data_.get());
    }
    for (int w : {mjWARN_BADQACC, mjWARN_BADQPOS, mjWARN_BADQVEL}) {
      SKILL_THROW_UNLESS(data_->warning[w].number == warnings_at_load_[w],
                         "physics world: the simulation became unstable at t = "
                             << data_->time << " s (MuJoCo warning " << w << ", info " << data_->warning[w].lastinfo
                             << ")");
    }
  }

  double time() const override { return data_->time; }

  JointState measured_position() const override {
    JointState q;
    for (int j = 0; j < learning::kScaraJoints; ++j) q[kJoints[j]] = data_->qpos[idx_.qadr[j]];
    return q;
  }

  JointState measured_velocity() const override {
    JointState v;
    for (int j = 0; j < learning::kScaraJoints; ++j) v[kJoints[j]] = data_->qvel[idx_.dadr[j]];
    return v;
  }

  double gripper_opening() const override {
    return data_->qpos[idx_.finger_qadr[0]] + data_->qpos[idx_.finger_qadr[1]];
  }

  bool gripper_holding() const override {
    return servo_close_ && !servo_pending_ && gripper_settled() &&
           gripper_opening() > gripper_.closed_width_m + kHoldingGap_m && pad_touches_[0] && pad_touches_[1];
  }

  bool gripper_settled() const override {
    if (servo_pending_) return false;
    const double finger_speed =
        std::max(std::abs(data_->qvel[idx_.finger_dadr[0]]), std::abs(data_->qvel[idx_.finger_dadr[1]]));
    if (finger_speed >= kFingerStopped_m_per_s) return false;
    if (!servo_close_) {
      return servo_gap_ >= gripper_.open_width_m && gripper_opening() >= gripper_.open_width_m - kGapReached_m;
    }
    if (servo_gap_ <= gripper_.closed_width_m && gripper_opening() <= gripper_.closed_width_m + kGapReached_m) {
      return true;  // closed on nothing
    }
    for (int f = 0; f < 2; ++f) {
      const double push = gains_.finger_kp * (servo_gap_ / 2.0 - data_->qpos[idx_.finger_qadr[f]]);
      if (push > -kSqueezeFraction * params_.grip_force_n) return false;
    }
    return true;  // both fingers squeezing at full force against something
  }

  std::vector<PegStatus> pegs() const override {
    std::vector<PegStatus> out(kPegCount);
    for (int p = 0; p < kPegCount; ++p) out[p] = Status(p);
    return out;
  }

  CellScene scene() const override {
    CellScene s = scene_;
    const CellGeometry& g = scene_.geometry;
    const double lowest_held_top = std::min(g.table_peg_top_z(), g.seated_peg_top_z());
    for (int p = 0; p < kPegCount; ++p) {
      const PegStatus status = Status(p);
      const double bottom_z = status.top_centre.z() - g.peg_height_m * Upright(p);
      const PlanarPose pose{status.top_centre.x(), status.top_centre.y(), status.yaw};
      if (status.in_hole >= 0) {
        s.pegs[p] = PegInHole(status.in_hole);
      } else if (status.held || bottom_z > kLiftedAboveTable_m) {
        // A tilted or jammed peg may show its top lower than CellScene allows a held one: drawn at that bound.
        s.pegs[p] = PegHeld(pose, std::max(status.top_centre.z(), lowest_held_top));
      } else {
        s.pegs[p] = PegOnTable(pose);
      }
    }
    return s;
  }

  std::uint64_t collisions() const override { return collisions_; }
  std::string last_collision() const override { return last_collision_; }

 private:
  enum class Part : std::int8_t { kOther, kTable, kBase, kPeg, kPalm, kPadLeft, kPadRight, kFingerLeft, kFingerRight };
  struct GeomInfo {
    Part part = Part::kOther;
    int peg = -1;
  };
  struct Indices {
    std::array<int, learning::kScaraJoints> qadr{}, dadr{}, actuator{};
    std::array<int, 2> finger_qadr{}, finger_dadr{}, finger_actuator{};
    std::array<int, kPegCount> peg_qadr{};
    int tool_body = -1;
    std::vector<GeomInfo> geoms;
  };
  struct Gains {
    std::array<double, learning::kScaraJoints> kp{}, kd{};
    double finger_kp = 0.0, finger_kd = 0.0;
  };

  static bool IsArm(Part p) { return p >= Part::kPalm; }
  static bool IsPad(Part p) { return p == Part::kPadLeft || p == Part::kPadRight; }

  static std::string PartName(const GeomInfo& g) {
    switch (g.part) {
      case Part::kTable: return "the table";
      case Part::kBase: return "the base";
      case Part::kPeg: return "peg " + std::to_string(g.peg) + " (" + PegName(g.peg) + ")";
      case Part::kPalm: return "the palm";
      case Part::kPadLeft: return "the left finger's pad";
      case Part::kPadRight: return "the right finger's pad";
      case Part::kFingerLeft: return "the left finger";
      case Part::kFingerRight: return "the right finger";
      case Part::kOther: break;
    }
    return "another object";
  }

  static int Id(const mjModel* m, int type, const std::string& name) {
    const int id = mj_name2id(m, type, name.c_str());
    SKILL_DEMAND(id >= 0);
    return id;
  }

  static Indices FindIndices(const mjModel* m) {
    Indices idx;
    const char* joint_names[] = {"j1", "j2", "z", "r"};
    for (int j = 0; j < learning::kScaraJoints; ++j) {
      const int joint = Id(m, mjOBJ_JOINT, joint_names[j]);
      idx.qadr[j] = m->jnt_qposadr[joint];
      idx.dadr[j] = m->jnt_dofadr[joint];
      idx.actuator[j] = Id(m, mjOBJ_ACTUATOR, joint_names[j]);
    }
    const char* finger_names[] = {"finger_left", "finger_right"};
    for (int f = 0; f < 2; ++f) {
      const int joint = Id(m, mjOBJ_JOINT, finger_names[f]);
      idx.finger_qadr[f] = m->jnt_qposadr[joint];
      idx.finger_dadr[f] = m->jnt_dofadr[joint];
      idx.finger_actuator[f] = Id(m, mjOBJ_ACTUATOR, finger_names[f]);
    }
    idx.tool_body = Id(m, mjOBJ_BODY, "tool");
    idx.geoms.assign(m->ngeom, GeomInfo{});
    const int base_body = Id(m, mjOBJ_BODY, "base");
    for (int g = 0; g < m->ngeom; ++g) {
      if (m->geom_bodyid[g] == base_body) idx.geoms[g].part = Part::kBase;
    }
    idx.geoms[Id(m, mjOBJ_GEOM, "table")].part = Part::kTable;
    idx.geoms[Id(m, mjOBJ_GEOM, "palm")].part = Part::kPalm;
    idx.geoms[Id(m, mjOBJ_GEOM, "pad_left")].part = Part::kPadLeft;
    idx.geoms[Id(m, mjOBJ_GEOM, "pad_right")].part = Part::kPadRight;
    idx.geoms[Id(m, mjOBJ_GEOM, "finger_left")].part = Part::kFingerLeft;
    idx.geoms[Id(m, mjOBJ_GEOM, "finger_right")].part = Part::kFingerRight;
    for (int p = 0; p < kPegCount; ++p) {
      const std::string name = "peg" + std::to_string(p);
      idx.geoms[Id(m, mjOBJ_GEOM, name)] = GeomInfo{Part::kPeg, p};
      idx.peg_qadr[p] = m->jnt_qposadr[Id(m, mjOBJ_JOINT, name)];
    }
    return idx;
  }

  // PD gains from the arm's inertia at the stretched pose (J1's largest), for the asked bandwidth and damping;
  // the damping goes into the model as joint damping, which MuJoCo's Euler integrator treats implicitly.
  Gains ComputeGains(mjModel* m, const Indices& idx) const {
    DataPtr ref(mj_makeData(m));
    ref->qpos[idx.qadr[2]] = (limits_.z_min_m + limits_.z_max_m()) / 2.0;
    for (int f = 0; f < 2; ++f) ref->qpos[idx.finger_qadr[f]] = gripper_.open_width_m / 2.0;
    mj_forward(m, ref.get());
    Gains gains;
    const double w = 2.0 * kPi * params_.arm_bandwidth_hz;
    for (int j = 0; j < learning::kScaraJoints; ++j) {
      const double inertia = ref->qM[m->dof_Madr[idx.dadr[j]]];
      gains.kp[j] = inertia * w * w;
      gains.kd[j] = 2.0 * params_.arm_damping_ratio * inertia * w;
      m->dof_damping[idx.dadr[j]] = gains.kd[j];
    }
    const double wf = 2.0 * kPi * params_.finger_bandwidth_hz;
    const double finger_inertia = ref->qM[m->dof_Madr[idx.finger_dadr[0]]];
    gains.finger_kp = finger_inertia * wf * wf;
    gains.finger_kd = 2.0 * finger_inertia * wf;
    for (int f = 0; f < 2; ++f) m->dof_damping[idx.finger_dadr[f]] = gains.finger_kd;
    return gains;
  }

  // The servo moves its gap target at its speed once the dead time since the command has passed.
  void UpdateServo() {
    if (servo_pending_ && data_->time >= servo_switch_time_) {
      if (servo_close_ && !close_command_) {  // opening: the peg held now is being let go
        released_peg_ = -1;
        for (int p = 0; p < kPegCount; ++p) {
          if (peg_pads_[p] == 3) released_peg_ = p;
        }
      }
      servo_close_ = close_command_;
      servo_pending_ = false;
    }
    const double goal = servo_close_ ? gripper_.closed_width_m : gripper_.open_width_m;
    const double step = gripper_.speed_m_per_s * params_.timestep_s;
    if (servo_gap_ < goal) {
      servo_gap_ = std::min(goal, servo_gap_ + step);
      servo_rate_ = gripper_.speed_m_per_s;
    } else if (servo_gap_ > goal) {
      servo_gap_ = std::max(goal, servo_gap_ - step);
      servo_rate_ = -gripper_.speed_m_per_s;
    } else {
      servo_rate_ = 0.0;
    }
  }

  // The position target ramps from the previous setpoint to the new one over the period (a servo drive's fine
  // interpolation; `fraction` of the period has passed at the end of this substep), the velocity and
  // acceleration are held. PD with velocity and inertial (M qdd) feed-forward and compensation of gravity and Coriolis forces (qM and
  // qfrc_bias are current after mj_step1), its net effort clamped to the actuator's bound. The loop's damping acts through the model's
  // joint damping (implicit, for stability at high gains), so the motor adds back what that damping takes.
  void ApplyControl(double fraction) {
    std::fill(acceleration_.begin(), acceleration_.end(), 0.0);
    for (int j = 0; j < learning::kScaraJoints; ++j) acceleration_[idx_.dadr[j]] = command_acceleration_[j];
    mj_mulM(model_.get(), data_.get(), inertial_.data(), acceleration_.data());
    for (int j = 0; j < learning::kScaraJoints; ++j) {
      const Joint joint = kJoints[j];
      const int dof = idx_.dadr[j];
      const double effort = params_.max_effort[joint];
      const double target = previous_command_[joint] + fraction * (command_[joint] - previous_command_[joint]);
      const double net = gains_.kp[j] * (target - data_->qpos[idx_.qadr[j]]) +
                         gains_.kd[j] * (command_velocity_[joint] - data_->qvel[dof]) + inertial_[dof] +
                         data_->qfrc_bias[dof];
      data_->ctrl[idx_.actuator[j]] = std::clamp(net, -effort, effort) + gains_.kd[j] * data_->qvel[dof];
    }
    for (int f = 0; f < 2; ++f) {
      const int dof = idx_.finger_dadr[f];
      const double net = gains_.finger_kp * (servo_gap_ / 2.0 - data_->qpos[idx_.finger_qadr[f]]) +
                         gains_.finger_kd * (servo_rate_ / 2.0 - data_->qvel[dof]) + data_->qfrc_bias[dof];
      data_->ctrl[idx_.finger_actuator[f]] =
          std::clamp(net, -params_.grip_force_n, params_.grip_force_n) + gains_.finger_kd * data_->qvel[dof];
    }
  }

  // After mj_step1 (contacts current): which pads touch which pegs, and the onsets of arm contacts.
  void ScanContacts(bool count_onsets) {
    peg_pads_.fill(0);
    pad_touches_.fill(false);
    touching_.clear();
    const int ngeom = model_->ngeom;
    for (int c = 0; c < data_->ncon; ++c) {
      const mjContact& contact = data_->contact[c];
      if (contact.exclude != 0) continue;
      const GeomInfo& a = idx_.geoms[contact.geom1];
      const GeomInfo& b = idx_.geoms[contact.geom2];
      if (IsArm(a.part) == IsArm(b.part)) continue;
      const GeomInfo& arm = IsArm(a.part) ? a : b;
      const GeomInfo& other = IsArm(a.part) ? b : a;
      if (IsPad(arm.part)) {
        const int side = arm.part == Part::kPadLeft ? 0 : 1;
        pad_touches_[side] = true;
        if (other.part == Part::kPeg) peg_pads_[other.peg] |= static_cast<std::uint8_t>(1 << side);
      }
      const int g1 = std::min(contact.geom1, contact.geom2), g2 = std::max(contact.geom1, contact.geom2);
      touching_.push_back(static_cast<std::uint64_t>(g1) * ngeom + g2);
    }
    if (count_onsets) {
      const mjtNum* tool = data_->xmat + 9 * idx_.tool_body;  // row-major: column 0 is the tool's x axis
      for (int c = 0; c < data_->ncon; ++c) {
        const mjContact& contact = data_->contact[c];
        if (contact.exclude != 0) continue;
        const GeomInfo& a = idx_.geoms[contact.geom1];
        const GeomInfo& b = idx_.geoms[contact.geom2];
        if (IsArm(a.part) == IsArm(b.part)) continue;
        const int g1 = std::min(contact.geom1, contact.geom2), g2 = std::max(contact.geom1, contact.geom2);
        const std::uint64_t key = static_cast<std::uint64_t>(g1) * ngeom + g2;
        if (std::binary_search(touching_before_.begin(), touching_before_.end(), key)) continue;
        touching_before_.insert(std::lower_bound(touching_before_.begin(), touching_before_.end(), key), key);
        const GeomInfo& arm = IsArm(a.part) ? a : b;
        const GeomInfo& other = IsArm(a.part) ? b : a;
        if (other.part == Part::kPeg) {
          if (peg_pads_[other.peg] == 3) continue;  // the held peg
          const double along_closing =
              std::abs(contact.frame[0] * tool[0] + contact.frame[1] * tool[3] + contact.frame[2] * tool[6]);
          if (close_command_ && IsPad(arm.part) && along_closing > kGraspNormalCos) continue;  // the grasp
          // The release: a pad parting from the peg it let go touches it again while the fingers open (the
          // peg settles in its hole's clearance).
          if (IsPad(arm.part) && other.peg == released_peg_ && !servo_close_ &&
              gripper_opening() < gripper_.open_width_m - kGapReached_m) {
            continue;
          }
        }
        ++collisions_;
        std::ostringstream what;
        what << PartName(arm) << " hit " << PartName(other) << " at " << Position(contact.pos) << " (t = "
             << std::fixed << std::setprecision(3) << data_->time << " s)";
        last_collision_ = what.str();
      }
    }
    std::sort(touching_.begin(), touching_.end());
    touching_.erase(std::unique(touching_.begin(), touching_.end()), touching_.end());
    std::swap(touching_, touching_before_);
  }

  // cos(tilt) of peg p: the z component of its body z axis.
  double Upright(int p) const {
    const mjtNum* q = data_->qpos + idx_.peg_qadr[p] + 3;
    mjtNum r[9];
    mju_quat2Mat(r, q);
    return r[8];
  }

  PegStatus Status(int p) const {
    const CellGeometry& g = scene_.geometry;
    const mjtNum* pos = data_->qpos + idx_.peg_qadr[p];
    mjtNum r[9];
    mju_quat2Mat(r, pos + 3);
    const double half_h = g.peg_height_m / 2.0;
    PegStatus s;
    s.peg = p;
    s.top_centre = Eigen::Vector3d(pos[0] + r[2] * half_h, pos[1] + r[5] * half_h, pos[2] + r[8] * half_h);
    s.yaw = WrapAngle(std::atan2(r[3], r[0]));
    s.held = peg_pads_[p] == 3;
    s.tilt_rad = std::acos(std::clamp(static_cast<double>(r[8]), -1.0, 1.0));
    const double bottom_z = pos[2] - r[8] * half_h;
    const bool upright = r[8] > std::cos(kSeatedTilt_rad);
    const bool on_floor = std::abs(bottom_z - g.hole_floor_z()) <= kSeatedFloorTolerance_m;
    if (upright && on_floor) {
      const double slack = g.clearance_m / 2.0 + kSeatedLateralSlack_m;
      const double c = std::cos(scene_.base.yaw), sn = std::sin(scene_.base.yaw);
      for (int h = 0; h < kHoleCount; ++h) {
        const Eigen::Vector3d hole = HoleCentre(scene_, h);
        const double dx = pos[0] - hole.x(), dy = pos[1] - hole.y();
        const double local_x = c * dx + sn * dy, local_y = -sn * dx + c * dy;
        if (std::abs(local_x) <= slack && std::abs(local_y) <= slack) s.in_hole = h;
      }
    }
    return s;
  }

  learning::ScaraLimits limits_;
  GripperParams gripper_;
  PhysicsParams params_;

  ModelPtr model_;
  DataPtr data_;
  Indices idx_;
  Gains gains_;
  CellScene scene_;

  JointState command_;
  JointState previous_command_;  // the setpoint of the period before
  JointState command_velocity_;
  std::array<double, learning::kScaraJoints> command_acceleration_{};
  std::vector<mjtNum> acceleration_;  // nv: the commanded joint accelerations (scratch)
  std::vector<mjtNum> inertial_;      // nv: M times them
  bool close_command_ = false;   // as last commanded
  bool servo_close_ = false;     // as the servo executes it
  bool servo_pending_ = false;   // close_command_ reaches the servo at servo_switch_time_
  int released_peg_ = -1;        // the peg held when the servo last began to open, or -1
  double servo_switch_time_ = 0.0;
  double servo_gap_ = 0.0;       // the servo's gap target, m
  double servo_rate_ = 0.0;      // its rate, m/s

  std::array<std::uint8_t, kPegCount> peg_pads_{};  // bit 0: touches the left pad, bit 1: the right pad
  std::array<bool, 2> pad_touches_{};
  std::vector<std::uint64_t> touching_;         // arm contact pairs of this substep (scratch)
  std::vector<std::uint64_t> touching_before_;  // ... of the previous one, sorted
  std::uint64_t collisions_ = 0;
  std::string last_collision_;
  std::array<int, mjNWARNING> warnings_at_load_{};
};

}  // namespace

void PhysicsParams::CheckInvariants() const {
  const double values[] = {timestep_s,          arm_bandwidth_hz, arm_damping_ratio, finger_bandwidth_hz,
                           grip_force_n,        pad_friction,     peg_friction,      contact_time_constant_s,
                           max_effort.j1,       max_effort.j2,    max_effort.z,      max_effort.r};
  const char* names[] = {"timestep_s",      "arm_bandwidth_hz", "arm_damping_ratio", "finger_bandwidth_hz",
                         "grip_force_n",    "pad_friction",     "peg_friction",      "contact_time_constant_s",
                         "max_effort.j1",   "max_effort.j2",    "max_effort.z",      "max_effort.r"};
  for (int i = 0; i < 12; ++i) {
    SKILL_THROW_UNLESS(std::isfinite(values[i]) && values[i] > 0.0,
                       "physics " << names[i] << " must be finite and > 0, got " << values[i]);
  }
  SKILL_THROW_UNLESS(contact_time_constant_s >= 2.0 * timestep_s,
                     "physics contact_time_constant_s " << contact_time_constant_s << " must be >= 2 timestep_s = "
                                                        << 2.0 * timestep_s);
}

std::unique_ptr<CellWorld> MakePhysicsWorld(const learning::ScaraLimits& limits, const GripperParams& gripper,
                                            const PhysicsParams& params) {
  return std::make_unique<PhysicsWorld>(limits, gripper, params);
}

}  // namespace skill::sim
