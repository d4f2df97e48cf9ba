// The kinematic world (sim/cell_world.h): the arm is exactly where it is commanded, the gripper follows its
// servo model, and grasps, releases and collisions are judged geometrically.
//
// Judging, in the base frame:
// - Grasp: while the fingers close, a peg that is not held is grasped if the tool point lies within
//   grasp_tolerance_m of its top centre in the xy distance and in z, and the yaw difference d modulo 90 deg
//   lies within grasp_yaw_tolerance_rad. The first finger touches it when the gap is its width across the
//   fingers (side (|cos d| + |sin d|)) plus twice its offset along them; the fingers then push it to their
//   middle (its offset along the tool's x vanishes) and stop at its width. It then keeps its pose relative
//   to the tool.
// - Release: when the fingers start to open, a held peg whose footprint fits inside a free hole (in the
//   hole's frame, the base's yaw: |offset| + side/2 (|cos d| + |sin d|) <= hole side / 2 on both axes; so
//   the centre lies within clearance / 2 of the hole centre when aligned) drops in and is seated; otherwise
//   it is put down where it is: on the base top if its centre is over the base, else on the table.
// - Collision: a finger tip (a point finger_length_m below the tool point, half the gap either side of it
//   along the tool's x), the palm (the tool point) or the held peg's bottom (sampled at its corners, edge
//   midpoints and centre) below the surface under it: the table, the base top outside the holes, a hole's
//   floor or a seated peg inside one, or the top of a peg that is not held. Each contact that begins counts
//   once; it ends when nothing is below its surface any more.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>

#include "core/error.h"
#include "sim/cell_world.h"

namespace skill::sim {

void GripperParams::CheckInvariants() const {
  auto finite_nonneg = [](double v, const char* field) {
    SKILL_THROW_UNLESS(std::isfinite(v) && v >= 0.0,
                       "GripperParams." << field << " must be finite and >= 0, got " << v);
  };
  finite_nonneg(open_width_m, "open_width_m");
  finite_nonneg(closed_width_m, "closed_width_m");
  finite_nonneg(finger_length_m, "finger_length_m");
  finite_nonneg(dead_time_s, "dead_time_s");
  finite_nonneg(grasp_tolerance_m, "grasp_tolerance_m");
  finite_nonneg(grasp_yaw_tolerance_rad, "grasp_yaw_tolerance_rad");
  SKILL_THROW_UNLESS(open_width_m > closed_width_m, "GripperParams.open_width_m (" << open_width_m
                                                        << ") must exceed closed_width_m (" << closed_width_m << ")");
  SKILL_THROW_UNLESS(std::isfinite(speed_m_per_s) && speed_m_per_s > 0.0,
                     "GripperParams.speed_m_per_s must be finite and > 0, got " << speed_m_per_s);
}

namespace {

// How far beyond the released peg's width plus the clearance the fingers open before they can hit it again.
constexpr double kReleaseMargin = 0.001;

constexpr double kHalfPi = 1.57079632679489661923;
// How far below a surface a point may be before it counts as touching it (rounding, plans at exact heights).
constexpr double kContactSlack = 1e-4;

// The distance of `yaw` from the nearest multiple of 90 deg, in [0, pi/4].
double QuarterTurnDistance(double yaw) {
  double r = std::fmod(yaw, kHalfPi);
  if (r < 0) r += kHalfPi;
  return std::min(r, kHalfPi - r);
}

// A square of side `side` turned by `yaw` relative to the axes: its extent along one axis.
double TurnedWidth(double side, double yaw) { return side * (std::abs(std::cos(yaw)) + std::abs(std::sin(yaw))); }

// `p` in a frame at `origin` turned by `yaw`.
Eigen::Vector2d ToLocal(const Eigen::Vector2d& p, const Eigen::Vector2d& origin, double yaw) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  const Eigen::Vector2d d = p - origin;
  return {c * d.x() + s * d.y(), -s * d.x() + c * d.y()};
}

struct Peg {
  Eigen::Vector3d top = Eigen::Vector3d::Zero();  // top centre
  double yaw = 0.0;
  int hole = -1;
  bool held = false;
};

class KinematicWorld final : public CellWorld {
 public:
  KinematicWorld(const learning::ScaraLimits& limits, const GripperParams& gripper)
      : limits_(limits), gripper_(gripper) {
    limits_.CheckInvariants();
    gripper_.CheckInvariants();
    Load(NominalScene(), learning::JointState{0.0, 0.0, 0.15, 0.0});
  }

  const char* mode() const override { return "kinematic"; }

