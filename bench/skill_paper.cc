// skill-paper: the paper's experiments on the simulator, in one command, with the paper's numbers beside ours.
//   Table 1: segmentation time per demonstration (Algorithm 1, the paper's rule, ZCV) and accuracy against the
//            simulator's truth (which the paper could not measure);
//   Tables 2-7: the six peg-in-hole experiments on the physics cell, run by skill-demo (every process of the
//            product: skill-server, skillctl, scara-sim, robot-agent), Tables 2-6 as paper 4.2 defines them;
//   the figures' data (JSON and PNG under DIR/figures/data), drawn by client/python/skill_server/figures.py
//   with matplotlib when it is installed, and `skillctl report` makes DIR/report.html of it all.
// Writes DIR/RESULTS.md and DIR/results.json. Seeded and deterministic (timings aside).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "client/paper_tables.h"
#include "client/process.h"
#include "core/allocator_tuning.h"
#include "vision/goal_generalisation.h"
#include "learning/preprocess.h"
#include "learning/segment.h"
#include "learning/skill_learner.h"
#include "vision/vsl.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "sim/evaluation.h"
#include "sim/top_camera.h"

#ifndef SKILL_SOURCE_DIR
#define SKILL_SOURCE_DIR "."
#endif

namespace {

using namespace skill;
namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

struct Options {
  std::string out;
  bool quick = false;
  std::uint64_t seed = 1;
  std::string mode = "physics";
  double speed = 6.0;
  std::string bin_dir;
  std::string python = "/usr/bin/python3";  // Debian's, with python3-matplotlib
  std::string source_dir = SKILL_SOURCE_DIR;
  bool figures = true;
  bool chain_operations = false;
};

double Seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

std::string ReadFile(const fs::path& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

json Vec(const Eigen::VectorXd& v) { return std::vector<double>(v.data(), v.data() + v.size()); }
json Rows(const Eigen::MatrixXd& m) {
  json rows = json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    json row = json::array();
    for (Eigen::Index c = 0; c < m.cols(); ++c) row.push_back(m(r, c));
    rows.push_back(row);
  }
  return rows;
}
json Point(const Eigen::Vector3d& p) { return {p.x(), p.y(), p.z()}; }
json Spans(const std::array<learning::PhaseSpan, 3>& phases) {
  json out = json::array();
  for (const auto& s : phases) {
    out.push_back({{"name", learning::PhaseName(s.phase)}, {"start_index", s.start_index}, {"end_index", s.end_index}});
  }
  return out;
}

std::string Fixed(double v, int digits) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", digits, v);
  return b;
}

