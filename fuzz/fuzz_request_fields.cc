// Fuzzes the server's request-field validators (server/request_fields.h), the checks every call runs on what a
// client sends before any work: names, points, LearningParameters, an imported skill's DMPs, request images. The
// first byte picks the validator, the rest is the field (a binary protobuf message, a name, image bytes). Each
// validator either accepts or throws what the server answers INVALID_ARGUMENT / RESOURCE_EXHAUSTED (ServiceError,
// or a domain error of that kind); anything else (another status, a crash) is a finding, and so is an accepted value that breaks the limit it checks.
#include <cmath>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include "server/config.h"
#include "server/request_fields.h"
#include "server/status.h"
#include "skill/v1/service.pb.h"
#include "vision/camera.h"

namespace {

using skill::server::Limits;

// Small limits, so the fuzzer reaches the refusals with short inputs.
Limits FuzzLimits() {
  Limits l;
  l.max_image_width = 256;
  l.max_image_height = 256;
  l.max_image_bytes = 1 << 20;
  l.max_name_length = 16;
  return l;
}

void Check(int which, const std::string& field, const Limits& limits) {
  switch (which) {
    case 0:
      skill::server::CheckName(field, "name", limits.max_name_length);
      if (field.empty() || static_cast<int>(field.size()) > limits.max_name_length) std::abort();
      for (unsigned char c : field) {
        if (c < 0x20 || c > 0x7e) std::abort();  // an accepted name never carries a control or escape byte
      }
      return;
    case 1: {
      skill::v1::Vector3 v;
      if (!v.ParseFromString(field)) return;
      const Eigen::Vector3d p = skill::server::BoundedPoint(v, "goal", limits);
      if (!p.allFinite() || p.cwiseAbs().maxCoeff() > limits.max_coordinate_m) std::abort();
      return;
    }
    case 2: {
      skill::v1::LearningParameters p;
      if (!p.ParseFromString(field)) return;
      skill::server::CheckLearningParameters(p, limits);
      if (p.steps() > static_cast<std::uint32_t>(limits.max_learning_steps) ||
          p.k_max() > static_cast<std::uint32_t>(limits.max_learning_k) ||
          p.em_max_iterations() > static_cast<std::uint32_t>(limits.max_em_iterations)) {
        std::abort();
      }
      return;
    }
    case 3: {
      skill::v1::Skill s;
      if (!s.ParseFromString(field)) return;
      skill::server::CheckImportedDmps(s, limits);
      for (const auto& primitive : s.primitives()) {
        // An accepted phase is at most max_dmp_tau_s long (a NaN tau is not "at most").
        if (!(primitive.dmp().tau() <= limits.max_dmp_tau_s)) std::abort();
      }
      return;
    }
    case 4: {
      const std::vector<std::uint8_t> data(field.begin(), field.end());
      skill::server::RefuseOversizedImage(data, limits, "image");
      return;
    }
    default: {
      skill::learning::CameraCalibration c;
      c.width = 64;
      c.height = 48;
      const cv::Mat image = skill::server::DecodeRequestImage(field, limits, c);
      if (image.cols != c.width || image.rows != c.height) std::abort();
      return;
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  static const Limits limits = FuzzLimits();
  const std::string field(reinterpret_cast<const char*>(data) + 1, size - 1);
  try {
    Check(data[0] % 6, field, limits);
  } catch (const std::exception& e) {
    // As the server answers it (server/status.cc): the image decoder's LearningError by its kind, for instance.
    const grpc::StatusCode code = skill::server::ToStatus(e).error_code();
    if (code != grpc::StatusCode::INVALID_ARGUMENT && code != grpc::StatusCode::RESOURCE_EXHAUSTED) std::abort();
  }
  return 0;
}
