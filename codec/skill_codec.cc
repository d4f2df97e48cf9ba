#include "codec/skill_codec.h"

#include <cmath>

#include <google/protobuf/util/json_util.h>

#include "core/error.h"
#include "codec/vector3.h"

namespace skill::codec {
namespace {

using learning::LearningError;

template <typename Derived>
void ToMatrix(const Eigen::MatrixBase<Derived>& m, v1::Matrix* out) {
  out->set_rows(static_cast<std::uint32_t>(m.rows()));
  out->set_cols(static_cast<std::uint32_t>(m.cols()));
  out->clear_data();
  out->mutable_data()->Reserve(static_cast<int>(m.size()));
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    for (Eigen::Index j = 0; j < m.cols(); ++j) out->add_data(m(i, j));
  }
}

Eigen::MatrixXd FromMatrix(const v1::Matrix& m, const std::string& field) {
  SKILL_THROW_UNLESS(static_cast<std::uint64_t>(m.rows()) * m.cols() == static_cast<std::uint64_t>(m.data_size()),
                     field << ": " << m.rows() << " x " << m.cols() << " matrix with " << m.data_size() << " values");
  Eigen::MatrixXd out(m.rows(), m.cols());
  for (std::uint32_t i = 0; i < m.rows(); ++i) {
    for (std::uint32_t j = 0; j < m.cols(); ++j) {
      const double v = m.data(static_cast<int>(i * m.cols() + j));
      SKILL_THROW_UNLESS(std::isfinite(v), field << "[" << i << "][" << j << "] is not finite (" << v << ")");
      out(i, j) = v;
    }
  }
  return out;
}

Eigen::VectorXd FromRepeated(const google::protobuf::RepeatedField<double>& r, const std::string& field) {
  Eigen::VectorXd out(r.size());
  for (int i = 0; i < r.size(); ++i) {
    SKILL_THROW_UNLESS(std::isfinite(r.Get(i)), field << "[" << i << "] is not finite (" << r.Get(i) << ")");
    out(i) = r.Get(i);
  }
  return out;
}

v1::Phase ToPhase(learning::Phase p) {
  switch (p) {
    case learning::Phase::kApproachPick: return v1::PHASE_APPROACH_PICK;
    case learning::Phase::kArrivePlace: return v1::PHASE_ARRIVE_PLACE;
    case learning::Phase::kWithdraw: return v1::PHASE_WITHDRAW;
  }
  return v1::PHASE_UNSPECIFIED;
}

learning::Phase FromPhase(v1::Phase p, const std::string& field) {
  switch (p) {
    case v1::PHASE_APPROACH_PICK: return learning::Phase::kApproachPick;
    case v1::PHASE_ARRIVE_PLACE: return learning::Phase::kArrivePlace;
    case v1::PHASE_WITHDRAW: return learning::Phase::kWithdraw;
    default: break;
  }
  SKILL_THROW_UNLESS(false, field << ": phase " << static_cast<int>(p) << " is not one of the three");
  return learning::Phase::kApproachPick;
}

// ---- DMP parameters: every enum has its explicit mapping both ways ---------------------------------------

v1::DmpParameters ToDmpParameters(const learning::DmpParams& p) {
  v1::DmpParameters out;
  out.set_formulation(p.formulation == learning::DmpFormulation::kPaper ? v1::DMP_FORMULATION_PAPER
                                                                        : v1::DMP_FORMULATION_SHAPE_PRESERVING);
  switch (p.goal_shift) {
    case learning::DmpGoalShift::kPhase: out.set_goal_shift(v1::DMP_GOAL_SHIFT_PHASE); break;
    case learning::DmpGoalShift::kMinimumJerk: out.set_goal_shift(v1::DMP_GOAL_SHIFT_MINIMUM_JERK); break;
    case learning::DmpGoalShift::kDemonstrated: out.set_goal_shift(v1::DMP_GOAL_SHIFT_DEMONSTRATED); break;
    case learning::DmpGoalShift::kDemonstratedSpeed:
      out.set_goal_shift(v1::DMP_GOAL_SHIFT_DEMONSTRATED_SPEED);
      break;
  }
  out.set_spacing(p.spacing == learning::DmpBasisSpacing::kPhase ? v1::DMP_BASIS_SPACING_PHASE
                                                                 : v1::DMP_BASIS_SPACING_TIME);
  out.set_regression(p.regression == learning::DmpRegression::kLocallyWeighted ? v1::DMP_REGRESSION_LOCALLY_WEIGHTED
                                                                               : v1::DMP_REGRESSION_LEAST_SQUARES);
  out.set_basis_count(static_cast<std::uint32_t>(p.basis_count));
  out.set_max_basis_count(static_cast<std::uint32_t>(p.max_basis_count));
  out.set_auto_tolerance(p.auto_tolerance);
  out.set_auto_smoothness_tolerance(p.auto_smoothness_tolerance);
  out.set_auto_goal_tolerance(p.auto_goal_tolerance);
  out.set_alpha_z(p.alpha_z);
  out.set_beta_z(p.beta_z);
  out.set_alpha_x(p.alpha_x);
  out.set_width_scale(p.width_scale);
  out.set_knots_per_width(static_cast<std::uint32_t>(p.knots_per_width));
  out.set_start_at_rest(p.start_at_rest);
  return out;
}

learning::DmpParams FromDmpParameters(const v1::DmpParameters& p, const std::string& field) {
  learning::DmpParams out;
  switch (p.formulation()) {
    case v1::DMP_FORMULATION_PAPER: out.formulation = learning::DmpFormulation::kPaper; break;
    case v1::DMP_FORMULATION_SHAPE_PRESERVING: out.formulation = learning::DmpFormulation::kShapePreserving; break;
    default: SKILL_THROW_UNLESS(false, field << ".formulation: " << p.formulation() << " is not a formulation");
  }
  switch (p.goal_shift()) {
    case v1::DMP_GOAL_SHIFT_PHASE: out.goal_shift = learning::DmpGoalShift::kPhase; break;
    case v1::DMP_GOAL_SHIFT_MINIMUM_JERK: out.goal_shift = learning::DmpGoalShift::kMinimumJerk; break;
    case v1::DMP_GOAL_SHIFT_DEMONSTRATED: out.goal_shift = learning::DmpGoalShift::kDemonstrated; break;
    case v1::DMP_GOAL_SHIFT_DEMONSTRATED_SPEED: out.goal_shift = learning::DmpGoalShift::kDemonstratedSpeed; break;
    default: SKILL_THROW_UNLESS(false, field << ".goal_shift: " << p.goal_shift() << " is not a goal shift");
  }
  switch (p.spacing()) {
    case v1::DMP_BASIS_SPACING_PHASE: out.spacing = learning::DmpBasisSpacing::kPhase; break;
    case v1::DMP_BASIS_SPACING_TIME: out.spacing = learning::DmpBasisSpacing::kTime; break;
    default: SKILL_THROW_UNLESS(false, field << ".spacing: " << p.spacing() << " is not a basis spacing");
  }
  switch (p.regression()) {
    case v1::DMP_REGRESSION_LOCALLY_WEIGHTED: out.regression = learning::DmpRegression::kLocallyWeighted; break;
    case v1::DMP_REGRESSION_LEAST_SQUARES: out.regression = learning::DmpRegression::kLeastSquares; break;
    default: SKILL_THROW_UNLESS(false, field << ".regression: " << p.regression() << " is not a regression");
  }
  out.basis_count = static_cast<int>(p.basis_count());
  out.max_basis_count = static_cast<int>(p.max_basis_count());
  out.auto_tolerance = p.auto_tolerance();
  out.auto_smoothness_tolerance = p.auto_smoothness_tolerance();
  out.auto_goal_tolerance = p.auto_goal_tolerance();
  out.alpha_z = p.alpha_z();
  out.beta_z = p.beta_z();
  out.alpha_x = p.alpha_x();
  out.width_scale = p.width_scale();
  out.knots_per_width = static_cast<int>(p.knots_per_width());
  out.start_at_rest = p.start_at_rest();
  try {
    learning::ValidateDmpParams(out);
  } catch (const LearningError& e) {
    throw LearningError(e.kind(), field + ": " + e.what());
  }
  return out;
}

v1::ReproductionError ToReproduction(const learning::ReproductionError& e) {
  v1::ReproductionError out;
  out.set_max_abs_m(e.max_abs_m);
  out.set_rms_m(e.rms_m);
  out.set_fraction_of_range(e.fraction_of_range);
  return out;
}

learning::ReproductionError FromReproduction(const v1::ReproductionError& e) {
  return learning::ReproductionError{e.max_abs_m(), e.rms_m(), e.fraction_of_range()};
}

v1::PhaseSpan ToSpan(const learning::PhaseSpan& s) {
  v1::PhaseSpan out;
  out.set_phase(ToPhase(s.phase));
  out.set_start_index(static_cast<std::uint32_t>(s.start_index));
  out.set_end_index(static_cast<std::uint32_t>(s.end_index));
  out.set_start_s(s.start_s);
  out.set_end_s(s.end_s);
  return out;
}

v1::LearningParameters ToParameters(const learning::SkillLearningParams& p) {
  v1::LearningParameters out;
  out.set_preprocess_window(static_cast<std::uint32_t>(p.preprocess.moving_average_window));
  out.set_steps(static_cast<std::uint32_t>(p.preprocess.steps));
  out.set_rate_hz(p.segmentation.rate_hz);
  out.set_first_window(static_cast<std::uint32_t>(p.segmentation.first_window));
  out.set_second_window(static_cast<std::uint32_t>(p.segmentation.second_window));
  out.set_threshold(p.segmentation.threshold);
  out.set_remove_glitches(p.segmentation.remove_glitches);
  out.set_min_motion_steps(static_cast<std::uint32_t>(p.segmentation.min_motion_steps));
  out.set_refine_boundaries(p.segmentation.refine_boundaries);
  out.set_rest_fraction(p.segmentation.rest_fraction);
  out.set_window_rate_hz(p.segmentation.window_rate_hz);
  out.set_max_pause_depth(p.segmentation.max_pause_depth);
  out.set_max_pause_travel(p.segmentation.max_pause_travel);
  out.set_fit_boundaries(p.segmentation.fit_boundaries);
  out.set_max_fit_shift_s(p.segmentation.max_fit_shift_s);
  out.set_k_min(static_cast<std::uint32_t>(p.k_min));
  out.set_k_max(static_cast<std::uint32_t>(p.k_max));
  out.set_em_max_iterations(static_cast<std::uint32_t>(p.gmm.max_iterations));
  out.set_em_tolerance(p.gmm.tolerance);
  out.set_gmm_regularization(p.gmm.regularization);
  out.set_seed(p.gmm.seed);
  out.set_dtw_band_fraction(p.dtw.band_fraction);
  out.set_fixed_basis_count(static_cast<std::uint32_t>(p.fixed_basis_count));
  *out.mutable_dmp() = ToDmpParameters(p.dmp);
  v1::QualityGates* q = out.mutable_quality();
  q->set_min_demonstrations(static_cast<std::uint32_t>(p.quality.min_demonstrations));
  q->set_min_duration_s(p.quality.min_duration_s);
  q->set_min_phase_s(p.quality.min_phase_s);
  q->set_max_phase_s(p.quality.max_phase_s);
  q->set_max_jump_m(p.quality.max_jump_m);
  q->set_max_frozen_s(p.quality.max_frozen_s);
  q->set_outlier_ratio(p.quality.outlier_ratio);
  q->set_outlier_min_m(p.quality.outlier_min_m);
  return out;
}

learning::SkillLearningParams FromParameters(const v1::LearningParameters& p) {
  learning::SkillLearningParams out;
  out.preprocess.moving_average_window = static_cast<int>(p.preprocess_window());
  out.preprocess.steps = p.steps();
  out.segmentation.steps = p.steps();
  out.segmentation.rate_hz = p.rate_hz();
  out.segmentation.first_window = static_cast<int>(p.first_window());
  out.segmentation.second_window = static_cast<int>(p.second_window());
  out.segmentation.threshold = p.threshold();
  out.segmentation.remove_glitches = p.remove_glitches();
  out.preprocess.remove_glitches = p.remove_glitches();
  out.segmentation.min_motion_steps = p.min_motion_steps();
  out.segmentation.refine_boundaries = p.refine_boundaries();
  out.segmentation.rest_fraction = p.rest_fraction();
  // Issue 15's fields: unset keeps the default (a skill stored or a request sent before they existed).
  const auto at_least_zero = [](double value, const char* field) {
    SKILL_THROW_UNLESS(std::isfinite(value) && value >= 0.0, "parameters." << field << ": " << value << ", must be >= 0");
    return value;
  };
  if (p.has_window_rate_hz()) out.segmentation.window_rate_hz = at_least_zero(p.window_rate_hz(), "window_rate_hz");
  if (p.has_max_pause_depth()) {
    out.segmentation.max_pause_depth = at_least_zero(p.max_pause_depth(), "max_pause_depth");
    SKILL_THROW_UNLESS(out.segmentation.max_pause_depth < 1.0,
                       "parameters.max_pause_depth: " << p.max_pause_depth() << ", must be in [0, 1)");
  }
  if (p.has_max_pause_travel()) out.segmentation.max_pause_travel = at_least_zero(p.max_pause_travel(), "max_pause_travel");
  if (p.has_fit_boundaries()) out.segmentation.fit_boundaries = p.fit_boundaries();
  if (p.has_max_fit_shift_s()) out.segmentation.max_fit_shift_s = at_least_zero(p.max_fit_shift_s(), "max_fit_shift_s");
  out.k_min = static_cast<int>(p.k_min());
  out.k_max = static_cast<int>(p.k_max());
  out.gmm.max_iterations = static_cast<int>(p.em_max_iterations());
  out.gmm.tolerance = p.em_tolerance();
  out.gmm.regularization = p.gmm_regularization();
  out.gmm.seed = p.seed();
  out.dtw.band_fraction = p.dtw_band_fraction();
  out.fixed_basis_count = static_cast<int>(p.fixed_basis_count());
  out.dmp = FromDmpParameters(p.dmp(), "parameters.dmp");
  // Quality gates: a field left at 0 (or a skill stored before they existed) keeps the default.
  const v1::QualityGates& q = p.quality();
  const auto set = [](double given, double* field) {
    if (given != 0.0) *field = given;
  };
  if (q.min_demonstrations() != 0) out.quality.min_demonstrations = static_cast<int>(q.min_demonstrations());
  SKILL_THROW_UNLESS(out.quality.min_demonstrations >= 2, "parameters.quality.min_demonstrations: "
                                                              << q.min_demonstrations() << ", must be >= 2");
  set(q.min_duration_s(), &out.quality.min_duration_s);
  set(q.min_phase_s(), &out.quality.min_phase_s);
  set(q.max_phase_s(), &out.quality.max_phase_s);
  set(q.max_jump_m(), &out.quality.max_jump_m);
  set(q.max_frozen_s(), &out.quality.max_frozen_s);
  set(q.outlier_ratio(), &out.quality.outlier_ratio);
  set(q.outlier_min_m(), &out.quality.outlier_min_m);
  for (const auto& [value, name] : {std::pair{out.quality.min_duration_s, "min_duration_s"},
                                    {out.quality.min_phase_s, "min_phase_s"}, {out.quality.max_phase_s, "max_phase_s"},
                                    {out.quality.max_jump_m, "max_jump_m"}, {out.quality.max_frozen_s, "max_frozen_s"},
                                    {out.quality.outlier_ratio, "outlier_ratio"},
                                    {out.quality.outlier_min_m, "outlier_min_m"}}) {
    SKILL_THROW_UNLESS(std::isfinite(value) && value > 0.0,
                       "parameters.quality." << name << ": " << value << ", must be finite and > 0");
  }
  return out;
}

}  // namespace

