#include "codec/task_codec.h"

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "vision/media/media.h"
#include "codec/vector3.h"

namespace skill::codec {
namespace {

v1::Pixel ToPixel(const cv::Point2d& p) {
  v1::Pixel out;
  out.set_u(p.x);
  out.set_v(p.y);
  return out;
}

cv::Point2d FromPixel(const v1::Pixel& p) { return {p.u(), p.v()}; }

v1::Observation EncodeObservation(const learning::ObservationPatch& patch) {
  cv::Mat bgra;
  cv::Mat planes[4];
  cv::split(patch.image, planes);
  planes[3] = patch.mask;
  cv::merge(planes, 4, bgra);
  std::vector<std::uint8_t> png;
  SKILL_DEMAND(media::EncodeImage(".png", bgra, &png));
  v1::Observation out;
  out.set_png(png.data(), png.size());
  *out.mutable_centre() = ToPixel(patch.centre);
  *out.mutable_origin() = ToPixel(cv::Point2d(patch.origin));
  out.set_width(static_cast<std::uint32_t>(patch.image.cols));
  out.set_height(static_cast<std::uint32_t>(patch.image.rows));
  out.set_keyframe(static_cast<std::uint32_t>(patch.keyframe));
  return out;
}

learning::ObservationPatch DecodeObservation(const v1::Observation& m, const std::string& field) {
  SKILL_THROW_UNLESS(!m.png().empty(), field << ".png is empty");
  const std::vector<std::uint8_t> bytes(m.png().begin(), m.png().end());
  cv::Mat bgra;
  try {
    bgra = media::DecodeImage(bytes, media::kDecodeUnchanged);
  } catch (const cv::Exception& e) {
    SKILL_THROW_UNLESS(false, field << ".png cannot be decoded: " << e.what());
  }
  SKILL_THROW_UNLESS(!bgra.empty(), field << ".png cannot be decoded as PNG");
  SKILL_THROW_UNLESS(bgra.type() == CV_8UC4,
                     field << ".png must be 8-bit BGRA (the alpha channel is the feature mask), got "
                           << bgra.channels() << " channel(s)");
  SKILL_THROW_UNLESS(bgra.cols == static_cast<int>(m.width()) && bgra.rows == static_cast<int>(m.height()),
                     field << ".png is " << bgra.cols << "x" << bgra.rows << ", width x height say " << m.width()
                           << "x" << m.height());
  learning::ObservationPatch patch;
  cv::Mat planes[4];
  cv::split(bgra, planes);
  cv::merge(planes, 3, patch.image);
  patch.mask = planes[3];
  patch.centre = FromPixel(m.centre());
  patch.origin = cv::Point(static_cast<int>(m.origin().u()), static_cast<int>(m.origin().v()));
  patch.keyframe = static_cast<int>(m.keyframe());
  return patch;
}

}  // namespace

v1::GoalParameters EncodeGoalParameters(const learning::GoalLearningParams& p) {
  v1::GoalParameters m;
  m.set_pick_frame_px(static_cast<std::uint32_t>(p.pick_frame_px));
  m.set_place_frame_px(static_cast<std::uint32_t>(p.place_frame_px));
  *m.mutable_initial_point() = ToVector3(p.initial_point);
  *m.mutable_final_point() = ToVector3(p.final_point);
  *m.mutable_pick_offset() = ToVector3(p.pick_offset);
  *m.mutable_peg_offset() = ToVector3(p.peg_offset);
  m.set_pick_surface_m(p.pick_surface_m);
  m.set_place_surface_m(p.place_surface_m);
  m.set_base_surface_m(p.base_surface_m);
  m.set_approach_clearance_m(p.approach_clearance_m);
  m.set_chain_operations(p.chain_operations);
  m.set_change_threshold(p.change_threshold);
  m.set_min_change_area_px(static_cast<std::uint32_t>(p.min_change_area_px));
  return m;
}

learning::GoalLearningParams DecodeGoalParameters(const v1::GoalParameters& m) {
  learning::GoalLearningParams p;
  p.pick_frame_px = static_cast<int>(m.pick_frame_px());
  p.place_frame_px = static_cast<int>(m.place_frame_px());
  SKILL_THROW_UNLESS(m.has_initial_point(), "parameters.initial_point is missing");
  SKILL_THROW_UNLESS(m.has_final_point(), "parameters.final_point is missing");
  SKILL_THROW_UNLESS(m.has_pick_offset(), "parameters.pick_offset is missing");
  SKILL_THROW_UNLESS(m.has_peg_offset(), "parameters.peg_offset is missing");
  p.initial_point = FromVector3(m.initial_point());
  p.final_point = FromVector3(m.final_point());
  p.pick_offset = FromVector3(m.pick_offset());
  p.peg_offset = FromVector3(m.peg_offset());
  p.pick_surface_m = m.pick_surface_m();
  p.place_surface_m = m.place_surface_m();
  p.base_surface_m = m.base_surface_m();
  p.approach_clearance_m = m.approach_clearance_m();
  p.chain_operations = m.chain_operations();
  p.change_threshold = m.change_threshold();
  p.min_change_area_px = static_cast<int>(m.min_change_area_px());
  try {
    p.CheckInvariants();
  } catch (const learning::LearningError& e) {
    throw learning::LearningError(e.kind(), std::string("parameters.") + e.what());
  }
  return p;
}

v1::Task EncodeTask(const learning::TaskModel& model, const std::string& name) {
  v1::Task m;
  m.set_name(name);
  for (const learning::LearnedOperation& op : model.operations) {
    v1::TaskOperation* o = m.add_operations();
    o->set_operation(static_cast<std::uint32_t>(op.operation));
    *o->mutable_pre_pick() = EncodeObservation(op.pre_pick);
    *o->mutable_peg_in_hole() = EncodeObservation(op.peg_in_hole);
    *o->mutable_pick_px() = ToPixel(op.pick_px);
    *o->mutable_place_px() = ToPixel(op.place_px);
    o->set_pick_area_px(op.pick_area_px);
    o->set_place_area_px(op.place_area_px);
    o->set_transport_rotation_rad(op.transport_rotation_rad);
    o->set_pick_yaw_rad(op.pick_yaw_rad);
    o->set_place_yaw_rad(op.place_yaw_rad);
  }
  *m.mutable_parameters() = EncodeGoalParameters(model.params);
  m.set_image_width(static_cast<std::uint32_t>(model.image_size.width));
  m.set_image_height(static_cast<std::uint32_t>(model.image_size.height));
  return m;
}

learning::TaskModel DecodeTask(const v1::Task& m) {
  learning::TaskModel model;
  SKILL_THROW_UNLESS(m.has_parameters(), "parameters are missing");
  model.params = DecodeGoalParameters(m.parameters());
  model.image_size = cv::Size(static_cast<int>(m.image_width()), static_cast<int>(m.image_height()));
  SKILL_THROW_UNLESS(m.operations_size() > 0, "operations: the task has none");
  for (int i = 0; i < m.operations_size(); ++i) {
    const v1::TaskOperation& o = m.operations(i);
    const std::string field = "operations[" + std::to_string(i) + "]";
    learning::LearnedOperation op;
    op.operation = static_cast<int>(o.operation());
    SKILL_THROW_UNLESS(o.has_pre_pick(), field << ".pre_pick is missing");
    SKILL_THROW_UNLESS(o.has_peg_in_hole(), field << ".peg_in_hole is missing");
    op.pre_pick = DecodeObservation(o.pre_pick(), field + ".pre_pick");
    op.peg_in_hole = DecodeObservation(o.peg_in_hole(), field + ".peg_in_hole");
    op.pick_px = FromPixel(o.pick_px());
    op.place_px = FromPixel(o.place_px());
    op.pick_area_px = o.pick_area_px();
    op.place_area_px = o.place_area_px();
    op.transport_rotation_rad = o.transport_rotation_rad();
    op.pick_yaw_rad = o.pick_yaw_rad();
    op.place_yaw_rad = o.place_yaw_rad();
    model.operations.push_back(std::move(op));
  }
  model.CheckInvariants();
  return model;
}

v1::Calibration EncodeCalibration(const learning::CameraCalibration& c, const std::string& name) {
  v1::Calibration m;
  m.set_name(name);
  v1::Matrix* k = m.mutable_camera_matrix();
  k->set_rows(3);
  k->set_cols(3);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) k->add_data(c.camera_matrix(i, j));
  }
  for (int i = 0; i < 5; ++i) m.add_distortion(c.distortion(i));
  v1::Matrix* t = m.mutable_base_t_camera();
  t->set_rows(4);
  t->set_cols(4);
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) t->add_data(c.base_T_camera.matrix()(i, j));
  }
  m.set_table_z(c.table_z);
  m.set_image_width(static_cast<std::uint32_t>(c.width));
  m.set_image_height(static_cast<std::uint32_t>(c.height));
  return m;
}

