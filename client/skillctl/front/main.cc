// skillctl, the program users run. The offline trajectory commands (segment, split, learn, rollout, task) run here,
// in a program that loads neither gRPC nor OpenCV, so they start in a few milliseconds; every other command line
// (online and image commands, help pages below the root, usage errors, --frame camera) is handed to
// skillctl-full by exec with the same arguments (handover.h), which prints exactly what it would print run
// directly. `skillctl --help` prints skillctl-full's root help, captured when it was built (root_help.cmake).
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>

#include <CLI/CLI.hpp>

#include "cli/conventions.h"
#include "client/skillctl/commands.h"
#include "client/skillctl/front/handover.h"
#include "client/skillctl/front/root_help.inc"  // kRootHelp

namespace {

// After a complete parse, before the command runs: does this command line need skillctl-full after all?
bool NeedsFull(CLI::App& app) {
  for (CLI::App* command : app.get_subcommands()) {
    // --frame camera --calibration FILE: calibration files are OpenCV YAML.
    if (const CLI::Option* o = command->get_option_no_throw("--calibration"); o != nullptr && o->count() > 0) return true;
    // skillctl-full's `task` also has the online `task learn|list|show|...`: this program runs `task` only for an
    // existing SKILL.json (anything else, skillctl-full reads as it always has, error included).
    if (command->get_name() == "task") {
      const CLI::Option* skill = command->get_option_no_throw("skill");
      std::error_code ec;
      if (skill == nullptr || !std::filesystem::is_regular_file(skill->as<std::string>(), ec)) return true;
    }
  }
  return false;
}

}  // namespace

int main(int argc, char** argv) {
  using skill::skillctl::front::HandOver;
  if (argc == 2 && (std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0)) {
    std::fwrite(kRootHelp, 1, sizeof kRootHelp - 1, stdout);
    return 0;
  }
  CLI::App app{"skillctl: learn, inspect and generalise peg-in-hole skills"};
  skill::cli::Prepare(app, "skillctl");  // --version as skillctl-full has it
  app.require_subcommand(1);
  skill::skillctl::AddTrajectoryCommands(app);
  bool complete = false;
  app.parse_complete_callback([&] {
    complete = true;
    if (NeedsFull(app)) HandOver(argv);
  });
  return skill::skillctl::RunReportingErrors([&] {
    try {
      app.parse(argc, argv);
    } catch (const CLI::CallForVersion& e) {
      return app.exit(e);
    } catch (const CLI::ParseError&) {
      // Anything this program does not parse to the end (another command, a help page, a usage error, a global
      // option of the online commands) is skillctl-full's to answer. Once the command ran, it is its own error.
      if (!complete) HandOver(argv);
      throw;
    }
    return 0;
  });
}
