// A point or a vector of the learning library (Eigen, metres) as skill.v1.Vector3 and back: for the codecs, and
// for every program that fills a request's points.
#pragma once

#include <Eigen/Core>

#include "skill/v1/skill.pb.h"

namespace skill::codec {

inline v1::Vector3 ToVector3(const Eigen::Vector3d& v) {
  v1::Vector3 out;
  out.set_x(v.x());
  out.set_y(v.y());
  out.set_z(v.z());
  return out;
}

inline Eigen::Vector3d FromVector3(const v1::Vector3& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace skill::codec
