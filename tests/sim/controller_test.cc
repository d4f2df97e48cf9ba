#include "sim/controller.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "sim/cell.h"
#include "sim/cell_world.h"

namespace skill::sim {
namespace {

using learning::Elbow;
using learning::JointState;

constexpr double kRate = 500.0;
constexpr double kPeriod = 1.0 / kRate;
const learning::ScaraLimits kLimits;

// A minimum-jerk joint motion from `q0` to `q1` in `duration` s at the control rate: seq 1, 2, ..., t from 0.
std::vector<Setpoint> MinimumJerk(const JointState& q0, const JointState& q1, double duration) {
  std::vector<Setpoint> out;
  const int n = static_cast<int>(std::lround(duration * kRate));
  for (int k = 0; k <= n; ++k) {
    const double tau = static_cast<double>(k) / n;
    const double s = tau * tau * tau * (10 - 15 * tau + 6 * tau * tau);
    const double ds = 30 * tau * tau * (1 - 2 * tau + tau * tau) / duration;
    Setpoint sp;
    sp.seq = static_cast<std::uint64_t>(k + 1);
    sp.t = k * kPeriod;
    sp.position = {q0.j1 + s * (q1.j1 - q0.j1), q0.j2 + s * (q1.j2 - q0.j2), q0.z + s * (q1.z - q0.z),
                   q0.r + s * (q1.r - q0.r)};
    sp.velocity = {ds * (q1.j1 - q0.j1), ds * (q1.j2 - q0.j2), ds * (q1.z - q0.z), ds * (q1.r - q0.r)};
    out.push_back(sp);
  }
  return out;
}

std::vector<Setpoint> Slice(const std::vector<Setpoint>& all, std::size_t from, std::size_t count) {
  from = std::min(from, all.size());
  return {all.begin() + static_cast<std::ptrdiff_t>(from),
          all.begin() + static_cast<std::ptrdiff_t>(std::min(all.size(), from + count))};
}

double MaxAbsDiff(const JointState& a, const JointState& b) {
  return std::max({std::abs(a.j1 - b.j1), std::abs(a.j2 - b.j2), std::abs(a.z - b.z), std::abs(a.r - b.r)});
}

// A world that lags the kinematic one by `offset` on J1 after `after` steps (a tracking failure).
class LaggingWorld : public CellWorld {
 public:
  LaggingWorld(int after, double offset) : inner_(MakeKinematicWorld()), after_(after), offset_(offset) {}
  const char* mode() const override { return "lagging"; }
  void Load(const CellScene& s, const JointState& j) override { inner_->Load(s, j); }
  void Step(const JointState& p, const JointState& v, bool c, double dt) override {
    inner_->Step(p, v, c, dt);
    ++steps_;
  }
  double time() const override { return inner_->time(); }
  JointState measured_position() const override {
    JointState q = inner_->measured_position();
    if (steps_ > after_) q.j1 -= offset_;
    return q;
  }
  JointState measured_velocity() const override { return inner_->measured_velocity(); }
  double gripper_opening() const override { return inner_->gripper_opening(); }
  bool gripper_holding() const override { return inner_->gripper_holding(); }
  bool gripper_settled() const override { return inner_->gripper_settled(); }
  std::vector<PegStatus> pegs() const override { return inner_->pegs(); }
  CellScene scene() const override { return inner_->scene(); }
  std::uint64_t collisions() const override { return inner_->collisions(); }
  std::string last_collision() const override { return inner_->last_collision(); }

 private:
  std::unique_ptr<CellWorld> inner_;
  int after_;
  double offset_;
  int steps_ = 0;
};

class ControllerTest : public ::testing::Test {
 protected:
  ControllerTest() : controller_(MakeKinematicWorld(), NominalScene()) {}

