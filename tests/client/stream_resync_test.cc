// Issue 14, acceptance 5: the setpoint stream resynchronises. The robot agent's flow control (BatchScheduler,
// client/robot_agent/flow.h) against the real controller (sim/controller.h), through a channel that drops and
// delays batches at random (a delayed batch holds back the ones after it, as on one gRPC stream) and reports the
// controller's state back after every batch and every 20 ms with a latency. Virtual time: the controller ticks
// either at its rate (paced) or unpaced, as scara-sim --speed 0 does, waiting for setpoints while the buffered
// lookahead is short (Controller::AwaitingSetpoints) and ticking on when they stop coming (the watchdog holds).
#include <cmath>
#include <cstdint>
#include <deque>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "client/robot_agent/flow.h"
#include "sim/cell.h"
#include "sim/cell_world.h"
#include "sim/controller.h"

namespace skill::robot_agent {
namespace {

using learning::JointState;

constexpr double kRate = 500.0;

// A minimum-jerk joint motion from `q0` to `q1` in `duration` s at the control rate (seq 1, 2, ...).
std::vector<sim::Setpoint> MinimumJerk(const JointState& q0, const JointState& q1, double duration) {
  std::vector<sim::Setpoint> out;
  const int n = static_cast<int>(std::lround(duration * kRate));
  for (int k = 0; k <= n; ++k) {
    const double tau = static_cast<double>(k) / n;
    const double s = tau * tau * tau * (10 - 15 * tau + 6 * tau * tau);
    const double ds = 30 * tau * tau * (1 - 2 * tau + tau * tau) / duration;
    sim::Setpoint sp;
    sp.seq = static_cast<std::uint64_t>(k + 1);
    sp.t = k / kRate;
    sp.position = {q0.j1 + s * (q1.j1 - q0.j1), q0.j2 + s * (q1.j2 - q0.j2), q0.z + s * (q1.z - q0.z),
                   q0.r + s * (q1.r - q0.r)};
    sp.velocity = {ds * (q1.j1 - q0.j1), ds * (q1.j2 - q0.j2), ds * (q1.z - q0.z), ds * (q1.r - q0.r)};
    out.push_back(sp);
  }
  return out;
}

struct ChannelParams {
  double drop_probability = 0.0;   ///< per batch
  double delay_probability = 0.0;  ///< per batch
  double max_delay_s = 0.0;        ///< a delayed batch arrives up to this much later (and holds the later ones)
  double latency_s = 0.001;        ///< every batch and every report
  bool unpaced = false;            ///< the controller ticks as fast as it can (10 ticks per 1 ms of wall)
  double silence_from_s = -1.0;    ///< the agent sends nothing in [silence_from_s, silence_from_s + silence_s)
  double silence_s = 0.0;
};

struct RunResult {
  sim::ControllerState final_state;
  int drops = 0, delays = 0;
  std::uint64_t rewinds = 0;
  bool held = false;        // a hold (the watchdog, starved) was seen
  double wall_s = 0.0;      // virtual wall time to the motion's end
};

RunResult RunStream(const std::vector<sim::Setpoint>& motion, const ChannelParams& channel, std::uint64_t seed) {
  sim::Controller controller(sim::MakeKinematicWorld(), sim::NominalScene());
  EXPECT_TRUE(controller.Open("m", learning::Elbow::kRight, false).ok());
  FlowParams params;
  params.rate_hz = kRate;
  params.capacity = controller.State().buffer_capacity;
  BatchScheduler scheduler(motion.size(), params);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);

