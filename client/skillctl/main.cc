// skillctl: the operator's command line. Offline commands work on files; online ones (online*.cc) talk to the
// skill server.
#include <cstdio>
#include <exception>
#include <optional>

#include <CLI/CLI.hpp>

#include "cli/conventions.h"
#include "core/allocator_tuning.h"
#include "client/skillctl/commands.h"
#include "client/trajectory_io.h"
#include "core/error.h"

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
  try {
    if (const std::optional<int> code = skill::cli::Parse(app, argc, argv)) return *code;
  } catch (const skill::skillctl::ExitStatus& e) {
    std::fflush(stdout);
    return e.code;
  } catch (const skill::client::InputError& e) {
    std::fprintf(stderr, "skillctl: error: %s\n", e.what());
    return 1;
  } catch (const skill::learning::LearningError& e) {
    std::fprintf(stderr, "skillctl: error: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "skillctl: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