  // Ticks `n` times, recording the commanded positions.
  void Run(int n) {
    for (int i = 0; i < n; ++i) {
      controller_.Tick();
      commanded_.push_back(controller_.State().commanded_position);
    }
  }
  // Ticks until the motion is done or `limit` ticks passed.
  void RunToEnd(int limit = 5000) {
    for (int i = 0; i < limit && !controller_.State().motion_done; ++i) Run(1);
  }
  // The largest step between consecutive commanded positions, per joint relative to its speed limit * period.
  double MaxStepOverLimit() const {
    double worst = 0.0;
    for (std::size_t i = 1; i < commanded_.size(); ++i) {
      for (int j = 0; j < 4; ++j) {
        const auto joint = static_cast<learning::Joint>(j);
        worst = std::max(worst, std::abs(commanded_[i][joint] - commanded_[i - 1][joint]) /
                                    (kLimits.max_velocity[joint] * kPeriod));
      }
    }
    return worst;
  }
  // The largest second difference of the commanded positions, relative to the acceleration limit.
  double MaxAccelerationOverLimit() const {
    double worst = 0.0;
    for (std::size_t i = 2; i < commanded_.size(); ++i) {
      for (int j = 0; j < 4; ++j) {
        const auto joint = static_cast<learning::Joint>(j);
        const double a = (commanded_[i][joint] - 2 * commanded_[i - 1][joint] + commanded_[i - 2][joint]) /
                         (kPeriod * kPeriod);
        worst = std::max(worst, std::abs(a) / kLimits.max_acceleration[joint]);
      }
    }
    return worst;
  }
  // Opens a new motion and pushes `setpoints` in one batch.
  ControlResult Start(const std::vector<Setpoint>& setpoints, bool end, Elbow elbow = Elbow::kRight) {
    const ControlResult open = controller_.Open("m1", elbow, false);
    EXPECT_TRUE(open.ok()) << open.message;
    return controller_.Push(setpoints, end);
  }
  void ExpectFault(const ControlResult& r, FaultCode code, const std::string& needle) {
    EXPECT_EQ(r.code, ControlCode::kFaulted) << r.message;
    const ControllerState s = controller_.State();
    EXPECT_EQ(s.mode, ControllerMode::kFault);
    EXPECT_EQ(s.fault, code) << FaultCodeName(s.fault) << ": " << s.fault_message;
    EXPECT_NE(s.fault_message.find(needle), std::string::npos) << s.fault_message;
    EXPECT_EQ(s.fault_message, r.message);
  }

