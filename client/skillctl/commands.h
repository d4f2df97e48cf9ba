// skillctl's commands. Each Add* registers one command group on the app; the handlers throw
// client::InputError or learning::LearningError on bad input, which main() turns into one message and a
// non-zero exit.
#pragma once

#include <functional>

#include <CLI/CLI.hpp>

namespace skill::skillctl {

/// Thrown by a handler that has already said what happened and wants main() to exit with `code`.
struct ExitStatus {
  int code;
};

/// Runs `body` (the parse of the command line and its command) as skillctl's mains do and returns the exit status:
/// body's own, an ExitStatus's code, or 1 after printing "skillctl: error: MESSAGE" for any other exception
/// (client::InputError, learning::LearningError, ...). exit.cc.
int RunReportingErrors(const std::function<int()>& body);

/// `simulate demos`: the simulated human demonstrator.
void AddSimulateCommands(CLI::App& app);
/// `simulate scenes`: the top camera's demonstration keyframes, video, six experiments and truth.
void AddSimulateScenesCommand(CLI::App& simulate);
/// `segment`, `split`, `learn`, `rollout`, `task`: the offline trajectory side of the paper (trajectory.cc; it calls
/// AddGenerationCommands for the last two).
void AddTrajectoryCommands(CLI::App& app);
/// `rollout`, `task`: trajectories generated from a learned skill file (generate.cc).
void AddGenerationCommands(CLI::App& app);
/// `goals learn`, `goals generalize`: goal configurations (paper 2.5, Algorithm 2).
void AddGoalsCommands(CLI::App& app);
/// `calibrate camera`, `calibrate hand-eye`: the cell calibration file from chessboard photos and robot poses.
void AddCalibrateCommands(CLI::App& app);
/// `report`: one self-contained HTML page of skill-paper's results (RESULTS.md, figures) (client/skillctl/report.cc).
void AddReportCommand(CLI::App& app);
/// The online commands against skill-server (client/skillctl/online*.cc): the root options --server, --token,
/// --token-file, and demo, skill, task learn|list|show|..., calibration, goals generalize (online form), plan,
/// generate, token, backup. Call after AddTrajectoryCommands and AddGoalsCommands: it joins their `task` and
/// `goals generalize`.
void AddOnlineCommands(CLI::App& app);

}  // namespace skill::skillctl
