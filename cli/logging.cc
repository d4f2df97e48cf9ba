#include "cli/logging.h"

#include <cstdio>

#include <spdlog/pattern_formatter.h>

namespace skill::cli {
namespace {

// %j: the message as the contents of a JSON string (quotes, backslashes and control characters escaped).
class JsonMessageFlag final : public spdlog::custom_flag_formatter {
 public:
  void format(const spdlog::details::log_msg& msg, const std::tm&, spdlog::memory_buf_t& dest) override {
    for (const char c : msg.payload) {
      switch (c) {
        case '"': dest.append(std::string_view("\\\"")); break;
        case '\\': dest.append(std::string_view("\\\\")); break;
        case '\n': dest.append(std::string_view("\\n")); break;
        case '\r': dest.append(std::string_view("\\r")); break;
        case '\t': dest.append(std::string_view("\\t")); break;
        default:
          if (static_cast<unsigned char>(c) < 0x20) {
            char buf[8];
            std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(static_cast<unsigned char>(c)));
            dest.append(std::string_view(buf));
          } else {
            dest.push_back(c);
          }
      }
    }
  }
  std::unique_ptr<custom_flag_formatter> clone() const override { return std::make_unique<JsonMessageFlag>(); }
};

}  // namespace

void AddLogOptions(CLI::App& app, LogOptions& o) {
  app.add_option("--log-level", o.level, "log level: trace, debug, info, warn, error, critical or off")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "critical", "off"}));
  app.add_option("--log-format", o.format, "log lines as 'text' or 'json' (one object per line)")
      ->check(CLI::IsMember({"text", "json"}))
      ->capture_default_str();
}

std::unique_ptr<spdlog::formatter> LogFormatter(const std::string& format) {
  if (format != "json") return std::make_unique<spdlog::pattern_formatter>();
  auto f = std::make_unique<spdlog::pattern_formatter>();
  f->add_flag<JsonMessageFlag>('j').set_pattern(
      R"({"time":"%Y-%m-%dT%H:%M:%S.%f%z","level":"%l","logger":"%n","message":"%j"})");
  return f;
}

void ApplyLogOptions(spdlog::logger& log, const LogOptions& o, const std::string& fallback_level) {
  log.set_formatter(LogFormatter(o.format));
  log.set_level(spdlog::level::from_str(o.level.empty() ? fallback_level : o.level));
}

}  // namespace skill::cli
