// The top camera over the simulated cell: renders a CellScene through a CameraCalibration (distortion
// included) as the camera would see it, and the demonstration as keyframes and as a video with a moving hand.
//
// Rendering model. Every pixel's ray (undistorted through the calibration and cached per pixel when the camera is
// made) is intersected with the horizontal planes of the cell, nearest first: held peg tops, peg tops, the base
// top with its four holes (their walls and floors), the base's sides, and the table. Pegs are drawn by their top
// faces only: their bodies are left out (from 1 m above they show a few pixels of side at most), so that what
// changes in the image when a peg moves is exactly its top face, whose centre is the ground truth. Pixels where
// surfaces meet are supersampled 4 x 4 (rays interpolated inside the pixel), so region centres agree with the
// truth to well below a tenth of a pixel. Albedo (0..1) is then exposed with the scene's Lighting and sensor
// noise into an 8-bit BGR image.
//
// Appearance: a light, nearly textureless table (low-frequency shading only); a grey base with a rich,
// asymmetric printed top (labels 1-4 by the holes, an arrow at its +y end, a stripe at its -y end) and dark
// holes; four pegs whose tops carry dense textures in their colour families (blue, orange, green, red), fixed
// by the peg's index alone (the same physical objects in every scene), each with one low-contrast corner close
// to the table's colour.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "vision/camera.h"
#include "sim/cell.h"

namespace skill::sim {

/// The kinds of surface the renderer draws (for coverage queries).
enum class Surface {
  kTable,
  kBaseTop,       ///< the printed top face, holes excluded
  kBaseSide,      ///< index 0..3: the faces at local -x, +x, -y, +y; index -1: any
  kHoleInterior,  ///< index 0..3: the visible walls and floor of that hole
  kPegTop,        ///< index 0..3: that peg's top face
};

/// How the camera's view looks. kRendered: the drawn appearance above. kPhoto: every surface textured with
/// pieces cut from real photographs (sim/photo/NOTICE.md: OpenCV's sample photographs, Apache-2.0): a wooden
/// desk as the table, a circuit board as the base's top, and on the pegs a mandrill's face, an orange slice,
/// an aerial view of a town and a butterfly's wing; a plain peg shows a photographed apple's smooth skin,
/// tinted to its colour family (little texture, as real pegs often have).
enum class SceneStyle { kRendered, kPhoto };
const char* SceneStyleName(SceneStyle style);

struct CameraLook {
  SceneStyle style = SceneStyle::kRendered;
  /// kPhoto only: bit i set = peg i has a plain top (see SceneStyle).
  unsigned plain_pegs = 0;
};

/// An object on the table that belongs to no operation: a square block with a photographed top (a brick
/// house's front), drawn like a peg.
struct Distractor {
  PlanarPose pose;
  double side_m = 0.055;
  double height_m = 0.045;
};

/// The corners of a distractor's footprint, counter-clockwise seen from above.
Footprint DistractorFootprint(const Distractor& distractor);

/// The faults of one exposure beyond Lighting's gain, gradient and noise: an optical blur (applied before the
/// sensor noise), JPEG compression, and a distractor in the scene.
struct CameraFaults {
  double blur_sigma_px = 0.0;  ///< Gaussian, pixels (0 = sharp); symmetric, so no centre moves
  int jpeg_quality = 0;        ///< 1..100: encoded and decoded at this quality; 0: no compression
  std::optional<Distractor> distractor;

  /// Throws LearningError naming the field unless every value is in range.
  void CheckInvariants() const;
};

/// Renders the top camera's view of the cell. Immutable after construction: rendering is const and safe to call
/// from several threads at once. Holds about 40 MB of per-pixel caches for 1920 x 1080.
class TopCamera {
 public:
  /// Caches every pixel's ray and the table's shading. Throws LearningError unless `calibration` satisfies
  /// CheckInvariants(), its table_z is 0 (the cell's table plane) and the camera is above the table.
  explicit TopCamera(const learning::CameraCalibration& calibration, const CameraLook& look = {});

  const learning::CameraCalibration& calibration() const { return calibration_; }
  const CameraLook& look() const { return look_; }
  int width() const { return calibration_.width; }
  int height() const { return calibration_.height; }

