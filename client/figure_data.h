// The data of the paper's figures as the JSON that client/python/skill_server/figures.py draws, built in one place
// for every program that exports it: skill-paper (from its simulated run) and `skillctl report` (from a skill or a
// task stored on the server), so that a figure means the same wherever it was made. And the one way to run the
// figures module: which Python, where the package is, what its exit status means.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "learning/skill_learner.h"
#include "core/trajectory.h"
#include "vision/vsl.h"

namespace skill::client {

/// Figure 5: one demonstration as recorded and after paper 2.1's preprocessing with `params`.
nlohmann::json Figure5Json(const learning::Trajectory& recording, const learning::PreprocessParams& params);

/// Figure 6: Algorithm 1 on one demonstration's normalised squared speed (its sets: local minima, eliminated
/// minima, intersections, chosen points; the phases after refinement and by the paper's rule), with `params` the
/// skill's. `truth_boundaries` (the four internal boundaries on the 100-step timeline) may be empty: unknown.
nlohmann::json Figure6Json(const learning::Trajectory& recording, const learning::SkillLearningParams& params,
                           const std::vector<double>& truth_boundaries);

/// Figure 11: the ZCV-like baseline against Algorithm 1 on one demonstration (truth as for Figure 6).
nlohmann::json Figure11Json(const learning::Trajectory& recording, const learning::SkillLearningParams& params,
                            const std::vector<double>& truth_boundaries);

/// Figure 7: per phase and axis, the demonstrations (each time-scaled onto the reference's span), the GMM
/// components, the GMR mean with its sd and the DMP reproduction (paper eq. 9-10 rolled out from the GMR's start
/// to its goal). `used[j]` is the recording that skill.segmentations[j] segmented (the used demonstrations, in
/// the order learning used them). Throws std::invalid_argument if the counts differ.
nlohmann::json Figure7Json(const std::vector<learning::Trajectory>& used, const learning::SkillModel& skill);

/// Writes fig5.json, fig6.json and fig7.json into `dir` (and fig11.json when `with_zcv`): Figures 5, 6 and 11 of
/// used.front(), Figure 7 of them all.
void WriteSkillFigures(const std::vector<learning::Trajectory>& used, const learning::SkillModel& skill,
                       const std::vector<double>& truth_boundaries, bool with_zcv, const std::filesystem::path& dir);

/// Figure 8: writes every operation's observations (obs_N_pre_pick.png, obs_N_peg_in_hole.png and their
/// _mask.png) into `dir` (through media/, never OpenCV's imgcodecs directly) and returns fig8.json's content.
/// `keyframe` names the demonstration's first keyframe written beside them ("" when there is none).
nlohmann::json Figure8Json(const learning::TaskModel& task, const std::filesystem::path& dir,
                           const std::string& keyframe);

/// Writes `j` as `dir`/`name` (one line); throws std::runtime_error naming the file if it cannot.
void WriteFigureJson(const nlohmann::json& j, const std::filesystem::path& dir, const std::string& name);

/// How the figures were drawn (figures.py's exit status: 0 drawn, 3 no matplotlib, else failed).
struct FigureDrawing {
  enum class Outcome { kDrawn, kNoMatplotlib, kFailed };
  Outcome outcome = Outcome::kFailed;
  std::string message;  ///< one line for a person: what happened and, when not drawn, what to do
};

/// Where figures.py is: in the build tree (BIN/python/skill_server, the python_stubs target), else the installed
/// package (PREFIX/lib/python3/dist-packages/skill_server), else the source tree this program was built from.
/// Empty if none exists.
std::filesystem::path DefaultFiguresScript();

/// Debian's interpreter, with python3-matplotlib (another python3 on PATH may lack it).
inline constexpr const char* kDefaultFiguresPython = "/usr/bin/python3";

/// Runs `python script --data data_dir --out out_dir` (figures.py, as a script: it needs nothing of the package
/// but matplotlib), its output in `log`; PNG and SVG, or PNG only unless `with_svg`. Never throws for a figure that
/// cannot be drawn: the outcome says why.
FigureDrawing DrawFigures(const std::string& python, const std::filesystem::path& script,
                          const std::filesystem::path& data_dir, const std::filesystem::path& out_dir,
                          const std::filesystem::path& log, bool with_svg = true);

}  // namespace skill::client
