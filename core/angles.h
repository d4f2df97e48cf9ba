// Angles: the one pi of the project and the wraps every part uses (tool yaws, base turns, quarter turns of a
// square peg). Header-only, no dependencies beyond <cmath>.
#pragma once

#include <cmath>

namespace skill::core {

inline constexpr double kPi = 3.14159265358979323846;

/// `angle` wrapped to (-pi, pi].
inline double WrapAngle(double angle) {
  double a = std::remainder(angle, 2.0 * kPi);  // [-pi, pi]
  if (a <= -kPi) a += 2.0 * kPi;
  return a;
}

/// `angle` folded into [-pi/4, pi/4) by whole quarter turns.
inline double FoldQuarterTurn(double angle) {
  constexpr double kQuarter = 0.5 * kPi;
  return angle - kQuarter * std::floor(angle / kQuarter + 0.5);
}

}  // namespace skill::core
