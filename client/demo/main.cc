// skill-demo: the main job of the README. For now the trajectory side of the paper, end to end on the
// simulator: 10 demonstrations are segmented (Algorithm 1) and learned (DTW, GMM by BIC, GMR, DMP) into a
// three-phase skill, which is generalised to new initial, pick, place and final points and compared with
// the quintic baseline (paper section 4.2). Later issues grow it into the whole cell.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "learning/evaluation.h"
#include "learning/skill_learner.h"
#include "proto/codec/skill_codec.h"
#include "sim/demonstrator.h"
#include "sim/evaluation.h"

namespace {

using namespace skill;
using Clock = std::chrono::steady_clock;

double Ms(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

std::string Fmt(const Eigen::Vector3d& p) {
  char b[64];
  std::snprintf(b, sizeof b, "(%.3f, %.3f, %.3f)", p.x(), p.y(), p.z());
  return b;
}

int Run(const std::string& out_dir, std::uint64_t seed, int count) {
  const auto t0 = Clock::now();
  const sim::DemonstratorParams params;
  const std::vector<sim::SimulatedDemo> sims = sim::SimulateDemonstrations(count, seed, params);
  std::vector<learning::Trajectory> demos;
  std::vector<std::string> names;
  for (std::size_t i = 0; i < sims.size(); ++i) {
    demos.push_back(sims[i].trajectory);
    names.push_back("demo_" + std::to_string(i));
  }
  const auto t1 = Clock::now();
  const learning::SkillModel skill = learning::LearnSkill(demos, {}, names);
  const auto t2 = Clock::now();

  std::printf("skill-demo (seed %llu): %d simulated pick-and-place demonstrations at 15 Hz\n\n",
              static_cast<unsigned long long>(seed), count);
  std::printf("Segmentation, Algorithm 1 (normalised steps of 100; truth in brackets)\n");
  double worst = 0.0;
  for (std::size_t i = 0; i < sims.size(); ++i) {
    const auto& ph = skill.segmentations[i].phases;
    const Eigen::Index found[4] = {ph[0].end_index, ph[1].start_index, ph[1].end_index, ph[2].start_index};
    std::printf("  demo %2zu  %3lld samples  approach-pick 0..%-3lld  arrive-place %lld..%-3lld  withdraw %lld..%-3lld  [",
                i, static_cast<long long>(sims[i].trajectory.size()), static_cast<long long>(ph[0].end_index),
                static_cast<long long>(ph[1].start_index), static_cast<long long>(ph[1].end_index),
                static_cast<long long>(ph[2].start_index), static_cast<long long>(ph[2].end_index));
    for (int b = 0; b < 4; ++b) {
      const double truth = sims[i].truth.NormalisedBoundary(b);
      worst = std::max(worst, std::abs(truth - static_cast<double>(found[b])));
      std::printf("%s%.1f", b ? " " : "", truth);
    }
    std::printf("]\n");
  }
  std::printf("  largest boundary error: %.2f steps\n\n", worst);

  std::printf("Learning: GMM over (t, x, y, z) with K by BIC over 1..10, GMR, DMP\n");
  for (learning::Phase p : learning::kPhases) {
    const learning::Primitive& pr = skill.primitive(p);
    std::printf("  %-13s %.2f s  K = %d (BIC %.1f)  DMP with %d basis functions reproduces GMR to %.3f%% of the "
                "range; the paper's fixed 10: %.3f%%\n",
                learning::PhaseName(p), pr.duration_s, pr.selection.k, pr.selection.chosen_bic(), pr.dmp.basis_count(),
                100.0 * pr.reproduction.fraction_of_range, 100.0 * pr.reproduction_fixed.fraction_of_range);
  }

  std::mt19937_64 rng(seed ^ 0x5eedULL);
  learning::TaskPoints pts;
  pts.initial = sim::DrawNear(params.initial, 0.05, rng);
  pts.operations.emplace_back(sim::DrawNear(params.pick, 0.05, rng), sim::DrawNear(params.place, 0.05, rng));
  pts.final_point = sim::DrawNear(params.final_point, 0.05, rng);
  const auto t3 = Clock::now();
  const learning::TaskTrajectory task = learning::GenerateTask(skill, pts, 1.0 / 15.0);
  const auto t4 = Clock::now();
  std::printf("\nGeneralisation to new points: initial %s, pick %s, place %s, final %s\n", Fmt(pts.initial).c_str(),
              Fmt(pts.operations[0].first).c_str(), Fmt(pts.operations[0].second).c_str(),
              Fmt(pts.final_point).c_str());
  std::printf("  %lld samples over %.2f s; gripper closes at %.2f s, opens at %.2f s\n",
              static_cast<long long>(task.trajectory.size()), task.trajectory.t(task.trajectory.size() - 1),
              task.gripper[0].t, task.gripper[1].t);
  std::printf("  %-13s %11s %11s %11s   %11s %11s\n", "phase", "similarity", "smoothness", "GMR's own",
              "quintic sim", "quintic sm");
  nlohmann::json phases = nlohmann::json::array();
  const auto legs = learning::PhaseLegs(pts.initial, pts.operations[0].first, pts.operations[0].second,
                                        pts.final_point);
  for (learning::Phase p : learning::kPhases) {
    const auto& leg = legs[static_cast<int>(p)];
    const learning::PhaseEvaluation e = learning::EvaluatePhase(skill, p, leg.first, leg.second);
    std::printf("  %-13s %11.4f %11.3e %11.3e   %11.4f %11.3e\n", learning::PhaseName(p), e.similarity, e.smoothness,
                e.reference_smoothness, e.quintic_similarity, e.quintic_smoothness);
    phases.push_back({{"phase", learning::PhaseName(p)}, {"similarity", e.similarity}, {"smoothness", e.smoothness},
                      {"reference_smoothness", e.reference_smoothness}, {"quintic_similarity", e.quintic_similarity},
                      {"quintic_smoothness", e.quintic_smoothness}});
  }
  std::printf("\nTimings: simulate %.2f ms, learn %.2f ms (", Ms(t0, t1), Ms(t1, t2));
  for (std::size_t i = 0; i < skill.timings.size(); ++i) {
    std::printf("%s%s %.2f", i ? ", " : "", skill.timings[i].stage.c_str(), 1000.0 * skill.timings[i].seconds);
  }
  std::printf("), task trajectory %.3f ms\n", Ms(t3, t4));

  if (!out_dir.empty()) {
    std::filesystem::create_directories(out_dir);
    const std::string skill_path = (std::filesystem::path(out_dir) / "skill.json").string();
    std::ofstream(skill_path) << codec::ToJson(codec::EncodeSkill(skill, "peg-in-hole", names)) << "\n";
    nlohmann::json summary;
    summary["seed"] = seed;
    summary["demonstrations"] = count;
    summary["generalisation"] = phases;
    summary["learn_ms"] = Ms(t1, t2);
    std::ofstream(std::filesystem::path(out_dir) / "summary.json") << summary.dump(2) << "\n";
    std::printf("Wrote %s and summary.json\n", skill_path.c_str());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"skill-demo: learn a pick-and-place skill from simulated demonstrations and generalise it"};
  std::string out;
  std::uint64_t seed = 1;
  int count = 10;
  app.add_option("--out", out, "directory for skill.json and summary.json");
  app.add_option("--seed", seed, "seed of the simulated demonstrations and new points")->capture_default_str();
  app.add_option("--count", count, "demonstrations")->capture_default_str()->check(CLI::Range(2, 1000));
  CLI11_PARSE(app, argc, argv);
  try {
    return Run(out, seed, count);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "skill-demo: error: %s\n", e.what());
    return 1;
  }
}