// Table 1: the time of each method on each of the paper's 10 demonstrations (the mean of `repetitions` calls on
// the recording, preprocessing included), then total, mean and sample sd over the demonstrations.
json Table1(const std::vector<sim::SimulatedDemo>& demos, int repetitions, int accuracy_count, std::uint64_t seed) {
  learning::SegmentationParams ours;
  learning::SegmentationParams rule;
  rule.refine_boundaries = false;
  struct Method {
    const char* name;
    std::function<bool(const learning::Trajectory&)> run;
  };
  const Method methods[] = {
      {"Algorithm 1 (refined, ours)", [&](const learning::Trajectory& t) { return learning::Segment(t, ours).ok; }},
      {"Algorithm 1 (the paper's rule)", [&](const learning::Trajectory& t) { return learning::Segment(t, rule).ok; }},
      {"similar to ZCV", [&](const learning::Trajectory& t) { return learning::SegmentZcv(t, ours).ok; }},
  };
  json out = {{"repetitions", repetitions}, {"methods", json::array()}};
  for (const Method& m : methods) {
    std::vector<double> per_demo;
    int ok = 0;
    for (const sim::SimulatedDemo& d : demos) {
      const auto t0 = Clock::now();
      bool segmented = false;
      for (int r = 0; r < repetitions; ++r) segmented = m.run(d.trajectory);
      per_demo.push_back(Seconds(t0, Clock::now()) / repetitions);
      ok += segmented ? 1 : 0;
    }
    const learning::MeanSd s = learning::MeanAndSd(per_demo);
    double total = 0.0;
    for (double v : per_demo) total += v;
    out["methods"].push_back({{"method", m.name}, {"per_demo_s", per_demo}, {"total_s", total}, {"average_s", s.mean},
                              {"sd_s", s.sd}, {"segmented", ok}, {"demonstrations", demos.size()}});
  }
  json paper = json::array();
  for (const auto& r : paper::kTable1) {
    paper.push_back({{"method", r.method}, {"total_s", r.total_s}, {"average_s", r.average_s}, {"sd_s", r.sd_s}});
  }
  out["paper"] = paper;
  // Accuracy against the truth: the four internal boundaries within 2 of 100 steps.
  const sim::SegmentationComparison cmp = sim::EvaluateSegmentation(accuracy_count, seed);
  const sim::SegmentationAccuracy literal = sim::EvaluateSegmentation(accuracy_count, seed, 2.0, {}, rule).algorithm1;
  json acc = json::array();
  for (const auto& [name, a] : {std::make_pair("Algorithm 1 (refined, ours)", cmp.algorithm1),
                                std::make_pair("Algorithm 1 (the paper's rule)", literal),
                                std::make_pair("similar to ZCV", cmp.zcv)}) {
    acc.push_back({{"method", name}, {"within_2_steps", a.fraction()}, {"within", a.within}, {"boundaries", a.boundaries},
                   {"not_segmented", a.failed}, {"mean_abs_error_steps", a.mean_abs_error},
                   {"max_abs_error_steps", a.max_abs_error}});
  }
  out["accuracy"] = {{"demonstrations", accuracy_count}, {"seed", seed}, {"tolerance_steps", 2.0}, {"methods", acc}};
  return out;
}

std::string Table1Markdown(const json& t) {
  std::ostringstream md;
  md << "Segmentation time of the paper's 10 demonstrations (here: 10 simulated, each timed as the mean of "
     << t.at("repetitions").get<int>() << " calls, preprocessing included; this machine, shared with other "
     << "work, so the figures are noisy):\n\n| method | total (s) | average (s) | sd (s) | segmented |\n|---|---|---|---|---|\n";
  for (const json& m : t.at("methods")) {
    char b[256];
    std::snprintf(b, sizeof b, "| here: %s | %.3e | %.3e | %.3e | %d of %zu |\n", m.at("method").get<std::string>().c_str(),
                  m.at("total_s").get<double>(), m.at("average_s").get<double>(), m.at("sd_s").get<double>(),
                  m.at("segmented").get<int>(), m.at("demonstrations").get<std::size_t>());
    md << b;
  }
  for (const json& m : t.at("paper")) {
    char b[256];
    std::snprintf(b, sizeof b, "| the paper: %s | %.4f | %.5f | %.4f | 10 of 10 |\n",
                  m.at("method").get<std::string>().c_str(), m.at("total_s").get<double>(),
                  m.at("average_s").get<double>(), m.at("sd_s").get<double>());
    md << b;
  }
  md << "\nBP-AR-HMM is not implemented here (the paper's 355 s per demonstration is quoted only).\n\n";
  const json& a = t.at("accuracy");
  md << "Accuracy against the simulator's truth (the paper had none): the four internal boundaries of "
     << a.at("demonstrations").get<int>() << " demonstrations (seed " << a.at("seed").get<std::uint64_t>()
     << ") within 2 of 100 normalised steps:\n\n| method | within 2 steps | not segmented | mean error (steps) | max error "
        "(steps) |\n|---|---|---|---|---|\n";
  for (const json& m : a.at("methods")) {
    char b[256];
    std::snprintf(b, sizeof b, "| %s | %.1f%% (%d of %d) | %d | %.2f | %.2f |\n", m.at("method").get<std::string>().c_str(),
                  100.0 * m.at("within_2_steps").get<double>(), m.at("within").get<int>(), m.at("boundaries").get<int>(),
                  m.at("not_segmented").get<int>(), m.at("mean_abs_error_steps").get<double>(),
                  m.at("max_abs_error_steps").get<double>());
    md << b;
  }
  return md.str();
}

