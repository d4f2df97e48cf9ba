// INTERNAL to skillctl's online library commands (online_demos.cc: demo; online_library.cc: skill; online_tasks.cc:
// task, calibration; online_admin.cc: token, backup, execution): the option shapes and output pieces they share.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

#include <CLI/CLI.hpp>

#include "client/skillctl/online.h"

namespace skill::skillctl::online {

using Clock = std::chrono::steady_clock;
using Options = std::shared_ptr<const GlobalOptions>;

inline double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

inline std::string Or(const std::string& s, const char* fallback) { return s.empty() ? fallback : s; }

/// A group that may also be an offline command with required options of its own (`task SKILL.json --initial ...`):
/// its required options become optional when one of our subcommands is given, and stay required otherwise. The
/// online subcommands end the program (RunOnline throws ExitStatus) before the offline callback would run.
CLI::App* Group(CLI::App& app, const std::string& name, const std::string& description);

struct NameVersionOptions {
  std::string name;
  std::uint32_t version = 0;
  bool json = false;
  std::string out;
};

struct ImportOptions {
  std::string file;
  std::string rename;
  bool json = false;
};

struct PinOptions {
  std::string name;
  std::uint32_t version = 0;
  bool json = false;
};

/// Writes an export to the file `out`, or to stdout when it is empty.
void WriteExport(const std::string& json, const std::string& out, const std::string& what);

/// "skill NAME: unpinned, ..." or "... version V pinned (latest L)".
void PrintPinned(const char* what, const std::string& name, std::uint32_t pinned, std::uint32_t latest);

/// `demo upload|list|show|delete` (online_demos.cc).
void AddDemoCommands(CLI::App& app, const Options& g);
/// `task learn|list|show|export|import|pin|delete`, `calibration put|get|list` (online_tasks.cc).
void AddTaskCommands(CLI::App& app, const Options& g);
/// `token create|list|revoke`, `backup`, `execution list|show` (online_admin.cc).
void AddAdminCommands(CLI::App& app, const Options& g);

}  // namespace skill::skillctl::online