  struct InFlight {
    BatchRange batch;
    double arrives = 0.0;
  };
  struct Report {
    sim::ControllerState state;
    double arrives = 0.0;
  };
  std::deque<InFlight> to_controller;
  std::deque<Report> to_agent;
  RunResult out;
  const double step = 0.001;  // the agent's loop and the channel, s of wall time
  const double period = 1.0 / kRate;
  double controller_clock = 0.0, next_report = 0.0;
  double waiting_since = -1.0;  // unpaced: since when the controller has waited for setpoints
  for (double now = 0.0; now < 120.0; now += step) {
    // The agent: the reports that have arrived, then what to send.
    while (!to_agent.empty() && to_agent.front().arrives <= now) {
      const sim::ControllerState& st = to_agent.front().state;
      scheduler.OnState(st.last_received_seq, st.last_executed_seq, st.buffer_capacity, now);
      scheduler.OnRefusals(st.refused_batches, st.last_received_seq, st.last_executed_seq);
      to_agent.pop_front();
    }
    const bool silent = now >= channel.silence_from_s && now < channel.silence_from_s + channel.silence_s;
    while (!silent) {
      const std::optional<BatchRange> b = scheduler.Next(now);
      if (!b) break;
      scheduler.MarkSent(*b, now);
      if (unit(rng) < channel.drop_probability) {
        ++out.drops;
        continue;
      }
      double arrives = now + channel.latency_s;
      if (unit(rng) < channel.delay_probability) {
        ++out.delays;
        arrives += channel.max_delay_s * unit(rng);
      }
      if (!to_controller.empty()) arrives = std::max(arrives, to_controller.back().arrives);  // in order
      to_controller.push_back({*b, arrives});
    }
    // The controller: the batches that have arrived, each answered with a report.
    while (!to_controller.empty() && to_controller.front().arrives <= now) {
      const BatchRange b = to_controller.front().batch;
      to_controller.pop_front();
      const std::vector<sim::Setpoint> batch(motion.begin() + static_cast<std::ptrdiff_t>(b.first - 1),
                                             motion.begin() + static_cast<std::ptrdiff_t>(b.last));
      const sim::ControlResult r = controller.Push(batch, b.last == motion.size());
      EXPECT_TRUE(r.ok() || r.code == sim::ControlCode::kRefused) << r.message;
      to_agent.push_back({controller.State(), now + channel.latency_s});
    }
    // Its clock: paced, one tick per period of wall time; unpaced, up to 10 per step while it has setpoints
    // (it waits for them for up to 0.25 s of wall time, as scara-sim does, then ticks on).
    if (channel.unpaced) {
      for (int k = 0; k < 10; ++k) {
        if (controller.AwaitingSetpoints()) {
          if (waiting_since < 0.0) waiting_since = now;
          if (now - waiting_since < 0.25) break;
        } else {
          waiting_since = -1.0;
        }
        controller.Tick();
      }
    } else {
      while (controller_clock + period <= now + 1e-12) {
        controller.Tick();
        controller_clock += period;
      }
    }
    const sim::ControllerState st = controller.State();
    out.held = out.held || st.mode == sim::ControllerMode::kHold;
    if (now >= next_report) {
      to_agent.push_back({st, now + channel.latency_s});
      next_report = now + 0.02;
    }
    if (st.motion_done || st.mode == sim::ControllerMode::kFault) {
      out.wall_s = now;
      break;
    }
  }
  out.final_state = controller.State();
  out.rewinds = scheduler.rewinds();
  return out;
}

class StreamResyncTest : public ::testing::Test {
 protected:
  const JointState home_ = sim::HomeJoints();
  const JointState target_{0.6, 1.2, 0.10, 0.4};
};

TEST_F(StreamResyncTest, VerifiesThatDroppedAndDelayedBatchesEndInTheWholeMotionWithOneRefusalPerGap) {
  const std::vector<sim::Setpoint> motion = MinimumJerk(home_, target_, 6.0);  // 3001 setpoints, 301 batches
  int drops = 0, delays = 0, seeds = 0;
  for (const bool unpaced : {false, true}) {
    for (std::uint64_t seed = 1; seed <= 6; ++seed) {
      SCOPED_TRACE(std::string(unpaced ? "unpaced" : "paced") + " seed " + std::to_string(seed));
      ChannelParams channel;
      channel.drop_probability = 0.02;
      channel.delay_probability = 0.05;
      channel.max_delay_s = 0.15;
      channel.unpaced = unpaced;
      const RunResult r = RunStream(motion, channel, seed);
      const sim::ControllerState& s = r.final_state;
      EXPECT_TRUE(s.motion_done) << sim::ControllerModeName(s.mode) << ": " << s.fault_message;
      EXPECT_EQ(s.fault, sim::FaultCode::kNone) << s.fault_message;
      EXPECT_EQ(s.last_executed_seq, motion.size());
      EXPECT_LT(std::abs(s.commanded_position.j1 - target_.j1), 1e-12);
      // At most one refusal per gap, and the agent went back once per refusal (or per batch lost at the end of
      // what it had sent, noticed by its resend timeout).
      EXPECT_LE(s.refused_batches, static_cast<std::uint64_t>(r.drops));
      EXPECT_LE(r.rewinds, static_cast<std::uint64_t>(r.drops));
      drops += r.drops;
      delays += r.delays;
      ++seeds;
    }
  }
  EXPECT_GT(drops, 2 * seeds);  // the channel did drop and delay, in every run on average
  EXPECT_GT(delays, 5 * seeds);
}

TEST_F(StreamResyncTest, VerifiesThatTheArmHoldsWhenSetpointsStopComingAndGoesOnWhenTheyResume) {
  const std::vector<sim::Setpoint> motion = MinimumJerk(home_, target_, 4.0);
  for (const bool unpaced : {false, true}) {
    SCOPED_TRACE(unpaced ? "unpaced" : "paced");
    ChannelParams channel;
    channel.unpaced = unpaced;
    channel.silence_from_s = unpaced ? 0.08 : 1.5;  // mid-motion (unpaced, the controller's clock runs ~10x)
    channel.silence_s = 1.0;                       // longer than the 0.5 s lookahead and the 0.25 s patience
    const RunResult r = RunStream(motion, channel, 7);
    EXPECT_TRUE(r.held);  // the watchdog stopped the arm on its path
    EXPECT_TRUE(r.final_state.motion_done) << r.final_state.fault_message;
    EXPECT_EQ(r.final_state.fault, sim::FaultCode::kNone) << r.final_state.fault_message;
    EXPECT_EQ(r.final_state.refused_batches, 0u);
  }
}

TEST_F(StreamResyncTest, VerifiesThatUnpacedTheControllerWaitsForTheStreamInsteadOfStarving) {
  // Unpaced with a clean channel, the motion never holds (it waited instead), and it is done in less wall time
  // than the motion lasts.
  const std::vector<sim::Setpoint> motion = MinimumJerk(home_, target_, 4.0);
  ChannelParams channel;
  channel.unpaced = true;
  const RunResult r = RunStream(motion, channel, 3);
  EXPECT_TRUE(r.final_state.motion_done);
  EXPECT_FALSE(r.held);
  EXPECT_LT(r.wall_s, 4.0);
}

}  // namespace
}  // namespace skill::robot_agent
