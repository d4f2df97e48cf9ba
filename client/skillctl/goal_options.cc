#include "client/skillctl/goal_options.h"

#include "client/trajectory_io.h"
#include "core/error.h"

namespace skill::skillctl {

void GoalParameterOptions::Add(CLI::App* c) {
  options.push_back(c->add_option("--pick-frame", pick_frame_px, "pre-pick observation side, px")->capture_default_str());
  options.push_back(
      c->add_option("--place-frame", place_frame_px, "peg-in-hole observation side, px")->capture_default_str());
  options.push_back(c->add_option("--pick-offset", pick_offset, "D_pick X,Y,Z in m (default 0,0,0: the tool point at the top face)"));
  options.push_back(c->add_option("--peg-offset", peg_offset, "D_peg X,Y,Z in m (default 0,0,0)"));
  options.push_back(c->add_option("--initial", initial, "P_initial X,Y,Z in m (default 0.15,-0.30,0.15)"));
  options.push_back(c->add_option("--final", final_point, "P_final X,Y,Z in m (default 0.15,0.30,0.15)"));
  options.push_back(c->add_option("--pick-surface", pick_surface_m, "height of the objects' seen top above the table, m")
                        ->capture_default_str());
  options.push_back(
      c->add_option("--place-surface", place_surface_m, "height of a seated object's top above the table, m")
          ->capture_default_str());
  options.push_back(
      c->add_option("--base-surface", base_surface_m, "height of the peg-in-hole base's top above the table, m")
          ->capture_default_str());
  options.push_back(c->add_option("--approach-clearance", approach_clearance_m,
                                  "how far straight above each pick and place the gripper aligns before a vertical "
                                  "move onto it, m (0: the paper's phases exactly)")
                        ->capture_default_str());
  options.push_back(c->add_flag("--chain-operations", chain_operations,
                                "start each operation at P_final, where the previous one ended (beyond the paper; "
                                "default: paper Algorithm 2, every operation from P_initial with a transfer move "
                                "P_final -> P_initial between operations)"));
  options.push_back(
      c->add_option("--change-threshold", change_threshold,
                    "grey levels that count as a change (0: automatic, from each keyframe pair's noise)")->capture_default_str());
}

bool GoalParameterOptions::AnyGiven() const {
  for (const CLI::Option* o : options) {
    if (o->count() > 0) return true;
  }
  return false;
}

learning::GoalLearningParams GoalParameterOptions::Params() const {
  learning::GoalLearningParams p;
  p.pick_frame_px = pick_frame_px;
  p.place_frame_px = place_frame_px;
  if (!pick_offset.empty()) p.pick_offset = client::ParseVector3(pick_offset, "--pick-offset");
  if (!peg_offset.empty()) p.peg_offset = client::ParseVector3(peg_offset, "--peg-offset");
  if (!initial.empty()) p.initial_point = client::ParseVector3(initial, "--initial");
  if (!final_point.empty()) p.final_point = client::ParseVector3(final_point, "--final");
  p.pick_surface_m = pick_surface_m;
  p.place_surface_m = place_surface_m;
  p.base_surface_m = base_surface_m;
  p.approach_clearance_m = approach_clearance_m;
  p.chain_operations = chain_operations;
  p.change_threshold = change_threshold;
  try {
    p.CheckInvariants();
  } catch (const learning::LearningError& e) {
    throw client::InputError(std::string("goal parameters: ") + e.what());
  }
  return p;
}

}  // namespace skill::skillctl
