// skill-demo's judge (see judge.h).
#include "client/demo/judge.h"

#include <cstdio>
#include <string>

#include "core/angles.h"
#include "learning/evaluation.h"

namespace skill::demo {

JudgedScene JudgeScene(const v1::GeneralizedGoals& goals, const scara::sim::v1::WorldState& after,
                       const nlohmann::json& agent, const learning::SkillModel& skill,
                       const learning::GoalLearningParams& params, bool chain_operations) {
  // The truth: peg i seated in hole i (the task's order: blue, orange, green, red).
  nlohmann::json subtasks = nlohmann::json::array();
  // Paper Algorithm 2 line 12: every operation from P_initial; chained, operations 2-4 from P_final.
  Eigen::Vector3d current = params.initial_point;
  learning::TaskPoints planned_points;  // what the server planned, for Figure 10
  planned_points.initial = params.initial_point;
  planned_points.final_point = params.final_point;
  planned_points.approach_clearance_m = params.approach_clearance_m;
  planned_points.chain_operations = chain_operations;
  for (int i = 0; i < goals.operations_size(); ++i) {
    const v1::OperationGoals& g = goals.operations(i);
    bool seated = false;
    for (const scara::sim::v1::PegTruth& peg : after.pegs()) {
      if (static_cast<int>(peg.peg()) == i) seated = peg.in_hole() == i;
    }
    nlohmann::json sub = {{"operation", i + 1}, {"success", seated}};
    std::string reason;
    if (agent.contains("operations")) {
      for (const auto& op : agent["operations"]) {
        if (op.value("operation", 0) == i + 1) {
          sub["agent_outcome"] = op.value("outcome", "");
          reason = op.value("reason", "");
        }
      }
    }
    if (!g.pick().found() || !g.place().found()) {
      reason = "match rejected: " + (g.pick().found() ? g.place().rejection() : g.pick().rejection());
      sub["similarity"] = nullptr;
      sub["smoothness"] = nullptr;
    } else {
      const Eigen::Vector3d pick(g.pick().point().x(), g.pick().point().y(), g.pick().point().z());
      const Eigen::Vector3d place(g.place().point().x(), g.place().point().y(), g.place().point().z());
      // The phases the plan rolled out: between the points straight above the pick and the place (the
      // vertical moves onto them are beyond the paper and not measured), concatenated as Tables 2-5 define.
      const Eigen::Vector3d up(0.0, 0.0, params.approach_clearance_m);
      const learning::SubtaskEvaluation e =
          learning::EvaluateSubtask(skill, current, pick + up, place + up, params.final_point);
      sub["pick"] = {pick.x(), pick.y(), pick.z()};
      sub["place"] = {place.x(), place.y(), place.z()};
      sub["from"] = {current.x(), current.y(), current.z()};
      sub["similarity"] = e.normalised_similarity();
      sub["similarity_raw"] = e.similarity;
      sub["quintic_similarity"] = e.normalised_quintic_similarity();
      sub["quintic_similarity_raw"] = e.quintic_similarity;
      sub["smoothness"] = e.smoothness;
      sub["quintic_smoothness"] = e.quintic_smoothness;
      sub["reference_smoothness"] = e.reference_smoothness;
      sub["reference_phase_smoothness"] = e.reference_phase_smoothness;
      sub["displacement_m"] = e.displacement_m;
      sub["steps"] = e.steps;
      nlohmann::json phase_similarity = nlohmann::json::array(), phase_quintic = nlohmann::json::array();
      for (int k = 0; k < 3; ++k) {
        phase_similarity.push_back(learning::NormalisedSimilarity(e.phase_similarity[k]));
        phase_quintic.push_back(learning::NormalisedSimilarity(e.phase_quintic_similarity[k]));
      }
      sub["phase_similarity"] = phase_similarity;  // normalised, per phase against its own reference
      sub["phase_quintic_similarity"] = phase_quintic;
      sub["leg_m"] = e.leg_m;
      sub["demonstrated_leg_m"] = e.demonstrated_leg_m;
      planned_points.operations.emplace_back(pick, place);
      if (chain_operations) current = params.final_point;
    }
    if (!seated && reason.empty()) {
      reason = "not seated";
      for (const scara::sim::v1::PegTruth& peg : after.pegs()) {
        if (static_cast<int>(peg.peg()) == i) {
          char b[160];
          std::snprintf(b, sizeof b, "jammed or dropped: peg top at (%.4f, %.4f, %.4f), tilted %.1f deg%s", peg.x(),
                        peg.y(), peg.z(), peg.tilt_rad() * 180.0 / core::kPi,
                        peg.held() ? ", still held" : "");
          reason = b;
        }
      }
    }
    // The arm stopped because Z could not follow: the peg stuck on its way into the hole.
    if (!seated && reason.rfind("FAULT_TRACKING: ", 0) == 0 && reason.find(": Z measured") != std::string::npos) {
      reason = "jammed (" + reason + ")";
    }
    if (!seated && reason.rfind("jammed (", 0) == 0) {  // where the peg ended, for the report
      for (const scara::sim::v1::PegTruth& peg : after.pegs()) {
        if (static_cast<int>(peg.peg()) != i) continue;
        char b[200];
        std::snprintf(b, sizeof b, "; peg top at (%.4f, %.4f, %.4f), tilted %.1f deg%s", peg.x(), peg.y(), peg.z(),
                      peg.tilt_rad() * 180.0 / core::kPi, peg.held() ? ", still held" : "");
        reason += b;
      }
    }
    if (!reason.empty()) sub["reason"] = reason;
    subtasks.push_back(sub);
  }
  nlohmann::json planned = nlohmann::json::array();
  if (!planned_points.operations.empty()) {
    const learning::TaskTrajectory task = learning::GenerateTask(skill, planned_points, 0.02);
    for (Eigen::Index r = 0; r < task.trajectory.size(); r += 5) {
      planned.push_back({task.trajectory.x(r, 0), task.trajectory.x(r, 1), task.trajectory.x(r, 2)});
    }
  }
  return {subtasks, planned};
}

}  // namespace skill::demo
