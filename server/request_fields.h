// Checks of request fields against the server's limits (internal to the server): names, points, image sizes,
// learning parameters, imported DMPs. Each throws ServiceError (INVALID_ARGUMENT, or RESOURCE_EXHAUSTED for a
// limit) with a message naming the field and its value.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "server/config.h"
#include "skill/v1/service.pb.h"
#include "vision/camera.h"

namespace skill::server {

/// A name a client gives: not empty, at most `max_length` printable ASCII characters.
void CheckName(const std::string& name, const char* field, int max_length);

// A decompression bomb is refused from its header, before any pixel is decoded: RESOURCE_EXHAUSTED, like the
// byte limit (DecodeImage would refuse it too, but as a malformed image).
void RefuseOversizedImage(const std::vector<std::uint8_t>& data, const Limits& limits, const std::string& what);

/// A point a client gives: finite.
Eigen::Vector3d FromVector3(const v1::Vector3& v, const std::string& field);

// A point a client gives: finite, and within max_coordinate_m of the base on every axis.
Eigen::Vector3d BoundedPoint(const v1::Vector3& v, const std::string& field, const Limits& limits);

// Refuses a request whose answer would have more than max_points_per_request points, before any is made.
void CheckPoints(double points, const std::string& what, const Limits& limits);

// LearnSkill's parameters against the work limits, before any demonstration is read (the learner's own checks
// follow when they are decoded).
void CheckLearningParameters(const v1::LearningParameters& p, const Limits& limits);

// An imported skill's DMPs against the work their rollouts cost, before the skill is decoded: the phase's
// duration (points = tau / dt) and the integration knots, knots_per_width / min(width / (alpha_x centre))
// (learning/dmp.cc: a tiny width costs CPU as 1 / width).
void CheckImportedDmps(const v1::Skill& skill, const Limits& limits);

/// A request's image (GeneralizeGoals, PlanTask): within the byte and size limits, of the calibration's size.
cv::Mat DecodeRequestImage(const std::string& bytes, const Limits& limits, const learning::CameraCalibration& c);

}  // namespace skill::server