v1::LearningParameters EncodeLearningParameters(const learning::SkillLearningParams& p) { return ToParameters(p); }

learning::SkillLearningParams DecodeLearningParameters(const v1::LearningParameters& p) { return FromParameters(p); }

v1::Skill EncodeSkill(const learning::SkillModel& model, const std::string& name,
                      const std::vector<std::string>& sources) {
  v1::Skill out;
  out.set_name(name);
  *out.mutable_parameters() = ToParameters(model.params);
  for (learning::Phase phase : learning::kPhases) {
    const learning::Primitive& p = model.primitive(phase);
    v1::Primitive* prim = out.add_primitives();
    prim->set_phase(ToPhase(phase));
    v1::GaussianMixture* gmm = prim->mutable_gmm();
    gmm->set_dimension(static_cast<std::uint32_t>(p.gmm().dimension()));
    for (const learning::GaussianComponent& c : p.gmm().components) {
      v1::GaussianComponent* gc = gmm->add_components();
      gc->set_prior(c.prior);
      for (Eigen::Index i = 0; i < c.mean.size(); ++i) gc->add_mean(c.mean(i));
      ToMatrix(c.covariance, gc->mutable_covariance());
    }
    v1::GmrTrajectory* gmr = prim->mutable_gmr();
    for (Eigen::Index i = 0; i < p.gmr.t.size(); ++i) gmr->add_t(p.gmr.t(i));
    ToMatrix(p.gmr.mean, gmr->mutable_mean());
    Eigen::MatrixXd cov(static_cast<Eigen::Index>(p.gmr.covariance.size()), 9);
    for (std::size_t i = 0; i < p.gmr.covariance.size(); ++i) {
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) cov(static_cast<Eigen::Index>(i), 3 * r + c) = p.gmr.covariance[i](r, c);
      }
    }
    ToMatrix(cov, gmr->mutable_covariance());
    v1::Dmp* dmp = prim->mutable_dmp();
    *dmp->mutable_parameters() = ToDmpParameters(p.dmp.params);
    dmp->set_tau(p.dmp.tau);
    for (Eigen::Index i = 0; i < p.dmp.centers.size(); ++i) dmp->add_centers(p.dmp.centers(i));
    for (Eigen::Index i = 0; i < p.dmp.widths.size(); ++i) dmp->add_widths(p.dmp.widths(i));
    ToMatrix(p.dmp.weights, dmp->mutable_weights());
    *dmp->mutable_start() = ToVector3(p.dmp.y0);
    *dmp->mutable_goal() = ToVector3(p.dmp.goal);
    *dmp->mutable_start_velocity() = ToVector3(p.dmp.start_velocity);
    for (Eigen::Index i = 0; i < p.dmp.progress_coefficients.size(); ++i) {
      dmp->add_progress_coefficients(p.dmp.progress_coefficients(i));
    }
    dmp->set_samples(static_cast<std::uint64_t>(p.dmp.samples));
    v1::PrimitiveReport* r = prim->mutable_report();
    for (std::size_t k = 0; k < p.selection.ks.size(); ++k) {
      r->add_candidate_k(static_cast<std::uint32_t>(p.selection.ks[k]));
      r->add_bic(p.selection.bic[k]);
      r->add_log_likelihood(p.selection.log_likelihood[k]);
    }
    r->set_chosen_k(static_cast<std::uint32_t>(p.selection.k));
    r->set_aligned_steps(static_cast<std::uint32_t>(p.aligned_steps));
    r->set_basis_count(static_cast<std::uint32_t>(p.dmp.basis_count()));
    *r->mutable_reproduction() = ToReproduction(p.reproduction);
    *r->mutable_reproduction_fixed_basis() = ToReproduction(p.reproduction_fixed);
    r->set_fixed_basis_count(static_cast<std::uint32_t>(model.params.fixed_basis_count));
    r->set_duration_s(p.duration_s);
  }
  v1::LearningReport* report = out.mutable_report();
  report->set_demonstrations(static_cast<std::uint32_t>(model.segmentations.size()));
  // `sources` name either every demonstration offered (one per verdict) or the used ones.
  const bool per_offered = !model.verdicts.empty() && sources.size() == model.verdicts.size();
  for (std::size_t i = 0; i < model.segmentations.size(); ++i) {
    v1::DemonstrationSegmentation* d = report->add_segmentations();
    const std::size_t k = per_offered && i < model.used.size() ? model.used[i] : i;
    d->set_source(k < sources.size() ? sources[k] : "demonstration " + std::to_string(i + 1));
    for (const learning::PhaseSpan& s : model.segmentations[i].phases) *d->add_phases() = ToSpan(s);
    if (i < model.samples.size()) d->set_samples(static_cast<std::uint32_t>(model.samples[i]));
    if (i < model.durations_s.size()) d->set_duration_s(model.durations_s[i]);
  }
  for (std::size_t i = 0; i < model.verdicts.size(); ++i) {
    v1::DemonstrationVerdict* v = report->add_verdicts();
    v->set_source(per_offered ? sources[i] : model.verdicts[i].name);
    v->set_used(model.verdicts[i].used);
    v->set_reason(model.verdicts[i].reason);
  }
  for (const std::string& w : model.warnings) report->add_warnings(w);
  for (const learning::StageTiming& t : model.timings) {
    v1::Timing* timing = report->add_timings();
    timing->set_stage(t.stage);
    timing->set_seconds(t.seconds);
  }
  return out;
}

