// Keyframes from a demonstration video (beyond the paper, which extracted them by hand): static-scene
// detection between hand movements. Frames are analysed at a reduced size as they arrive, so a long 1080p video
// is never held in memory; each static stretch is kept as the mean of its frames (less sensor noise).
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "vision/vsl.h"

namespace skill::learning {

struct KeyframeParams {
  int analysis_width = 480;         ///< frames are compared for motion at this width
  double motion_threshold = 10.0;   ///< grey levels between consecutive analysis frames that count as motion
  double still_fraction = 2e-4;     ///< a frame is still if at most this share of its pixels moved
  int min_still_frames = 3;         ///< a static scene lasts at least this many consecutive still frames
  GoalLearningParams change;        ///< how changes between static scenes are found (FindChanges)

  /// Throws LearningError naming the field unless every value is in range.
  void CheckInvariants() const;
};

/// What the extractor found.
struct ExtractedKeyframes {
  /// 2 * eta + 1 keyframes in LearnGoals' convention. Between two hand-free scenes a real video shows no
  /// hand-free frame with the object lifted away, so k(2i-1) is composed: k(2i-2) with the pick region taken
  /// from k(2i).
  std::vector<cv::Mat> keyframes;
  /// For each keyframe, the index of the video frame at the middle of its static stretch (for k(2i-1), that of
  /// k(2i)).
  std::vector<int> frame_indices;
  int frames = 0;                ///< frames read
  int static_scenes = 0;         ///< static stretches found
  int hand_scenes = 0;           ///< static stretches rejected because a hand (a change touching the image
                                 ///< border, or larger than any object) was in view
};

/// Feeds frames in order; Finish() returns the keyframes.
class KeyframeExtractor {
 public:
  /// Throws LearningError if the parameters are invalid.
  explicit KeyframeExtractor(KeyframeParams params = {});

  /// Adds the next frame (8-bit BGR, every frame the same size). Throws LearningError on a frame of another
  /// size or type, naming its index.
  void Add(const cv::Mat& frame);

  /// Ends the video and extracts the keyframes. The video must start with the scene at rest and no hand in
  /// view. Throws LearningError if it does not fit a demonstration: no static scene, fewer than two
  /// hand-free scenes, or a step between hand-free scenes that is not one object picked and one placed.
  ExtractedKeyframes Finish();

  int frames() const { return frames_; }

 private:
  struct StaticScene {
    cv::Mat mean;       // 8-bit BGR, full size
    int first = 0;
    int last = 0;
  };
  void CloseRun();

  KeyframeParams params_;
  int frames_ = 0;
  cv::Size size_;
  cv::Mat previous_small_;
  cv::Mat run_sum_;       // CV_32FC3 sum of the current still run
  int run_first_ = -1;
  int run_count_ = 0;
  std::vector<StaticScene> scenes_;
};

}  // namespace skill::learning
