// The robot agent's pure core: a plan checked and turned into the joint stream (client/robot_agent/
// execution.h), the PlanTask stream read into a plan (plan.h), flow control and outcomes (flow.h).
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "codec/plan_codec.h"

#include "client/robot_agent/execution.h"
#include "client/robot_agent/flow.h"
#include "client/robot_agent/plan.h"
#include "client/skill_client.h"
#include "learning/quintic.h"
#include "tests/test_util.h"

namespace skill::robot_agent {
namespace {

using learning::Elbow;
using learning::JointState;

constexpr double kDt = 0.02;

// A one-operation plan as the server sends it: approach-pick from `initial` to `pick`, arrive-place to
// `place`, withdraw to `initial`, each a minimum-jerk move of `phase_s` seconds at kDt, the tool at `yaw`;
// close at the pick, open at the place (each event at its point). The header and the columns, as stored.
v1::Plan MakePlan(double phase_s, Eigen::Vector3d initial = {0.25, 0.0, 0.15},
                  Eigen::Vector3d pick = {0.28, 0.08, 0.05}, Eigen::Vector3d place = {0.25, -0.08, 0.055},
                  double yaw = 0.0) {
  v1::Plan plan;
  v1::PlanHeader& h = *plan.mutable_header();
  v1::TrajectoryChunk& c = *plan.mutable_columns();
  h.set_plan_id("plan-1");
  h.set_dt(kDt);
  const Eigen::Vector3d ends[4] = {initial, pick, place, initial};
  const v1::Phase phases[3] = {v1::PHASE_APPROACH_PICK, v1::PHASE_ARRIVE_PLACE, v1::PHASE_WITHDRAW};
  const auto steps = static_cast<Eigen::Index>(std::llround(phase_s / kDt)) + 1;
  double t = 0.0;
  for (int ph = 0; ph < 3; ++ph) {
    const learning::Positions x = learning::QuinticRestToRest(ends[ph], ends[ph + 1], steps);
    v1::TrajectorySegment* s = h.add_segments();
    s->set_operation(1);
    s->set_phase(phases[ph]);
    s->set_first(static_cast<std::uint32_t>(c.t_size()));
    for (Eigen::Index k = ph == 0 ? 0 : 1; k < steps; ++k) {
      c.add_t(t);
      c.add_x(x(k, 0));
      c.add_y(x(k, 1));
      c.add_z(x(k, 2));
      c.add_r(yaw);
      t += kDt;
    }
    s->set_last(static_cast<std::uint32_t>(c.t_size() - 1));
    if (ph < 2) {
      v1::GripperEvent* e = h.add_gripper_events();
      e->set_t(t - kDt);
      e->set_action(ph == 0 ? v1::GRIPPER_CLOSE : v1::GRIPPER_OPEN);
      e->set_operation(1);
      e->set_point(static_cast<std::uint32_t>(c.t_size() - 1));
    }
  }
  h.set_points(static_cast<std::uint32_t>(c.t_size()));
  return plan;
}

JointState StartOf(const TaskPlan& plan, Elbow elbow = Elbow::kRight) {
  const learning::IkSolution ik = learning::InverseKinematics(
      learning::ToolPose{plan.tool.pose(0, 0), plan.tool.pose(0, 1), plan.tool.pose(0, 2), plan.tool.pose(0, 3)},
      elbow, learning::ScaraLimits{});
  EXPECT_TRUE(ik.ok()) << ik.reason;
  return ik.joints;
}

// Expects PrepareExecution to refuse with a message containing every one of `needles`.
void ExpectRefused(const TaskPlan& plan, const JointState& measured, const ExecutionOptions& options,
                   const std::vector<std::string>& needles) {
  try {
    PrepareExecution(plan, measured, options);
    ADD_FAILURE() << "the plan was not refused";
  } catch (const PlanError& e) {
    for (const std::string& needle : needles) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << "message: " << e.what();
    }
  }
}

TEST(RobotAgentExecution, EasingToRestKeepsThePathAndRampsThePace) {
  // Verifies the re-timing of a stretch: the ends stay, each end's ramp adds ease_s, the middle keeps its
  // pace, and the pace near the ends drops towards zero (the first and last steps take longer than planned).
  Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(101, 2.0, 4.0);  // 2 s at 50 Hz, starting at 2 s
  const Eigen::VectorXd u = EaseToRest(t, 0.3);
  ASSERT_EQ(u.size(), t.size());
  EXPECT_DOUBLE_EQ(u(0), 2.0);
  EXPECT_NEAR(u(100), 4.0 + 0.6, 1e-9);
  for (Eigen::Index i = 1; i < u.size(); ++i) EXPECT_GT(u(i), u(i - 1)) << i;
  EXPECT_NEAR(u(50) - u(49), t(50) - t(49), 1e-9);  // the middle: the plan's own pace
  EXPECT_GT(u(1) - u(0), 4.0 * (t(1) - t(0)));        // the start: a pace near 0
  EXPECT_GT(u(100) - u(99), 4.0 * (t(100) - t(99)));  // the end likewise
  // A short stretch ramps over a quarter of its duration at each end.
  const Eigen::VectorXd s = EaseToRest(Eigen::VectorXd::LinSpaced(11, 0.0, 0.4), 0.3);
  EXPECT_NEAR(s(10), 0.4 + 0.2, 1e-9);
  EXPECT_EQ(EaseToRest(t, 0.0), t);
  EXPECT_DOUBLE_EQ(Interpolate(u, t, u(37)), t(37));
}

TEST(RobotAgentExecution, FeasiblePlanBecomesACheckedStreamWithDwells) {
  // Verifies that a plan within the limits becomes a stream at the controller's rate that passes every check,
  // starts at the measured state and ends at the plan's last point, with a dwell at each gripper event: the
  // point repeated at rest for the dwell, the gripper command on the dwell's first setpoint only.
  const TaskPlan plan = TaskPlanFromProto(MakePlan(1.5));
  ExecutionOptions options;
  options.ease_s = 0.0;  // the plan's own timing (the ramps to rest are checked below)
  const JointState start = StartOf(plan);
  const PreparedExecution ex = PrepareExecution(plan, start, options);
  EXPECT_TRUE(ex.move_to_start.empty());
  EXPECT_DOUBLE_EQ(ex.slowdown, 1.0);
  EXPECT_TRUE(ex.slowdown_note.empty());
  const auto dwell = static_cast<std::uint64_t>(std::llround(options.gripper_dwell_s * options.rate_hz));
  ASSERT_EQ(dwell, 175u);
  const double plan_s = plan.tool.t(plan.tool.size() - 1);
  EXPECT_NEAR(ex.task.duration(), plan_s + 2 * options.gripper_dwell_s, 2.0 / options.rate_hz);
  EXPECT_TRUE(learning::CheckJointTrajectory(ex.task.ToJointTrajectory(), options.elbow, options.limits, start).empty());

  ASSERT_EQ(ex.operations.size(), 1u);
  const OperationSpan& op = ex.operations[0];
  EXPECT_EQ(op.first_seq, 1u);
  EXPECT_EQ(op.last_seq, ex.task.size());
  EXPECT_EQ(op.close_settled_seq - op.close_seq + 1, dwell);
  EXPECT_EQ(op.open_settled_seq - op.open_seq + 1, dwell);
  EXPECT_LT(op.close_settled_seq, op.open_seq);
  int closes = 0, opens = 0;
  for (std::uint64_t k = 0; k < ex.task.size(); ++k) {
    const StreamPoint& p = ex.task.points[k];
    if (p.gripper == GripperCommand::kClose) {
      ++closes;
      EXPECT_EQ(k + 1, op.close_seq);
    }
    if (p.gripper == GripperCommand::kOpen) {
      ++opens;
      EXPECT_EQ(k + 1, op.open_seq);
    }
  }
  EXPECT_EQ(closes, 1);
  EXPECT_EQ(opens, 1);
  // The dwell holds the pick point at rest: the tool at the pick by forward kinematics.
  for (std::uint64_t seq = op.close_seq - 1; seq <= op.close_settled_seq; ++seq) {
    const StreamPoint& p = ex.task.points[seq - 1];
    const learning::ToolPose tool = learning::ForwardKinematics(p.q, options.limits);
    EXPECT_NEAR(tool.x, 0.28, 1e-9);
    EXPECT_NEAR(tool.y, 0.08, 1e-9);
    EXPECT_NEAR(tool.z, 0.05, 1e-9);
    EXPECT_EQ(p.qd.j1, 0.0);
    EXPECT_EQ(p.qd.z, 0.0);
  }
  const learning::ToolPose end = learning::ForwardKinematics(ex.task.points.back().q, options.limits);
  EXPECT_NEAR(end.x, 0.25, 1e-9);
  EXPECT_NEAR(end.z, 0.15, 1e-9);
  EXPECT_NEAR(end.yaw, 0.0, 1e-9);
}

TEST(RobotAgentExecution, RefusesAPointOutsideTheWorkspaceNamingIt) {
  // Verifies that a point beyond the arm's reach refuses the whole plan before any motion, naming the point.
  v1::Plan proto = MakePlan(1.5);
  proto.mutable_columns()->set_x(30, 0.45);
  const TaskPlan plan = TaskPlanFromProto(proto);
  ExpectRefused(plan, StartOf(plan), ExecutionOptions{}, {"point 30 ", "t = 0.6 s", "unreachable"});
}

TEST(RobotAgentExecution, RefusesNaNNamingThePoint) {
  // Verifies that a non-finite coordinate refuses the plan, naming the point and the value.
  v1::Plan proto = MakePlan(1.5);
  proto.mutable_columns()->set_y(17, std::numeric_limits<double>::quiet_NaN());
  const TaskPlan plan = TaskPlanFromProto(proto);
  ExpectRefused(plan, StartOf(plan), ExecutionOptions{}, {"point 17 ", "y = nan", "not finite"});
}

TEST(RobotAgentExecution, RefusesAPlanThatNeedsAnElbowFlip) {
  // Verifies that a plan whose place lies where only the other elbow branch reaches within J1's range is
  // refused (never flipped), naming the point; and that the arm measured on the other branch is refused.
  const Eigen::Vector3d place{0.03, -0.30, 0.06};
  const learning::ScaraLimits limits;
  ASSERT_TRUE(learning::InverseKinematics({place.x(), place.y(), place.z(), 0.0}, Elbow::kLeft, limits).ok());
  ASSERT_EQ(learning::InverseKinematics({place.x(), place.y(), place.z(), 0.0}, Elbow::kRight, limits).failure,
            learning::IkFailure::kJointLimit);
  const TaskPlan plan = TaskPlanFromProto(MakePlan(1.5, {0.25, 0.0, 0.15}, {0.28, 0.08, 0.05}, place));
  ExpectRefused(plan, StartOf(plan), ExecutionOptions{}, {"point ", "J1 = ", "right elbow branch"});

  const TaskPlan fine = TaskPlanFromProto(MakePlan(1.5));
  JointState other = StartOf(fine, Elbow::kLeft);
  ExpectRefused(fine, other, ExecutionOptions{}, {"measured start state", "elbow"});
}

TEST(RobotAgentExecution, SlowsDownAPlanThatIsTooFast) {
  // Verifies that a smooth plan over the speed and acceleration limits is slowed down (not refused) by the
  // least factor that fits, says so, and the slowed stream passes every check.
  const TaskPlan plan = TaskPlanFromProto(MakePlan(0.3));
  ExecutionOptions options;
  const JointState start = StartOf(plan);
  // Precondition: at its own timing the plan violates limits.
  const learning::JointConversion raw = learning::ConvertToJoints(plan.tool, options.elbow, options.limits, start);
  ASSERT_TRUE(raw.TimingOnly());
  const PreparedExecution ex = PrepareExecution(plan, start, options);
  EXPECT_GT(ex.slowdown, 1.05);
  EXPECT_LT(ex.slowdown, options.max_slowdown);
  EXPECT_NE(ex.slowdown_note.find("slowed down"), std::string::npos) << ex.slowdown_note;
  EXPECT_NE(ex.slowdown_note.find("to respect "), std::string::npos) << ex.slowdown_note;
  EXPECT_TRUE(learning::CheckJointTrajectory(ex.task.ToJointTrajectory(), options.elbow, options.limits, start).empty());
  EXPECT_GT(ex.task.duration(), plan.tool.t(plan.tool.size() - 1) + 2 * options.gripper_dwell_s + 0.1);

  // More slow-down than allowed: refused instead.
  options.max_slowdown = 1.01;
  ExpectRefused(plan, start, options, {"slowed down", "more than the allowed"});
}

TEST(RobotAgentExecution, RefusesATeleportingPoint) {
  // Verifies that a single point jumping 3 cm off an otherwise feasible path is refused, naming that point,
  // rather than the whole plan being slowed down to crawl through the jump.
  v1::Plan proto = MakePlan(1.5);
  proto.mutable_columns()->set_x(25, proto.columns().x(25) + 0.03);
  const TaskPlan plan = TaskPlanFromProto(proto);
  ExpectRefused(plan, StartOf(plan), ExecutionOptions{}, {"point 25 ", "jumps off the path"});
}

TEST(RobotAgentExecution, FindJumpsTellsATeleportFromAVelocityStep) {
  // Verifies that FindJumps flags a point out and back off the path, but not a velocity step (a joint moving
  // steadily, then stopping at once), which a slow-down can make feasible.
  learning::JointTrajectory step;
  const int n = 40;
  step.t = Eigen::VectorXd::LinSpaced(n, 0.0, (n - 1) * kDt);
  step.q = Eigen::MatrixXd::Zero(n, 4);
  for (int i = 0; i < n; ++i) step.q(i, 0) = 1.0 * std::min(i, 20) * kDt;  // 1 rad/s, then at rest at once
  learning::JointTrajectory spike = step;
  const learning::ScaraLimits limits;
  ASSERT_GT(1.0 / kDt, limits.max_acceleration.j1);  // the stop itself is over the limit
  EXPECT_TRUE(FindJumps(step, limits).empty());
  for (int i = 0; i < n; ++i) spike.q(i, 0) = 0.1 * i * kDt;
  spike.q(12, 0) += 0.02;
  const std::vector<learning::Violation> jumps = FindJumps(spike, limits);
  ASSERT_EQ(jumps.size(), 1u);
  EXPECT_EQ(jumps[0].index, 12);
  // 0.02 rad of J1 moves the tool 8 mm at the reach: a jump beyond a 5 mm tolerance, a kink within a 1 cm one.
  EXPECT_EQ(FindJumps(spike, limits, 4.0, 0.005).size(), 1u);
  EXPECT_TRUE(FindJumps(spike, limits, 4.0, 0.01).empty());
}

TEST(RobotAgentExecution, MovesToTheStartFirstWhenTheArmIsElsewhere) {
  // Verifies that an arm away from the plan's first point gets a separate minimum-jerk move there that
  // starts at the measured state, ends exactly at the task stream's first setpoint and passes the checks.
  const TaskPlan plan = TaskPlanFromProto(MakePlan(1.5));
  ExecutionOptions options;
  JointState measured = StartOf(plan);
  measured.j1 += 10.0 * learning::kScaraRadPerDeg;
  measured.z -= 0.03;
  const PreparedExecution ex = PrepareExecution(plan, measured, options);
  ASSERT_FALSE(ex.move_to_start.empty());
  EXPECT_DOUBLE_EQ(ex.move_to_start.points.front().q.j1, measured.j1);
  const JointState& end = ex.move_to_start.points.back().q;
  const JointState& first = ex.task.points.front().q;
  EXPECT_DOUBLE_EQ(end.j1, first.j1);
  EXPECT_DOUBLE_EQ(end.j2, first.j2);
  EXPECT_DOUBLE_EQ(end.z, first.z);
  EXPECT_DOUBLE_EQ(end.r, first.r);
  EXPECT_TRUE(learning::CheckJointTrajectory(ex.move_to_start.ToJointTrajectory(), options.elbow, options.limits,
                                             measured).empty());
}

TEST(RobotAgentExecution, MinimumJerkMoveStaysWithinItsFractionOfTheLimits) {
  // Verifies that the move to the start keeps every joint within start_move_fraction of its speed limit and
  // takes no more than a little over the least time that allows.
  ExecutionOptions options;
  const JointState from{0.0, 1.0, 0.1, 0.0}, to{1.2, 0.4, 0.15, -0.5};
  const JointStream move = MinimumJerkMove(from, to, options);
  double peak = 0.0;
  for (std::size_t k = 1; k < move.points.size(); ++k) {
    peak = std::max(peak, std::abs(move.points[k].q.j1 - move.points[k - 1].q.j1) * options.rate_hz);
  }
  const double vmax = options.start_move_fraction * options.limits.max_velocity.j1;
  EXPECT_LE(peak, vmax * 1.0001);
  EXPECT_GT(peak, 0.8 * vmax);  // J1 moves farthest: it sets the duration (speed or acceleration)
}

TEST(RobotAgentPlan, YawIsUnwrappedAndEventsMustFallOnPoints) {
  // Verifies that the plan's yaw is unwrapped across +-pi and that a gripper event between points is refused.
  v1::Plan proto = MakePlan(1.5);
  for (int i = 0; i < proto.columns().t_size(); ++i) proto.mutable_columns()->set_r(i, i < 40 ? 3.1 : -3.1);
  const TaskPlan plan = TaskPlanFromProto(proto);
  EXPECT_NEAR(plan.tool.pose(41, 3), 2.0 * 3.14159265358979323846 - 3.1, 1e-12);
  ASSERT_EQ(plan.events.size(), 2u);
  EXPECT_EQ(plan.events[0].command, GripperCommand::kClose);
  EXPECT_EQ(plan.events[0].point, 75);

  // An event whose time is not its point's, and (without a point) one between points.
  v1::GripperEvent& close = *proto.mutable_header()->mutable_gripper_events(0);
  close.set_t(close.t() + 0.013);
  EXPECT_THROW(TaskPlanFromProto(proto), PlanError);
  close.clear_point();
  EXPECT_THROW(TaskPlanFromProto(proto), PlanError);
  // Without a point (a plan stored before issue 16), the event goes by its time.
  close.set_t(close.t() - 0.013);
  EXPECT_EQ(TaskPlanFromProto(proto).events[0].point, 75);
}

// A PlanTask stream from memory.
class FakePlanReader : public grpc::ClientReaderInterface<v1::PlanChunk> {
 public:
  FakePlanReader(std::vector<v1::PlanChunk> chunks, grpc::Status status)
      : chunks_(std::move(chunks)), status_(std::move(status)) {}
  bool NextMessageSize(std::uint32_t* size) override {
    *size = 0;
    return next_ < chunks_.size();
  }
  bool Read(v1::PlanChunk* chunk) override {
    if (next_ >= chunks_.size()) return false;
    *chunk = chunks_[next_++];
    return true;
  }
  void WaitForInitialMetadata() override {}
  grpc::Status Finish() override { return status_; }

