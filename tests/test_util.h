// Test helpers shared by the test programs.
#pragma once

#include <cstdint>
#include <cstdlib>
#include <string>

#include <Eigen/Core>
#include <gtest/gtest.h>

#include "core/error.h"

namespace skill::testing {

/// Compares two matrices elementwise; on failure prints both and their difference.
template <typename A, typename B>
::testing::AssertionResult MatrixNear(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b, double tol) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) {
    return ::testing::AssertionFailure() << "shapes differ: " << a.rows() << "x" << a.cols() << " vs " << b.rows()
                                         << "x" << b.cols();
  }
  const double err = (a.template cast<double>() - b.template cast<double>()).cwiseAbs().maxCoeff();
  if (err <= tol) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "max |a - b| = " << err << " > " << tol << "\na =\n"
                                       << a << "\nb =\n" << b << "\na - b =\n" << (a - b);
}

/// Property-test settings: SKILL_PROPERTY_COUNT and SKILL_PROPERTY_SEED from the environment, small defaults.
inline int PropertyCount(int fallback) {
  const char* s = std::getenv("SKILL_PROPERTY_COUNT");
  return s != nullptr ? std::atoi(s) : fallback;
}
inline std::uint64_t PropertySeed(std::uint64_t fallback = 1) {
  const char* s = std::getenv("SKILL_PROPERTY_SEED");
  return s != nullptr ? std::strtoull(s, nullptr, 10) : fallback;
}

/// Expects `call` to throw LearningError whose message contains `needle`.
template <typename Call>
void ExpectThrowNaming(Call call, const std::string& needle) {
  try {
    call();
    ADD_FAILURE() << "no LearningError thrown (expected a message containing \"" << needle << "\")";
  } catch (const ::skill::learning::LearningError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << "message: " << e.what();
  }
}

}  // namespace skill::testing
