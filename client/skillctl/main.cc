// skillctl: the operator's command line. Offline commands work on files; online ones (online*.cc) talk to the
// skill server.
#include <cstdio>
#include <exception>

#include <CLI/CLI.hpp>

#include "learning/allocator_tuning.h"
#include "client/skillctl/commands.h"
#include "client/trajectory_io.h"
#include "learning/error.h"

int main(int argc, char** argv) {
  skill::learning::TuneAllocatorForVision();  // SIFT's pyramids stay on the heap between images
  CLI::App app{"skillctl: learn, inspect and generalise peg-in-hole skills"};
  app.require_subcommand(1);
  skill::skillctl::AddSimulateCommands(app);
  skill::skillctl::AddTrajectoryCommands(app);
  skill::skillctl::AddGoalsCommands(app);
  skill::skillctl::AddCalibrateCommands(app);
  skill::skillctl::AddReportCommand(app);
  skill::skillctl::AddOnlineCommands(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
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
