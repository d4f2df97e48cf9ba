// skillctl-full: the whole of skillctl, the operator's command line. Offline commands work on files; online ones
// (online*.cc) talk to the skill server. Users run skillctl (front/main.cc), which runs the offline trajectory
// commands itself and hands every other command line to this program, unchanged.
#include <optional>

#include <CLI/CLI.hpp>

#include "cli/conventions.h"
#include "core/allocator_tuning.h"
#include "client/skillctl/commands.h"

int main(int argc, char** argv) {
  skill::learning::TuneAllocatorForVision();  // SIFT's pyramids stay on the heap between images
  CLI::App app{"skillctl: learn, inspect and generalise peg-in-hole skills"};
  skill::cli::Prepare(app, "skillctl");  // --version, global options after the command too
  app.require_subcommand(1);
  skill::skillctl::AddSimulateCommands(app);
  skill::skillctl::AddTrajectoryCommands(app);
  skill::skillctl::AddGoalsCommands(app);
  skill::skillctl::AddCalibrateCommands(app);
  skill::skillctl::AddReportCommand(app);
  skill::skillctl::AddOnlineCommands(app);
  return skill::skillctl::RunReportingErrors([&] { return skill::cli::Parse(app, argc, argv).value_or(0); });
}
