// Conversion between learned goal configurations (vision/vsl.h, vision/goal_generalisation.h) and the
// skill.v1 Task and GeneralizedGoals messages. Observation patches travel as PNG with the feature mask in the
// alpha channel.
#pragma once

#include <string>
#include <vector>

#include "vision/camera.h"
#include "vision/goal_generalisation.h"
#include "vision/vsl.h"
#include "skill/v1/skill.pb.h"

namespace skill::codec {

/// The learned task as its message (PNG-encoded observations).
v1::Task EncodeTask(const learning::TaskModel& model, const std::string& name);

/// The message as a task ready to generalise, checked with TaskModel::CheckInvariants. Throws
/// learning::LearningError naming the field at fault (an undecodable PNG, a missing alpha channel, a centre
/// outside its patch, a missing parameter).
learning::TaskModel DecodeTask(const v1::Task& message);

/// The goal-learning parameters as a message and back (DecodeGoalParameters checks them).
v1::GoalParameters EncodeGoalParameters(const learning::GoalLearningParams& p);
learning::GoalLearningParams DecodeGoalParameters(const v1::GoalParameters& m);

/// The camera calibration as its message, and back (checked with CameraCalibration::CheckInvariants; throws
/// learning::LearningError naming the field, e.g. "camera_matrix: 2 x 3 matrix, expected 3 x 3").
v1::Calibration EncodeCalibration(const learning::CameraCalibration& c, const std::string& name);
learning::CameraCalibration DecodeCalibration(const v1::Calibration& m);

/// Generalised goals as their message.
v1::GeneralizedGoals EncodeGoals(const std::vector<learning::OperationGoals>& goals);

}  // namespace skill::codec
