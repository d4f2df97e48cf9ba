// What sim/controller.cc and sim/controller_setpoints.cc share: joint order, tolerances and the messages'
// number formats. Internal to the controller; not part of sim's interface.
#pragma once

#include <array>
#include <cstdio>
#include <string>

#include "core/angles.h"
#include "sim/controller.h"

namespace skill::sim::controller_internal {

using learning::Joint;
using learning::JointState;

inline constexpr std::array<Joint, 4> kJoints{Joint::kJ1, Joint::kJ2, Joint::kZ, Joint::kR};
inline constexpr double kRadToDeg = 180.0 / core::kPi;
// Slack on J2's sign: J2 = 0 (the stretched arm) belongs to both branches.
inline constexpr double kElbowSlack = 1e-9;
// How far from one period consecutive setpoints' times may be, s.
inline constexpr double kTimeStepTolerance = 1e-6;

inline bool IsAngle(Joint j) { return j != Joint::kZ; }

// "1.7453 rad (100.00 deg)" or "0.2500 m"; `per` appends "/s" or "/s^2".
inline std::string Value(Joint j, double v, const char* per = "") {
  char buf[96];
  if (IsAngle(j)) {
    std::snprintf(buf, sizeof(buf), "%.4f rad%s (%.2f deg%s)", v, per, v * kRadToDeg, per);
  } else {
    std::snprintf(buf, sizeof(buf), "%.4f m%s", v, per);
  }
  return buf;
}

inline std::string Where(const Setpoint& sp) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "seq %llu (t = %.4f s)", static_cast<unsigned long long>(sp.seq), sp.t);
  return buf;
}

inline ControlResult Result(ControlCode code, std::string message) { return {code, std::move(message)}; }

}  // namespace skill::sim::controller_internal
