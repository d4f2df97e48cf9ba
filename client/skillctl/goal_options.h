// The goal-learning parameters as command-line options, shared by `goals learn` (offline) and `task learn`
// (online).
#pragma once

#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "vision/vsl.h"

namespace skill::skillctl {

struct GoalParameterOptions {
  int pick_frame_px = learning::GoalLearningParams{}.pick_frame_px;
  int place_frame_px = learning::GoalLearningParams{}.place_frame_px;
  std::string pick_offset, peg_offset, initial, final_point;
  double pick_surface_m = learning::GoalLearningParams{}.pick_surface_m;
  double place_surface_m = learning::GoalLearningParams{}.place_surface_m;
  double base_surface_m = learning::GoalLearningParams{}.base_surface_m;
  double approach_clearance_m = learning::GoalLearningParams{}.approach_clearance_m;
  double change_threshold = learning::GoalLearningParams{}.change_threshold;
  bool chain_operations = learning::GoalLearningParams{}.chain_operations;
  std::vector<const CLI::Option*> options;  ///< the registered options, to tell whether any was given

  /// Registers --pick-frame, --place-frame, --pick-offset, --peg-offset, --initial, --final, --pick-surface,
  /// --place-surface, --base-surface, --chain-operations and --change-threshold on `command`.
  void Add(CLI::App* command);
  /// True if any of them was given on the command line.
  bool AnyGiven() const;
  /// The parameters, checked; throws client::InputError naming the option.
  learning::GoalLearningParams Params() const;
};

}  // namespace skill::skillctl