  const JointState home_ = HomeJoints();
  const JointState target_{0.3, 0.8, 0.12, 0.2};
  Controller controller_;
  std::vector<JointState> commanded_;
};

TEST_F(ControllerTest, VerifiesThatAMotionIsExecutedOnTimeToItsEnd) {
  const auto motion = MinimumJerk(home_, target_, 1.0);
  ASSERT_TRUE(Start(motion, true).ok());
  EXPECT_EQ(controller_.State().mode, ControllerMode::kRunning);
  // The path clock starts at full pace: setpoint k is commanded exactly at tick k.
  for (std::size_t k = 0; k < motion.size(); ++k) {
    Run(1);
    ASSERT_LT(MaxAbsDiff(commanded_.back(), motion[k].position), 1e-12) << "tick " << k;
  }
  const ControllerState s = controller_.State();
  EXPECT_EQ(s.mode, ControllerMode::kIdle);
  EXPECT_TRUE(s.motion_done);
  EXPECT_EQ(s.last_executed_seq, motion.size());
  EXPECT_EQ(s.last_received_seq, motion.size());
  EXPECT_EQ(s.buffer_depth, 0u);
  EXPECT_LT(MaxAbsDiff(s.measured_position, target_), 1e-12);
  const learning::ToolPose tool = ForwardKinematics(target_, kLimits);
  EXPECT_NEAR(s.tool.x, tool.x, 1e-12);
  EXPECT_NEAR(s.tool.yaw, tool.yaw, 1e-12);
  EXPECT_LT(MaxStepOverLimit(), 1.0);
  // A second motion can follow from where the first ended, once the first stream is closed.
  EXPECT_EQ(controller_.Open("m2", Elbow::kRight, false).code, ControlCode::kFailedPrecondition);
  controller_.StreamLost();
  ASSERT_TRUE(controller_.Open("m2", Elbow::kRight, false).ok());
  const auto back = MinimumJerk(target_, home_, 1.0);
  EXPECT_TRUE(controller_.Push(back, true).ok());
  RunToEnd();
  EXPECT_LT(MaxAbsDiff(controller_.State().measured_position, home_), 1e-12);
}

TEST_F(ControllerTest, VerifiesThatNonFiniteValuesFault) {
  auto motion = MinimumJerk(home_, target_, 0.5);
  motion[4].velocity.z = std::numeric_limits<double>::quiet_NaN();
  ExpectFault(Start(motion, true), FaultCode::kNan, "seq 5 (t = 0.0080 s): Z velocity is nan");
  // Nothing of the faulty batch was buffered, and nothing more is accepted until Reset.
  EXPECT_EQ(controller_.State().last_received_seq, 0u);
  EXPECT_EQ(controller_.Push(MinimumJerk(home_, target_, 0.5), true).code, ControlCode::kFailedPrecondition);
  EXPECT_TRUE(controller_.Reset().ok());
  EXPECT_EQ(controller_.State().mode, ControllerMode::kIdle);
  EXPECT_EQ(controller_.State().fault, FaultCode::kNone);
}

TEST_F(ControllerTest, VerifiesThatSequenceAndTimeErrorsFault) {
  auto gap = MinimumJerk(home_, target_, 0.5);
  gap[7].seq = 10;
  ExpectFault(Start(gap, false), FaultCode::kSequence, "seq 10 (t = 0.0140 s): follows seq 7");
  controller_.StreamLost();
  ASSERT_TRUE(controller_.Reset().ok());
  auto late = MinimumJerk(home_, target_, 0.5);
  for (std::size_t k = 20; k < late.size(); ++k) late[k].t += 0.001;
  ExpectFault(Start(late, false), FaultCode::kSequence, "seq 21");
}

TEST_F(ControllerTest, VerifiesThatABatchOutOfSequenceIsRefusedWithoutAFault) {
  const auto motion = MinimumJerk(home_, target_, 1.0);
  ASSERT_TRUE(Start(Slice(motion, 0, 100), false).ok());
  const ControlResult r = controller_.Push(Slice(motion, 110, 10), false);  // seq 111.. after 100
  EXPECT_EQ(r.code, ControlCode::kRefused);
  EXPECT_NE(r.message.find("batch starts at seq 111, expected 101"), std::string::npos) << r.message;
  ControllerState s = controller_.State();
  EXPECT_EQ(s.mode, ControllerMode::kRunning);
  EXPECT_EQ(s.last_received_seq, 100u);
  EXPECT_EQ(s.refused_batches, 1u);
  EXPECT_EQ(s.last_refusal, r.message);
  // Going on from last_received_seq + 1 is accepted.
  EXPECT_TRUE(controller_.Push(Slice(motion, 100, 401), true).ok());
  RunToEnd();
  EXPECT_TRUE(controller_.State().motion_done);
  EXPECT_EQ(controller_.State().fault, FaultCode::kNone);
}

TEST_F(ControllerTest, VerifiesThatAGapIsRefusedOnceAndSetpointsSentAgainAreSkipped) {
  // Issue 14: one refusal per gap (the batches after it are not buffered and not counted again), and a batch
  // that repeats received setpoints (the agent went back) is acknowledged, never refused: no loop of refusals.
  const auto motion = MinimumJerk(home_, target_, 1.0);
  ASSERT_TRUE(Start(Slice(motion, 0, 100), false).ok());
  EXPECT_EQ(controller_.Push(Slice(motion, 110, 10), false).code, ControlCode::kRefused);  // 111.. after 100
  EXPECT_EQ(controller_.Push(Slice(motion, 120, 10), false).code, ControlCode::kRefused);  // sent after it
  EXPECT_EQ(controller_.State().refused_batches, 1u);
  EXPECT_NE(controller_.State().last_refusal.find("batch starts at seq 111, expected 101"), std::string::npos);
  EXPECT_TRUE(controller_.Push(Slice(motion, 100, 10), false).ok());  // 101..110: the gap filled
  EXPECT_TRUE(controller_.Push(Slice(motion, 95, 25), false).ok());   // 96..120: 111..120 are new
  EXPECT_EQ(controller_.State().last_received_seq, 120u);
  EXPECT_TRUE(controller_.Push(Slice(motion, 100, 20), false).ok());  // all repeats
  EXPECT_EQ(controller_.State().last_received_seq, 120u);
  // A second gap is a second refusal.
  EXPECT_EQ(controller_.Push(Slice(motion, 130, 10), false).code, ControlCode::kRefused);
  EXPECT_EQ(controller_.State().refused_batches, 2u);
  EXPECT_TRUE(controller_.Push(Slice(motion, 120, motion.size() - 120), true).ok());
  // The end batch sent again after the end: acknowledged.
  EXPECT_TRUE(controller_.Push(Slice(motion, motion.size() - 10, 10), true).ok());
  RunToEnd();
  const ControllerState s = controller_.State();
  EXPECT_TRUE(s.motion_done);
  EXPECT_EQ(s.fault, FaultCode::kNone) << s.fault_message;
  EXPECT_EQ(s.last_executed_seq, motion.size());
  EXPECT_LT(MaxAbsDiff(s.commanded_position, target_), 1e-12);
}

TEST_F(ControllerTest, VerifiesThatAMotionAwaitsSetpointsWhileItsLookaheadIsShortOfAFullStop) {
  const auto motion = MinimumJerk(home_, target_, 2.0);
  ASSERT_TRUE(controller_.Open("m", Elbow::kRight, false).ok());
  EXPECT_TRUE(controller_.AwaitingSetpoints());  // nothing received
  ASSERT_TRUE(controller_.Push(Slice(motion, 0, 50), false).ok());  // 0.1 s: less than a full stop (0.15 s)
  EXPECT_TRUE(controller_.AwaitingSetpoints());
  ASSERT_TRUE(controller_.Push(Slice(motion, 50, 200), false).ok());  // 0.5 s
  EXPECT_FALSE(controller_.AwaitingSetpoints());
  Run(200);  // 0.4 s executed: 0.1 s left ahead
  EXPECT_TRUE(controller_.AwaitingSetpoints());
  ASSERT_TRUE(controller_.Push(Slice(motion, 250, motion.size() - 250), true).ok());
  EXPECT_FALSE(controller_.AwaitingSetpoints());  // the end is in
}

TEST_F(ControllerTest, VerifiesThatABatchOverTheCapacityIsRefused) {
  ControllerOptions options;
  options.buffer_capacity = 150;
  Controller small(MakeKinematicWorld(), NominalScene(), {}, options);
  const auto motion = MinimumJerk(home_, target_, 1.0);
  ASSERT_TRUE(small.Open("m", Elbow::kRight, false).ok());
  ASSERT_TRUE(small.Push(Slice(motion, 0, 100), false).ok());
  const ControlResult r = small.Push(Slice(motion, 100, 60), false);
  EXPECT_EQ(r.code, ControlCode::kRefused);
  EXPECT_NE(r.message.find("does not fit: 100 of 150 buffered"), std::string::npos) << r.message;
  EXPECT_EQ(small.State().buffer_capacity, 150u);
  EXPECT_EQ(small.State().fault, FaultCode::kNone);
}

TEST_F(ControllerTest, VerifiesThatAToolPointOutsideTheAnnulusIsUnreachable) {
  auto motion = MinimumJerk(home_, target_, 0.5);
  motion[0].position.j2 = 170.0 * learning::kScaraRadPerDeg;  // folded past J2's range, inside the inner circle
  ExpectFault(Start(motion, true), FaultCode::kUnreachable, "seq 1 (t = 0.0000 s): the tool point");
  EXPECT_NE(controller_.State().fault_message.find("outside the reachable annulus [0.0557, 0.4000] m"),
            std::string::npos)
      << controller_.State().fault_message;
}

TEST_F(ControllerTest, VerifiesThatAJointOutsideItsRangeFaults) {
  const auto motion = MinimumJerk(home_, JointState{1.6, 0.4, 0.12, 0.0}, 1.0);  // past 90 deg near the end
  ExpectFault(Start(motion, true), FaultCode::kJointLimit, "J1 = 1.5");
  EXPECT_NE(controller_.State().fault_message.find("outside [-1.5708, 1.5708] rad"), std::string::npos)
      << controller_.State().fault_message;
  controller_.StreamLost();
  ASSERT_TRUE(controller_.Reset().ok());
  const auto high = MinimumJerk(home_, JointState{0.0, 0.3, 0.2105, 0.0}, 1.0);
  ExpectFault(Start(high, true), FaultCode::kJointLimit, "Z = 0.21");
}

TEST_F(ControllerTest, VerifiesThatTheOtherElbowBranchFaults) {
  const auto motion = MinimumJerk(home_, target_, 0.5);  // J2 from 0 up: the right branch (J2 >= 0)
  ExpectFault(Start(motion, true, Elbow::kLeft), FaultCode::kWrongElbow, "seq 2 (t = 0.0020 s): J2 = ");
  EXPECT_NE(controller_.State().fault_message.find("on the right elbow branch, but motion 'm1' is on the left"),
            std::string::npos)
      << controller_.State().fault_message;
}

TEST_F(ControllerTest, VerifiesThatAFirstSetpointAwayFromTheArmFaults) {
  JointState start = home_;
  start.r = 0.05;  // 2.9 deg from the measured R (tolerance 1 deg)
  ExpectFault(Start(MinimumJerk(start, target_, 0.5), true), FaultCode::kStartMismatch,
              "the first setpoint's R = 0.0500 rad (2.86 deg) is 0.0500 rad (2.86 deg) from the measured");
}

TEST_F(ControllerTest, VerifiesThatSpeedAndAccelerationOverTheLimitsFault) {
  auto jump = MinimumJerk(home_, target_, 1.0);
  for (std::size_t k = 300; k < jump.size(); ++k) jump[k].position.j1 += 0.02;  // 10 rad/s for one period
  ExpectFault(Start(jump, true), FaultCode::kSpeedLimit, "seq 301 (t = 0.6000 s): J1 speed");
  controller_.StreamLost();
  ASSERT_TRUE(controller_.Reset().ok());
  // 0.5 s for 0.8 rad is fast but under the speed limit; 0.25 s is over the acceleration limit first.
  ExpectFault(Start(MinimumJerk(home_, target_, 0.25), true), FaultCode::kSpeedLimit, "J2 acceleration");
  controller_.StreamLost();
  ASSERT_TRUE(controller_.Reset().ok());
  // A motion must end at rest.
  auto moving = Slice(MinimumJerk(home_, target_, 1.0), 0, 300);
  ExpectFault(Start(moving, true), FaultCode::kSpeedLimit, "seq 300 (t = 0.5980 s): the motion ends at J1 speed");
  controller_.StreamLost();
  ASSERT_TRUE(controller_.Reset().ok());
  auto field = MinimumJerk(home_, target_, 1.0);
  field[50].velocity.r = 7.0;
  ExpectFault(Start(field, true), FaultCode::kSpeedLimit, "seq 51 (t = 0.1000 s): R velocity 7.0000 rad/s");
}

TEST_F(ControllerTest, VerifiesThatACollisionFaultsAndTheArmStopsOnThePath) {
  // Down onto the table at the home's x: the fingers reach it when Z < 0.022 m.
  const JointState down{0.0, 0.0, 0.005, 0.0};
  const auto motion = MinimumJerk(home_, down, 1.0);
  ASSERT_TRUE(Start(motion, true).ok());
  RunToEnd(1000);
  const ControllerState s = controller_.State();
  EXPECT_EQ(s.mode, ControllerMode::kFault);
  EXPECT_EQ(s.fault, FaultCode::kCollision);
  EXPECT_NE(s.fault_message.find("finger hit the table"), std::string::npos) << s.fault_message;
  EXPECT_FALSE(s.motion_done);
  EXPECT_EQ(s.rate_scale, 0.0);
  EXPECT_GT(s.commanded_position.z, 0.005);  // stopped on the path before its end
  EXPECT_LT(MaxStepOverLimit(), 1.0);
  EXPECT_LT(MaxAccelerationOverLimit(), 1.0);
  // An injected collision faults while idle too.
  ASSERT_TRUE(controller_.Reset().ok());
  controller_.InjectCollision("a test obstacle");
  Run(1);
  EXPECT_EQ(controller_.State().fault, FaultCode::kCollision);
  EXPECT_NE(controller_.State().fault_message.find("injected collision: a test obstacle"), std::string::npos);
}

TEST_F(ControllerTest, VerifiesThatATrackingErrorFaults) {
  Controller lagging(std::make_unique<LaggingWorld>(100, 0.06), NominalScene());
  ASSERT_TRUE(lagging.Open("m", Elbow::kRight, false).ok());
  ASSERT_TRUE(lagging.Push(MinimumJerk(home_, target_, 1.0), true).ok());
  for (int i = 0; i < 100; ++i) lagging.Tick();
  EXPECT_EQ(lagging.State().fault, FaultCode::kNone);
  lagging.Tick();
  const ControllerState s = lagging.State();
  EXPECT_EQ(s.fault, FaultCode::kTracking);
  EXPECT_NE(s.fault_message.find("cycle 101: J1 measured"), std::string::npos) << s.fault_message;
  EXPECT_NE(s.fault_message.find("tracking error 0.0600 rad (3.44 deg) exceeds 0.0524 rad (3.00 deg)"),
            std::string::npos)
      << s.fault_message;
}

TEST_F(ControllerTest, VerifiesThatALostStreamHoldsWithinThreeCyclesAndResumes) {
  const auto motion = MinimumJerk(home_, target_, 1.0);
  ASSERT_TRUE(Start(Slice(motion, 0, 300), false).ok());  // 0.6 s buffered
  Run(100);
  const std::uint64_t lost_at = controller_.State().cycle;
  controller_.StreamLost();
  Run(3);
  ControllerState s = controller_.State();
  EXPECT_EQ(s.mode, ControllerMode::kHold);
  EXPECT_EQ(s.hold_reason, HoldReason::kStreamLost);
  EXPECT_EQ(s.stream_lost_cycle, lost_at);
  EXPECT_GE(s.hold_cycle, lost_at);
  EXPECT_LE(s.hold_cycle, lost_at + 3);
  EXPECT_LT(s.rate_scale, 1.0);  // already braking
  Run(300);
  s = controller_.State();
  EXPECT_EQ(s.rate_scale, 0.0);
  EXPECT_LT(s.last_executed_seq, 300u);  // stopped before the last buffered setpoint
  EXPECT_GT(s.buffer_depth, 0u);
  // A new motion is refused while this one is held; a resume stream with its name continues it.
  EXPECT_EQ(controller_.Open("other", Elbow::kRight, false).code, ControlCode::kFailedPrecondition);
  EXPECT_EQ(controller_.Open("other", Elbow::kRight, true).code, ControlCode::kFailedPrecondition);
  EXPECT_EQ(controller_.Open("m1", Elbow::kLeft, true).code, ControlCode::kInvalidArgument);
  ASSERT_TRUE(controller_.Open("m1", Elbow::kRight, true).ok());
  EXPECT_EQ(controller_.Open("m1", Elbow::kRight, true).code, ControlCode::kFailedPrecondition);  // one stream
  ASSERT_TRUE(controller_.Push(Slice(motion, s.last_received_seq, 1000), true).ok());
  RunToEnd();
  s = controller_.State();
  EXPECT_TRUE(s.motion_done);
  EXPECT_EQ(s.mode, ControllerMode::kIdle);
  EXPECT_LT(MaxAbsDiff(s.commanded_position, target_), 1e-12);
  EXPECT_LT(MaxStepOverLimit(), 1.0);
  EXPECT_LT(MaxAccelerationOverLimit(), 1.0);
}

TEST_F(ControllerTest, VerifiesThatStarvationStopsAtTheLastSetpointAtMostAndResumesByItself) {
  const auto motion = MinimumJerk(home_, target_, 1.0);
  ASSERT_TRUE(Start(Slice(motion, 0, 200), false).ok());  // 0.4 s buffered, then nothing
  Run(400);
  ControllerState s = controller_.State();
  EXPECT_EQ(s.mode, ControllerMode::kHold);
  EXPECT_EQ(s.hold_reason, HoldReason::kStarved);
  EXPECT_GT(s.hold_cycle, 0u);
  EXPECT_EQ(s.rate_scale, 0.0);
  // Every joint of this motion moves monotonically: the arm never passed setpoint 200.
  for (const JointState& q : commanded_) {
    ASSERT_LE(q.j1, motion[199].position.j1 + 1e-12);
    ASSERT_LE(q.j2, motion[199].position.j2 + 1e-12);
  }
  EXPECT_LE(s.last_executed_seq, 200u);
  EXPECT_LT(MaxStepOverLimit(), 1.0);
  EXPECT_LT(MaxAccelerationOverLimit(), 1.0);
  // More setpoints: it resumes on its own and completes.
  ASSERT_TRUE(controller_.Push(Slice(motion, 200, 1000), true).ok());
  Run(1);
  EXPECT_EQ(controller_.State().mode, ControllerMode::kRunning);
  RunToEnd();
  s = controller_.State();
  EXPECT_TRUE(s.motion_done);
  EXPECT_LT(MaxAbsDiff(s.commanded_position, target_), 1e-12);
  EXPECT_LT(MaxStepOverLimit(), 1.0);
  EXPECT_LT(MaxAccelerationOverLimit(), 1.0);
}

// The agent's side of a stream: batches of 10 with ~0.5 s lookahead, going on from last_received_seq + 1
// after a refusal; one batch is lost on the way, and the agent stalls once for longer than its lookahead.
TEST_F(ControllerTest, VerifiesThatDroppedAndLateBatchesCompleteWithoutAJump) {
  const auto motion = MinimumJerk(home_, target_, 2.0);
  ASSERT_TRUE(controller_.Open("m1", Elbow::kRight, false).ok());
  std::size_t next = 0;
  bool dropped = false, stalled = false, held = false;
  int refused = 0, stall_left = 0;
  for (int tick = 0; tick < 5000 && !controller_.State().motion_done; ++tick) {
    if (tick == 700 && !stalled) {
      stalled = true;
      stall_left = 400;  // the agent is late by 0.8 s: longer than the 0.5 s lookahead
    }
    if (stall_left > 0) {
      --stall_left;
    } else if (tick % 10 == 0) {
      const ControllerState s = controller_.State();
      while (next < motion.size() && next < s.last_executed_seq + 250) {
        const auto batch = Slice(motion, next, 10);
        const bool end = next + batch.size() >= motion.size();
        if (!dropped && next == 300) {  // this batch is lost on the way
          dropped = true;
          next += batch.size();
          continue;
        }
        const ControlResult r = controller_.Push(batch, end);
        if (r.code == ControlCode::kRefused) {
          ++refused;
          next = controller_.State().last_received_seq;
          continue;
        }
        ASSERT_TRUE(r.ok()) << r.message;
        next += batch.size();
      }
    }
    Run(1);
    held = held || controller_.State().mode == ControllerMode::kHold;
  }
  const ControllerState s = controller_.State();
  EXPECT_TRUE(s.motion_done);
  EXPECT_EQ(s.fault, FaultCode::kNone) << s.fault_message;
  EXPECT_EQ(refused, 1);
  EXPECT_TRUE(held);  // the stall starved it
  EXPECT_LT(MaxAbsDiff(s.commanded_position, target_), 1e-12);
  EXPECT_LT(MaxStepOverLimit(), 1.0);
  EXPECT_LT(MaxAccelerationOverLimit(), 1.0);
}

TEST_F(ControllerTest, VerifiesStopEstopAndReset) {
  const auto motion = MinimumJerk(home_, target_, 1.0);
  ASSERT_TRUE(Start(motion, true).ok());
  Run(100);
  EXPECT_EQ(controller_.Reset().code, ControlCode::kFailedPrecondition);  // running
  EXPECT_EQ(controller_.SetGripper(true).code, ControlCode::kFailedPrecondition);
  controller_.Stop(false);
  Run(1);
  ControllerState s = controller_.State();
  EXPECT_EQ(s.mode, ControllerMode::kHold);
  EXPECT_EQ(s.hold_reason, HoldReason::kStop);
  const ControlResult braking = controller_.Reset();
  EXPECT_EQ(braking.code, ControlCode::kFailedPrecondition);
  EXPECT_NE(braking.message.find("still braking"), std::string::npos) << braking.message;
  Run(200);
  EXPECT_EQ(controller_.State().rate_scale, 0.0);
  EXPECT_LT(MaxStepOverLimit(), 1.0);
  EXPECT_LT(MaxAccelerationOverLimit(), 1.0);
  ASSERT_TRUE(controller_.Reset().ok());
  s = controller_.State();
  EXPECT_EQ(s.mode, ControllerMode::kIdle);
  EXPECT_EQ(s.buffer_depth, 0u);
  EXPECT_EQ(s.last_received_seq, 0u);
  // ESTOP: the commanded position freezes at once; nothing is accepted until Reset.
  controller_.StreamLost();
  JointState here = s.measured_position;
  ASSERT_TRUE(Start(MinimumJerk(here, target_, 1.0), true).ok());
  Run(100);
  controller_.Stop(true);
  const JointState frozen = controller_.State().commanded_position;
  Run(10);
  s = controller_.State();
  EXPECT_EQ(s.mode, ControllerMode::kEstop);
  EXPECT_EQ(MaxAbsDiff(s.commanded_position, frozen), 0.0);
  EXPECT_EQ(controller_.Push(Slice(MinimumJerk(here, target_, 1.0), 501, 10), false).code,
            ControlCode::kFailedPrecondition);
  ASSERT_TRUE(controller_.Reset().ok());
  EXPECT_EQ(controller_.State().mode, ControllerMode::kIdle);
}

TEST_F(ControllerTest, VerifiesThatGripperCommandsAreIssuedWhenTheirSetpointIsExecuted) {
  auto motion = MinimumJerk(home_, target_, 1.0);
  motion[100].gripper = GripperCommand::kClose;
  ASSERT_TRUE(Start(motion, true).ok());
  Run(100);  // setpoints 1..100 executed
  EXPECT_EQ(controller_.State().last_executed_seq, 100u);
  EXPECT_DOUBLE_EQ(controller_.State().gripper_opening_m, GripperParams{}.open_width_m);
  Run(18);  // 101 executed: 36 ms later still inside the 40 ms dead time
  ControllerState s = controller_.State();
  EXPECT_DOUBLE_EQ(s.gripper_opening_m, GripperParams{}.open_width_m);
  Run(40);
  s = controller_.State();
  EXPECT_LT(s.gripper_opening_m, GripperParams{}.open_width_m);
  EXPECT_FALSE(s.gripper_closed);  // still moving
  RunToEnd();
  EXPECT_TRUE(controller_.State().gripper_closed);
  EXPECT_FALSE(controller_.State().gripper_holding);  // closed on nothing
  EXPECT_TRUE(controller_.SetGripper(false).ok());     // idle
}

TEST_F(ControllerTest, VerifiesTheLatenessPercentilesOfTheCurrentMotion) {
  ASSERT_TRUE(Start(MinimumJerk(home_, target_, 2.0), true).ok());
  for (int i = 0; i < 980; ++i) controller_.Tick(0.0001);
  for (int i = 0; i < 20; ++i) controller_.Tick(0.002);
  const Lateness l = controller_.State().lateness;
  EXPECT_EQ(l.cycles, 1000u);
  EXPECT_NEAR(l.p50_s, 0.0001, 1e-5);
  EXPECT_NEAR(l.p99_s, 0.002, 1e-5);
  EXPECT_DOUBLE_EQ(l.max_s, 0.002);
  controller_.Tick();  // unmeasured
  EXPECT_EQ(controller_.State().lateness.cycles, 1000u);
}

TEST_F(ControllerTest, VerifiesThatOpenAndPushValidateTheirState) {
  EXPECT_EQ(controller_.Push(MinimumJerk(home_, target_, 0.5), true).code, ControlCode::kFailedPrecondition);
  EXPECT_EQ(controller_.Open("", Elbow::kRight, false).code, ControlCode::kInvalidArgument);
  EXPECT_EQ(controller_.Open("m", Elbow::kRight, true).code, ControlCode::kFailedPrecondition);  // nothing held
  ASSERT_TRUE(controller_.Open("m", Elbow::kRight, false).ok());
  EXPECT_EQ(controller_.Push({}, true).code, ControlCode::kInvalidArgument);  // an end without setpoints
  EXPECT_TRUE(controller_.Push({}, false).ok());                               // a keep-alive
  ASSERT_TRUE(controller_.Push(MinimumJerk(home_, target_, 1.0), true).ok());
  EXPECT_EQ(controller_.Push(MinimumJerk(home_, target_, 1.0), false).code, ControlCode::kFailedPrecondition);
  controller_.StreamLost();  // after the end: the motion goes on
  Run(10);
  EXPECT_EQ(controller_.State().mode, ControllerMode::kRunning);
  EXPECT_EQ(controller_.State().stream_lost_cycle, 0u);
  RunToEnd();
  EXPECT_TRUE(controller_.State().motion_done);
  // LoadScene puts the arm home.
  CellScene scene = ExperimentScene(3, 7);
  ASSERT_TRUE(controller_.LoadScene(scene).ok());
  EXPECT_LT(MaxAbsDiff(controller_.State().measured_position, home_), 1e-12);
  scene.pegs[0].hole = 7;
  scene.pegs[0].placement = PegPlacement::kInHole;
  const ControlResult bad = controller_.LoadScene(scene);
  EXPECT_EQ(bad.code, ControlCode::kInvalidArgument);
}

}  // namespace
}  // namespace skill::sim
