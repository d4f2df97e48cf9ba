#include "client/figure_data.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "client/process.h"
#include "learning/dmp.h"
#include "learning/preprocess.h"
#include "learning/segment.h"
#include "vision/media/media.h"

#ifndef SKILL_SOURCE_DIR
#define SKILL_SOURCE_DIR "."
#endif

namespace skill::client {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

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

json Spans(const std::array<learning::PhaseSpan, 3>& phases) {
  json out = json::array();
  for (const auto& s : phases) {
    out.push_back({{"name", learning::PhaseName(s.phase)}, {"start_index", s.start_index}, {"end_index", s.end_index}});
  }
  return out;
}

std::string ReadText(const fs::path& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

}  // namespace

json Figure5Json(const learning::Trajectory& recording, const learning::PreprocessParams& params) {
  const learning::Trajectory pre = learning::Preprocess(recording, params);
  return {{"title", "Figure 5: one demonstration, raw (as tracked) and preprocessed (MAF n = " +
                        std::to_string(params.moving_average_window) + ", spline to " + std::to_string(params.steps) +
                        " steps)"},
          {"raw_t", Vec(recording.t)}, {"raw", Rows(recording.x)},
          {"preprocessed_t", Vec(pre.t)}, {"preprocessed", Rows(pre.x)}};
}

json Figure6Json(const learning::Trajectory& recording, const learning::SkillLearningParams& params,
                 const std::vector<double>& truth_boundaries) {
  const learning::Trajectory pre = learning::Preprocess(recording, params.preprocess);
  const learning::Segmentation s = learning::Segment(recording, params.segmentation);
  learning::SegmentationParams rule = params.segmentation;
  rule.refine_boundaries = false;
  const learning::Segmentation literal = learning::Segment(recording, rule);
  return {{"title", "Figure 6: Algorithm 1 on the normalised squared speed of one demonstration"},
          {"threshold", params.segmentation.threshold},
          {"speed", Vec(s.speed)}, {"timeline_s", Vec(s.timeline_s)},
          {"local_minima", s.local_minima}, {"eliminated_minima", s.eliminated_minima},
          {"minima", s.minima}, {"intersections", s.intersections},
          {"first_intersection_deleted", s.first_intersection_deleted}, {"chosen", s.chosen},
          {"segmented", s.ok}, {"problem", s.problem},
          {"phases", s.ok ? Spans(s.phases) : json::array()},
          {"paper_rule_phases", literal.ok ? Spans(literal.phases) : json::array()},
          {"refined_boundaries", s.refined}, {"truth_boundaries", truth_boundaries},
          {"preprocessed", Rows(pre.x)}};
}

json Figure11Json(const learning::Trajectory& recording, const learning::SkillLearningParams& params,
                  const std::vector<double>& truth_boundaries) {
  const learning::Trajectory pre = learning::Preprocess(recording, params.preprocess);
  const learning::Segmentation s = learning::Segment(recording, params.segmentation);
  const learning::ZcvSegmentation z = learning::SegmentZcv(recording, params.segmentation);
  return {{"title", "Figure 11: ZCV against Algorithm 1 on one demonstration"},
          {"threshold", params.segmentation.threshold}, {"speed", Vec(z.speed)},
          {"rising_edges", z.rising_edges}, {"falling_edges", z.falling_edges},
          {"zcv_ok", z.ok}, {"zcv_phases", z.ok ? Spans(z.phases) : json::array()},
          {"ours_phases", s.ok ? Spans(s.phases) : json::array()}, {"truth_boundaries", truth_boundaries},
          {"preprocessed", Rows(pre.x)}};
}

json Figure7Json(const std::vector<learning::Trajectory>& used, const learning::SkillModel& skill) {
  if (used.size() != skill.segmentations.size()) {
    throw std::invalid_argument("Figure 7: " + std::to_string(used.size()) + " demonstrations for " +
                                std::to_string(skill.segmentations.size()) + " segmentations of the skill");
  }
  json phases = json::array();
  for (learning::Phase phase : learning::kPhases) {
    const learning::Primitive& p = skill.primitive(phase);
    const double reference_end = p.gmr.t(p.gmr.t.size() - 1);
    json demos = json::array();  // each demonstration's phase, time scaled onto the reference's span
    for (std::size_t i = 0; i < used.size(); ++i) {
      const learning::Trajectory prep = learning::Preprocess(used[i], skill.params.preprocess);
      const learning::Trajectory ph = learning::ExtractPhase(prep, skill.segmentations[i].phases[static_cast<int>(phase)]);
      const double span = std::max(1e-9, ph.t(ph.size() - 1) - ph.t(0));
      const Eigen::VectorXd t = (ph.t.array() - ph.t(0)) * (reference_end / span);
      demos.push_back({{"t", Vec(t)}, {"x", Rows(ph.x)}});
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
    phases.push_back({{"phase", learning::PhaseName(phase)}, {"demonstrations", demos}, {"gmm", components},
                      {"k", p.gmm().size()}, {"gmr_t", Vec(p.gmr.t)}, {"gmr_mean", Rows(p.gmr.mean)}, {"gmr_sd", sd},
                      {"dmp", Rows(rollout)}, {"basis_functions", p.dmp.basis_count()}});
  }
  return {{"title", "Figure 7: per phase and axis, the demonstrations, the GMM (1-sd ellipses), the GMR mean with a "
                    "2-sd band and the DMP reproduction"},
          {"phases", phases}};
}

void WriteFigureJson(const json& j, const fs::path& dir, const std::string& name) {
  std::ofstream f(dir / name);
  f << j.dump() << "\n";
  f.close();
  if (!f) throw std::runtime_error((dir / name).string() + ": cannot write");
}

void WriteSkillFigures(const std::vector<learning::Trajectory>& used, const learning::SkillModel& skill,
                       const std::vector<double>& truth_boundaries, bool with_zcv, const fs::path& dir) {
  if (used.empty()) throw std::invalid_argument("the skill's figures need at least one demonstration");
  WriteFigureJson(Figure5Json(used.front(), skill.params.preprocess), dir, "fig5.json");
  WriteFigureJson(Figure6Json(used.front(), skill.params, truth_boundaries), dir, "fig6.json");
  if (with_zcv) WriteFigureJson(Figure11Json(used.front(), skill.params, truth_boundaries), dir, "fig11.json");
  WriteFigureJson(Figure7Json(used, skill), dir, "fig7.json");
}

json Figure8Json(const learning::TaskModel& task, const fs::path& dir, const std::string& keyframe) {
  json ops = json::array();
  for (const auto& op : task.operations) {
    json o = {{"operation", op.operation}};
    for (const auto& [name, patch] : {std::make_pair("pre_pick", &op.pre_pick), std::make_pair("peg_in_hole", &op.peg_in_hole)}) {
      const std::string file = "obs_" + std::to_string(op.operation) + "_" + name + ".png";
      const std::string mask = "obs_" + std::to_string(op.operation) + "_" + name + "_mask.png";
      if (!media::WriteImage((dir / file).string(), patch->image) || !media::WriteImage((dir / mask).string(), patch->mask)) {
        throw std::runtime_error((dir / file).string() + ": cannot write the observation");
      }
      o[name] = {{"image", file}, {"mask", mask}, {"centre", {patch->centre.x, patch->centre.y}},
                 {"origin", {patch->origin.x, patch->origin.y}}, {"keyframe", patch->keyframe}};
    }
    ops.push_back(o);
  }
  return {{"title", "Figure 8: the learned observations (pre-pick " + std::to_string(task.params.pick_frame_px) + " x " +
                        std::to_string(task.params.pick_frame_px) + ", peg-in-hole " +
                        std::to_string(task.params.place_frame_px) + " x " + std::to_string(task.params.place_frame_px) +
                        ") with their feature masks"},
          {"keyframe", keyframe}, {"operations", ops}};
}

fs::path DefaultFiguresScript() {
  const fs::path bin = DefaultBinDir();
  const fs::path candidates[] = {bin / "python/skill_server/figures.py",
                                 bin / "lib/python3/dist-packages/skill_server/figures.py",
                                 fs::path(SKILL_SOURCE_DIR) / "client/python/skill_server/figures.py"};
  for (const fs::path& c : candidates) {
    std::error_code ec;
    if (fs::is_regular_file(c, ec)) return c;
  }
  return {};
}

FigureDrawing DrawFigures(const std::string& python, const fs::path& script, const fs::path& data_dir,
                          const fs::path& out_dir, const fs::path& log, bool with_svg) {
  FigureDrawing d;
  std::error_code ec;
  if (script.empty() || !fs::is_regular_file(script, ec)) {
    d.message = "not drawn: the figures module (skill_server/figures.py) was not found" +
                (script.empty() ? std::string() : " at " + script.string());
    return d;
  }
  fs::remove(log, ec);
  int code = -1;
  try {
    code = RunToEnd({python, script.string(), "--data", fs::absolute(data_dir).string(), "--out",
                     fs::absolute(out_dir).string(), "--formats", with_svg ? "png,svg" : "png"},
                    log, log, std::chrono::seconds(300));
  } catch (const std::exception& e) {
    d.message = std::string("not drawn: ") + e.what();
    return d;
  }
  std::string text = ReadText(log);
  while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
  const std::size_t last_line = text.rfind('\n');
  const std::string tail = last_line == std::string::npos ? text : text.substr(last_line + 1);
  if (code == 0) {
    d.outcome = FigureDrawing::Outcome::kDrawn;
    d.message = "drawn";
  } else if (code == 3) {
    d.outcome = FigureDrawing::Outcome::kNoMatplotlib;
    d.message = "not drawn: " + python + " has no matplotlib (Debian: apt-get install python3-matplotlib)";
  } else if (code == 127) {
    d.message = "not drawn: " + python + " cannot be run (Debian: apt-get install python3 python3-matplotlib)";
  } else {
    d.message = "not drawn: " + python + " " + script.string() + " exited " + std::to_string(code) + ": " +
                tail.substr(0, 300) + " (the whole output: " + log.string() + ")";
  }
  return d;
}

}  // namespace skill::client
