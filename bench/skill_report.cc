// skill-report: the accuracy figures of the trajectory side, measured on the simulated demonstrator.
//   segmentation: boundaries within 2 of 100 steps of the truth (Algorithm 1 and the ZCV baseline)
//   reproduction: DMP vs GMR reference per phase, basis count from the data and the paper's fixed 10
//   generalisation: similarity (eq. 13) and smoothness (eq. 14) per phase over new points, quintic beside
#include <cstdio>

#include <CLI/CLI.hpp>

#include "learning/segment.h"
#include "learning/skill_learner.h"
#include "sim/demonstrator.h"
#include "sim/evaluation.h"

int main(int argc, char** argv) {
  using namespace skill;
  CLI::App app{"skill-report: accuracy of segmentation, DMP reproduction and generalisation on the simulator"};
  int segment_count = 200, learn_count = 10, generalise_count = 100;
  std::uint64_t seed = 1;
  double radius = 0.05;
  app.add_option("--segment-count", segment_count, "demonstrations for the segmentation figure")->capture_default_str();
  app.add_option("--learn-count", learn_count, "demonstrations the skill is learned from")->capture_default_str();
  app.add_option("--generalise-count", generalise_count, "generalisations")->capture_default_str();
  app.add_option("--radius", radius, "new points within this distance of the demonstrated ones, m")->capture_default_str();
  app.add_option("--seed", seed, "seed")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  const sim::SegmentationComparison seg = sim::EvaluateSegmentation(segment_count, seed);
  learning::SegmentationParams paper;
  paper.refine_boundaries = false;
  const sim::SegmentationAccuracy literal = sim::EvaluateSegmentation(segment_count, seed, 2.0, {}, paper).algorithm1;
  std::printf("Segmentation of %d simulated demonstrations, boundaries within 2 of 100 steps of the truth:\n",
              segment_count);
  for (const auto& [name, acc] : {std::make_pair("Algorithm 1", seg.algorithm1), std::make_pair("paper rule", literal),
                                  std::make_pair("ZCV", seg.zcv)}) {
    std::printf("  %-12s %6.2f%% (%d of %d), %d not segmented, mean error %.2f steps, max %.2f\n", name,
                100.0 * acc.fraction(), acc.within, acc.boundaries, acc.failed, acc.mean_abs_error,
                acc.max_abs_error);
  }

  std::vector<learning::Trajectory> demos;
  for (const auto& d : sim::SimulateDemonstrations(learn_count, seed + 1000)) demos.push_back(d.trajectory);
  const learning::SkillModel skill = learning::LearnSkill(demos);
  std::printf("DMP reproduction of the GMR reference (%d demonstrations):\n", learn_count);
  for (learning::Phase p : learning::kPhases) {
    const learning::Primitive& pr = skill.primitive(p);
    std::printf("  %-13s %2d basis functions: %.3f%% of range (%.3f mm)   fixed 10: %.3f%% (%.3f mm)\n",
                learning::PhaseName(p), pr.dmp.basis_count(), 100.0 * pr.reproduction.fraction_of_range,
                1000.0 * pr.reproduction.max_abs_m, 100.0 * pr.reproduction_fixed.fraction_of_range,
                1000.0 * pr.reproduction_fixed.max_abs_m);
  }

  const auto gen = sim::EvaluateGeneralisation(skill, generalise_count, seed + 2000, radius);
  std::printf("Generalisation to %d new sets of points within %.0f mm (against the GMR reference):\n",
              generalise_count, 1000.0 * radius);
  std::printf("  %-13s %10s %10s %12s %12s %10s %10s\n", "phase", "sim mean", "sim min", "smooth/ref", "max ratio",
              "quintic sim", "quintic sm");
  for (learning::Phase p : learning::kPhases) {
    const sim::PhaseStatistics& s = gen[static_cast<int>(p)];
    std::printf("  %-13s %10.4f %10.4f %12.3f %12.3f %10.4f %10.3e   (smoothness %.3e, reference %.3e)\n",
                learning::PhaseName(p), s.mean_similarity, s.min_similarity, s.mean_smoothness_ratio,
                s.max_smoothness_ratio, s.mean_quintic_similarity, s.mean_quintic_smoothness, s.mean_smoothness,
                s.reference_smoothness);
  }
  return 0;
}