learning::CameraCalibration DecodeCalibration(const v1::Calibration& m) {
  learning::CameraCalibration c;
  const v1::Matrix& k = m.camera_matrix();
  SKILL_THROW_UNLESS(k.rows() == 3 && k.cols() == 3 && k.data_size() == 9,
                     "camera_matrix: " << k.rows() << " x " << k.cols() << " with " << k.data_size()
                                       << " values, expected 3 x 3");
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) c.camera_matrix(i, j) = k.data(3 * i + j);
  }
  SKILL_THROW_UNLESS(m.distortion_size() == 5 || m.distortion_size() == 0,
                     "distortion: " << m.distortion_size() << " coefficients, expected 5 (k1 k2 p1 p2 k3)");
  for (int i = 0; i < m.distortion_size(); ++i) c.distortion(i) = m.distortion(i);
  const v1::Matrix& t = m.base_t_camera();
  SKILL_THROW_UNLESS(t.rows() == 4 && t.cols() == 4 && t.data_size() == 16,
                     "base_T_camera: " << t.rows() << " x " << t.cols() << " with " << t.data_size()
                                       << " values, expected 4 x 4");
  Eigen::Matrix4d matrix;
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) matrix(i, j) = t.data(4 * i + j);
  }
  c.base_T_camera.matrix() = matrix;
  c.table_z = m.table_z();
  c.width = static_cast<int>(m.image_width());
  c.height = static_cast<int>(m.image_height());
  c.CheckInvariants();
  return c;
}

