// robot-agent: the client beside the arm. Captures the scene with the controller's camera, has the skill server
// plan the task in it, checks the plan and turns it into joint setpoints (execution.h), streams them to the
// controller with flow control (motion_streamer.h, flow.h), resumes after a lost connection, stops on
// SIGINT/SIGTERM, and reports the outcome per operation to the skill server (report.h). The rounds are in
// agent.h and round.h; this file is the command line.
//
// Exit codes (report.h): 0 every executed operation succeeded; 1 bad input or a refused plan; 2 a usage error
// (cli/conventions.h), or a server or controller error; 3 some operation failed; 130 interrupted.
#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include <CLI/CLI.hpp>
#include <grpcpp/grpcpp.h>

#include "cli/conventions.h"
#include "cli/logging.h"
#include "client/robot_agent/agent.h"
#include "client/robot_agent/log.h"
#include "client/robot_agent/plan.h"
#include "client/robot_agent/report.h"
#include "client/skill_client.h"
#include "client/trajectory_io.h"

namespace skill::robot_agent {
namespace {

// Exit status for a failed skill-server call: the caller's mistake (1) or the server's or the network's (2).
int ExitCodeOf(const grpc::Status& status) {
  switch (status.error_code()) {
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::NOT_FOUND:
    case grpc::StatusCode::FAILED_PRECONDITION:
      return kExitInput;
    default:
      return kExitRpc;
  }
}

int RunWithSession(const AgentOptions& o) {
  const client::Connection connection = client::ResolveConnection(o.server);
  if (o.controller.find(':') == std::string::npos) {
    throw client::InputError("--controller: '" + o.controller + "' has no port, expected HOST:PORT");
  }
  // One session (skillctl's): a signal cancels the server call in flight and stops the motion in a controlled
  // way; a second one exits at once (the controller holds on the lost stream).
  client::Session session(connection);
  client::InterruptPolicy policy;
  policy.on_first = [](int signal_number) {
    Log().warn("{}: stopping (a second signal exits at once)", client::SignalName(signal_number));
  };
  policy.second_notice = "robot-agent: second signal: exiting at once (the controller holds on the lost stream)\n";
  policy.second_exit_code = kExitInterrupted;
  session.SetInterruptPolicy(std::move(policy));
  try {
    return Run(o, session, scara::v1::Controller::NewStub(
                               grpc::CreateChannel(o.controller, grpc::InsecureChannelCredentials())));
  } catch (const client::RpcError& e) {
    if (session.interrupted() && e.status().error_code() == grpc::StatusCode::CANCELLED) throw Interrupted();
    Log().error("skill server: {}", e.what());
    const std::string next = client::NextStep(e.status(), connection);
    if (!next.empty()) Log().error("hint: {}", next);
    return ExitCodeOf(e.status());
  }
}

}  // namespace
}  // namespace skill::robot_agent

int main(int argc, char** argv) {
  using namespace skill::robot_agent;
  AgentOptions o;
  skill::cli::LogOptions log_options;
  CLI::App app{"robot-agent: capture the cell, plan the task on the skill server, check it, stream it to the "
               "SCARA controller, report the outcome"};
  skill::cli::Prepare(app, "robot-agent");
  app.add_option("--server", o.server.server,
                 "skill server HOST:PORT, or several replicas HOST:PORT,HOST:PORT,... (default: $SKILL_SERVER)");
  app.add_option("--token", o.server.token, "bearer token (default: $SKILL_TOKEN)");
  app.add_option("--token-file", o.server.token_file, "file whose first line is the bearer token");
  app.add_option("--controller", o.controller, "the arm's controller HOST:PORT (scara.v1.Controller)")->required();
  app.add_option("--task", o.task, "the task to execute")->required();
  app.add_option("--skill", o.skill, "the skill that moves between the goals")->required();
  app.add_option("--calibration", o.calibration, "the stored camera calibration (default: \"default\")");
  app.add_option("--cell", o.cell, "this cell's name in the execution report (default: the host name)");
  app.add_option("--elbow", o.elbow, "elbow branch (default: the one the arm is on)")
      ->check(CLI::IsMember({"left", "right"}));
  app.add_option("--rate", o.rate_hz, "setpoint rate, Hz (default: the controller's)");
  app.add_option("--gripper-dwell", o.gripper_dwell_s, "wait at each gripper event, s")->capture_default_str();
  app.add_option("--ease", o.ease_s, "re-time each stretch between gripper events to start and end at rest over "
                                     "this much of its plan time, s (0: off)")->capture_default_str();
  app.add_option("--lookahead", o.streaming.lookahead_s, "motion kept buffered ahead in the controller, s")
      ->capture_default_str();
  app.add_option("--reconnect-timeout", o.streaming.reconnect_timeout_s,
                 "give up resuming after a lost connection after, s")
      ->capture_default_str();
  app.add_option("--max-slowdown", o.max_slowdown, "refuse a plan needing more slow-down than this")
      ->capture_default_str();
  app.add_option("--limit-fraction", o.limit_fraction,
                 "keep joint speeds and accelerations within this fraction of the limits (slowing the plan down "
                 "where needed), in (0, 1]")
      ->capture_default_str()
      ->check(CLI::Range(0.01, 1.0));
  app.add_option("--dt", o.dt, "plan resolution, s")->capture_default_str();
  app.add_option("--recaptures", o.recaptures,
                 "capture the cell again this many times for operations whose goals a capture did not show (each "
                 "time after the operations that could be planned ran), before giving them up")
      ->capture_default_str()
      ->check(CLI::Range(0, 10));
  app.add_flag("--reset", o.reset, "reset a controller found in HOLD, FAULT or ESTOP before starting");
  app.add_flag("--json", o.json, "print the outcome as JSON");
  app.add_flag("--dry-run", o.dry_run, "capture, plan and check; print what would be streamed; no motion");
  app.add_option("--recover", o.recover, "after a fault: 'jams' (a tracking fault: a peg stuck in a hole's mouth), "
                                         "'faults' (any but an e-stop) or 'none': reset, let go, lift straight up "
                                         "and go on with the operations not yet attempted, from a new capture")
      ->check(CLI::IsMember({"none", "jams", "faults"}))
      ->capture_default_str();
  skill::cli::AddLogOptions(app, log_options);
  if (const std::optional<int> code = skill::cli::Parse(app, argc, argv)) return *code;
  ConfigureLog(log_options);
  try {
    return RunWithSession(o);
  } catch (const Interrupted&) {
    Log().warn("interrupted before any motion");
    return kExitInterrupted;
  } catch (const skill::client::InputError& e) {
    Log().error("error: {}", e.what());
    return kExitInput;
  } catch (const PlanError& e) {
    Log().error("error: {}", e.what());
    return kExitInput;
  } catch (const ControllerError& e) {
    Log().error("{}", e.what());
    return kExitRpc;
  } catch (const std::exception& e) {
    Log().error("error: {}", e.what());
    return kExitRpc;
  }
}