// Figures 5, 6, 7 and 11: one demonstration raw and preprocessed, Algorithm 1's sets, ZCV's edges, and every
// phase's demonstrations, GMM, GMR and DMP.
void WriteTrajectoryFigures(const std::vector<sim::SimulatedDemo>& demos, const learning::SkillModel& skill,
                            const fs::path& dir) {
  const sim::SimulatedDemo& d = demos.front();
  const learning::Trajectory pre = learning::Preprocess(d.trajectory);
  const json fig5 = {{"title", "Figure 5: one demonstration, raw (as tracked) and preprocessed (MAF n = 4, spline to 100 steps)"},
                     {"raw_t", Vec(d.trajectory.t)}, {"raw", Rows(d.trajectory.x)},
                     {"preprocessed_t", Vec(pre.t)}, {"preprocessed", Rows(pre.x)}};
  std::ofstream(dir / "fig5.json") << fig5.dump() << "\n";

  const learning::Segmentation s = learning::Segment(d.trajectory);
  learning::SegmentationParams rule;
  rule.refine_boundaries = false;
  const learning::Segmentation literal = learning::Segment(d.trajectory, rule);
  const learning::ZcvSegmentation z = learning::SegmentZcv(d.trajectory);
  json truth = json::array();
  for (int b = 0; b < 4; ++b) truth.push_back(d.truth.NormalisedBoundary(b, 100));
  const json fig6 = {{"title", "Figure 6: Algorithm 1 on the normalised squared speed of one demonstration"},
                     {"threshold", skill.params.segmentation.threshold},
                     {"speed", Vec(s.speed)}, {"timeline_s", Vec(s.timeline_s)},
                     {"local_minima", s.local_minima}, {"eliminated_minima", s.eliminated_minima},
                     {"minima", s.minima}, {"intersections", s.intersections},
                     {"first_intersection_deleted", s.first_intersection_deleted}, {"chosen", s.chosen},
                     {"phases", Spans(s.phases)}, {"paper_rule_phases", Spans(literal.phases)},
                     {"refined_boundaries", s.refined}, {"truth_boundaries", truth},
                     {"preprocessed", Rows(pre.x)}};
  std::ofstream(dir / "fig6.json") << fig6.dump() << "\n";
  const json fig11 = {{"title", "Figure 11: ZCV against Algorithm 1 on one demonstration"},
                      {"threshold", skill.params.segmentation.threshold}, {"speed", Vec(z.speed)},
                      {"rising_edges", z.rising_edges}, {"falling_edges", z.falling_edges},
                      {"zcv_ok", z.ok}, {"zcv_phases", z.ok ? Spans(z.phases) : json::array()},
                      {"ours_phases", Spans(s.phases)}, {"truth_boundaries", truth}, {"preprocessed", Rows(pre.x)}};
  std::ofstream(dir / "fig11.json") << fig11.dump() << "\n";

  json phases = json::array();
  for (learning::Phase phase : learning::kPhases) {
    const learning::Primitive& p = skill.primitive(phase);
    json demos_json = json::array();  // each demonstration's phase, time scaled onto the reference's span
    for (std::size_t i = 0; i < demos.size(); ++i) {
      const learning::Trajectory prep = learning::Preprocess(demos[i].trajectory, skill.params.preprocess);
      const learning::Trajectory ph = learning::ExtractPhase(prep, skill.segmentations[i].phases[static_cast<int>(phase)]);
      const double span = std::max(1e-9, ph.t(ph.size() - 1) - ph.t(0));
      Eigen::VectorXd t = (ph.t.array() - ph.t(0)) * (p.gmr.t(p.gmr.t.size() - 1) / span);
      demos_json.push_back({{"t", Vec(t)}, {"x", Rows(ph.x)}});
    }
    json components = json::array();
    for (const auto& c : p.gmm().components) {
      components.push_back({{"prior", c.prior}, {"mean", Vec(c.mean)}, {"covariance", Rows(c.covariance)}});
    }
    json sd = json::array();
    for (const Eigen::Matrix3d& c : p.gmr.covariance) sd.push_back({std::sqrt(c(0, 0)), std::sqrt(c(1, 1)), std::sqrt(c(2, 2))});
    learning::Positions rollout;
    learning::RolloutInto(p.dmp, p.gmr.mean.row(0).transpose(), p.gmr.mean.bottomRows(1).transpose(), p.gmr.mean.rows(),
                          p.dmp.tau, &rollout);
    phases.push_back({{"phase", learning::PhaseName(phase)}, {"demonstrations", demos_json}, {"gmm", components},
                      {"k", p.gmm().size()}, {"gmr_t", Vec(p.gmr.t)}, {"gmr_mean", Rows(p.gmr.mean)}, {"gmr_sd", sd},
                      {"dmp", Rows(rollout)}, {"basis_functions", p.dmp.basis_count()}});
  }
  const json fig7 = {{"title", "Figure 7: per phase and axis, the demonstrations, the GMM (1-sd ellipses), the GMR mean "
                               "with a 2-sd band and the DMP reproduction"},
                     {"phases", phases}};
  std::ofstream(dir / "fig7.json") << fig7.dump() << "\n";
}

