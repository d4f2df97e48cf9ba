// Child processes for the programs that run the whole product (the main job): start a program with its output
// in files, wait for a server's "listening on HOST:PORT" line, run a command to its end with a time limit, and
// stop them all (SIGTERM, then SIGKILL) however the parent ends: a child is asked to die with its parent
// (PR_SET_PDEATHSIG), so a Ctrl-C or a crash of the parent leaves nothing running.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <vector>

namespace skill::client {

class ChildProcess {
 public:
  /// Starts `argv` (argv[0] the program's path) with stdout to `stdout_file` and stderr to `stderr_file`
  /// (appended; empty: inherited). Throws std::runtime_error if it cannot be started.
  ChildProcess(std::vector<std::string> argv, const std::filesystem::path& stdout_file,
               const std::filesystem::path& stderr_file = {});
  /// Stop(): a child never outlives this object.
  ~ChildProcess();
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  /// Waits until the child's stdout says "listening on HOST:PORT" and returns HOST:PORT. Throws
  /// std::runtime_error if it exits first (naming `stderr_file` to read) or the time runs out.
  std::string WaitForListening(std::chrono::seconds timeout);

  /// Waits for the child to exit; its exit code (128 + signal if killed). Throws std::runtime_error, after
  /// killing it, if it runs longer than `timeout`.
  int Wait(std::chrono::seconds timeout);

  /// True, with its exit code in *code, once the child has exited; false while it runs.
  bool Poll(int* code) { return Reap(false, code); }

  /// SIGTERM, up to `grace` for it to exit, then SIGKILL. Returns its exit code, or -1 if it had already
  /// been reaped.
  int Stop(std::chrono::seconds grace = std::chrono::seconds(10));

  pid_t pid() const { return pid_; }
  const std::string& name() const { return name_; }

 private:
  bool Reap(bool block, int* code);

  std::string name_;
  std::filesystem::path stdout_file_;
  std::filesystem::path stderr_file_;
  pid_t pid_ = -1;
};

/// Runs `argv` to its end (stdout to `stdout_file`, stderr appended to `stderr_file`) and returns its exit
/// code. Throws std::runtime_error if it cannot start or exceeds `timeout`.
int RunToEnd(std::vector<std::string> argv, const std::filesystem::path& stdout_file,
             const std::filesystem::path& stderr_file, std::chrono::seconds timeout);

/// The build (or install) tree of the running program, which lives one folder below it (BIN/client/skill-demo,
/// BIN/bench/skill-paper): where the other programs are found. The working directory if /proc/self/exe cannot
/// be read.
std::filesystem::path DefaultBinDir();

}  // namespace skill::client
