#include "sim/photo_scenes.h"

#include <cmath>
#include <random>

#include "core/angles.h"
#include "core/error.h"

namespace skill::sim {
namespace {

using skill::core::kPi;

std::uint64_t SplitMix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

double Uniform(std::mt19937_64& rng, double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }

Lighting DrawLighting(std::mt19937_64& rng, const PhotoFaultRanges& r) {
  Lighting l;
  l.gain = 1.0 + Uniform(rng, -r.flicker, r.flicker);
  const double magnitude = Uniform(rng, 0.0, r.gradient_max_per_m);
  const double direction = Uniform(rng, -kPi, kPi);
  l.gradient_per_m = magnitude * Eigen::Vector2d(std::cos(direction), std::sin(direction));
  l.noise_sigma = r.noise_sigma;
  l.noise_seed = rng();
  return l;
}

void DrawBlurAndCompression(std::mt19937_64& rng, const PhotoFaultRanges& r, CameraFaults* f) {
  f->blur_sigma_px = Uniform(rng, r.blur_min_px, r.blur_max_px);
  f->jpeg_quality = std::uniform_int_distribution<int>(r.jpeg_min_quality, r.jpeg_max_quality)(rng);
}

}  // namespace

void PhotoFaultRanges::CheckInvariants() const {
  SKILL_THROW_UNLESS(std::isfinite(flicker) && flicker >= 0.0 && flicker < 0.5, "flicker must be in [0, 0.5), got "
                                                                                   << flicker);
  SKILL_THROW_UNLESS(std::isfinite(gradient_max_per_m) && gradient_max_per_m >= 0.0 && gradient_max_per_m <= 1.5,
                     "gradient_max_per_m must be in [0, 1.5], got " << gradient_max_per_m);
  SKILL_THROW_UNLESS(std::isfinite(noise_sigma) && noise_sigma >= 0.0, "noise_sigma must be >= 0, got " << noise_sigma);
  SKILL_THROW_UNLESS(std::isfinite(blur_min_px) && blur_min_px >= 0.0 && blur_max_px >= blur_min_px && blur_max_px <= 5.0,
                     "blur must satisfy 0 <= blur_min_px <= blur_max_px <= 5, got " << blur_min_px << ", " << blur_max_px);
  SKILL_THROW_UNLESS(jpeg_min_quality >= 1 && jpeg_max_quality >= jpeg_min_quality && jpeg_max_quality <= 100,
                     "jpeg quality must satisfy 1 <= min <= max <= 100, got " << jpeg_min_quality << ", " << jpeg_max_quality);
  SKILL_THROW_UNLESS(std::isfinite(camera_height_spread) && camera_height_spread >= 0.0 && camera_height_spread <= 0.3,
                     "camera_height_spread must be in [0, 0.3], got " << camera_height_spread);
  SKILL_THROW_UNLESS(std::isfinite(max_base_yaw_rad) && max_base_yaw_rad >= 0.0 && max_base_yaw_rad <= kPi,
                     "max_base_yaw_rad must be in [0, pi], got " << max_base_yaw_rad);
}

learning::CameraCalibration CameraAtHeight(const learning::CameraCalibration& nominal, double factor) {
  SKILL_THROW_UNLESS(std::isfinite(factor) && factor > 0.0, "camera height factor must be > 0, got " << factor);
  learning::CameraCalibration c = nominal;
  Eigen::Vector3d t = c.base_T_camera.translation();
  t.z() = c.table_z + factor * (t.z() - c.table_z);
  c.base_T_camera.translation() = t;
  return c;
}

PhotoShot PhotoDemonstrationShot(std::uint64_t seed, const learning::CameraCalibration& nominal,
                                 const PhotoFaultRanges& ranges) {
  ranges.CheckInvariants();
  std::mt19937_64 rng(SplitMix64(seed ^ 0x50484F544F44454DULL));  // "PHOTODEM"
  PhotoShot shot;
  shot.scene = DemonstrationScene(seed);
  shot.scene.lighting = DrawLighting(rng, ranges);
  DrawBlurAndCompression(rng, ranges, &shot.faults);
  shot.calibration = nominal;
  return shot;
}

std::uint64_t ExperimentShotSeed(int experiment, std::uint64_t seed) {
  return seed * 1000003ULL + 900000ULL + static_cast<std::uint64_t>(experiment);
}

CellScene PhotoRandomLayout(std::uint64_t seed, const PhotoFaultRanges& ranges) {
  ranges.CheckInvariants();
  for (std::uint64_t k = 0; k < 100000; ++k) {
    CellScene s = RandomScene(SplitMix64(seed * 0x9E3779B97F4A7C15ULL + k));
    if (std::abs(WrapAngle(s.base.yaw)) <= ranges.max_base_yaw_rad) return s;
  }
  SKILL_THROW_UNLESS(false, "no random layout with the base within " << ranges.max_base_yaw_rad << " rad");
  return {};
}

PhotoShot PhotoShotOf(const CellScene& layout, std::uint64_t seed, const learning::CameraCalibration& nominal,
                      const PhotoFaultRanges& ranges) {
  ranges.CheckInvariants();
  layout.CheckInvariants();
  std::mt19937_64 rng(SplitMix64(seed ^ 0x50484F544F53484FULL));  // "PHOTOSHO"
  PhotoShot shot;
  shot.scene = layout;
  shot.scene.lighting = DrawLighting(rng, ranges);
  DrawBlurAndCompression(rng, ranges, &shot.faults);
  shot.camera_height_factor = 1.0 + Uniform(rng, -ranges.camera_height_spread, ranges.camera_height_spread);
  shot.calibration = CameraAtHeight(nominal, shot.camera_height_factor);
  if (!ranges.distractor) return shot;
  // The distractor: on the reachable table (where a part might stand), clear of the base and the pegs.
  std::vector<Footprint> taken{BaseFootprint(layout)};
  for (int i = 0; i < kPegCount; ++i) {
    if (layout.pegs[i].placement == PegPlacement::kOnTable) taken.push_back(PegFootprint(layout, i));
  }
  for (int attempt = 0; attempt < 5000; ++attempt) {
    Distractor d;
    d.side_m = Uniform(rng, 0.045, 0.065);
    d.height_m = Uniform(rng, 0.030, 0.060);
    const double radius = Uniform(rng, 0.16, 0.38), angle = Uniform(rng, -kPi / 2.0, kPi / 2.0);
    d.pose = PlanarPose{radius * std::cos(angle), radius * std::sin(angle), Uniform(rng, -kPi, kPi)};
    if (d.pose.x < 0.06) continue;
    const Footprint f = DistractorFootprint(d);
    bool clear = true;
    for (const Footprint& t : taken) clear = clear && FootprintGap(f, t) >= 0.02;
    if (!clear) continue;
    bool in_view = true;
    for (const Eigen::Vector2d& corner : f) {
      const Eigen::Vector2d px = learning::ProjectToPixel(shot.calibration, Eigen::Vector3d(corner.x(), corner.y(), d.height_m));
      in_view = in_view && px.x() > 8 && px.y() > 8 && px.x() < shot.calibration.width - 9 &&
                px.y() < shot.calibration.height - 9;
    }
    if (!in_view) continue;
    shot.faults.distractor = d;
    return shot;
  }
  SKILL_THROW_UNLESS(false, "no free place on the table for the distractor (seed " << seed << ")");
  return shot;
}

}  // namespace skill::sim