// Figures 8 and 9: the observations learned from the rendered demonstration, and the matches on experiment 6.
json WriteVisionFigures(std::uint64_t seed, const fs::path& dir) {
  learning::CameraCalibration c = sim::SimulatedCameraCalibration();
  const sim::TopCamera camera(c);
  const sim::Demonstration demonstration(camera, sim::DemonstrationScene(seed));
  std::vector<cv::Mat> keyframes;
  for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(demonstration.Keyframe(k));
  const learning::TaskModel task = learning::LearnGoals(keyframes, {}, c);
  json ops = json::array();
  for (const auto& op : task.operations) {
    json o = {{"operation", op.operation}};
    for (const auto& [name, patch] : {std::make_pair("pre_pick", &op.pre_pick), std::make_pair("peg_in_hole", &op.peg_in_hole)}) {
      const std::string file = "obs_" + std::to_string(op.operation) + "_" + name + ".png";
      const std::string mask = "obs_" + std::to_string(op.operation) + "_" + name + "_mask.png";
      cv::imwrite((dir / file).string(), patch->image);
      cv::imwrite((dir / mask).string(), patch->mask);
      o[name] = {{"image", file}, {"mask", mask}, {"centre", {patch->centre.x, patch->centre.y}},
                 {"origin", {patch->origin.x, patch->origin.y}}, {"keyframe", patch->keyframe}};
    }
    ops.push_back(o);
  }
  cv::imwrite((dir / "keyframe_0.png").string(), keyframes.front());
  const json fig8 = {{"title", "Figure 8: the learned observations (pre-pick 120 x 120, peg-in-hole 300 x 300) with their "
                               "feature masks"},
                     {"keyframe", "keyframe_0.png"}, {"operations", ops}};
  std::ofstream(dir / "fig8.json") << fig8.dump(1) << "\n";

  const learning::GoalGeneraliser generaliser(task);
  const sim::CellScene scene = sim::ExperimentScene(6, seed);
  const cv::Mat image = camera.Render(scene);
  cv::imwrite((dir / "experiment6.png").string(), image);
  const sim::SceneTruth truth = sim::ComputeTruth(scene, c);
  const auto goals = generaliser.Generalise(image, c);
  json found = json::array();
  double worst_px = 0.0;
  for (std::size_t i = 0; i < goals.size(); ++i) {
    json g = {{"operation", goals[i].operation}};
    const Eigen::Vector2d tpx[2] = {truth.operations[i].pick_pixel, truth.operations[i].place_pixel};
    int k = 0;
    for (const auto& [name, r] : {std::make_pair("pick", &goals[i].pick), std::make_pair("place", &goals[i].place)}) {
      json outline = json::array();
      for (const auto& p : r->outline) outline.push_back({p.x, p.y});
      g[name] = {{"found", r->found}, {"rejection", r->rejection}, {"pixel", {r->pixel.x, r->pixel.y}},
                 {"truth_pixel", {tpx[k].x(), tpx[k].y()}}, {"matches", r->matches}, {"inliers", r->inliers},
                 {"outline", outline}, {"point", Point(r->point)}};
      if (r->found) worst_px = std::max(worst_px, (Eigen::Vector2d(r->pixel.x, r->pixel.y) - tpx[k]).norm());
      ++k;
    }
    found.push_back(g);
  }
  const json fig9 = {{"title", "Figure 9: experiment 6 (a new scene): each observation's mapped outline and centre, "
                               "against the truth"},
                     {"image", "experiment6.png"}, {"goals", found}, {"worst_pixel_error", worst_px}};
  std::ofstream(dir / "fig9.json") << fig9.dump(1) << "\n";
  return {{"experiment", 6}, {"goals", 2 * goals.size()}, {"worst_pixel_error", worst_px}};
}