  void Load(const CellScene& scene, const learning::JointState& joints) override {
    scene.CheckInvariants();
    for (double v : {joints.j1, joints.j2, joints.z, joints.r}) {
      SKILL_THROW_UNLESS(std::isfinite(v), "Load: the arm's joints must be finite, got J1 "
                                               << joints.j1 << " J2 " << joints.j2 << " Z " << joints.z << " R "
                                               << joints.r);
    }
    std::array<Peg, kPegCount> pegs;
    for (int i = 0; i < kPegCount; ++i) {
      const PegState& p = scene.pegs[i];
      SKILL_THROW_UNLESS(p.placement == PegPlacement::kOnTable || p.placement == PegPlacement::kInHole,
                         "Load: peg " << i << " (" << PegName(i) << ") must be on the table or in a hole");
      pegs[i].top = PegTopCentre(scene, i);
      pegs[i].yaw = PegYaw(scene, i);
      pegs[i].hole = p.placement == PegPlacement::kInHole ? p.hole : -1;
    }
    const CellScene old_scene = scene_;
    const auto old_pegs = pegs_;
    const learning::JointState old_joints = joints_;
    const int old_held = held_;
    scene_ = scene;
    pegs_ = pegs;
    joints_ = joints;
    held_ = -1;
    std::string contact = Contact();
    if (!contact.empty()) {
      scene_ = old_scene;
      pegs_ = old_pegs;
      joints_ = old_joints;
      held_ = old_held;
      SKILL_THROW_UNLESS(false, "Load: the arm would start inside an object: " << contact);
    }
    velocity_ = {};
    time_ = 0.0;
    gap_ = gripper_.open_width_m;
    close_ = false;
    command_time_ = -std::numeric_limits<double>::infinity();
    holding_ = false;
    held_ = -1;
    released_ = -1;
    collisions_ = 0;
    in_contact_ = false;
    last_collision_.clear();
  }

  void Step(const learning::JointState& position, const learning::JointState& velocity, bool close_gripper,
            double dt) override {
    SKILL_THROW_UNLESS(std::isfinite(dt) && dt > 0.0, "Step: dt must be finite and > 0, got " << dt);
    time_ += dt;
    joints_ = position;
    velocity_ = velocity;
    const learning::ToolPose tool = ForwardKinematics(joints_, limits_);
    MoveHeldPeg(tool);
    StepGripper(close_gripper, tool, dt);
    const std::string contact = Contact();
    if (!contact.empty() && !in_contact_) {
      ++collisions_;
      last_collision_ = contact;
    }
    in_contact_ = !contact.empty();
  }

  double time() const override { return time_; }
  learning::JointState measured_position() const override { return joints_; }
  learning::JointState measured_velocity() const override { return velocity_; }
  double gripper_opening() const override { return gap_; }
  bool gripper_holding() const override { return holding_; }
  bool gripper_settled() const override {
    if (!close_) return gap_ >= gripper_.open_width_m;
    return holding_ || gap_ <= gripper_.closed_width_m;
  }

  std::vector<PegStatus> pegs() const override {
    std::vector<PegStatus> out;
    for (int i = 0; i < kPegCount; ++i) {
      PegStatus s;
      s.peg = i;
      s.top_centre = pegs_[i].top;
      s.yaw = pegs_[i].yaw;
      s.in_hole = pegs_[i].hole;
      s.held = pegs_[i].held;
      out.push_back(s);
    }
    return out;
  }

  CellScene scene() const override {
    CellScene s = scene_;
    const CellGeometry& g = scene_.geometry;
    const double lowest_held = std::min(g.table_peg_top_z(), g.seated_peg_top_z());
    for (int i = 0; i < kPegCount; ++i) {
      const Peg& p = pegs_[i];
      const PlanarPose pose{p.top.x(), p.top.y(), p.yaw};
      if (p.hole >= 0) {
        s.pegs[i] = PegInHole(p.hole);
      } else if (p.held || p.top.z() > g.table_peg_top_z() + 1e-6) {
        s.pegs[i] = PegHeld(pose, std::max(p.top.z(), lowest_held));
      } else {
        s.pegs[i] = PegOnTable(pose);
      }
    }
    return s;
  }

  std::uint64_t collisions() const override { return collisions_; }
  std::string last_collision() const override { return last_collision_; }

 private:
  const CellGeometry& geometry() const { return scene_.geometry; }