learning::SkillModel DecodeSkill(const v1::Skill& message) {
  learning::SkillModel model;
  SKILL_THROW_UNLESS(message.primitives_size() == 3,
                     "skill '" << message.name() << "': " << message.primitives_size() << " primitives, 3 expected");
  model.params = FromParameters(message.parameters());
  std::array<bool, 3> seen{false, false, false};
  for (int i = 0; i < message.primitives_size(); ++i) {
    const v1::Primitive& in = message.primitives(i);
    const std::string field = "primitives[" + std::to_string(i) + "]";
    const learning::Phase phase = FromPhase(in.phase(), field + ".phase");
    const int index = static_cast<int>(phase);
    SKILL_THROW_UNLESS(!seen[index], field << ": phase " << learning::PhaseName(phase) << " given twice");
    seen[index] = true;
    learning::Primitive& p = model.primitives[index];
    p.phase = phase;
    // GMM
    learning::Gmm gmm;
    for (int c = 0; c < in.gmm().components_size(); ++c) {
      const v1::GaussianComponent& gc = in.gmm().components(c);
      const std::string cf = field + ".gmm.components[" + std::to_string(c) + "]";
      gmm.components.push_back({gc.prior(), FromRepeated(gc.mean(), cf + ".mean"),
                                FromMatrix(gc.covariance(), cf + ".covariance")});
    }
    SKILL_THROW_UNLESS(!gmm.components.empty(), field << ".gmm: no components");
    p.selection.best.model = std::move(gmm);
    p.selection.k = static_cast<int>(in.report().chosen_k());
    SKILL_THROW_UNLESS(in.report().bic_size() == in.report().candidate_k_size() &&
                           in.report().log_likelihood_size() == in.report().candidate_k_size(),
                       field << ".report: " << in.report().candidate_k_size() << " candidate K but "
                             << in.report().bic_size() << " BIC and " << in.report().log_likelihood_size()
                             << " log-likelihood values");
    for (int k = 0; k < in.report().candidate_k_size(); ++k) {
      p.selection.ks.push_back(static_cast<int>(in.report().candidate_k(k)));
      p.selection.bic.push_back(in.report().bic(k));
      p.selection.log_likelihood.push_back(in.report().log_likelihood(k));
    }
    // GMR
    p.gmr.t = FromRepeated(in.gmr().t(), field + ".gmr.t");
    const Eigen::MatrixXd mean = FromMatrix(in.gmr().mean(), field + ".gmr.mean");
    SKILL_THROW_UNLESS(mean.cols() == 3 && mean.rows() == p.gmr.t.size(),
                       field << ".gmr.mean: " << mean.rows() << " x " << mean.cols() << ", expected "
                             << p.gmr.t.size() << " x 3");
    p.gmr.mean = mean;
    const Eigen::MatrixXd cov = FromMatrix(in.gmr().covariance(), field + ".gmr.covariance");
    SKILL_THROW_UNLESS(cov.cols() == 9 && cov.rows() == p.gmr.t.size(),
                       field << ".gmr.covariance: " << cov.rows() << " x " << cov.cols() << ", expected "
                             << p.gmr.t.size() << " x 9");
    for (Eigen::Index r = 0; r < cov.rows(); ++r) {
      Eigen::Matrix3d m;
      for (int a = 0; a < 3; ++a) {
        for (int b = 0; b < 3; ++b) m(a, b) = cov(r, 3 * a + b);
      }
      p.gmr.covariance.push_back(m);
    }
    // DMP
    const v1::Dmp& d = in.dmp();
    p.dmp.params = FromDmpParameters(d.parameters(), field + ".dmp.parameters");
    p.dmp.tau = d.tau();
    p.dmp.centers = FromRepeated(d.centers(), field + ".dmp.centers");
    p.dmp.widths = FromRepeated(d.widths(), field + ".dmp.widths");
    const Eigen::MatrixXd weights = FromMatrix(d.weights(), field + ".dmp.weights");
    SKILL_THROW_UNLESS(weights.cols() == 3 && weights.rows() == p.dmp.centers.size(),
                       field << ".dmp.weights: " << weights.rows() << " x " << weights.cols() << ", expected "
                             << p.dmp.centers.size() << " x 3");
    p.dmp.weights = weights;
    p.dmp.y0 = FromVector3(d.start());
    p.dmp.goal = FromVector3(d.goal());
    p.dmp.start_velocity = FromVector3(d.start_velocity());
    p.dmp.progress_coefficients = FromRepeated(d.progress_coefficients(), field + ".dmp.progress_coefficients");
    p.dmp.samples = static_cast<Eigen::Index>(d.samples());
    p.reproduction = FromReproduction(in.report().reproduction());
    p.reproduction_fixed = FromReproduction(in.report().reproduction_fixed_basis());
    p.duration_s = in.report().duration_s();
    p.aligned_steps = in.report().aligned_steps();
  }
  for (const v1::DemonstrationSegmentation& d : message.report().segmentations()) {
    learning::Segmentation s;
    s.ok = true;
    SKILL_THROW_UNLESS(d.phases_size() == 3, "report.segmentations['" << d.source() << "']: " << d.phases_size()
                                                                      << " phases, 3 expected");
    for (int k = 0; k < 3; ++k) {
      const v1::PhaseSpan& ps = d.phases(k);
      s.phases[k] = learning::PhaseSpan{FromPhase(ps.phase(), "report.segmentations.phases"), ps.start_index(),
                                        ps.end_index(), ps.start_s(), ps.end_s()};
    }
    model.segmentations.push_back(std::move(s));
    model.samples.push_back(d.samples());
    model.durations_s.push_back(d.duration_s());
  }
  for (const v1::Timing& t : message.report().timings()) model.timings.push_back({t.stage(), t.seconds()});
  for (const v1::DemonstrationVerdict& v : message.report().verdicts()) {
    model.verdicts.push_back({v.source(), v.used(), v.reason()});
  }
  for (std::size_t i = 0, used = 0; i < model.verdicts.size(); ++i) {
    if (model.verdicts[i].used && used++ < model.segmentations.size()) model.used.push_back(i);
  }
  for (const std::string& w : message.report().warnings()) model.warnings.push_back(w);
  model.CheckInvariants();
  return model;
}

std::string ToJson(const google::protobuf::Message& message) {
  google::protobuf::util::JsonPrintOptions options;
  options.add_whitespace = true;
  options.always_print_primitive_fields = true;
  options.preserve_proto_field_names = true;
  std::string out;
  const auto status = google::protobuf::util::MessageToJsonString(message, &out, options);
  SKILL_THROW_UNLESS(status.ok(), "cannot write JSON: " << status.ToString());
  return out;
}

void ParseJson(const std::string& json, google::protobuf::Message* message, const std::string& what) {
  google::protobuf::util::JsonParseOptions options;
  options.ignore_unknown_fields = false;
  const auto status = google::protobuf::util::JsonStringToMessage(json, message, options);
  SKILL_THROW_UNLESS(status.ok(), what << ": not a valid " << message->GetTypeName() << " in JSON: "
                                       << status.message().as_string());
}

}  // namespace skill::codec
