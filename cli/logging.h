// --log-level and --log-format for the long-running programs (skill-server, scara-sim, robot-agent), and the
// formatter of JSON log lines: one object per line {"time","level","logger","message"}, the message escaped.
#pragma once

#include <memory>
#include <string>

#include <CLI/CLI.hpp>
#include <spdlog/formatter.h>
#include <spdlog/logger.h>

namespace skill::cli {

struct LogOptions {
  std::string level;            ///< empty: the program's default (or its configuration file's)
  std::string format = "text";  ///< "text" or "json"
};

/// Adds --log-level (trace, debug, info, warn, error, critical, off) and --log-format (text, json) bound to `o`.
void AddLogOptions(CLI::App& app, LogOptions& o);

/// A formatter for `format` ("text": spdlog's default pattern; "json": one JSON object per line).
std::unique_ptr<spdlog::formatter> LogFormatter(const std::string& format);

/// Sets `log`'s formatter from o.format and its level from o.level, or `fallback_level` if that is empty.
void ApplyLogOptions(spdlog::logger& log, const LogOptions& o, const std::string& fallback_level = "info");

}  // namespace skill::cli
