// skillctl's commands. Each Add* registers one command group on the app; the handlers throw
// client::InputError or learning::LearningError on bad input, which main() turns into one message and a
// non-zero exit.
#pragma once

#include <CLI/CLI.hpp>

namespace skill::skillctl {

/// `simulate demos`: the simulated human demonstrator.
void AddSimulateCommands(CLI::App& app);
/// `segment`, `split`, `learn`, `rollout`, `task`: the offline trajectory side of the paper.
void AddTrajectoryCommands(CLI::App& app);

}  // namespace skill::skillctl