  /// The camera image of `scene`: CV_8UC3 BGR, width() x height(), exposed with scene.lighting (its noise
  /// draw included). Deterministic: the same scene gives the same bytes. Throws as CellScene::CheckInvariants.
  cv::Mat Render(const CellScene& scene) const;
  /// The same with `faults` (its distractor drawn, blurred, exposed, compressed). Deterministic as Render.
  cv::Mat Render(const CellScene& scene, const CameraFaults& faults) const;

  /// The scene's albedo before exposure: CV_32FC3 BGR in [0, 1]. Held pegs are drawn, removed ones are not.
  cv::Mat RenderAlbedo(const CellScene& scene, const Distractor* distractor = nullptr) const;

  /// Exposes an albedo image (CV_32FC3, width() x height()) with `lighting` (see Lighting) into CV_8UC3.
  /// Pixels whose ray misses the table are black.
  cv::Mat Expose(const cv::Mat& albedo, const Lighting& lighting) const;
  /// The same with `faults`' blur before the noise and its JPEG compression after (its distractor is ignored:
  /// it belongs in the albedo).
  cv::Mat Expose(const cv::Mat& albedo, const Lighting& lighting, const CameraFaults& faults) const;

  /// Draws only peg `peg`'s top face of `scene` (typically held) over `albedo` (CV_32FC3, width() x height()),
  /// blended by its anti-aliased coverage: the video's carried peg. A removed peg draws nothing.
  void CompositePeg(const CellScene& scene, int peg, cv::Mat* albedo) const;

  /// The fraction (0..1) of every pixel covered by `surface` (see Surface for `index`), with the renderer's
  /// own anti-aliasing: CV_32FC1. For tests of where things land in the image.
  cv::Mat Coverage(const CellScene& scene, Surface surface, int index = -1) const;

  /// The point of the table plane (z = 0) seen at the centre of pixel (u, v), from the per-pixel cache; NaN
  /// if that ray misses the table. Precondition: 0 <= u < width(), 0 <= v < height() (checked).
  Eigen::Vector2d TablePoint(int u, int v) const;

 private:
  struct Texture {
    cv::Mat texels;      // CV_32FC3, columns along the object's local +x, rows along its local -y (so that
                         // the print reads unmirrored from above)
    double half_x = 0;   // the face it covers: local x in [-half_x, half_x], m
    double half_y = 0;
  };
  struct SceneModel;

  SceneModel Model(const CellScene& scene, bool table, bool base, int only_peg,
                   const Distractor* distractor = nullptr) const;
  // The nearest surface the model draws along the ray through table point (tx, ty): its identifier, and its
  // albedo in `colour` (`table` is the table's albedo at that pixel).
  static int Shade(const SceneModel& m, double tx, double ty, const cv::Vec3f& table, cv::Vec3f* colour);
  // The pixel rectangles (clipped to the image) that hold everything the model draws.
  std::vector<cv::Rect> Regions(const CellScene& scene, const SceneModel& model) const;
  template <typename Target>
  void RenderRegion(const SceneModel& model, const cv::Rect& roi, cv::Mat* albedo, Target target,
                    cv::Mat* coverage) const;