// Figure 10: each experiment's planned and executed tool paths with the pick and place points.
void WriteTaskFigure(const json& experiments, const fs::path& dir) {
  json exps = json::array();
  for (const json& e : experiments) {
    json picks = json::array(), places = json::array();
    for (const json& s : e.at("subtasks")) {
      picks.push_back(s.contains("pick") ? s["pick"] : json(nullptr));
      places.push_back(s.contains("place") ? s["place"] : json(nullptr));
    }
    exps.push_back({{"experiment", e.at("experiment")}, {"planned", e.value("planned_path", json::array())},
                    {"executed", e.value("executed_path", json::array())}, {"picks", picks}, {"places", places}});
  }
  const json fig10 = {{"title", "Figure 10: the task's tool paths, planned (every operation from P_initial) against "
                                "executed (the controller's measured tool point, with the arm's move from its home "
                                "to the start), with the pick (o) and place (+) points"},
                      {"experiments", exps}};
  std::ofstream(dir / "fig10.json") << fig10.dump() << "\n";
}

int Run(const Options& o) {
  const auto t_start = Clock::now();
  const fs::path out(o.out);
  const fs::path figures = out / "figures";
  const fs::path data = figures / "data";
  fs::create_directories(data);
  const fs::path bin = o.bin_dir.empty() ? client::DefaultBinDir() : fs::path(o.bin_dir);
  json results = {{"seed", o.seed}, {"quick", o.quick}, {"mode", o.mode}};

  // Table 1 and the skill of the paper's 10 demonstrations.
  std::printf("skill-paper: seed %llu%s, output in %s\n", static_cast<unsigned long long>(o.seed),
              o.quick ? " (quick)" : "", out.c_str());
  std::fflush(stdout);
  const std::vector<sim::SimulatedDemo> demos = sim::SimulateDemonstrations(10, o.seed);
  const json table1 = Table1(demos, o.quick ? 20 : 1000, o.quick ? 40 : 200, o.seed);
  results["table1"] = table1;
  std::vector<learning::Trajectory> trajectories;
  for (const auto& d : demos) trajectories.push_back(d.trajectory);
  const learning::SkillModel skill = learning::LearnSkill(trajectories);
  WriteTrajectoryFigures(demos, skill, data);
  results["vision"] = WriteVisionFigures(o.seed, data);
  const auto t_offline = Clock::now();
  std::printf("  Table 1 and the figures' data in %.1f s\n", Seconds(t_start, t_offline));
  std::fflush(stdout);

  // Tables 2-7: the six experiments on the cell, every process of the product.
  const fs::path cell = out / "cell";
  fs::create_directories(cell);
  std::vector<std::string> argv = {(bin / "client/skill-demo").string(), "--out", cell.string(), "--seed",
                                   std::to_string(o.seed), "--mode", o.mode, "--speed", std::to_string(o.speed)};
  if (o.chain_operations) argv.push_back("--chain-operations");
  std::printf("  running %s ...\n", (bin / "client/skill-demo").c_str());
  std::fflush(stdout);
  const int code = client::RunToEnd(argv, cell / "skill-demo.out", cell / "skill-demo.err", std::chrono::seconds(3600));
  const auto t_cell = Clock::now();
  std::printf("  skill-demo exited %d after %.1f s (its output: %s)\n", code, Seconds(t_offline, t_cell),
              (cell / "skill-demo.out").c_str());
  if (!fs::exists(cell / "summary.json")) {
    std::fprintf(stderr, "skill-paper: skill-demo wrote no summary.json (exit %d); see %s\n", code,
                 (cell / "skill-demo.err").c_str());
    return 1;
  }
  const json summary = json::parse(ReadFile(cell / "summary.json"));
  const json& experiments = summary.at("experiments");
  const json tables = paper::Tables2To6Json(experiments);
  const json table7 = paper::Table7Json(experiments);
  results["tables_2_6"] = tables;
  results["table7"] = table7;
  results["cell"] = {{"exit", code}, {"seconds", summary.value("seconds", 0.0)}, {"mode", summary.value("mode", "")},
                     {"chain_operations", summary.value("chain_operations", false)}};
  WriteTaskFigure(experiments, data);

  // The figures, drawn by matplotlib where it is installed.
  std::string figures_status = "not drawn (--no-figures)";
  if (o.figures) {
    const fs::path log = figures / "figures.log";
    const std::string cmd = "cd '" + o.source_dir + "/client/python' && '" + o.python + "' -m skill_server.figures --data '" +
                            fs::absolute(data).string() + "' --out '" + fs::absolute(figures).string() + "' > '" +
                            fs::absolute(log).string() + "' 2>&1";
    const int rc = std::system(cmd.c_str());
    figures_status = rc == 0 ? "drawn" : "not drawn: see " + log.string() + " (" + ReadFile(log).substr(0, 300) + ")";
  }
  results["figures"] = figures_status;
  std::printf("  figures: %s\n", figures_status.c_str());

  const auto t_end = Clock::now();
  results["seconds"] = {{"total", Seconds(t_start, t_end)}, {"table1_and_figure_data", Seconds(t_start, t_offline)},
                        {"cell", Seconds(t_offline, t_cell)}};

  std::ostringstream md;
  md << "# The paper's results reproduced on the simulator\n\n"
     << "Written by `skill-paper --out " << o.out << (o.quick ? " --quick" : "") << " --seed " << o.seed << "` ("
     << o.mode << " cell" << (o.quick ? ", quick: fewer repetitions and demonstrations" : "") << ") in "
     << Fixed(Seconds(t_start, t_end), 1) << " s (Table 1 and the figures' data " << Fixed(Seconds(t_start, t_offline), 1)
     << " s, the six experiments " << Fixed(Seconds(t_offline, t_cell), 1) << " s). The paper's numbers are printed "
     << "beside ours. Figures: `figures/` (" << figures_status << ").\n\n"
     << "## Table 1: segmentation\n\n" << Table1Markdown(table1) << "\n"
     << "## Tables 2-6: trajectory generalisation\n\n"
     << "Each subtask (one peg-in-hole operation) over its three phases concatenated, "
     << (summary.value("chain_operations", false) ? "operations 2-4 from P_final (chained, beyond the paper)"
                                                   : "every operation from P_initial as paper Algorithm 2 (line 12) plans it")
     << ", against the skill's concatenated GMR reference. The phases run between the points 6 cm above each pick and "
     << "place (the vertical moves onto them are beyond the paper and not measured). Similarity is eq. 13 normalised "
     << tables.at("similarity_normalisation").get<std::string>() << "; smoothness eq. 14 in "
     << tables.at("smoothness_unit").get<std::string>() << ".\n\n"
     << paper::Tables2To6Markdown(tables) << "\n"
     << "## Table 7: success per subtask (" << summary.value("mode", "") << " cell, the simulator's truth: peg seated "
     << "in its hole)\n\n" << paper::Table7Markdown(table7) << "\n"
     << "## Not reproduced\n\n"
     << "- BP-AR-HMM (Table 1) and the image identification method of [12] (Table 8) are not implemented; the paper's "
     << "figures are quoted only.\n"
     << "- Vision (Figure 9, in-process on the same seed): the " << results["vision"].at("goals").get<std::size_t>()
     << " goals of experiment 6 found within " << Fixed(results["vision"].at("worst_pixel_error").get<double>(), 2)
     << " px of the truth.\n";
  std::ofstream(out / "RESULTS.md") << md.str();
  std::ofstream(out / "results.json") << results.dump(2) << "\n";

  // The HTML report of it all.
  const int report = client::RunToEnd({(bin / "client/skillctl").string(), "report", "--results", out.string(), "--out",
                                       (out / "report.html").string()},
                                      out / "report.out", out / "report.err", std::chrono::seconds(120));
  std::printf("Wrote %s/RESULTS.md, results.json%s in %.1f s\n", o.out.c_str(),
              report == 0 ? " and report.html" : " (skillctl report failed: see report.err)", Seconds(t_start, t_end));
  return code == 0 || code == 3 ? 0 : 1;  // 3: skill-demo ran, some subtask failed (Table 7 says which)
}

}  // namespace