v1::GeneralizedGoals EncodeGoals(const std::vector<learning::OperationGoals>& goals) {
  v1::GeneralizedGoals m;
  for (const learning::OperationGoals& g : goals) {
    v1::OperationGoals* o = m.add_operations();
    o->set_operation(static_cast<std::uint32_t>(g.operation));
    const learning::GoalResult* results[2] = {&g.pick, &g.place};
    v1::GoalMatch* out[2] = {o->mutable_pick(), o->mutable_place()};
    for (int k = 0; k < 2; ++k) {
      const learning::GoalResult& r = *results[k];
      out[k]->set_found(r.found);
      out[k]->set_rejection(r.rejection);
      *out[k]->mutable_pixel() = ToPixel(r.pixel);
      *out[k]->mutable_point() = ToVector3(r.point);
      out[k]->set_matches(static_cast<std::uint32_t>(r.matches));
      out[k]->set_inliers(static_cast<std::uint32_t>(r.inliers));
      out[k]->set_quality(r.quality);
      out[k]->set_inlier_rms_px(r.inlier_rms_px);
      out[k]->set_rotation_rad(r.rotation_rad);
    }
    o->set_gripper_rotation_rad(g.gripper_rotation_rad);
    o->set_pick_yaw_rad(g.pick_yaw_rad);
    o->set_place_yaw_rad(g.place_yaw_rad);
  }
  return m;
}

}  // namespace skill::codec
