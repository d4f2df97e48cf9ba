// robot-agent's one logger ("robot-agent", on stderr). Text lines read "robot-agent: message", as the agent
// printed them before it had levels; --log-level filters them and --log-format json writes one JSON object per
// line (cli/logging.h, the convention of skill-server and scara-sim).
#pragma once

#include <spdlog/logger.h>

#include "cli/logging.h"

namespace skill::robot_agent {

/// The agent's logger (created on first use, at level info, in the text format).
spdlog::logger& Log();

/// Applies --log-level and --log-format to Log().
void ConfigureLog(const cli::LogOptions& options);

}  // namespace skill::robot_agent
