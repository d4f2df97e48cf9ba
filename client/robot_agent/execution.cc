#include "client/robot_agent/execution.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/angles.h"
#include "core/error.h"

namespace skill::robot_agent {
namespace {

using learning::Joint;
using learning::JointConversion;
using learning::JointState;
using learning::JointTrajectory;
using learning::ToolTrajectory;
using learning::Violation;
using learning::ViolationKind;

constexpr Joint kJoints[] = {Joint::kJ1, Joint::kJ2, Joint::kZ, Joint::kR};

std::string Num(double v, int precision = 6) {
  std::ostringstream s;
  s.precision(precision);
  s << v;
  return s.str();
}

// A joint quantity as people read it: degrees for the rotary joints, metres for Z.
std::string Quantity(Joint joint, double v, const char* per) {
  if (joint == Joint::kZ) return Num(v) + " m" + per;
  return Num(v / learning::kScaraRadPerDeg) + " deg" + per;
}

std::string PointText(Eigen::Index i, double t) { return "point " + std::to_string(i) + " (t = " + Num(t) + " s)"; }

bool IsTiming(const Violation& v) {
  return v.kind == ViolationKind::kSpeedLimit || v.kind == ViolationKind::kAccelerationLimit;
}

// A refusal by the arm's checks, typed by what its message names (the first violation): whether that is the
// position of R, which a quarter turn of the (square) grasp may bring into range.
class ArmRefusal : public PlanError {
 public:
  ArmRefusal(const std::string& message, std::vector<std::string> details, bool about_r)
      : PlanError(message, std::move(details)), about_r_(about_r) {}
  bool about_r() const { return about_r_; }

