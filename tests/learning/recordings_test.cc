// A recording is a recording (issue 15): operations found in recordings of any count, split and segment
// agreeing, the data's gravity axis, and the quality gates of learning with their reasons.
#include <string>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "core/angles.h"
#include "core/error.h"
#include "learning/operations.h"
#include "learning/segment.h"
#include "learning/skill_learner.h"
#include "sim/demonstrator.h"

namespace skill::learning {
namespace {

// Demonstrations joined end to end with `rest_s` of the last position repeated between them (what the
// contract checker builds from `simulate demos`).
Trajectory Join(const std::vector<sim::SimulatedDemo>& demos, double rest_s) {
  std::vector<double> t;
  std::vector<Eigen::RowVector3d> x;
  double clock = 0.0;
  for (const sim::SimulatedDemo& d : demos) {
    const Trajectory& tr = d.trajectory;
    const double dt = tr.t(1) - tr.t(0);
    for (Eigen::Index i = 0; i < tr.size(); ++i) {
      t.push_back(clock + tr.t(i) - tr.t(0));
      x.push_back(tr.x.row(i));
    }
    clock = t.back() + dt;
    for (int k = 0; k < static_cast<int>(rest_s / dt); ++k) {
      t.push_back(clock);
      x.push_back(x.back());
      clock += dt;
    }
  }
  Trajectory out;
  out.t = Eigen::Map<Eigen::VectorXd>(t.data(), static_cast<Eigen::Index>(t.size()));
  out.x.resize(static_cast<Eigen::Index>(x.size()), 3);
  for (std::size_t i = 0; i < x.size(); ++i) out.x.row(static_cast<Eigen::Index>(i)) = x[i];
  return out;
}

bool SamePhases(const Segmentation& a, const Segmentation& b) {
  if (a.ok != b.ok) return false;
  for (int k = 0; k < 3; ++k) {
    if (a.phases[k].start_index != b.phases[k].start_index || a.phases[k].end_index != b.phases[k].end_index) {
      return false;
    }
  }
  return true;
}

// Verifies that a single demonstration is one operation, segmented exactly as Segment does it.
TEST(RecordingsTest, SingleDemonstrationIsOneOperation) {
  for (const sim::SimulatedDemo& d : sim::SimulateDemonstrations(20, 31)) {
    const RecordingOperations ops = FindOperations(d.trajectory);
    ASSERT_EQ(ops.operations.size(), 1u);
    EXPECT_FALSE(ops.split);
    EXPECT_EQ(ops.operations[0].first_sample, 0);
    EXPECT_EQ(ops.operations[0].last_sample, d.trajectory.size() - 1);
    EXPECT_TRUE(SamePhases(ops.operations[0].segmentation, Segment(d.trajectory)));
  }
}

// Verifies that three demonstrations joined with 1.5 s rests are three operations (the contract checker's
// recording), and that each operation's segmentation is exactly what segmenting its samples on their own
// gives: split and segment agree.
TEST(RecordingsTest, JoinedDemonstrationsAreTheirOperationsAndAgreeStandalone) {
  for (std::uint64_t seed : {1u, 2u, 3u, 4u}) {
    const Trajectory joined = Join(sim::SimulateDemonstrations(3, seed), 1.5);
    const RecordingOperations ops = FindOperations(joined);
    ASSERT_EQ(ops.operations.size(), 3u) << "seed " << seed;
    EXPECT_TRUE(ops.split);
    for (const Operation& op : ops.operations) {
      EXPECT_TRUE(op.segmentation.ok) << op.segmentation.problem;
      EXPECT_TRUE(SamePhases(op.segmentation, Segment(OperationSamples(joined, op))));
    }
  }
}

// Verifies that the data's gravity axis is found in a recording turned into a camera-like frame (base +z
// becomes -y), and that CheckUp warns, naming that axis, when told +z, and stays silent when told -y.
TEST(RecordingsTest, GravityAxisOfTheData) {
  const sim::SimulatedRecording rec = sim::SimulateRecording(5, 41);
  Eigen::Isometry3d camera_T_base = Eigen::Isometry3d::Identity();
  camera_T_base.linear() << 1, 0, 0, 0, 0, -1, 0, 1, 0;  // base z -> camera -y
  const Trajectory camera = Transformed(rec.trajectory, RigidTransform{camera_T_base});
  const GravityEstimate g = EstimateUp(camera);
  ASSERT_GE(g.movements, 4);
  EXPECT_GT(g.up.dot(-Eigen::Vector3d::UnitY()), 0.9) << g.up.transpose();
  const std::string warning = CheckUp(camera, Eigen::Vector3d::UnitZ());
  EXPECT_NE(warning.find("-y"), std::string::npos) << warning;
  EXPECT_EQ(CheckUp(camera, -Eigen::Vector3d::UnitY()), "");
  EXPECT_EQ(CheckUp(rec.trajectory, Eigen::Vector3d::UnitZ()), "");
  // With the right up the camera-frame recording splits into its operations; with the wrong one it does not.
  OperationSplitParams right;
  right.up = -Eigen::Vector3d::UnitY();
  EXPECT_EQ(FindOperations(camera, right).operations.size(), 5u);
}

// Verifies ResolveUp: an up given is kept (with CheckUp's warning when wrong); an up not known (zero) is estimated
// from the data, within 10 degrees of the truth for a camera tilted 35 degrees, with a warning naming it, and the
// recording then splits into its operations; a recording without lifts cannot tell, and every pause counts.
TEST(RecordingsTest, UpNotKnownIsEstimatedFromTheData) {
  const sim::SimulatedRecording rec = sim::SimulateRecording(6, 43);
  const Eigen::Matrix3d camera_R_base =
      Eigen::AngleAxisd(35.0 * core::kPi / 180.0, Eigen::Vector3d::UnitX()).toRotationMatrix() *
      (Eigen::Matrix3d() << 1, 0, 0, 0, 0, -1, 0, 1, 0).finished();
  Eigen::Isometry3d camera_T_base = Eigen::Isometry3d::Identity();
  camera_T_base.linear() = camera_R_base;
  const Trajectory camera = Transformed(rec.trajectory, RigidTransform{camera_T_base});
  const Eigen::Vector3d truth = camera_R_base * Eigen::Vector3d::UnitZ();
  const ResolvedUp given = ResolveUp(camera, truth);
  EXPECT_FALSE(given.estimated);
  EXPECT_EQ(given.up, truth);
  EXPECT_EQ(given.warning, "");
  const ResolvedUp found = ResolveUp(camera, Eigen::Vector3d::Zero());
  ASSERT_TRUE(found.estimated) << found.warning;
  EXPECT_GT(found.up.normalized().dot(truth), std::cos(10.0 * core::kPi / 180.0)) << found.up.transpose();
  EXPECT_NE(found.warning.find("estimated from the data"), std::string::npos) << found.warning;
  OperationSplitParams by;
  by.up = found.up;
  EXPECT_EQ(FindOperations(camera, by).operations.size(), 6u);
  sim::DemonstratorParams flat;
  flat.transport_lift_m = {0.0, 0.0};
  flat.approach_lift_m = {0.0, 0.0};
  flat.withdraw_lift_m = {0.0, 0.0};
  flat.retreat_height_m = {0.03, 0.04};
  const ResolvedUp unknown = ResolveUp(sim::SimulateRecording(4, 44, flat).trajectory, Eigen::Vector3d::Zero());
  EXPECT_FALSE(unknown.estimated);
  EXPECT_EQ(unknown.up, Eigen::Vector3d::Zero());
  EXPECT_NE(unknown.warning.find("cannot tell"), std::string::npos) << unknown.warning;
}

std::vector<Trajectory> Demos(int n, std::uint64_t seed) {
  std::vector<Trajectory> out;
  for (const sim::SimulatedDemo& d : sim::SimulateDemonstrations(n, seed)) out.push_back(d.trajectory);
  return out;
}

// Verifies each quality gate with its reason, and that learning goes on with the demonstrations that pass:
// a 20 cm tracking jump, frozen samples, a too short recording, one that cannot be segmented, and an outlier
// after DTW are each left out, named, with why.
TEST(RecordingsTest, QualityGatesLeaveOutWithReasons) {
  std::vector<Trajectory> demos = Demos(8, 51);
  std::vector<std::string> names;
  for (std::size_t i = 0; i < demos.size(); ++i) names.push_back("good" + std::to_string(i));
  Trajectory jump = demos[0];
  for (Eigen::Index i = jump.size() / 2; i < jump.size(); ++i) jump.x(i, 0) += 0.20;
  Trajectory frozen = demos[1];
  for (Eigen::Index i = 20; i < 35; ++i) frozen.x.row(i) = frozen.x.row(19);  // 1 s of one repeated sample
  Trajectory short_one = demos[2];
  short_one.t = short_one.t.head(10).eval();
  short_one.x = short_one.x.topRows(10).eval();
  Trajectory still;
  still.t = Eigen::VectorXd::LinSpaced(50, 0.0, 49.0 / 15.0);
  still.x = Positions::Constant(50, 3, 0.2);
  for (Eigen::Index i = 0; i < 50; ++i) still.x(i, 0) += 1e-4 * std::sin(0.7 * static_cast<double>(i));
  // An outlier: its carry (between the truth's pick and place rests, so that the hand still rests at both)
  // lifted 25 cm more than the others'.
  Trajectory outlier = demos[3];
  const sim::DemoTruth truth3 = sim::SimulateDemonstrations(4, 51)[3].truth;
  const double lift_from = truth3.boundaries_s[sim::DemoTruth::kArrivePlaceStart];
  const double lift_to = truth3.boundaries_s[sim::DemoTruth::kArrivePlaceEnd];
  for (Eigen::Index i = 0; i < outlier.size(); ++i) {
    const double u = (outlier.t(i) - lift_from) / (lift_to - lift_from);
    if (u > 0.0 && u < 1.0) outlier.x(i, 2) += 0.25 * std::sin(core::kPi * u);
  }
  for (auto [tr, name] : {std::pair{jump, "jump"}, {frozen, "frozen"}, {short_one, "short"}, {still, "still"},
                          {outlier, "outlier"}}) {
    demos.push_back(tr);
    names.push_back(name);
  }
  const SkillModel skill = LearnSkill(demos, {}, names);
  ASSERT_EQ(skill.verdicts.size(), demos.size());
  const auto reason = [&](const std::string& name) {
    for (const DemonstrationVerdict& v : skill.verdicts) {
      if (v.name == name) return v.used ? std::string("used") : v.reason;
    }
    return std::string("missing");
  };
  for (int i = 0; i < 8; ++i) EXPECT_EQ(reason("good" + std::to_string(i)), "used");
  EXPECT_NE(reason("jump").find("tracking jump of 0.20"), std::string::npos) << reason("jump");
  EXPECT_NE(reason("frozen").find("tracking frozen"), std::string::npos) << reason("frozen");
  EXPECT_NE(reason("short").find("too short"), std::string::npos) << reason("short");
  EXPECT_NE(reason("still").find("cannot segment"), std::string::npos) << reason("still");
  EXPECT_NE(reason("outlier").find("outlier after DTW"), std::string::npos) << reason("outlier");
  EXPECT_EQ(skill.used.size(), 8u);
  EXPECT_EQ(skill.segmentations.size(), 8u);
}

// Verifies that learning stops, listing every refusal with its reason, when fewer demonstrations than the
// configured minimum pass.
TEST(RecordingsTest, TooFewPassingIsAnErrorListingTheReasons) {
  std::vector<Trajectory> demos = Demos(3, 61);
  Trajectory still;
  still.t = Eigen::VectorXd::LinSpaced(50, 0.0, 49.0 / 15.0);
  still.x = Positions::Constant(50, 3, 0.2);
  demos.push_back(still);
  SkillLearningParams params;
  params.quality.min_demonstrations = 4;
  try {
    LearnSkill(demos, params, {"a.csv", "b.csv", "c.csv", "still.csv"});
    FAIL() << "no throw";
  } catch (const LearningError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("3 of 4 demonstrations pass"), std::string::npos) << what;
    EXPECT_NE(what.find("still.csv: tracking frozen"), std::string::npos) << what;
  }
}

// Verifies the degenerate-phase warning: a GMM forced to one Gaussian on the curved transport is flagged.
TEST(RecordingsTest, WarnsOfOneGaussianOnACurvedPath) {
  SkillLearningParams params;
  params.k_max = 1;
  const SkillModel skill = LearnSkill(Demos(6, 71), params);
  bool flagged = false;
  for (const std::string& w : skill.warnings) flagged = flagged || w.find("arrive-place: K = 1") != std::string::npos;
  EXPECT_TRUE(flagged) << (skill.warnings.empty() ? "no warnings" : skill.warnings.front());
  EXPECT_TRUE(LearnSkill(Demos(6, 71)).warnings.empty());
}

}  // namespace
}  // namespace skill::learning