int main(int argc, char** argv) {
  skill::learning::TuneAllocatorForVision();
  CLI::App app{"skill-paper: the paper's Tables 1-7 and Figures 5-11 reproduced on the simulator, ours beside the "
               "paper's, in DIR/RESULTS.md, DIR/results.json, DIR/figures/ and DIR/report.html"};
  Options o;
  app.add_option("--out", o.out, "output directory")->required();
  app.add_flag("--quick", o.quick, "for CI: kinematic cell, experiments 1-6 at full speed, fewer repetitions");
  app.add_option("--seed", o.seed, "seed of the demonstrations, the lighting and experiments 2-6")->capture_default_str();
  app.add_option("--mode", o.mode, "the cell's mode")->check(CLI::IsMember({"physics", "kinematic"}))->capture_default_str();
  app.add_option("--speed", o.speed, "scara-sim's clock against wall time (0: as fast as it computes)")->capture_default_str();
  app.add_option("--bin-dir", o.bin_dir, "the build directory (default: this program's)");
  app.add_option("--python", o.python, "the Python that draws the figures (needs matplotlib)")->capture_default_str();
  app.add_option("--source-dir", o.source_dir, "the source tree (for client/python)")->capture_default_str();
  app.add_flag("--chain-operations", o.chain_operations, "operations 2-4 from P_final (beyond the paper)");
  bool no_figures = false;
  app.add_flag("--no-figures", no_figures, "do not draw the figures (their data is written all the same)");
  CLI11_PARSE(app, argc, argv);
  o.figures = !no_figures;
  if (o.quick) {
    if (app.count("--mode") == 0) o.mode = "kinematic";
    if (app.count("--speed") == 0) o.speed = 0.0;
  }
  try {
    return Run(o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "skill-paper: error: %s\n", e.what());
    return 1;
  }
}
