// Photographic scenes: the cell's layouts seen by a real-looking top camera (SceneStyle::kPhoto) with the
// faults a real one has: sensor noise, a slight blur, JPEG artefacts, a lighting gradient, a global flicker of
// brightness between scenes (fixed while one demonstration is filmed), a distractor object that belongs to no
// operation, the camera's height off the nominal by up to +-10% (each scene comes with the calibration of the
// camera that took it), the base turned up to +-30 deg and the pegs at any turn. Deterministic in the seed.
//
// Pixel convention (as everywhere in the project, OpenCV's): pixel (u, v) is the sample at the centre of the
// pixel, so a square patch of n x n pixels has its centre at ((n - 1) / 2, (n - 1) / 2), and the truth of a
// scene (ComputeTruth with the shot's calibration) is where each centre lands in those coordinates.
#pragma once

#include <cstdint>

#include "vision/camera.h"
#include "sim/cell.h"
#include "sim/top_camera.h"

namespace skill::sim {

/// The ranges the faults are drawn from.
struct PhotoFaultRanges {
  double flicker = 0.20;                  ///< scene gain uniform in [1 - flicker, 1 + flicker]
  double gradient_max_per_m = 0.5;        ///< lighting gradient magnitude uniform in [0, this], any direction
  double noise_sigma = 3.0;               ///< sensor noise, grey levels
  double blur_min_px = 0.4;               ///< optical blur sigma uniform in [min, max], px
  double blur_max_px = 0.9;
  int jpeg_min_quality = 75;              ///< JPEG quality uniform in [min, max]
  int jpeg_max_quality = 92;
  double camera_height_spread = 0.10;     ///< camera height times 1 + U(-spread, spread)
  double max_base_yaw_rad = 30.0 * 3.14159265358979323846 / 180.0;  ///< PhotoRandomLayout's base turn bound
  bool distractor = true;                 ///< a distractor block on the table in every new scene

  /// Throws LearningError naming the field unless every value is in range.
  void CheckInvariants() const;
};

/// One photographic image's set-up: the layout and lighting, the faults, and the camera it is taken with.
struct PhotoShot {
  CellScene scene;
  CameraFaults faults;
  double camera_height_factor = 1.0;       ///< the camera's height over the table / the nominal's
  learning::CameraCalibration calibration; ///< the nominal calibration with the camera at that height
};

/// `nominal` with the camera moved along its height over the table by `factor` (> 0).
learning::CameraCalibration CameraAtHeight(const learning::CameraCalibration& nominal, double factor);

/// The demonstration's set-up: DemonstrationScene(seed)'s layout under the nominal camera, with one flicker
/// draw and gradient for the whole demonstration, blur and compression; no distractor.
PhotoShot PhotoDemonstrationShot(std::uint64_t seed, const learning::CameraCalibration& nominal,
                                 const PhotoFaultRanges& ranges = {});

/// A new scene's set-up: `layout` (its lighting replaced) with every fault drawn from `seed`: flicker,
/// gradient, noise, blur, compression, the camera's height and a distractor placed on the free table in view
/// (at least 2 cm from the base and every peg on the table). Throws LearningError if no free place is found.
PhotoShot PhotoShotOf(const CellScene& layout, std::uint64_t seed, const learning::CameraCalibration& nominal,
                      const PhotoFaultRanges& ranges = {});

/// The seed of experiment `experiment`'s photographic shot for the draw `seed` (as `skillctl simulate scenes
/// --style photo --seed seed` writes exp<experiment>.png, and scara-sim --scenes photo exposes it).
std::uint64_t ExperimentShotSeed(int experiment, std::uint64_t seed);

/// A random valid layout (RandomScene) with the base turned no more than ranges.max_base_yaw_rad; deterministic.
CellScene PhotoRandomLayout(std::uint64_t seed, const PhotoFaultRanges& ranges = {});

}  // namespace skill::sim
