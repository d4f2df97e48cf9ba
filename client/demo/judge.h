// skill-demo's judge of one scene: the simulator's truth after the agent ran (peg i seated in hole i, the paper's
// Table 7), each subtask's trajectory measured against the skill's concatenated GMR reference (eq. 13, eq. 14)
// beside the quintic baseline (Tables 2-6), and the path the server planned (Figure 10). main.cc drives the
// processes and the scene; this part only reads what they left.
#pragma once

#include <nlohmann/json.hpp>

#include "learning/skill_learner.h"
#include "scara/sim/v1/scenario.pb.h"
#include "skill/v1/service.pb.h"
#include "vision/vsl.h"

namespace skill::demo {

struct JudgedScene {
  nlohmann::json subtasks;      ///< per operation: success, the agent's outcome, the measures, the reason if not
  nlohmann::json planned_path;  ///< every 5th point of the task's plan (0.02 s), for Figure 10
};

/// Judges a scene: `goals` as the server found them in the agent's picture, `after` the world once the agent
/// ended, `agent` its --json report (an empty object if none), the skill and the task's parameters it planned
/// with; `chain_operations` the task's chaining (operations 2-4 from P_final, beyond the paper).
JudgedScene JudgeScene(const v1::GeneralizedGoals& goals, const scara::sim::v1::WorldState& after,
                       const nlohmann::json& agent, const learning::SkillModel& skill,
                       const learning::GoalLearningParams& params, bool chain_operations);

}  // namespace skill::demo
