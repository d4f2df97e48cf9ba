// Evaluation metrics of paper 4.2: trajectory similarity (eq. 13) and smoothness (eq. 14), and the RMSE.
#pragma once

#include <Eigen/Core>

#include "core/trajectory.h"

namespace skill::learning {

/// Paper eq. 13: the mean, over the T - 1 steps, of the cosine between corresponding displacements
/// x_{t+1} - x_t of `generated` and `reference` (both T rows). Implemented literally: the mean of raw
/// cosines, in [-1, 1] (a reversed path gives -1), although the paper's text says "normalised to [0, 1]".
/// The cosine is undefined for a zero displacement (a paused hand), so a step whose displacement norm is
/// below `epsilon` (metres) in both trajectories counts 1 (both at rest agree) and in exactly one counts 0.
/// Throws LearningError unless both have the same rows >= 2, values are finite and epsilon >= 0.
double Similarity(const Eigen::Ref<const Positions>& generated, const Eigen::Ref<const Positions>& reference,
                  double epsilon = 1e-9);

/// Paper eq. 14: the mean norm of the third difference x_{t+3} - 3x_{t+2} + 3x_{t+1} - x_t over the T - 3
/// quadruples of consecutive samples, per sample step (no division by dt, as the paper's figures are).
/// Throws LearningError unless x has >= 4 rows and finite values.
double Smoothness(const Eigen::Ref<const Positions>& x);

/// Root mean square over the rows of the Euclidean distance between corresponding samples (metres).
/// Throws LearningError unless both have the same rows >= 1 and finite values.
double Rmse(const Eigen::Ref<const Positions>& a, const Eigen::Ref<const Positions>& b);

}  // namespace skill::learning
