#include "vision/keyframes.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace skill::learning {
namespace {

// An object's change is never larger than this share of the frame; a bigger one is a hand and forearm.
constexpr double kMaxObjectShare = 0.02;

bool TouchesBorder(const cv::Rect& r, const cv::Size& size) {
  return r.x <= 1 || r.y <= 1 || r.x + r.width >= size.width - 1 || r.y + r.height >= size.height - 1;
}

// Similarity of the colours inside two masked regions (hue-saturation histograms, correlation in [-1, 1]).
double ColourSimilarity(const cv::Mat& a, const cv::Mat& mask_a, const cv::Mat& b, const cv::Mat& mask_b) {
  const int channels[2] = {0, 1};
  const int bins[2] = {30, 16};
  const float hue[2] = {0.f, 180.f};
  const float sat[2] = {0.f, 256.f};
  const float* ranges[2] = {hue, sat};
  cv::Mat hsv_a, hsv_b, hist_a, hist_b;
  cv::cvtColor(a, hsv_a, cv::COLOR_BGR2HSV);
  cv::cvtColor(b, hsv_b, cv::COLOR_BGR2HSV);
  cv::calcHist(&hsv_a, 1, channels, mask_a, hist_a, 2, bins, ranges);
  cv::calcHist(&hsv_b, 1, channels, mask_b, hist_b, 2, bins, ranges);
  return cv::compareHist(hist_a, hist_b, cv::HISTCMP_CORREL);
}

}  // namespace

void KeyframeParams::CheckInvariants() const {
  SKILL_THROW_UNLESS(analysis_width >= 32 && analysis_width <= 4096,
                     "analysis_width must be in [32, 4096], got " << analysis_width);
  SKILL_THROW_UNLESS(motion_threshold > 0.0 && motion_threshold < 255.0,
                     "motion_threshold must be in (0, 255), got " << motion_threshold);
  SKILL_THROW_UNLESS(still_fraction >= 0.0 && still_fraction < 1.0,
                     "still_fraction must be in [0, 1), got " << still_fraction);
  SKILL_THROW_UNLESS(min_still_frames >= 1, "min_still_frames must be >= 1, got " << min_still_frames);
  change.CheckInvariants();
}

KeyframeExtractor::KeyframeExtractor(KeyframeParams params) : params_(std::move(params)) { params_.CheckInvariants(); }

void KeyframeExtractor::Add(const cv::Mat& frame) {
  SKILL_THROW_UNLESS(!frame.empty() && frame.type() == CV_8UC3,
                     "video frame " << frames_ << ": expected an 8-bit BGR image");
  if (frames_ == 0) size_ = frame.size();
  SKILL_THROW_UNLESS(frame.size() == size_, "video frame " << frames_ << ": size " << frame.cols << "x" << frame.rows
                                                           << " differs from the first frame's " << size_.width
                                                           << "x" << size_.height);
  const double scale = std::min(1.0, static_cast<double>(params_.analysis_width) / frame.cols);
  cv::Mat small;
  cv::resize(frame, small, cv::Size(), scale, scale, cv::INTER_AREA);
  cv::cvtColor(small, small, cv::COLOR_BGR2GRAY);
  cv::GaussianBlur(small, small, cv::Size(3, 3), 0.0);

  bool still = false;
  if (!previous_small_.empty()) {
    cv::Mat diff;
    cv::absdiff(small, previous_small_, diff);
    const double moved = cv::countNonZero(diff > params_.motion_threshold);
    still = moved <= params_.still_fraction * static_cast<double>(diff.total());
  }
  if (still) {
    if (run_count_ == 0) {
      // The previous frame belongs to the stretch too, but only frames from here on are averaged.
      run_first_ = frames_;
      run_sum_ = cv::Mat::zeros(frame.size(), CV_32FC3);
    }
    cv::accumulate(frame, run_sum_);
    ++run_count_;
  } else {
    CloseRun();
  }
  previous_small_ = small;
  ++frames_;
}

void KeyframeExtractor::CloseRun() {
  if (run_count_ >= params_.min_still_frames) {
    StaticScene scene;
    run_sum_.convertTo(scene.mean, CV_8UC3, 1.0 / run_count_);
    scene.first = run_first_;
    scene.last = run_first_ + run_count_;
    scenes_.push_back(std::move(scene));
  }
  run_count_ = 0;
  run_sum_.release();
}

ExtractedKeyframes KeyframeExtractor::Finish() {
  CloseRun();
  ExtractedKeyframes out;
  out.frames = frames_;
  out.static_scenes = static_cast<int>(scenes_.size());
  SKILL_THROW_UNLESS(frames_ > 0, "video: no frames");
  SKILL_THROW_UNLESS(!scenes_.empty(), "video: no static scene in " << frames_ << " frames (the scene must rest for "
                                                                    << params_.min_still_frames
                                                                    << " frames between movements)");

  // Hand-free scenes: the first, then every static scene that differs from the last accepted one only by
  // object-sized changes away from the image border.
  const double max_object_area = kMaxObjectShare * static_cast<double>(size_.area());
  std::vector<const StaticScene*> accepted{&scenes_.front()};
  std::vector<std::vector<ChangeRegion>> steps;
  for (std::size_t s = 1; s < scenes_.size(); ++s) {
    std::vector<ChangeRegion> changes = FindChanges(accepted.back()->mean, scenes_[s].mean, params_.change);
    if (changes.empty()) continue;  // the same scene again
    const bool hand = std::any_of(changes.begin(), changes.end(), [&](const ChangeRegion& c) {
      return TouchesBorder(c.bounds, size_) || c.area_px > max_object_area;
    });
    if (hand) {
      ++out.hand_scenes;
      continue;
    }
    accepted.push_back(&scenes_[s]);
    steps.push_back(std::move(changes));
  }
  SKILL_THROW_UNLESS(accepted.size() >= 2, "video: " << scenes_.size() << " static scene(s), " << out.hand_scenes
                                                     << " with a hand in view, and no completed pick and place");

  const auto middle = [](const StaticScene* s) { return (s->first + s->last) / 2; };
  out.keyframes.push_back(accepted.front()->mean);
  out.frame_indices.push_back(middle(accepted.front()));
  for (std::size_t i = 0; i < steps.size(); ++i) {
    const cv::Mat& before = accepted[i]->mean;
    const cv::Mat& after = accepted[i + 1]->mean;
    const std::vector<ChangeRegion>& changes = steps[i];
    SKILL_THROW_UNLESS(changes.size() == 2, "video: between frames " << middle(accepted[i]) << " and "
                                                                    << middle(accepted[i + 1]) << " " << changes.size()
                                                                    << " change(s), expected two (one object picked "
                                                                    << "up, the same object placed)");
    // The object that vanished at the pick appears at the place: the before-colours of the pick region
    // resemble the after-colours of the place region.
    const double first_is_pick = ColourSimilarity(before, changes[0].mask, after, changes[1].mask);
    const double second_is_pick = ColourSimilarity(before, changes[1].mask, after, changes[0].mask);
    const ChangeRegion& pick = first_is_pick >= second_is_pick ? changes[0] : changes[1];
    cv::Mat lifted = before.clone();
    cv::Mat grown;
    cv::dilate(pick.mask, grown, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(9, 9)));
    after.copyTo(lifted, grown);
    out.keyframes.push_back(std::move(lifted));
    out.frame_indices.push_back(middle(accepted[i + 1]));
    out.keyframes.push_back(after);
    out.frame_indices.push_back(middle(accepted[i + 1]));
  }
  return out;
}

}  // namespace skill::learning
