// One round of robot-agent: capture the cell, have the skill server plan (the whole task, or only some of its
// operations from goals found in this capture), check each operation on the arm's branches before any motion,
// stream the ones that pass operation by operation, report the outcomes. And the recovery between rounds
// after a fault (let go, lift clear).
#pragma once

#include <string>
#include <vector>

#include "client/robot_agent/agent.h"
#include "client/robot_agent/report.h"

namespace skill::robot_agent {

/// What one round (capture, plan, check, stream, report) did.
struct RoundResult {
  RunSummary summary;  ///< its plan and its operations, in the task's numbering
  int code = kExitOk;  ///< the round's exit code
  bool dry_run = false;
  MotionEnd end = MotionEnd::kCompleted;
  sv1::FaultCode fault = sv1::FAULT_NONE;  ///< the controller's fault, when the motion ended in one
  learning::Elbow elbow = learning::Elbow::kLeft;
  std::vector<int> not_attempted;  ///< task operations the fault left unattempted
  std::vector<int> unfound;        ///< task operations skipped because this capture did not show their goals
};

/// Which operations a round plans: always from a new capture through PlanTask, the server finding the goals and
/// their yaws (one path for a first plan and a recovery, issue 16). `only` empty: every operation; otherwise
/// just these task operations (PlanTaskRequest.operations). `again` says why they are tried again ("after
/// recovery", ...), for the reason of an operation whose goals are still not found.
struct RoundScope {
  std::vector<int> only;
  std::string again;
};

RoundResult RunRound(const AgentOptions& o, AgentEnv& env, const RoundScope& scope);

/// After a fault: reset the controller, open the gripper where the arm stands (letting go of what it held) and
/// lift the tool straight up to kRecoveryClearZ_m, clear of the cell. Returns "" or why it could not.
std::string Recover(const AgentOptions& o, AgentEnv& env, learning::Elbow elbow, const std::string& motion);

}  // namespace skill::robot_agent
