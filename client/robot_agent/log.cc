#include "client/robot_agent/log.h"

#include <memory>

#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/stdout_sinks.h>

namespace skill::robot_agent {
namespace {

constexpr const char* kTextPattern = "%n: %v";  // "robot-agent: message"

std::shared_ptr<spdlog::logger> MakeLog() {
  auto log = std::make_shared<spdlog::logger>("robot-agent", std::make_shared<spdlog::sinks::stderr_sink_mt>());
  log->set_formatter(std::make_unique<spdlog::pattern_formatter>(kTextPattern));
  log->set_level(spdlog::level::info);
  log->flush_on(spdlog::level::trace);
  return log;
}

}  // namespace

spdlog::logger& Log() {
  static const std::shared_ptr<spdlog::logger> log = MakeLog();
  return *log;
}

void ConfigureLog(const cli::LogOptions& options) {
  spdlog::logger& log = Log();
  cli::ApplyLogOptions(log, options, "info");
  if (options.format != "json") log.set_formatter(std::make_unique<spdlog::pattern_formatter>(kTextPattern));
}

}  // namespace skill::robot_agent