 private:
  std::vector<v1::PlanChunk> chunks_;
  grpc::Status status_;
  std::size_t next_ = 0;
};

// The plan's stream in messages of 50 points, the header first (announcing `announced` points).
std::vector<v1::PlanChunk> Chunks(const v1::Plan& plan, std::uint32_t announced) {
  std::vector<v1::PlanChunk> out = codec::PlanMessages(plan, 50);
  out[0].mutable_header()->set_points(announced);
  return out;
}

TEST(RobotAgentPlan, ReadPlanAssemblesTheStreamAndChecksTheCount) {
  // Verifies that ReadPlan puts header and points together, and fails with DATA_LOSS when the header
  // announced another count, and with the call's status when the call failed.
  const v1::Plan sent = MakePlan(1.5);
  const auto n = static_cast<std::uint32_t>(sent.columns().t_size());
  FakePlanReader ok(Chunks(sent, n), grpc::Status::OK);
  const v1::Plan got = ReadPlan(&ok);
  EXPECT_EQ(got.SerializeAsString(), sent.SerializeAsString()) << "the plan as it was sent, in 5 messages";
  EXPECT_EQ(got.header().plan_id(), "plan-1");
  EXPECT_EQ(got.header().gripper_events_size(), 2);
  const TaskPlan plan = TaskPlanFromProto(got);
  EXPECT_EQ(plan.tool.pose(100, 0), sent.columns().x(100));
  EXPECT_EQ(plan.operation[100], 1);

  FakePlanReader short_stream(Chunks(sent, n + 1), grpc::Status::OK);
  try {
    ReadPlan(&short_stream);
    ADD_FAILURE() << "no error";
  } catch (const client::RpcError& e) {
    EXPECT_EQ(e.status().error_code(), grpc::StatusCode::DATA_LOSS);
  }
  FakePlanReader refused({}, grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "operation 2: pick not found"));
  try {
    ReadPlan(&refused);
    ADD_FAILURE() << "no error";
  } catch (const client::RpcError& e) {
    EXPECT_EQ(e.status().error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  }
}

TEST(RobotAgentFlow, KeepsTheLookaheadWithoutExceedingTheCapacity) {
  // Verifies, against a simulated controller executing one setpoint per period and reporting every 20 ms,
  // that the scheduler never has more outstanding than the buffer's capacity, keeps the lookahead (or the
  // capacity, when smaller) after the start, and sends every setpoint once, in order.
  for (const std::uint32_t capacity : {200u, 2000u}) {
    SCOPED_TRACE("capacity " + std::to_string(capacity));
    FlowParams params;
    params.capacity = capacity;
    const std::uint64_t total = 3000;
    const std::uint64_t lookahead = 250;  // 0.5 s at 500 Hz
    BatchScheduler s(total, params);
    std::uint64_t received = 0, executed = 0, max_outstanding = 0, min_ahead_running = total;
    const double period = 1.0 / params.rate_hz;
    for (int tick = 0; tick < 4000 && executed < total; ++tick) {
      const double now = tick * period;
      if (tick % 10 == 0) s.OnState(received, executed, capacity, now);
      while (auto b = s.Next(now)) {
        ASSERT_EQ(b->first, received + 1);  // no gaps, no repeats
        received = b->last;
        s.MarkSent(*b, now);
        ASSERT_LE(received - executed, capacity);
      }
      max_outstanding = std::max(max_outstanding, received - executed);
      if (executed < received) ++executed;
      if (tick > 50 && received < total) min_ahead_running = std::min(min_ahead_running, received - executed);
    }
    EXPECT_EQ(executed, total);
    EXPECT_LE(max_outstanding, std::min<std::uint64_t>(capacity, lookahead + params.batch_size));
    // Reports lag by up to 10 setpoints and batches are 10: the buffer stays within ~2 batches of the target.
    EXPECT_GE(min_ahead_running, std::min<std::uint64_t>(capacity, lookahead) - 2 * params.batch_size - 1);
    EXPECT_EQ(s.rewinds(), 0u);
  }
}

TEST(RobotAgentFlow, GoesOnAfterTheLastReceivedSeqWhenABatchIsRefused) {
  // Verifies that a batch the controller never took (refused or lost) is sent again from last_received + 1
  // once resend_after_s has passed, and not before.
  FlowParams params;
  params.capacity = 1000;
  params.resend_after_s = 0.1;
  BatchScheduler s(100, params);
  auto b1 = s.Next(0.0);
  ASSERT_TRUE(b1);
  s.MarkSent(*b1, 0.0);  // 1..10, received
  auto b2 = s.Next(0.0);
  ASSERT_TRUE(b2);
  s.MarkSent(*b2, 0.0);  // 11..20, lost
  auto b3 = s.Next(0.001);
  ASSERT_TRUE(b3);
  s.MarkSent(*b3, 0.001);  // 21..30, refused (a gap)
  s.OnState(10, 2, 1000, 0.05);
  auto early = s.Next(0.05);
  ASSERT_TRUE(early);
  EXPECT_EQ(early->first, 31u);  // not yet overdue: goes on
  s.MarkSent(*early, 0.05);
  s.OnState(10, 5, 1000, 0.2);
  auto again = s.Next(0.2);
  ASSERT_TRUE(again);
  EXPECT_EQ(again->first, 11u);
  EXPECT_EQ(s.rewinds(), 1u);
}

TEST(RobotAgentFlow, OperationOutcomesFromTheControllerStates) {
  // Verifies the judgement of an operation: succeeded when it held between close and open and released;
  // "dropped" when the gripper was not holding after the close; on a fault the operation in progress fails
  // with the fault's message and the later ones are skipped; on an abort they are aborted.
  OperationSpan a{1, 1, 100, 20, 30, 60, 70};
  OperationSpan b{2, 101, 200, 120, 130, 160, 170};
  const double rate = 100.0;
  {
    OperationTracker t({a, b}, rate);
    for (std::uint64_t e = 0; e <= 200; e += 5) {
      const bool holding = (e >= 25 && e < 65) || (e >= 125 && e < 165);
      t.Observe(e, holding, holding, e / rate);
    }
    const auto r = t.Finish(MotionEnd::kCompleted, "");
    ASSERT_EQ(r.size(), 2u);
    EXPECT_EQ(r[0].outcome, Outcome::kSucceeded) << r[0].reason;
    EXPECT_NEAR(r[0].seconds, 0.99, 1e-9);
    EXPECT_EQ(r[1].outcome, Outcome::kSucceeded) << r[1].reason;
  }
  {
    OperationTracker t({a, b}, rate);
    for (std::uint64_t e = 0; e <= 200; e += 5) t.Observe(e, e >= 125 && e < 165, false, e / rate);
    const auto r = t.Finish(MotionEnd::kCompleted, "");
    EXPECT_EQ(r[0].outcome, Outcome::kFailed);
    EXPECT_NE(r[0].reason.find("dropped"), std::string::npos);
    EXPECT_EQ(r[1].outcome, Outcome::kSucceeded);
  }
  {
    OperationTracker t({a, b}, rate);
    for (std::uint64_t e = 0; e <= 50; e += 5) t.Observe(e, e >= 25, e >= 25, e / rate);
    EXPECT_EQ(t.current(), 1);
    const auto r = t.Finish(MotionEnd::kFault, "FAULT_COLLISION: finger hit the base");
    EXPECT_EQ(r[0].outcome, Outcome::kFailed);
    EXPECT_EQ(r[0].reason, "FAULT_COLLISION: finger hit the base");
    EXPECT_EQ(r[1].outcome, Outcome::kSkipped);
    const auto aborted = t.Finish(MotionEnd::kAborted, "interrupted");
    EXPECT_EQ(aborted[0].outcome, Outcome::kAborted);
    EXPECT_EQ(aborted[1].outcome, Outcome::kAborted);
  }
}

// ---- issue 14: operation by operation, each on its own branch -------------------------------------------------

// A task of operations (from, pick, place, to) as learning::GenerateTask lays it out: three minimum-jerk phases
// of `phase_s` per operation at kDt, each segment's first row the previous one's last, close at each pick and
// open at each place; the tool yaw 0.
learning::TaskTrajectory QuinticTask(const std::vector<std::array<Eigen::Vector3d, 4>>& ops, double phase_s = 1.0,
                                     double yaw = 0.0) {
  const auto steps = static_cast<Eigen::Index>(std::llround(phase_s / kDt)) + 1;
  const auto rows = static_cast<Eigen::Index>(ops.size()) * 3 * (steps - 1) + 1;
  learning::TaskTrajectory task;
  task.trajectory.t.resize(rows);
  task.trajectory.x.resize(rows, 3);
  Eigen::Index row = 0;
  for (std::size_t i = 0; i < ops.size(); ++i) {
    for (int ph = 0; ph < 3; ++ph) {
      const learning::Positions x = learning::QuinticRestToRest(ops[i][ph], ops[i][ph + 1], steps);
      const Eigen::Index first = row == 0 ? 0 : row - 1;
      for (Eigen::Index k = row == 0 ? 0 : 1; k < steps; ++k, ++row) {
        task.trajectory.t(row) = static_cast<double>(row) * kDt;
        task.trajectory.x.row(row) = x.row(k);
      }
      task.segments.push_back({static_cast<int>(i) + 1, static_cast<learning::Phase>(ph), first, row - 1});
      if (ph < 2) {
        task.gripper.push_back({task.trajectory.t(row - 1),
                                ph == 0 ? learning::GripperAction::kClose : learning::GripperAction::kOpen,
                                static_cast<int>(i) + 1, row - 1});
      }
    }
  }
  task.yaw = Eigen::VectorXd::Constant(rows, yaw);
  return task;
}

TEST(PrepareOperationsTest, VerifiesThatAnOperationThatCannotBeDoneIsRefusedAndTheOthersArePrepared) {
  const Eigen::Vector3d home(0.25, 0.0, 0.15);
  const learning::TaskTrajectory task = QuinticTask({{home, {0.28, 0.08, 0.05}, {0.25, -0.08, 0.055}, home},
                                                     {home, {0.30, 0.05, 0.05}, {0.45, 0.0, 0.055}, home},
                                                     {home, {0.28, -0.02, 0.05}, {0.22, 0.1, 0.055}, home}});
  const TaskPlan plan = TaskPlanFromTask(task, "p");
  ASSERT_EQ(plan.operations, (std::vector<int>{1, 2, 3}));
  ExecutionOptions eo;
  const std::vector<OperationExecution> ops =
      PrepareOperations(plan, StartOf(plan), eo, {Elbow::kRight, Elbow::kLeft});
  ASSERT_EQ(ops.size(), 3u);
  EXPECT_TRUE(ops[0].feasible) << ops[0].refusal;
  EXPECT_FALSE(ops[1].feasible);
  EXPECT_NE(ops[1].refusal.find("unreachable"), std::string::npos) << ops[1].refusal;
  EXPECT_NE(ops[1].refusal.find("beyond the reach"), std::string::npos) << ops[1].refusal;
  EXPECT_TRUE(ops[2].feasible) << ops[2].refusal;
  ASSERT_FALSE(ops[2].ex.task.empty());
  // Operation 3 starts where operation 1 ended (the refused one is as if it were not there).
  const JointState end1 = ops[0].ex.task.points.back().q;
  const JointState start3 = ops[2].moves.empty() ? ops[2].ex.task.points.front().q : ops[2].moves.front().stream.points.front().q;
  EXPECT_NEAR(end1.j1, start3.j1, 1e-9);
  EXPECT_NEAR(end1.j2, start3.j2, 1e-9);
}

TEST(PrepareOperationsTest, VerifiesThatEachOperationTakesTheBranchItFitsAndSwitchesOnlyAtRestBetweenThem) {
  // Operation 1 lies where only the right elbow keeps J1 within +-90 deg (far on +y), operation 2 where only
  // the left one does (far on -y); both start and end at a point either branch reaches.
  const Eigen::Vector3d home(0.30, 0.0, 0.15);
  const learning::TaskTrajectory task = QuinticTask({{home, {0.10, 0.30, 0.05}, {0.02, 0.32, 0.055}, home},
                                                     {home, {0.10, -0.30, 0.05}, {0.02, -0.32, 0.055}, home}});
  const TaskPlan plan = TaskPlanFromTask(task, "p");
  ExecutionOptions eo;
  // One branch for the whole plan fails either way, as robot-agent's check did before.
  ExpectRefused(plan, StartOf(plan, Elbow::kRight), [&] { ExecutionOptions o = eo; o.elbow = Elbow::kRight; return o; }(),
                {"J1 = "});
  const std::vector<OperationExecution> ops =
      PrepareOperations(plan, StartOf(plan, Elbow::kRight), eo, {Elbow::kRight, Elbow::kLeft});
  ASSERT_EQ(ops.size(), 2u);
  ASSERT_TRUE(ops[0].feasible) << ops[0].refusal;
  ASSERT_TRUE(ops[1].feasible) << ops[1].refusal;
  EXPECT_EQ(ops[0].elbow, Elbow::kRight);
  EXPECT_EQ(ops[1].elbow, Elbow::kLeft);
  ASSERT_EQ(ops[1].moves.size(), 2u);
  const PreparatoryMove& m1 = ops[1].moves[0];
  const PreparatoryMove& m2 = ops[1].moves[1];
  EXPECT_EQ(m1.elbow, Elbow::kRight);
  EXPECT_EQ(m2.elbow, Elbow::kLeft);
  // From rest where operation 1 ended, through the stretched arm (at rest), to operation 2's first point.
  EXPECT_NEAR(m1.stream.points.front().q.j2, ops[0].ex.task.points.back().q.j2, 1e-9);
  EXPECT_EQ(m1.stream.points.back().q.j2, 0.0);
  EXPECT_EQ(m2.stream.points.front().q.j2, 0.0);
  EXPECT_NEAR(m2.stream.points.back().q.j1, ops[1].ex.task.points.front().q.j1, 1e-9);
  EXPECT_NEAR(m2.stream.points.back().q.j2, ops[1].ex.task.points.front().q.j2, 1e-9);
  for (const PreparatoryMove* m : {&m1, &m2}) {
    EXPECT_TRUE(learning::CheckJointTrajectory(m->stream.ToJointTrajectory(), m->elbow, eo.limits,
                                               m->stream.points.front().q)
                    .empty());
  }
  // And operation 1 on the left branch only is refused with its reason.
  const std::vector<OperationExecution> left = PrepareOperations(plan, StartOf(plan, Elbow::kLeft), eo, {Elbow::kLeft});
  EXPECT_FALSE(left[0].feasible);
  EXPECT_NE(left[0].refusal.find("J1 = "), std::string::npos) << left[0].refusal;
  EXPECT_TRUE(left[1].feasible) << left[1].refusal;
}

TEST(PrepareOperationsTest, VerifiesThatAnOperationWhoseROutOfRangeIsTurnedByAQuarterTurn) {
  // The tool yaw is constant; the links' angle j1 + j2 grows from the home to the pick by ~0.14 rad on the right
  // elbow, so R = yaw - (j1 + j2) starts 0.05 rad inside -180 deg and leaves the range on the way to the pick.
  // The refusal names R's position (typed: ArmRefusal::about_r, not its text): the square grasp turned by a
  // quarter turn fits.
  const Eigen::Vector3d home(0.25, 0.0, 0.15);
  const double phi0 = std::acos((0.25 * 0.25 - 0.08) / 0.08) / 2.0;  // j1 + j2 at the home (l1 = l2 = 0.2 m)
  const double yaw = -learning::kScaraRadPerDeg * 180.0 + 0.05 + phi0;
  const learning::TaskTrajectory task = QuinticTask({{home, {0.28, 0.08, 0.05}, {0.25, -0.08, 0.055}, home}}, 1.0, yaw);
  const TaskPlan plan = TaskPlanFromTask(task, "p");
  ExecutionOptions eo;
  ExpectRefused(plan, StartOf(plan), eo, {"R = "});
  const std::vector<OperationExecution> ops = PrepareOperations(plan, StartOf(plan), eo, {Elbow::kRight});
  ASSERT_EQ(ops.size(), 1u);
  ASSERT_TRUE(ops[0].feasible) << ops[0].refusal;
  EXPECT_NE(ops[0].quarter, 0);
}

}  // namespace
}  // namespace skill::robot_agent