  void MoveHeldPeg(const learning::ToolPose& tool) {
    if (held_ < 0) return;
    const double c = std::cos(tool.yaw), s = std::sin(tool.yaw);
    Peg& p = pegs_[held_];
    p.top = Eigen::Vector3d(tool.x + c * held_offset_.x() - s * held_offset_.y(),
                            tool.y + s * held_offset_.x() + c * held_offset_.y(), tool.z + held_offset_.z());
    p.yaw = tool.yaw + held_yaw_offset_;
  }

  void StepGripper(bool close, const learning::ToolPose& tool, double dt) {
    if (close != close_) {
      close_ = close;
      command_time_ = time_ - dt;  // the command arrived at the start of this period
    }
    const double moving = std::min(dt, time_ - command_time_ - gripper_.dead_time_s);
    if (moving <= 0.0) return;
    const double travel = gripper_.speed_m_per_s * moving;
    if (!close_) {
      if (held_ >= 0) Release();
      holding_ = false;
      gap_ = std::min(gripper_.open_width_m, gap_ + travel);
      return;
    }
    if (holding_) return;
    const double next = std::max(gripper_.closed_width_m, gap_ - travel);
    // The graspable peg the fingers touch first: a finger meets it when the gap is its width across the
    // fingers plus twice its offset along them; the closing fingers then push it to their middle.
    const double c = std::cos(tool.yaw), s = std::sin(tool.yaw);
    int best = -1;
    double best_contact = 0.0, best_width = 0.0, best_along = 0.0;
    for (int i = 0; i < kPegCount; ++i) {
      const Peg& p = pegs_[i];
      if (p.held) continue;
      const double d = QuarterTurnDistance(p.yaw - tool.yaw);
      const double width = TurnedWidth(geometry().peg_side_m, d);
      const double along = c * (p.top.x() - tool.x) + s * (p.top.y() - tool.y);
      const double contact = width + 2.0 * std::abs(along);
      const double xy = std::hypot(p.top.x() - tool.x, p.top.y() - tool.y);
      if (xy > gripper_.grasp_tolerance_m || std::abs(p.top.z() - tool.z) > gripper_.grasp_tolerance_m ||
          d > gripper_.grasp_yaw_tolerance_rad || contact > gap_ + 1e-12 || contact < next) {
        continue;
      }
      if (contact > best_contact) {
        best = i;
        best_contact = contact;
        best_width = width;
        best_along = along;
      }
    }
    if (best < 0) {
      gap_ = next;
      return;
    }
    gap_ = best_width;
    holding_ = true;
    held_ = best;
    Peg& p = pegs_[best];
    p.held = true;
    p.hole = -1;
    p.top.x() -= c * best_along;
    p.top.y() -= s * best_along;
    const Eigen::Vector3d d = p.top - Eigen::Vector3d(tool.x, tool.y, tool.z);
    held_offset_ = Eigen::Vector3d(c * d.x() + s * d.y(), -s * d.x() + c * d.y(), d.z());
    held_yaw_offset_ = p.yaw - tool.yaw;
  }

  // The hole peg `peg`'s footprint fits in (free, or -1).
  int FittingHole(const Peg& peg) const {
    const CellGeometry& g = geometry();
    const double half_hole = 0.5 * g.hole_side_m();
    const double half_extent = 0.5 * TurnedWidth(g.peg_side_m, QuarterTurnDistance(peg.yaw - scene_.base.yaw));
    for (int h = 0; h < kHoleCount; ++h) {
      bool taken = false;
      for (int j = 0; j < kPegCount; ++j) taken = taken || (pegs_[j].hole == h);
      if (taken) continue;
      const Eigen::Vector3d c = HoleCentre(scene_, h);
      const Eigen::Vector2d local = ToLocal(peg.top.head<2>(), c.head<2>(), scene_.base.yaw);
      if (std::abs(local.x()) + half_extent <= half_hole + 1e-12 &&
          std::abs(local.y()) + half_extent <= half_hole + 1e-12) {
        return h;
      }
    }
    return -1;
  }

  bool OverBase(const Eigen::Vector2d& p) const {
    const Eigen::Vector2d local = ToLocal(p, {scene_.base.x, scene_.base.y}, scene_.base.yaw);
    return std::abs(local.x()) <= 0.5 * geometry().base_width_m && std::abs(local.y()) <= 0.5 * geometry().base_length_m;
  }

  void Release() {
    Peg& p = pegs_[held_];
    const CellGeometry& g = geometry();
    p.held = false;
    const int hole = FittingHole(p);
    if (hole >= 0) {
      p.hole = hole;
      p.top = HoleCentre(scene_, hole);
      p.yaw = scene_.base.yaw;
    } else if (OverBase(p.top.head<2>())) {
      p.top.z() = g.base_top_z() + g.peg_height_m;
    } else {
      p.top.z() = g.table_peg_top_z();
    }
    // Seating snaps the peg onto the hole's centre (up to clearance / 2 sideways); the fingers, still at its
    // width, do not hit it while they open away from it.
    released_ = held_;
    release_gap_ = gap_;
    held_ = -1;
  }

