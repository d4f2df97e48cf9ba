// skillctl's online commands: the global --server/--token options, the wrapper that runs a command against the
// skill server, and the registration of the command groups (online_library.cc, online_motion.cc).
#include "client/skillctl/online.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "client/skillctl/commands.h"
#include "client/trajectory_io.h"
#include "codec/skill_codec.h"

namespace skill::skillctl {
namespace online {
namespace {

constexpr const char* kFooter =
    "Online commands (demo, skill, task learn|list|show|export|import|pin|delete, calibration, goals generalize\n"
    "without --calibration, plan, generate, token, backup, report --skill|--task|--plan) call skill-server at\n"
    "--server HOST:PORT (or $SKILL_SERVER) with the bearer token of --token, --token-file (its first line) or\n"
    "$SKILL_TOKEN. These options go before or after the command: skillctl skill list --server 127.0.0.1:50051\n"
    "--token-file T.\n"
    "Every call has a deadline (60 s; 600 s for learning, uploads of images and backups; --deadline overrides);\n"
    "Ctrl-C cancels the call in flight.\n"
    "\n"
    "Exit status: 0 success; 1 a local input error (a bad file or value, no server given); 2 a usage error (an\n"
    "unknown command or option, a missing or malformed value: 'skillctl: error: ...' with a suggestion), or the\n"
    "server or the connection failed or refused the call, printed as 'skillctl: error: CODE: message' with the gRPC status\n"
    "code's name (e.g. NOT_FOUND, PERMISSION_DENIED, UNAUTHENTICATED, UNAVAILABLE); 3 goals generalize found\n"
    "some goal not reliably; 130 interrupted.";

}  // namespace

std::chrono::milliseconds Client::Deadline(std::chrono::milliseconds fallback) const {
  if (options_.deadline_s > 0.0) {
    return std::chrono::milliseconds(static_cast<std::int64_t>(std::ceil(1000.0 * options_.deadline_s)));
  }
  return fallback;
}

void RunOnline(const GlobalOptions& options, const Handler& handler) {
  const client::Connection connection = client::ResolveConnection(options.connection);
  int code = kExitOk;
  {
    client::Session session(connection);
    try {
      Client c(session, options);
      code = handler(c);
    } catch (const client::RpcError& e) {
      EndProgress();
      std::fflush(stdout);
      if (session.interrupted()) {
        std::fprintf(stderr, "skillctl: interrupted (%s)\n", client::FormatStatus(e.status()).c_str());
        code = kExitInterrupted;
      } else {
        std::fprintf(stderr, "skillctl: error: %s\n", e.what());
        const std::string next = client::NextStep(e.status(), connection);
        if (!next.empty()) std::fprintf(stderr, "skillctl: hint: %s\n", next.c_str());
        code = kExitServerError;
      }
    } catch (...) {
      EndProgress();  // main() prints the message on a clean line
      throw;
    }
  }
  std::fflush(stdout);
  throw ExitStatus{code};
}

std::function<void()> Online(std::shared_ptr<const GlobalOptions> options, Handler handler) {
  return [options = std::move(options), handler = std::move(handler)] { RunOnline(*options, handler); };
}

CLI::App* FindSubcommand(CLI::App& parent, const std::string& name) {
  const std::vector<CLI::App*> found =
      parent.get_subcommands([&name](CLI::App* s) { return s->get_name() == name; });
  return found.empty() ? nullptr : found.front();
}

bool ProgressShown() {
  static const bool terminal = isatty(fileno(stderr)) != 0;
  return terminal;
}

void ShowProgress(const std::string& line) {
  if (!ProgressShown()) return;
  // \r, the line, then clear to the end of the line (a shorter line must not leave the old one's tail).
  std::fprintf(stderr, "\r%s\033[K", line.c_str());
  std::fflush(stderr);
}

void EndProgress() {
  if (!ProgressShown()) return;
  std::fprintf(stderr, "\r\033[K");
  std::fflush(stderr);
}

void NormaliseJson(nlohmann::json& j) {
  if (j.is_object()) {
    // A Vector3: exactly the three numbers x, y, z.
    if (j.size() == 3 && j.contains("x") && j.contains("y") && j.contains("z") && j["x"].is_number() &&
        j["y"].is_number() && j["z"].is_number()) {
      j = nlohmann::json::array({j["x"], j["y"], j["z"]});
      return;
    }
    for (auto& [key, value] : j.items()) {
      if (key == "phase" && value.is_string()) {
        for (int p : {v1::PHASE_APPROACH_PICK, v1::PHASE_ARRIVE_PLACE, v1::PHASE_WITHDRAW}) {
          if (value.get<std::string>() == v1::Phase_Name(static_cast<v1::Phase>(p))) value = PhaseName(p);
        }
      } else {
        NormaliseJson(value);
      }
    }
  } else if (j.is_array()) {
    for (auto& value : j) NormaliseJson(value);
  }
}

void PrintJson(const google::protobuf::Message& message) {
  nlohmann::json j = nlohmann::json::parse(codec::ToJson(message));
  NormaliseJson(j);
  std::printf("%s\n", j.dump(2).c_str());
}

std::string ReadBytes(const std::string& path, const std::string& what) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw client::InputError(what + ": " + path + ": cannot open");
  std::ostringstream s;
  s << f.rdbuf();
  if (f.bad()) throw client::InputError(what + ": " + path + ": read error");
  return s.str();
}

const char* PhaseName(int phase) {
  switch (phase) {
    case v1::PHASE_APPROACH_PICK: return "approach-pick";
    case v1::PHASE_ARRIVE_PLACE: return "arrive-place";
    case v1::PHASE_WITHDRAW: return "withdraw";
    default: return "?";
  }
}

const char* OutcomeName(v1::Outcome outcome) {
  switch (outcome) {
    case v1::OUTCOME_SUCCEEDED: return "succeeded";
    case v1::OUTCOME_FAILED: return "failed";
    case v1::OUTCOME_ABORTED: return "aborted";
    case v1::OUTCOME_SKIPPED: return "skipped";
    default: return "unspecified";
  }
}

std::string Bytes(double bytes) {
  char buf[32];
  if (bytes < 1024.0) {
    std::snprintf(buf, sizeof buf, "%.0f B", bytes);
  } else if (bytes < 1024.0 * 1024.0) {
    std::snprintf(buf, sizeof buf, "%.1f KiB", bytes / 1024.0);
  } else {
    std::snprintf(buf, sizeof buf, "%.1f MiB", bytes / (1024.0 * 1024.0));
  }
  return buf;
}

}  // namespace online