 private:
  bool about_r_;
};

bool AboutR(const Violation& v) {
  return v.joint == static_cast<int>(learning::Joint::kR) &&
         (v.kind == ViolationKind::kJointLimit || v.kind == ViolationKind::kStartMismatch ||
          v.kind == ViolationKind::kNonFinite);
}

[[noreturn]] void Refuse(const std::string& context, const std::vector<Violation>& violations) {
  std::vector<std::string> lines;
  for (const Violation& v : violations) lines.push_back(context + v.message);
  std::string message = lines.empty() ? context + "refused" : lines.front();
  if (lines.size() > 1) message += " (and " + std::to_string(lines.size() - 1) + " more)";
  throw ArmRefusal(message, std::move(lines), !violations.empty() && AboutR(violations.front()));
}

JointState Row(const Eigen::Matrix<double, Eigen::Dynamic, learning::kScaraJoints>& m, Eigen::Index i) {
  return JointState{m(i, 0), m(i, 1), m(i, 2), m(i, 3)};
}

// The slow-down a timing violation asks for, and what it is about ("J1 speed").
double NeededScale(const Violation& v, std::string* what) {
  const Joint joint = static_cast<Joint>(std::max(0, v.joint));
  if (v.limit <= 0.0) return 1.0;
  if (v.kind == ViolationKind::kSpeedLimit) {
    *what = std::string(learning::JointName(joint)) + " speed";
    return v.value / v.limit;
  }
  *what = std::string(learning::JointName(joint)) + " acceleration";
  return std::sqrt(v.value / v.limit);
}

// The plan's operation at (unscaled) plan time `t`: that of the last point at or before it.
int OperationAt(const TaskPlan& plan, double t) {
  const Eigen::VectorXd& times = plan.tool.t;
  Eigen::Index lo = 0, hi = times.size() - 1;
  if (t >= times(hi)) return plan.operation[static_cast<std::size_t>(hi)];
  while (hi - lo > 1) {
    const Eigen::Index mid = (lo + hi) / 2;
    if (times(mid) <= t + 1e-9) lo = mid; else hi = mid;
  }
  return plan.operation[static_cast<std::size_t>(lo)];
}

}  // namespace

void ExecutionOptions::CheckInvariants() const {
  SKILL_THROW_UNLESS(std::isfinite(rate_hz) && rate_hz > 0.0, "rate_hz: " << rate_hz << ", expected > 0");
  SKILL_THROW_UNLESS(std::isfinite(gripper_dwell_s) && gripper_dwell_s >= 0.0 && gripper_dwell_s <= 60.0,
                     "gripper_dwell_s: " << gripper_dwell_s << " s, expected in [0, 60]");
  SKILL_THROW_UNLESS(std::isfinite(ease_s) && ease_s >= 0.0 && ease_s <= 10.0,
                     "ease_s: " << ease_s << " s, expected in [0, 10]");
  SKILL_THROW_UNLESS(std::isfinite(max_slowdown) && max_slowdown >= 1.0,
                     "max_slowdown: " << max_slowdown << ", expected >= 1");
  SKILL_THROW_UNLESS(std::isfinite(limit_fraction) && limit_fraction > 0.0 && limit_fraction <= 1.0,
                     "limit_fraction: " << limit_fraction << ", expected in (0, 1]");
  SKILL_THROW_UNLESS(std::isfinite(start_move_fraction) && start_move_fraction > 0.0 && start_move_fraction <= 1.0,
                     "start_move_fraction: " << start_move_fraction << ", expected in (0, 1]");
  limits.CheckInvariants();
  tolerances.CheckInvariants();
}

JointTrajectory JointStream::ToJointTrajectory() const {
  JointTrajectory out;
  const Eigen::Index n = static_cast<Eigen::Index>(points.size());
  out.t.resize(n);
  out.q.resize(n, learning::kScaraJoints);
  out.qd.resize(n, learning::kScaraJoints);
  for (Eigen::Index k = 0; k < n; ++k) {
    const StreamPoint& p = points[static_cast<std::size_t>(k)];
    out.t(k) = static_cast<double>(k) / rate_hz;
    out.q.row(k) << p.q.j1, p.q.j2, p.q.z, p.q.r;
    out.qd.row(k) << p.qd.j1, p.qd.j2, p.qd.z, p.qd.r;
  }
  return out;
}

JointStream MinimumJerkMove(const JointState& from, const JointState& to, const ExecutionOptions& options) {
  for (Joint j : kJoints) {
    SKILL_THROW_UNLESS(std::isfinite(from[j]) && std::isfinite(to[j]),
                       "minimum-jerk move: " << learning::JointName(j) << " from " << from[j] << " to " << to[j]
                                             << " is not finite");
  }
  // The quintic's peaks: speed 1.875 D / T at u = 1/2, acceleration 10 / sqrt(3) D / T^2 at u = 1/2 -+ sqrt(3)/6.
  double duration = 0.2;
  for (Joint j : kJoints) {
    const double d = std::abs(to[j] - from[j]);
    const double f = options.start_move_fraction;
    duration = std::max(duration, 1.875 * d / (f * options.limits.max_velocity[j]));
    duration = std::max(duration, std::sqrt(5.773502691896258 * d / (f * options.limits.max_acceleration[j])));
  }
  const auto steps = static_cast<std::size_t>(std::ceil(duration * options.rate_hz - 1e-9));
  duration = static_cast<double>(steps) / options.rate_hz;
  JointStream out;
  out.rate_hz = options.rate_hz;
  out.points.resize(steps + 1);
  for (std::size_t k = 0; k <= steps; ++k) {
    const double u = static_cast<double>(k) / static_cast<double>(steps);
    const double s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
    const double ds = 30.0 * u * u * (1.0 - 2.0 * u + u * u) / duration;
    for (Joint j : kJoints) {
      out.points[k].q[j] = from[j] + (to[j] - from[j]) * s;
      out.points[k].qd[j] = (to[j] - from[j]) * ds;
    }
  }
  out.points.back().q = to;  // exactly, so that the task's first setpoint matches where this one ends
  return out;
}

std::vector<Violation> FindJumps(const JointTrajectory& joints, const learning::ScaraLimits& limits, double factor,
                                 double min_offset_m) {
  std::vector<Violation> out;
  const Eigen::Index n = joints.t.size();
  if (n < 3) return out;
  Eigen::MatrixXd v(n - 1, learning::kScaraJoints);
  for (Eigen::Index k = 0; k + 1 < n; ++k) v.row(k) = (joints.q.row(k + 1) - joints.q.row(k)) / (joints.t(k + 1) - joints.t(k));
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(n, learning::kScaraJoints);
  for (Eigen::Index i = 1; i + 1 < n; ++i) a.row(i) = (v.row(i) - v.row(i - 1)) / (0.5 * (joints.t(i + 1) - joints.t(i - 1)));
  for (Joint j : kJoints) {
    const int c = static_cast<int>(j);
    const double amax = limits.max_acceleration[j];
    std::vector<double> around(static_cast<std::size_t>(n), 0.0);
    std::vector<bool> spike(static_cast<std::size_t>(n), false);
    for (Eigen::Index i = 1; i + 1 < n; ++i) {
      double level = 0.0;
      for (Eigen::Index d = 2; d <= 4; ++d) {
        if (i - d >= 1) level = std::max(level, std::abs(a(i - d, c)));
        if (i + d <= n - 2) level = std::max(level, std::abs(a(i + d, c)));
      }
      around[static_cast<std::size_t>(i)] = level;
      const double acc = std::abs(a(i, c));
      spike[static_cast<std::size_t>(i)] = acc > amax && acc > factor * level;
    }
    for (Eigen::Index f = 1; f + 1 < n; ++f) {
      if (!spike[static_cast<std::size_t>(f)]) continue;
      Eigen::Index l = f;
      while (l + 2 < n && spike[static_cast<std::size_t>(l + 1)]) ++l;
      // A teleport leaves the velocity where it was (out and back, or a step of position); a velocity step
      // (a phase ending in motion) does not, and a slow-down can make it feasible.
      // The intervals just outside the run's neighbours (an out-and-back point flags itself only: its
      // neighbours see it within their own comparison window).
      const Eigen::Index in = std::max<Eigen::Index>(0, f - 2), out_k = std::min<Eigen::Index>(n - 2, l + 1);
      const double before = v(in, c), after = v(out_k, c);
      double swing = 0.0;
      Eigen::Index worst = f;
      for (Eigen::Index k = in; k <= out_k; ++k) swing = std::max(swing, std::abs(v(k, c) - before));
      for (Eigen::Index k = f; k <= l; ++k) {
        if (std::abs(a(k, c)) > std::abs(a(worst, c))) worst = k;
      }
      // How far the run lies off the chord of its neighbours, as a move of the tool (J1 by the whole arm, J2 by
      // link 2, Z itself; R turns the tool in place and is not excused).
      double offset = 0.0;
      {
        const Eigen::Index p = f - 1, q = l + 1;
        for (Eigen::Index k = f; k <= l; ++k) {
          const double u = (joints.t(k) - joints.t(p)) / (joints.t(q) - joints.t(p));
          offset = std::max(offset, std::abs(joints.q(k, c) - (joints.q(p, c) + u * (joints.q(q, c) - joints.q(p, c)))));
        }
        offset *= j == Joint::kJ1 ? limits.max_reach_m() : j == Joint::kJ2 ? limits.link2_m : 1.0;
      }
      const bool excused = j != Joint::kR && offset < min_offset_m;
      if (std::abs(after - before) < 0.5 * swing && !excused) {
        const double acc = std::abs(a(worst, c)), level = around[static_cast<std::size_t>(worst)];
        Violation run;
        run.kind = ViolationKind::kDiscontinuity;
        run.index = worst;
        run.first_index = f;
        run.last_index = l;
        run.t = joints.t(worst);
        run.joint = c;
        run.value = acc;
        run.limit = amax;
        run.message = PointText(worst, joints.t(worst)) + ": " + learning::JointName(j) + " acceleration " +
                      Quantity(j, acc, "/s^2") + " exceeds the limit " + Quantity(j, amax, "/s^2") + " and is " +
                      (level > 0.0 ? "more than " + Num(factor, 3) + " times the neighbouring points' (" +
                                         Quantity(j, level, "/s^2") + ")"
                                   : std::string("at a point whose neighbours are at rest")) +
                      ", and the velocity returns after it: the point jumps off the path; slowing down would not "
                      "fix it";
        out.push_back(run);
      }
      f = l;
    }
  }
  std::sort(out.begin(), out.end(), [](const Violation& x, const Violation& y) { return x.index < y.index; });
  return out;
}

double Interpolate(const Eigen::VectorXd& x, const Eigen::VectorXd& y, double at) {
  const Eigen::Index n = x.size();
  if (n == 0) return at;
  if (at <= x(0)) return y(0);
  if (at >= x(n - 1)) return y(n - 1);
  const Eigen::Index k = std::upper_bound(x.data(), x.data() + n, at) - x.data();
  const double f = (at - x(k - 1)) / (x(k) - x(k - 1));
  return y(k - 1) + f * (y(k) - y(k - 1));
}

PreparedExecution PrepareExecution(const TaskPlan& plan, const JointState& measured, const ExecutionOptions& options) {
  options.CheckInvariants();
  const learning::ScaraLimits& limits = options.limits;
  const learning::MotionTolerances& tol = options.tolerances;
  const Eigen::Index n = plan.tool.size();
  if (n == 0 || plan.tool.pose.rows() != n || plan.operation.size() != static_cast<std::size_t>(n)) {
    throw PlanError("plan " + plan.id + ": malformed (" + std::to_string(n) + " times, " +
                    std::to_string(plan.tool.pose.rows()) + " poses, " + std::to_string(plan.operation.size()) +
                    " operation numbers)");
  }
  PreparedExecution out;

  // Where the task stream starts: the measured state if the plan's first point is there, else the first
  // point itself, reached by a separate move.
  JointState start = measured;
  bool move_first = false;
  {
    const learning::ToolPose first{plan.tool.pose(0, 0), plan.tool.pose(0, 1), plan.tool.pose(0, 2),
                                   plan.tool.pose(0, 3)};
    const learning::IkSolution ik = learning::InverseKinematics(first, options.elbow, limits,
                                                                std::isfinite(measured.r) ? measured.r : 0.0);
    if (ik.ok()) {
      for (Joint j : kJoints) {
        if (!(std::abs(ik.joints[j] - measured[j]) <= tol.start[j])) move_first = true;
      }
      if (move_first) start = ik.joints;
    }
  }
  if (move_first) {
    out.move_to_start = MinimumJerkMove(measured, start, options);
    const std::vector<Violation> v =
        learning::CheckJointTrajectory(out.move_to_start.ToJointTrajectory(), options.elbow, limits, measured, tol);
    if (!v.empty()) Refuse("the move to the plan's first point: ", v);
  }
  out.start = start;

  // 1. The plan's own points: every check but timing refuses, naming the plan's point; so do jumps.
  const JointConversion raw = learning::ConvertToJoints(plan.tool, options.elbow, limits, start, tol);
  {
    std::vector<Violation> fatal;
    for (const Violation& v : raw.violations) {
      if (!IsTiming(v)) fatal.push_back(v);
    }
    if (!fatal.empty()) Refuse("plan " + plan.id + ": ", fatal);
  }

  // The stretches between gripper events, each run rest to rest (step 2).
  std::vector<Eigen::Index> bounds{0};
  for (const PlanEvent& e : plan.events) bounds.push_back(e.point);
  bounds.push_back(n - 1);
  std::sort(bounds.begin(), bounds.end());
  bounds.erase(std::unique(bounds.begin(), bounds.end()), bounds.end());
  {
    // A kink within the path tolerance (a DMP leg ending 0.3 mm off the point its next move starts from) is no
    // jump: the stretch's timing takes it.
    const std::vector<Violation> jumps = FindJumps(raw.joints, limits, 4.0, tol.path_deviation_m);
    if (!jumps.empty()) Refuse("plan " + plan.id + ": ", jumps);
  }

  // 2. Stretch by stretch between gripper events, rest to rest.

  JointStream& task = out.task;
  task.rate_hz = options.rate_hz;
  std::vector<std::pair<std::uint64_t, std::uint64_t>> dwell_of_event(plan.events.size(), {0, 0});
  const auto dwell_steps = static_cast<std::size_t>(std::llround(options.gripper_dwell_s * options.rate_hz));
  auto add_dwells_at = [&](Eigen::Index point) {
    for (std::size_t k = 0; k < plan.events.size(); ++k) {
      const PlanEvent& e = plan.events[k];
      if (e.point != point) continue;
      StreamPoint p = task.points.back();
      p.qd = JointState{};
      p.operation = e.operation;
      if (dwell_steps == 0) {
        task.points.back().gripper = e.command;
        dwell_of_event[k] = {task.size(), task.size()};
        continue;
      }
      const std::uint64_t first = task.size() + 1;
      for (std::size_t s = 0; s < dwell_steps; ++s) {
        p.gripper = s == 0 ? e.command : GripperCommand::kNone;
        task.points.push_back(p);
      }
      dwell_of_event[k] = {first, task.size()};
    }
  };

  JointState segment_start = start;
  std::string worst_what;
  for (std::size_t s = 0; s + 1 < bounds.size() || (bounds.size() == 1 && s == 0); ++s) {
    const Eigen::Index a = bounds[s], b = bounds.size() == 1 ? bounds[0] : bounds[s + 1];
    if (b == a) {  // a one-point plan
      StreamPoint p;
      p.q = segment_start;
      p.operation = plan.operation[static_cast<std::size_t>(a)];
      task.points.push_back(p);
      add_dwells_at(a);
      break;
    }
    const std::string context = "plan " + plan.id + ", between points " + std::to_string(a) + " (t = " +
                                Num(plan.tool.t(a)) + " s) and " + std::to_string(b) + " (t = " +
                                Num(plan.tool.t(b)) + " s) resampled at " + Num(options.rate_hz) + " Hz: ";
    ToolTrajectory stretch;
    const Eigen::VectorXd plan_t = plan.tool.t.segment(a, b - a + 1);
    stretch.t = EaseToRest(plan_t, options.ease_s);
    stretch.pose = plan.tool.pose.middleRows(a, b - a + 1);
    const ToolTrajectory dense = learning::ResampleToRate(stretch, options.rate_hz, /*rest_at_ends=*/true);
    JointConversion c = learning::ConvertToJoints(dense, options.elbow, limits, segment_start, tol);
    if (!c.ok() && !c.TimingOnly()) Refuse(context, c.violations);
    JointTrajectory joints = std::move(c.joints);
    // Re-timing maps the dense stretch's times (dense.t) to new ones; `scale` is the duration ratio.
    double scale = 1.0;
    const bool timing = c.TimingOnly();
    if (timing || options.limit_fraction < 1.0) {
      learning::TimeScaling uniform;
      learning::LocalTimeScaling local;
      if (options.local_retiming) {
        local = learning::RetimeLocally(joints, limits, options.limit_fraction, /*rest_at_ends=*/true);
        scale = local.duration_ratio;
      } else {
        uniform = learning::ScaleTimeToLimits(joints, limits, options.limit_fraction, /*rest_at_ends=*/true);
        scale = uniform.scale;
      }
      std::string what = timing ? "the limits" : Num(100.0 * options.limit_fraction, 3) + "% of the limits";
      const Violation* worst = nullptr;
      if (timing) {
        double needed = 0.0;
        for (const Violation& v : c.violations) {
          std::string w;
          const double k = NeededScale(v, &w);
          if (k > needed) {
            needed = k;
            what = w;
            worst = &v;
          }
        }
      }
      if (scale > options.max_slowdown) {
        throw PlanError(context + "the plan would have to be slowed down " + Num(scale, 3) + "x to respect " + what +
                            ", more than the allowed " + Num(options.max_slowdown, 3) + "x" +
                            (worst != nullptr ? " (worst: " + worst->message + ")" : ""),
                        {context + (worst != nullptr ? worst->message : what)});
      }
      if (scale > out.slowdown) {
        out.slowdown = scale;
        worst_what = what;
        if (options.local_retiming && local.peak_factor > scale * 1.001) {
          worst_what += " (locally up to " + Num(local.peak_factor, 3) + "x)";
        }
      }
      joints = options.local_retiming ? std::move(local.trajectory) : std::move(uniform.trajectory);
    }
    const JointTrajectory streamed = learning::ResampleToRate(joints, options.rate_hz);
    if (task.empty()) {  // the plan's first point, then any event there
      StreamPoint p;
      p.q = Row(streamed.q, 0);
      p.operation = plan.operation[static_cast<std::size_t>(a)];
      task.points.push_back(p);
      add_dwells_at(a);
    }
    for (Eigen::Index k = 1; k < streamed.size(); ++k) {
      StreamPoint p;
      p.q = Row(streamed.q, k);
      p.qd = Row(streamed.qd, k);
      const double plan_time = Interpolate(stretch.t, plan_t, Interpolate(joints.t, dense.t, streamed.t(k)));
      p.operation = OperationAt(plan, std::min(plan_time, plan.tool.t(b)));
      task.points.push_back(p);
    }
    // The stretch ends on plan point b exactly, at rest.
    task.points.back().q = Row(streamed.q, streamed.size() - 1);
    task.points.back().qd = JointState{};
    add_dwells_at(b);
    segment_start = task.points.back().q;
  }
  if (out.slowdown > 1.0) {
    out.slowdown_note = "slowed down " + Num(out.slowdown, 2) + "x to respect " + worst_what;
  }

  // 3. The whole stream as the controller will get it.
  {
    const std::vector<Violation> v =
        learning::CheckJointTrajectory(task.ToJointTrajectory(), options.elbow, limits, start, tol);
    if (!v.empty()) Refuse("plan " + plan.id + ", the assembled stream at " + Num(options.rate_hz) + " Hz: ", v);
  }

  // Where each operation lies.
  for (int op : plan.operations) {
    OperationSpan span;
    span.operation = op;
    for (std::uint64_t k = 0; k < task.size(); ++k) {
      if (task.points[k].operation != op) continue;
      if (span.first_seq == 0) span.first_seq = k + 1;
      span.last_seq = k + 1;
    }
    for (std::size_t k = 0; k < plan.events.size(); ++k) {
      if (plan.events[k].operation != op) continue;
      if (plan.events[k].command == GripperCommand::kClose) {
        span.close_seq = dwell_of_event[k].first;
        span.close_settled_seq = dwell_of_event[k].second;
      } else {
        span.open_seq = dwell_of_event[k].first;
        span.open_settled_seq = dwell_of_event[k].second;
      }
    }
    out.operations.push_back(span);
  }
  return out;
}

std::vector<OperationExecution> PrepareOperations(const TaskPlan& plan, const JointState& measured,
                                                  const ExecutionOptions& options,
                                                  const std::vector<learning::Elbow>& elbows) {
  options.CheckInvariants();
  SKILL_THROW_UNLESS(!elbows.empty(), "PrepareOperations: no elbow branch allowed");
  constexpr double kQuarter = 0.5 * core::kPi;  // rad
  const double branch_slack = options.tolerances.start.j2;
  std::vector<OperationExecution> out;
  JointState at = measured;  // where the arm will be when the next operation's turn comes
  for (int op : plan.operations) {
    OperationExecution result;
    result.operation = op;
    const TaskPlan sub = OperationPlan(plan, op);
    // The branch the arm is on first (no switch), then the others in the caller's order.
    std::vector<learning::Elbow> order;
    const bool stretched = std::abs(at.j2) <= branch_slack;
    const learning::Elbow current = at.j2 < 0.0 ? learning::Elbow::kLeft : learning::Elbow::kRight;
    if (!stretched && std::find(elbows.begin(), elbows.end(), current) != elbows.end()) order.push_back(current);
    for (learning::Elbow e : elbows) {
      if (std::find(order.begin(), order.end(), e) == order.end()) order.push_back(e);
    }
    for (learning::Elbow elbow : order) {
      ExecutionOptions eo = options;
      eo.elbow = elbow;
      const bool switching = !stretched && elbow != current;
      for (int quarter : kQuarterTurns) {
        TaskPlan turned = sub;
        turned.tool.pose.col(3).array() += quarter * kQuarter;
        try {
          std::vector<PreparatoryMove> moves;
          PreparedExecution ex;
          if (!switching) {
            ex = PrepareExecution(turned, at, eo);
            if (!ex.move_to_start.empty()) moves.push_back({"start", elbow, std::move(ex.move_to_start)});
          } else {
            const learning::IkSolution first = learning::InverseKinematics(
                {turned.tool.pose(0, 0), turned.tool.pose(0, 1), turned.tool.pose(0, 2), turned.tool.pose(0, 3)},
                elbow, options.limits, at.r);
            if (!first.ok()) {
              throw ArmRefusal("plan " + sub.id + ": its first point on the " + learning::ElbowName(elbow) +
                                   " elbow: " + first.reason, {},
                               first.failure == learning::IkFailure::kJointLimit && first.joint == learning::Joint::kR);
            }
            ex = PrepareExecution(turned, first.joints, eo);
            // At rest through the stretched arm: J1 and R halfway, Z the higher of the two (clear of the cell).
            const JointState mid{0.5 * (at.j1 + first.joints.j1), 0.0, std::max(at.z, first.joints.z),
                                 0.5 * (at.r + first.joints.r)};
            ExecutionOptions from_eo = options;
            from_eo.elbow = current;
            PreparatoryMove m1{"elbow-1", current, MinimumJerkMove(at, mid, from_eo)};
            PreparatoryMove m2{"elbow-2", elbow, MinimumJerkMove(mid, first.joints, eo)};
            const std::vector<Violation> v1 = learning::CheckJointTrajectory(m1.stream.ToJointTrajectory(), current,
                                                                             options.limits, at, options.tolerances);
            if (!v1.empty()) Refuse("plan " + sub.id + ", the elbow switch's first half: ", v1);
            const std::vector<Violation> v2 = learning::CheckJointTrajectory(m2.stream.ToJointTrajectory(), elbow,
                                                                             options.limits, mid, options.tolerances);
            if (!v2.empty()) Refuse("plan " + sub.id + ", the elbow switch's second half: ", v2);
            moves.push_back(std::move(m1));
            moves.push_back(std::move(m2));
          }
          result.feasible = true;
          result.elbow = elbow;
          result.quarter = quarter;
          result.moves = std::move(moves);
          result.ex = std::move(ex);
          break;
        } catch (const PlanError& e) {
          if (quarter == 0) {
            result.refusal += std::string(result.refusal.empty() ? "" : "; ") + learning::ElbowName(elbow) +
                              " elbow: " + e.what();
            for (const std::string& line : e.details().empty() ? std::vector<std::string>{e.what()} : e.details()) {
              result.details.push_back(std::string(learning::ElbowName(elbow)) + " elbow: " + line);
            }
          }
          const auto* arm = dynamic_cast<const ArmRefusal*>(&e);
          if (quarter == 0 && (arm == nullptr || !arm->about_r())) break;  // not about R: a turn cannot help
        }
      }
      if (result.feasible) break;
    }
    if (result.feasible) {
      result.refusal.clear();
      result.details.clear();
      at = result.ex.task.points.back().q;
    }
    out.push_back(std::move(result));
  }
  return out;
}

}  // namespace skill::robot_agent