  // The height of the surface under table point `p` ignoring the held peg, and what it is.
  double SurfaceAt(const Eigen::Vector2d& p, std::string* what) const {
    const CellGeometry& g = geometry();
    double z = 0.0;
    *what = "the table";
    if (OverBase(p)) {
      const Eigen::Vector2d local = ToLocal(p, {scene_.base.x, scene_.base.y}, scene_.base.yaw);
      z = g.base_top_z();
      *what = "the base";
      for (int h = 0; h < kHoleCount; ++h) {
        if (std::abs(local.x()) < 0.5 * g.hole_side_m() &&
            std::abs(local.y() - g.hole_local_y_m[h]) < 0.5 * g.hole_side_m()) {
          z = g.hole_floor_z();
          *what = "the floor of hole " + std::to_string(h);
        }
      }
    }
    for (int i = 0; i < kPegCount; ++i) {
      const Peg& q = pegs_[i];
      if (q.held) continue;
      if (i == released_ && gap_ < release_gap_ + g.clearance_m + kReleaseMargin) continue;
      const Eigen::Vector2d local = ToLocal(p, q.top.head<2>(), q.yaw);
      const double half = 0.5 * g.peg_side_m - 1e-9;
      if (std::abs(local.x()) < half && std::abs(local.y()) < half && q.top.z() > z) {
        z = q.top.z();
        *what = "peg " + std::to_string(i) + " (" + PegName(i) + ")";
      }
    }
    return z;
  }

  // A description of the first contact found, or empty.
  std::string Contact() const {
    const learning::ToolPose tool = ForwardKinematics(joints_, limits_);
    const Eigen::Vector2d centre(tool.x, tool.y);
    const Eigen::Vector2d across(std::cos(tool.yaw), std::sin(tool.yaw));
    std::string what;
    char buf[160];
    auto describe = [&](const char* part, const Eigen::Vector2d& p, double z) {
      std::snprintf(buf, sizeof(buf), "%s hit %s at (%.3f, %.3f, %.3f)", part, what.c_str(), p.x(), p.y(), z);
      return std::string(buf);
    };
    if (tool.z < SurfaceAt(centre, &what) - kContactSlack) return describe("palm", centre, tool.z);
    const double tip = tool.z - gripper_.finger_length_m;
    for (double side : {-1.0, 1.0}) {
      const Eigen::Vector2d p = centre + side * 0.5 * gap_ * across;
      if (tip < SurfaceAt(p, &what) - kContactSlack) return describe("finger", p, tip);
    }
    if (held_ >= 0) {
      const Peg& peg = pegs_[held_];
      const double bottom = peg.top.z() - geometry().peg_height_m;
      const double c = std::cos(peg.yaw), s = std::sin(peg.yaw);
      const double h = 0.5 * geometry().peg_side_m;
      for (double u : {-h, 0.0, h}) {
        for (double v : {-h, 0.0, h}) {
          const Eigen::Vector2d p = peg.top.head<2>() + Eigen::Vector2d(c * u - s * v, s * u + c * v);
          if (bottom < SurfaceAt(p, &what) - kContactSlack) {
            return describe(("held peg " + std::to_string(held_)).c_str(), p, bottom);
          }
        }
      }
    }
    return {};
  }

  learning::ScaraLimits limits_;
  GripperParams gripper_;
  CellScene scene_;
  std::array<Peg, kPegCount> pegs_;
  learning::JointState joints_;
  learning::JointState velocity_;
  double time_ = 0.0;
  double gap_ = 0.0;
  bool close_ = false;
  double command_time_ = 0.0;
  bool holding_ = false;
  int held_ = -1;
  int released_ = -1;         // the peg released last, and the finger gap then
  double release_gap_ = 0.0;
  Eigen::Vector3d held_offset_ = Eigen::Vector3d::Zero();  // the held peg's top centre in the tool frame
  double held_yaw_offset_ = 0.0;
  std::uint64_t collisions_ = 0;
  bool in_contact_ = false;
  std::string last_collision_;
};

}  // namespace

std::unique_ptr<CellWorld> MakeKinematicWorld(const learning::ScaraLimits& limits, const GripperParams& gripper) {
  return std::make_unique<KinematicWorld>(limits, gripper);
}

}  // namespace skill::sim
