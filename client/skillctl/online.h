// Shared pieces of skillctl's online commands (online*.cc): the global connection options, the wrapper that runs
// a command against the server and turns its failures into exit codes, and small output helpers.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <google/protobuf/message.h>

#include "client/skill_client.h"

namespace skill::skillctl::online {

/// Exit codes of the online commands (documented in skillctl --help).
constexpr int kExitOk = 0;
constexpr int kExitInputError = 1;   ///< a bad file or flag value; also what main() returns for InputError
constexpr int kExitServerError = 2;  ///< the server (or the connection to it) failed or refused the call
constexpr int kExitGoalsRejected = 3;  ///< goals generalize: some goal was not found reliably (as offline)
constexpr int kExitInterrupted = 130;  ///< SIGINT/SIGTERM cancelled the call in flight

/// Default deadlines: every call has one.
constexpr std::chrono::seconds kCallDeadline{60};
constexpr std::chrono::seconds kLongDeadline{600};  ///< learning, uploads of images and videos, backups

/// The root app's options that every online command uses.
struct GlobalOptions {
  client::ConnectionFlags connection;
  double deadline_s = 0.0;  ///< --deadline: overrides every default deadline when > 0
};

/// What an online command's handler works with: the session and the deadlines.
class Client {
 public:
  Client(client::Session& session, const GlobalOptions& options) : session_(session), options_(options) {}
  v1::SkillService::Stub& stub() { return session_.stub(); }
  /// A context for an ordinary call (60 s unless --deadline).
  std::shared_ptr<grpc::ClientContext> Call() { return session_.Context(Deadline(kCallDeadline)); }
  /// A context for long work: learning, big uploads, backups (600 s unless --deadline).
  std::shared_ptr<grpc::ClientContext> LongCall() { return session_.Context(Deadline(kLongDeadline)); }

 private:
  std::chrono::milliseconds Deadline(std::chrono::milliseconds fallback) const;
  client::Session& session_;
  const GlobalOptions& options_;
};

/// A command's work; returns the exit code (kExitOk unless the command defines another, e.g. goals rejected).
using Handler = std::function<int(Client&)>;

/// Connects, runs `handler` and ends the program: always throws ExitStatus, with the handler's code, or with
/// kExitServerError after printing "skillctl: error: CODE: message" for a failed call (kExitInterrupted if a signal
/// cancelled it). Ending here also keeps an offline command that shares a group's name (task) from running
/// after its online subcommand. client::InputError passes through to main() (exit 1).
[[noreturn]] void RunOnline(const GlobalOptions& options, const Handler& handler);

/// The callback form of RunOnline for CLI::App::callback.
std::function<void()> Online(std::shared_ptr<const GlobalOptions> options, Handler handler);

/// `demo`, `skill`, `task learn|list|show|export|import|delete`, `calibration`, `token`, `backup`.
void AddLibraryCommands(CLI::App& app, const std::shared_ptr<const GlobalOptions>& options);
/// `goals generalize` (online form), `plan`, `generate`.
void AddMotionCommands(CLI::App& app, const std::shared_ptr<const GlobalOptions>& options);

/// `report --skill|--task|--plan`: the online form of the offline `report --results` (online_report.cc), joined to
/// the `report` command that AddReportCommand made.
void AddReportOnline(CLI::App& app, const std::shared_ptr<const GlobalOptions>& options);

/// The subcommand `name` of `parent` if it exists, else nullptr.
CLI::App* FindSubcommand(CLI::App& parent, const std::string& name);

// ---- output helpers -----------------------------------------------------------------------------------------

/// True if stderr is a terminal: progress lines are shown only then.
bool ProgressShown();
/// Rewrites the progress line on stderr (terminal only).
void ShowProgress(const std::string& line);
/// Ends the progress line (terminal only).
void EndProgress();

/// Prints `message` as JSON in the one shape every printed --json of skillctl has (README, "JSON output"): the
/// field names of the .proto, defaults included (codec::ToJson), with every point (a Vector3) as [x, y, z] in
/// metres and every phase as approach-pick, arrive-place or withdraw; times are seconds, `t` from the start.
/// (Files for import, skill export and task export, stay protobuf JSON.)
void PrintJson(const google::protobuf::Message& message);

/// The rewrite PrintJson applies to protobuf JSON: {"x","y","z"} objects to [x, y, z], "PHASE_..." phases to
/// "approach-pick", "arrive-place", "withdraw".
void NormaliseJson(nlohmann::json& j);

/// The whole file as bytes; throws client::InputError naming `what` (the flag) and the file.
std::string ReadBytes(const std::string& path, const std::string& what);

/// "approach-pick", "arrive-place", "withdraw" (the offline commands' names), or "?".
const char* PhaseName(int phase);

/// "succeeded", "failed", "aborted", "skipped" or "unspecified".
const char* OutcomeName(v1::Outcome outcome);

/// A size in human units: "812 B", "3.4 MiB".
std::string Bytes(double bytes);

}  // namespace skill::skillctl::online