void AddOnlineCommands(CLI::App& app) {
  auto options = std::make_shared<online::GlobalOptions>();
  const std::string group = "Skill server (online commands)";
  // Bound as they are parsed, so that `goals generalize` can choose its online form while the command line is
  // still being parsed.
  app.add_option("--server", options->connection.server,
                 "skill-server address HOST:PORT, or several replicas HOST:PORT,HOST:PORT,... (default: $SKILL_SERVER)")
      ->group(group)
      ->trigger_on_parse();
  app.add_option("--token", options->connection.token, "bearer token (default: $SKILL_TOKEN)")
      ->group(group)
      ->trigger_on_parse();
  app.add_option("--token-file", options->connection.token_file,
                 "file whose first line is the token (e.g. DATA_DIR/operator.token)")
      ->group(group)
      ->trigger_on_parse();
  app.add_option("--tls-ca", options->connection.tls_ca_file, "PEM CA of the server's certificate: use TLS")
      ->group(group)
      ->trigger_on_parse();
  app.add_option("--tls-cert", options->connection.tls_cert_file, "PEM client certificate, if the server asks")
      ->group(group)
      ->trigger_on_parse();
  app.add_option("--tls-key", options->connection.tls_key_file, "PEM key of --tls-cert")
      ->group(group)
      ->trigger_on_parse();
  app.add_option("--deadline", options->deadline_s, "seconds every call may take (default 60; 600 for long work)")
      ->group(group)
      ->check(CLI::Range(0.001, 1e7))
      ->trigger_on_parse();
  app.footer(online::kFooter);
  online::AddLibraryCommands(app, options);
  online::AddMotionCommands(app, options);
  online::AddReportOnline(app, options);
}

}  // namespace skill::skillctl