  learning::CameraCalibration calibration_;
  CameraLook look_;
  Eigen::Vector3d centre_;   // the camera centre in the base frame
  cv::Mat table_points_;     // CV_32FC2: the table point of each pixel centre's ray (NaN if none)
  cv::Mat table_albedo_;     // CV_32FC3: the table's shading at those points
  std::vector<Texture> peg_textures_;
  Texture base_texture_;
  Texture distractor_texture_;
};

/// The phase of the demonstration a video frame shows.
enum class VideoPhase {
  kIdle,      ///< no hand in view, nothing moving
  kReach,     ///< the hand enters from the image's top border and comes down over the peg
  kGrasp,     ///< the hand rests on the peg (in view and static for a few frames)
  kCarry,     ///< the peg is lifted, carried over its hole and lowered into it
  kRelease,   ///< the hand rests on the seated peg
  kWithdraw,  ///< the hand leaves the view
};
const char* VideoPhaseName(VideoPhase phase);

/// Timing and motion of the demonstration video.
struct DemonstrationOptions {
  double fps = 10.0;                 ///< video frame rate, Hz (> 0)
  double start_pause_s = 1.0;        ///< static, no hand, before the first operation (>= 0)
  double between_pause_s = 0.8;      ///< static, no hand, between operations (>= 0)
  double end_pause_s = 1.0;          ///< static, no hand, after the last operation (>= 0)
  double reach_s = 1.6;              ///< from out of view to resting on the peg (> 0)
  double grasp_pause_s = 0.6;        ///< resting on the peg (>= 0)
  double carry_s = 2.2;              ///< lift, carry and lower into the hole (> 0)
  double release_pause_s = 0.5;      ///< resting on the seated peg (>= 0)
  double withdraw_s = 1.3;           ///< from the seated peg to out of view (> 0)
  double carry_lift_m = 0.08;        ///< how far above the higher of pick and seated top the peg is carried (>= 0)
  double keyframe_gain_spread = 0.015;            ///< each keyframe's own exposure draw (JitterLighting)
  double keyframe_gradient_spread_per_m = 0.02;
  std::uint64_t seed = 1;            ///< keyframe lighting draws and every frame's noise draw
  /// Every keyframe's and frame's blur and compression (a distractor, if any, stands still throughout).
  CameraFaults faults;
};

/// Ground truth of one video frame.
struct VideoFrameTruth {
  int index = 0;
  double time_s = 0.0;
  VideoPhase phase = VideoPhase::kIdle;
  int operation = -1;         ///< index into the task; -1 while idle
  bool hand_visible = false;  ///< some pixel of the hand or forearm is in the image
  bool peg_carried = false;   ///< the operation's peg is drawn held by the hand
  int background_state = 0;   ///< the static state (index into Demonstration::states()) behind the hand
  Eigen::Vector3d grasp_point = Eigen::Vector3d::Zero();  ///< the hand's grasp point (centre between its fingers), m
};

/// The demonstration of `task` from `initial`, seen by the top camera: the keyframes in the goal learner's
/// convention and a video of the same demonstration with a moving hand, each frame rendered on demand.
class Demonstration {
 public:
  /// Precomputes the states, the hand's motion and every frame's truth (the hand's visibility is measured on
  /// its rasterised outline). Keeps a reference to `camera`, which must outlive this object. Throws
  /// LearningError as DemonstrationStates, or for an option out of range.
  Demonstration(const TopCamera& camera, const CellScene& initial, std::vector<Operation> task = DefaultTask(),
                const DemonstrationOptions& options = {});

  /// The 2n + 1 static states: [0] initial, [2i + 1] after operation i's peg was lifted out of view, [2i + 2]
  /// after it was seated (see DemonstrationStates).
  const std::vector<CellScene>& states() const { return states_; }
  const std::vector<Operation>& task() const { return task_; }
  int keyframe_count() const { return static_cast<int>(states_.size()); }
  /// Keyframe k = states()[k] rendered with its own small lighting and noise draw (keyframe_lighting(k)).
  cv::Mat Keyframe(int k) const;
  Lighting keyframe_lighting(int k) const;
  /// The initial scene's truth for the task (pick and place of every operation).
  SceneTruth Truth() const;

  int frame_count() const { return static_cast<int>(frames_.size()); }
  double fps() const { return options_.fps; }
  const std::vector<VideoFrameTruth>& frames() const { return frames_; }
  /// Video frame i (0 <= i < frame_count(), checked): CV_8UC3, exposed with the initial scene's lighting and
  /// a noise draw of its own. Not const: the albedo of the last static state is cached, so that a sequential
  /// pass renders each state once and only composites the hand and the carried peg per frame.
  cv::Mat Frame(int i);

 private:
  cv::Mat FrameAlbedo(int i);

  const TopCamera& camera_;
  std::vector<Operation> task_;
  DemonstrationOptions options_;
  std::vector<CellScene> states_;
  std::vector<VideoFrameTruth> frames_;
  std::vector<double> carried_yaw_;  // per frame: the carried peg's yaw (when peg_carried)
  int cached_state_ = -1;
  cv::Mat cached_albedo_;
};

}  // namespace skill::sim
