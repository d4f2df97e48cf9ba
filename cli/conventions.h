// The command-line conventions every program of the project shares: `--version`, global flags accepted before or
// after a subcommand, and usage errors printed as "PROGRAM: error: ..." with a suggestion and exit status 2.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace skill::cli {

/// Exit status of a usage error (an unknown flag or command, a bad or missing value), as getopt-style tools use.
constexpr int kExitUsage = 2;

/// The project's version ("0.1.0"), from CMake's project().
const char* Version();

/// Sets the conventions on a root app; call before adding its subcommands (they inherit the fallthrough):
/// `--version` prints "PROGRAM VERSION", and options of the root app are accepted after a subcommand too.
void Prepare(CLI::App& app, const std::string& program);

/// Parses the command line. Returns std::nullopt when the program should go on, else the exit status after
/// printing: 0 for --help and --version, kExitUsage for a usage error ("PROGRAM: error: MESSAGE", a "did you
/// mean" when a close name exists, and where to find the usage). Exceptions other than CLI11's parse errors
/// (e.g. thrown by a subcommand's callback) pass through.
std::optional<int> Parse(CLI::App& app, int argc, char** argv);

/// The candidates closest to `word` by edit distance (at most 1, or a third of the word's length without its
/// dashes; a prefix of 3 or more characters counts as 1), best first.
std::vector<std::string> Closest(const std::string& word, const std::vector<std::string>& candidates);

}  // namespace skill::cli
