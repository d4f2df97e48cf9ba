// robot-agent's run: the options of the command line, what every round shares (the session with the skill
// server, the controller, the streamer), and the rounds themselves: the whole task first, then (after a fault
// --recover goes on after, or operations whose goals the capture did not show) the operations left, each
// round from a fresh capture (round.h).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "client/robot_agent/controller_client.h"
#include "client/robot_agent/motion_streamer.h"
#include "client/skill_client.h"

namespace skill::robot_agent {

/// Deadlines of the skill server's calls (PlanTask, GeneralizeGoals): planning a task decodes the scene image.
inline constexpr std::chrono::minutes kPlanDeadline{2};
/// The homes' height: above every peg and the base. A recovery lifts the tool straight up to it.
inline constexpr double kRecoveryClearZ_m = 0.15;

struct AgentOptions {
  client::ConnectionFlags server;
  std::string controller;
  std::string task, skill, calibration, cell;
  std::string elbow;  // "", "left", "right"
  double rate_hz = 0.0;
  double dt = 0.02;
  double gripper_dwell_s = 0.35;
  double ease_s = 0.3;
  double max_slowdown = 5.0;
  double limit_fraction = 1.0;
  /// Operations whose goals a capture did not find are tried again from this many fresh captures (each after
  /// the operations that could be planned ran) before they are given up.
  int recaptures = 1;
  bool reset = false;
  bool json = false;
  bool dry_run = false;
  std::string recover = "jams";  // "none", "jams", "faults"
  StreamerParams streaming;      // --lookahead, --reconnect-timeout; the rest named defaults
};

/// What every round of a run shares: the connections and the controller's rate.
struct AgentEnv {
  AgentEnv(client::Session& session, std::unique_ptr<sv1::Controller::StubInterface> controller,
           const AgentOptions& options);

  client::Session& session;
  std::unique_ptr<sv1::Controller::StubInterface> ctl;
  MotionStreamer streamer;
  std::string cell;
  double rate = 0.0;
};

/// Thrown when a signal came before any motion.
class Interrupted : public std::runtime_error {
 public:
  Interrupted() : std::runtime_error("interrupted") {}
};

/// The fault kinds `--recover` goes on after: "jams" a tracking fault (a peg stuck in a hole's mouth, the arm
/// unable to follow), "faults" every fault but an e-stop; "none" stops at the first.
bool Recoverable(const std::string& recover, sv1::FaultCode fault);

/// The whole run against the controller `controller` (its address: o.controller): checks the controller,
/// runs the rounds, prints the summary; returns the exit code (report.h). Throws client::InputError,
/// client::RpcError, PlanError, ControllerError or Interrupted for what stops it before an outcome.
int Run(const AgentOptions& o, client::Session& session, std::unique_ptr<sv1::Controller::StubInterface> controller);

}  // namespace skill::robot_agent
