// The MuJoCo physics world's cost per control period: one Step(0.002) (two 1 ms MuJoCo steps by default, with
// the PD loops, the gripper servo and the contact monitor), the figure that says how much faster than real
// time the physics cell runs (a 500 Hz controller needs it well under 2 ms).
//   BM_StepArmMoving      the arm swinging over the cell, the four pegs resting on the table
//   BM_StepCarryingPeg    the same with peg 0 held by friction between the fingers
//   BM_StepCarryingPeg/500us  ... at a 0.5 ms MuJoCo step (four substeps per period)
// Run: build/release/bench/bench_physics --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <cmath>
#include <memory>

#include <benchmark/benchmark.h>

#include "robot/scara.h"
#include "core/angles.h"
#include "sim/cell.h"
#include "sim/physics/physics_world.h"

namespace {

using namespace skill;
using learning::JointState;

constexpr double kPeriod = 0.002;
using skill::core::kPi;

JointState Ik(double x, double y, double z, double yaw) {
  const learning::IkSolution ik =
      learning::InverseKinematics(learning::ToolPose{x, y, z, yaw}, learning::Elbow::kRight, learning::ScaraLimits{});
  if (!ik.ok()) std::abort();
  return ik.joints;
}

// Minimum-jerk joint move, streamed at 500 Hz.
void Move(sim::CellWorld* world, const JointState& from, const JointState& to, double duration, bool close) {
  const int steps = static_cast<int>(duration / kPeriod);
  for (int k = 1; k <= steps; ++k) {
    const double s = static_cast<double>(k) / steps;
    const double f = s * s * s * (10.0 + s * (-15.0 + 6.0 * s));
    const double rate = 30.0 * s * s * (1.0 - s) * (1.0 - s) / duration;
    const JointState q{from.j1 + f * (to.j1 - from.j1), from.j2 + f * (to.j2 - from.j2), from.z + f * (to.z - from.z),
                       from.r + f * (to.r - from.r)};
    const JointState v{rate * (to.j1 - from.j1), rate * (to.j2 - from.j2), rate * (to.z - from.z),
                       rate * (to.r - from.r)};
    world->Step(q, v, close, kPeriod);
  }
}

// Steps the world forever along a slow swing of J1 and J2 around `centre` (a 2 s period, +-0.15 rad).
void Swing(benchmark::State& state, sim::CellWorld* world, const JointState& centre, bool close) {
  double t = 0.0;
  for (auto _ : state) {
    const double w = kPi;  // rad/s
    JointState q = centre, v{};
    q.j1 += 0.15 * std::sin(w * t);
    q.j2 -= 0.15 * std::sin(w * t);
    v.j1 = 0.15 * w * std::cos(w * t);
    v.j2 = -v.j1;
    world->Step(q, v, close, kPeriod);
    t += kPeriod;
  }
  state.counters["sim_s"] = t;
  state.counters["collisions"] = static_cast<double>(world->collisions());
}

void BM_StepArmMoving(benchmark::State& state) {
  auto world = sim::MakePhysicsWorld();
  const JointState home = Ik(0.30, 0.0, 0.15, 0.0);
  world->Load(sim::NominalScene(), home);
  Swing(state, world.get(), home, false);
}
BENCHMARK(BM_StepArmMoving)->Unit(benchmark::kMicrosecond);

void BM_StepCarryingPeg(benchmark::State& state) {
  sim::PhysicsParams params;
  params.timestep_s = state.range(0) * 1e-6;
  auto world = sim::MakePhysicsWorld({}, {}, params);
  const sim::CellScene scene = sim::NominalScene();
  const Eigen::Vector3d top = sim::PegTopCentre(scene, 0);
  const double yaw = sim::PegYaw(scene, 0);
  const JointState home = Ik(0.30, 0.0, 0.15, 0.0);
  const JointState above = Ik(top.x(), top.y(), 0.12, yaw);
  const JointState at = Ik(top.x(), top.y(), top.z(), yaw);
  world->Load(scene, home);
  Move(world.get(), home, above, 0.8, false);
  Move(world.get(), above, at, 0.5, false);
  Move(world.get(), at, at, 0.6, true);
  Move(world.get(), at, above, 0.5, true);
  if (!world->pegs()[0].held) {
    state.SkipWithError("peg 0 is not held after the pick");
    return;
  }
  Swing(state, world.get(), above, true);
  state.counters["held_at_end"] = world->pegs()[0].held ? 1.0 : 0.0;
}
BENCHMARK(BM_StepCarryingPeg)->Arg(1000)->Arg(500)->ArgName("timestep_us")->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
