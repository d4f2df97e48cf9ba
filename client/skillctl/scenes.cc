// `skillctl simulate scenes`: the top camera's view of the simulated cell. Writes the calibration, the
// demonstration's keyframes and video, the paper's six experiments (Figure 9), optionally random scenes, and
// the ground truth of all of them in truth.json.
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include <unistd.h>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "client/calibration_io.h"
#include "client/skillctl/commands.h"
#include "client/image_io.h"
#include "client/trajectory_io.h"
#include "vision/camera.h"
#include "vision/media/media.h"
#include "sim/cell.h"
#include "sim/photo_scenes.h"
#include "sim/top_camera.h"

namespace skill::skillctl {
namespace {

struct ScenesOptions {
  std::uint64_t seed = 1;
  std::string out;
  int random = 0;
  int quality = 95;
  std::string style = "rendered";
  std::vector<int> plain_pegs{3};
};

// The calibration the scenes are rendered with: the simulated Kinect over the cell with a small, realistic
// lens distortion, so that a consumer that skips undistortion is off by a few pixels at the image edges.
learning::CameraCalibration ScenesCalibration() {
  learning::CameraCalibration c = sim::SimulatedCameraCalibration();
  return c;
}

nlohmann::json Json(const Eigen::Vector3d& p) { return {p.x(), p.y(), p.z()}; }
nlohmann::json Json(const Eigen::Vector2d& p) { return {p.x(), p.y()}; }
nlohmann::json Json(const sim::PlanarPose& p) { return {{"x", p.x}, {"y", p.y}, {"yaw", p.yaw}}; }

const char* PlacementName(sim::PegPlacement p) {
  switch (p) {
    case sim::PegPlacement::kOnTable: return "table";
    case sim::PegPlacement::kInHole: return "hole";
    case sim::PegPlacement::kHeld: return "held";
    case sim::PegPlacement::kRemoved: return "removed";
  }
  return "unknown";
}

nlohmann::json Json(const sim::OperationTruth& o, int index) {
  return {{"operation", index},
          {"peg", o.operation.peg},
          {"peg_name", sim::PegName(o.operation.peg)},
          {"hole", o.operation.hole},
          {"pick_point", Json(o.pick_point)},
          {"pick_pixel", Json(o.pick_pixel)},
          {"pick_yaw", o.pick_yaw},
          {"place_point", Json(o.place_point)},
          {"place_pixel", Json(o.place_pixel)},
          {"place_yaw", o.place_yaw}};
}

nlohmann::json Json(const sim::SceneTruth& t) {
  nlohmann::json j;
  j["base"] = Json(t.base);
  j["pegs"] = nlohmann::json::array();
  for (int i = 0; i < sim::kPegCount; ++i) {
    const sim::PegTruth& p = t.pegs[i];
    nlohmann::json peg = {{"peg", i}, {"name", sim::PegName(i)}, {"placement", PlacementName(p.placement)},
                          {"visible", p.visible}};
    if (p.visible) {
      peg["pose"] = Json(p.pose);
      peg["top_centre"] = Json(p.top_centre);
      peg["pixel"] = Json(p.pixel);
    }
    j["pegs"].push_back(peg);
  }
  j["holes"] = nlohmann::json::array();
  for (int h = 0; h < sim::kHoleCount; ++h) {
    j["holes"].push_back({{"hole", h}, {"centre", Json(t.holes[h].centre)}, {"pixel", Json(t.holes[h].pixel)}});
  }
  j["operations"] = nlohmann::json::array();
  for (std::size_t i = 0; i < t.operations.size(); ++i) j["operations"].push_back(Json(t.operations[i], static_cast<int>(i)));
  return j;
}

nlohmann::json Json(const sim::CellGeometry& g) {
  return {{"base_width_m", g.base_width_m},     {"base_length_m", g.base_length_m},
          {"base_height_m", g.base_height_m},   {"hole_local_y_m", g.hole_local_y_m},
          {"hole_depth_m", g.hole_depth_m},     {"hole_side_m", g.hole_side_m()},
          {"clearance_m", g.clearance_m},       {"peg_side_m", g.peg_side_m},
          {"peg_height_m", g.peg_height_m},     {"seated_peg_top_z", g.seated_peg_top_z()},
          {"table_peg_top_z", g.table_peg_top_z()}};
}

nlohmann::json Json(const sim::Lighting& l) {
  return {{"gain", l.gain}, {"gradient_per_m", Json(l.gradient_per_m)}, {"noise_sigma", l.noise_sigma}};
}

nlohmann::json Json(const sim::CameraFaults& f) {
  nlohmann::json j = {{"blur_sigma_px", f.blur_sigma_px}, {"jpeg_quality", f.jpeg_quality}};
  if (f.distractor) {
    j["distractor"] = {{"pose", Json(f.distractor->pose)},
                       {"side_m", f.distractor->side_m},
                       {"height_m", f.distractor->height_m}};
  }
  return j;
}

std::string Join(const std::string& dir, const std::string& name) { return (std::filesystem::path(dir) / name).string(); }

void RunSimulateScenes(const ScenesOptions& o) {
  if (o.random < 0) throw client::InputError("--random: " + std::to_string(o.random) + ", must be >= 0");
  if (o.quality < 1 || o.quality > 100) {
    throw client::InputError("--quality: " + std::to_string(o.quality) + ", must be 1..100");
  }
  std::error_code ec;
  std::filesystem::create_directories(o.out, ec);
  if (ec) throw client::InputError(o.out + ": cannot create directory: " + ec.message());
  const auto started = std::chrono::steady_clock::now();

  if (o.style != "rendered" && o.style != "photo") {
    throw client::InputError("--style: '" + o.style + "', must be rendered or photo");
  }
  const bool photo = o.style == "photo";
  sim::CameraLook look;
  look.style = photo ? sim::SceneStyle::kPhoto : sim::SceneStyle::kRendered;
  for (int p : o.plain_pegs) {
    if (p < 0 || p >= sim::kPegCount) {
      throw client::InputError("--plain-pegs: " + std::to_string(p) + ", must be a peg 0.." +
                               std::to_string(sim::kPegCount - 1));
    }
    if (photo) look.plain_pegs |= 1u << p;
  }
  const learning::CameraCalibration calibration = ScenesCalibration();
  client::WriteCalibration(Join(o.out, "calibration.yaml"), calibration);
  const sim::TopCamera camera(calibration, look);

  nlohmann::json truth;
  truth["seed"] = o.seed;
  truth["calibration"] = "calibration.yaml";
  truth["image_size"] = {camera.width(), camera.height()};
  truth["conventions"] =
      "robot base frame, metres and radians (table z = 0, x forward, y left, z up); pixels in OpenCV's "
      "convention (pixel centres at integer coordinates), through the distorted calibration; pegs, holes and "
      "operations are 0-based (peg i belongs to hole i)";
  truth["geometry"] = Json(sim::CellGeometry());
  truth["style"] = o.style;
  if (photo) {
    nlohmann::json plain = nlohmann::json::array();
    for (int p = 0; p < sim::kPegCount; ++p) {
      if ((look.plain_pegs >> p) & 1u) plain.push_back(p);
    }
    truth["plain_pegs"] = plain;
    truth["photo"] =
        "textures cut from OpenCV's sample photographs (sim/photo/NOTICE.md); each new scene has its own camera "
        "height (its calibration file), flicker, gradient, noise, blur, JPEG quality and a distractor block";
  }

  // Progress on a terminal (issue 18: it was silent for half a minute): what is being drawn, item i of n.
  const bool terminal = isatty(fileno(stderr)) != 0;
  auto progress = [&](const char* what, int i, int n) {
    if (terminal) std::fprintf(stderr, "\rsimulate scenes: %s %d of %d\x1b[K", what, i + 1, n);
  };

  // The demonstration: keyframes k0..k(2n) and the video.
  nlohmann::json d_faults;
  sim::DemonstrationOptions demo_options;
  demo_options.seed = o.seed;
  sim::CellScene initial = sim::DemonstrationScene(o.seed);
  if (photo) {
    const sim::PhotoShot shot = sim::PhotoDemonstrationShot(o.seed, calibration);
    initial = shot.scene;
    demo_options.faults = shot.faults;
    demo_options.keyframe_gain_spread = 0.0;  // the flicker is fixed while one demonstration is filmed
    d_faults = Json(shot.faults);
  }
  sim::Demonstration demo(camera, initial, sim::DefaultTask(), demo_options);
  nlohmann::json d;
  if (photo) d["faults"] = d_faults;
  d["lighting"] = Json(initial.lighting);
  d["keyframes"] = nlohmann::json::array();
  for (int k = 0; k < demo.keyframe_count(); ++k) {
    progress("keyframe", k, demo.keyframe_count());
    const std::string name = "k" + std::to_string(k) + ".png";
    client::WritePng(Join(o.out, name), demo.Keyframe(k));
    std::string shows = "initial scene";
    if (k > 0) {
      const sim::Operation& op = demo.task()[(k - 1) / 2];
      shows = k % 2 == 1 ? std::string("after lifting peg ") + sim::PegName(op.peg) + " out of view"
                         : std::string("after seating peg ") + sim::PegName(op.peg) + " in hole " +
                               std::to_string(op.hole);
    }
    d["keyframes"].push_back({{"file", name}, {"index", k}, {"shows", shows}});
  }
  const sim::SceneTruth demo_truth = demo.Truth();
  d["truth"] = Json(demo_truth);
  d["operations"] = d["truth"]["operations"];
  for (std::size_t i = 0; i < demo_truth.operations.size(); ++i) {
    d["operations"][i]["keyframes"] = {{"before", 2 * i}, {"lifted", 2 * i + 1}, {"seated", 2 * i + 2}};
  }

  // OpenCV's own MJPEG writer honours the quality setting (Debian's FFmpeg backend ignores it and writes about
  // 45 kB a frame); any AVI reader, FFmpeg's included, decodes it.
  const std::string video_path = Join(o.out, "demo.avi");
  std::string writer_error;
  std::unique_ptr<media::VideoWriter> writer = media::OpenMjpegWriter(
      video_path, demo.fps(), cv::Size(camera.width(), camera.height()), o.quality, &writer_error);
  if (!writer) throw client::InputError(video_path + ": " + writer_error);
  double render_s = 0.0;
  nlohmann::json frames = nlohmann::json::array();
  for (int i = 0; i < demo.frame_count(); ++i) {
    if (i % 10 == 0) progress("demo.avi frame", i, demo.frame_count());
    const auto t0 = std::chrono::steady_clock::now();
    const cv::Mat frame = demo.Frame(i);
    render_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    writer->Write(frame);
    const sim::VideoFrameTruth& f = demo.frames()[i];
    frames.push_back({{"index", f.index},
                      {"time_s", f.time_s},
                      {"hand_visible", f.hand_visible},
                      {"phase", sim::VideoPhaseName(f.phase)},
                      {"operation", f.operation},
                      {"peg_carried", f.peg_carried},
                      {"background_keyframe", f.background_state},
                      {"grasp_point", Json(f.grasp_point)}});
  }
  writer.reset();
  d["video"] = {{"file", "demo.avi"}, {"codec", "MJPG"}, {"quality", o.quality}, {"fps", demo.fps()},
                {"frame_count", demo.frame_count()},
                {"frames", frames}};
  truth["demonstration"] = d;

  // The paper's six experiments, then the random scenes.
  // Photographic scenes: each with its own faults and camera height, so its own calibration file.
  auto write_scene = [&](const sim::CellScene& layout, const std::string& name, std::uint64_t shot_seed) {
    if (!photo) {
      client::WritePng(Join(o.out, name), camera.Render(layout));
      return nlohmann::json{{"file", name}, {"lighting", Json(layout.lighting)},
                            {"truth", Json(sim::ComputeTruth(layout, calibration))}};
    }
    const sim::PhotoShot shot = sim::PhotoShotOf(layout, shot_seed, calibration);
    const sim::TopCamera shot_camera(shot.calibration, look);
    const std::string stem = std::filesystem::path(name).stem().string();
    client::WriteCalibration(Join(o.out, stem + ".calibration.yaml"), shot.calibration);
    client::WritePng(Join(o.out, name), shot_camera.Render(shot.scene, shot.faults));
    return nlohmann::json{{"file", name},
                          {"calibration", stem + ".calibration.yaml"},
                          {"camera_height_factor", shot.camera_height_factor},
                          {"lighting", Json(shot.scene.lighting)},
                          {"faults", Json(shot.faults)},
                          {"truth", Json(sim::ComputeTruth(shot.scene, shot.calibration))}};
  };
  truth["experiments"] = nlohmann::json::array();
  for (int e = 1; e <= 6; ++e) {
    progress("experiment", e - 1, 6);
    nlohmann::json j = write_scene(sim::ExperimentScene(e, o.seed), "exp" + std::to_string(e) + ".png",
                                   sim::ExperimentShotSeed(e, o.seed));
    j["experiment"] = e;
    j["description"] = sim::ExperimentDescription(e);
    truth["experiments"].push_back(j);
  }
  truth["random"] = nlohmann::json::array();
  for (int r = 0; r < o.random; ++r) {
    progress("random scene", r, o.random);
    char name[32];
    std::snprintf(name, sizeof name, "random_%03d.png", r);
    const std::uint64_t seed = o.seed * 1000003ULL + static_cast<std::uint64_t>(r);
    nlohmann::json j = write_scene(photo ? sim::PhotoRandomLayout(seed) : sim::RandomScene(seed), name, seed);
    j["scene_seed"] = seed;
    truth["random"].push_back(j);
  }

  if (terminal) std::fprintf(stderr, "\r\x1b[K");
  const std::string truth_path = Join(o.out, "truth.json");
  std::ofstream f(truth_path);
  f << truth.dump(2) << '\n';
  if (!f) throw client::InputError(truth_path + ": cannot write");
  const double total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  std::printf("wrote to %s: calibration.yaml; k0.png..k%d.png; demo.avi (%d frames, %.1f s at %g fps, %.0f ms to "
              "render a frame); exp1.png..exp6.png",
              o.out.c_str(), demo.keyframe_count() - 1, demo.frame_count(), demo.frame_count() / demo.fps(),
              demo.fps(), 1000.0 * render_s / demo.frame_count());
  if (o.random > 0) std::printf("; random_000.png..random_%03d.png", o.random - 1);
  std::printf("; truth.json (%.1f s in all)\n", total_s);
}

}  // namespace

/// `simulate scenes`: registered on the `simulate` command group.
void AddSimulateScenesCommand(CLI::App& simulate) {
  auto options = std::make_shared<ScenesOptions>();
  CLI::App* s = simulate.add_subcommand(
      "scenes", "Top-camera images of the cell with truth: demonstration keyframes and video, experiments 1-6");
  s->add_option("--seed", options->seed, "random seed (lighting, noise, experiments 2-6)")->capture_default_str();
  s->add_option("--out", options->out,
                "output directory (calibration.yaml, k*.png, demo.avi, exp*.png, truth.json)")
      ->required();
  s->add_option("--random", options->random, "also write this many random scenes (random_NNN.png)")
      ->capture_default_str();
  s->add_option("--quality", options->quality, "JPEG quality of the video's frames, 1..100")->capture_default_str();
  s->add_option("--style", options->style,
                "rendered (the drawn cell) or photo (textures from real photographs, and a real camera's faults: "
                "noise, blur, JPEG, lighting gradient and flicker, a distractor, the camera's height +-10% with "
                "a calibration file per scene, the base turned up to +-30 deg in random scenes)")
      ->capture_default_str();
  s->add_option("--plain-pegs", options->plain_pegs, "photo style: pegs (0..3) with a plain, low-texture top")
      ->capture_default_str();
  s->callback([options] { RunSimulateScenes(*options); });
}

}  // namespace skill::skillctl
