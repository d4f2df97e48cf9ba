#include "server/request_fields.h"

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <utility>

#include "learning/dmp.h"
#include "server/status.h"
#include "vision/image_codec.h"

namespace skill::server {

using grpc::StatusCode;

namespace {

// An estimated count for a message: a double cast to long long beyond its range (or NaN) is undefined behaviour
// (fuzz/fuzz_request_fields found an imported DMP needing 2.29e256 knots: tests/data/fuzz/request_fields_*).
std::string Count(double n) {
  if (n >= 0.0 && n < 9e18) return std::to_string(static_cast<long long>(n));
  char text[32];
  std::snprintf(text, sizeof text, "%.3g", n);
  return text;
}

}  // namespace

void CheckName(const std::string& name, const char* field, int max_length) {
  if (name.empty()) InvalidArgument(std::string(field) + ": empty");
  if (static_cast<int>(name.size()) > max_length) {
    InvalidArgument(std::string(field) + ": '" + name.substr(0, 32) + "...' is " + std::to_string(name.size()) +
                    " characters, the limit is " + std::to_string(max_length));
  }
  for (unsigned char c : name) {
    if (c < 0x20 || c > 0x7e) InvalidArgument(std::string(field) + ": '" + name + "' has a non-printable character");
  }
}

void RefuseOversizedImage(const std::vector<std::uint8_t>& data, const Limits& limits, const std::string& what) {
  int w = 0, h = 0;
  if (learning::PeekImageSize(data, &w, &h) && (w > limits.max_image_width || h > limits.max_image_height)) {
    Fail(StatusCode::RESOURCE_EXHAUSTED, what + ": declared size " + std::to_string(w) + "x" + std::to_string(h) +
                                             " over the limit of " + std::to_string(limits.max_image_width) + "x" +
                                             std::to_string(limits.max_image_height) + " (refused before decoding)");
  }
}

Eigen::Vector3d FromVector3(const v1::Vector3& v, const std::string& field) {
  const Eigen::Vector3d p(v.x(), v.y(), v.z());
  if (!p.allFinite()) {
    InvalidArgument(field + ": (" + std::to_string(v.x()) + ", " + std::to_string(v.y()) + ", " + std::to_string(v.z()) +
                    ") is not finite");
  }
  return p;
}

Eigen::Vector3d BoundedPoint(const v1::Vector3& v, const std::string& field, const Limits& limits) {
  const Eigen::Vector3d p = FromVector3(v, field);
  if (p.cwiseAbs().maxCoeff() > limits.max_coordinate_m) {
    InvalidArgument(field + ": (" + std::to_string(v.x()) + ", " + std::to_string(v.y()) + ", " + std::to_string(v.z()) +
                    ") m is beyond max_coordinate_m = " + std::to_string(limits.max_coordinate_m) + " m");
  }
  return p;
}

void CheckPoints(double points, const std::string& what, const Limits& limits) {
  if (!(points <= static_cast<double>(limits.max_points_per_request))) {
    Fail(StatusCode::RESOURCE_EXHAUSTED, what + ": about " + Count(points) +
                                             " points, over max_points_per_request = " +
                                             std::to_string(limits.max_points_per_request));
  }
}

void CheckLearningParameters(const v1::LearningParameters& p, const Limits& limits) {
  const auto over = [](const std::string& field, std::uint64_t value, const char* limit, std::int64_t max) {
    Fail(StatusCode::RESOURCE_EXHAUSTED, "parameters." + field + ": " + std::to_string(value) + ", over " + limit +
                                             " = " + std::to_string(max));
  };
  if (p.steps() > static_cast<std::uint32_t>(limits.max_learning_steps)) over("steps", p.steps(), "max_learning_steps", limits.max_learning_steps);
  for (const auto& [field, value] : {std::pair<const char*, std::uint32_t>{"preprocess_window", p.preprocess_window()},
                                     {"first_window", p.first_window()},
                                     {"second_window", p.second_window()},
                                     {"min_motion_steps", p.min_motion_steps()}}) {
    if (value > static_cast<std::uint32_t>(limits.max_learning_steps)) over(field, value, "max_learning_steps", limits.max_learning_steps);
  }
  if (p.k_min() > static_cast<std::uint32_t>(limits.max_learning_k)) over("k_min", p.k_min(), "max_learning_k", limits.max_learning_k);
  if (p.k_max() > static_cast<std::uint32_t>(limits.max_learning_k)) over("k_max", p.k_max(), "max_learning_k", limits.max_learning_k);
  if (p.em_max_iterations() > static_cast<std::uint32_t>(limits.max_em_iterations)) {
    over("em_max_iterations", p.em_max_iterations(), "max_em_iterations", limits.max_em_iterations);
  }
  if (p.fixed_basis_count() > static_cast<std::uint32_t>(learning::kMaxDmpBasisCount)) {
    over("fixed_basis_count", p.fixed_basis_count(), "the DMP basis limit", learning::kMaxDmpBasisCount);
  }
  if (p.dmp().max_basis_count() > static_cast<std::uint32_t>(learning::kMaxDmpBasisCount)) {
    over("dmp.max_basis_count", p.dmp().max_basis_count(), "the DMP basis limit", learning::kMaxDmpBasisCount);
  }
  if (p.dmp().basis_count() > static_cast<std::uint32_t>(learning::kMaxDmpBasisCount)) {
    over("dmp.basis_count", p.dmp().basis_count(), "the DMP basis limit", learning::kMaxDmpBasisCount);
  }
}

void CheckImportedDmps(const v1::Skill& skill, const Limits& limits) {
  for (int i = 0; i < skill.primitives_size(); ++i) {
    const v1::Dmp& d = skill.primitives(i).dmp();
    const std::string f = "json.primitives[" + std::to_string(i) + "].dmp";
    if (!(d.tau() <= limits.max_dmp_tau_s)) {  // NaN too (fuzz_request_fields)
      Fail(StatusCode::RESOURCE_EXHAUSTED, f + ".tau: " + std::to_string(d.tau()) + " s, over max_dmp_tau_s = " +
                                               std::to_string(limits.max_dmp_tau_s) + " s");
    }
    const double alpha_x = d.parameters().alpha_x();
    double finest = std::numeric_limits<double>::infinity();
    for (int k = 0; k < d.widths_size() && k < d.centers_size(); ++k) {
      if (d.widths(k) > 0.0 && d.centers(k) > 0.0 && alpha_x > 0.0) finest = std::min(finest, d.widths(k) / (alpha_x * d.centers(k)));
    }
    const double knots = d.parameters().knots_per_width() / finest;
    if (knots > static_cast<double>(limits.max_dmp_knots)) {
      Fail(StatusCode::RESOURCE_EXHAUSTED, f + ".widths: the narrowest basis (" + std::to_string(finest) +
                                               " of the phase) needs about " + Count(knots) +
                                               " integration knots, over max_dmp_knots = " +
                                               std::to_string(limits.max_dmp_knots));
    }
  }
}

cv::Mat DecodeRequestImage(const std::string& bytes, const Limits& limits, const learning::CameraCalibration& c) {
  if (bytes.empty()) InvalidArgument("image: empty");
  if (static_cast<std::int64_t>(bytes.size()) > limits.max_image_bytes) {
    Fail(StatusCode::RESOURCE_EXHAUSTED, "image: " + std::to_string(bytes.size()) + " bytes, over the limit of " +
                                             std::to_string(limits.max_image_bytes));
  }
  const std::vector<std::uint8_t> data(bytes.begin(), bytes.end());
  RefuseOversizedImage(data, limits, "image");
  int w = 0, h = 0;  // the calibration's size from the header, before decoding
  if (learning::PeekImageSize(data, &w, &h) && (w != c.width || h != c.height)) {
    InvalidArgument("image: " + std::to_string(w) + "x" + std::to_string(h) + " (from its header), the calibration's size is " +
                    std::to_string(c.width) + "x" + std::to_string(c.height));
  }
  cv::Mat image = learning::DecodeImage(data, "image", {limits.max_image_width, limits.max_image_height, limits.max_image_bytes});
  if (image.cols != c.width || image.rows != c.height) {
    InvalidArgument("image: " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                    ", the calibration's size is " + std::to_string(c.width) + "x" + std::to_string(c.height));
  }
  return image;
}

}  // namespace skill::server
