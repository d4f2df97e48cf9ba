// `skillctl goals learn|generalize`: the offline goal-configuration commands (paper 2.5, Algorithm 2).
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "client/calibration_io.h"
#include "client/image_io.h"
#include "client/skillctl/commands.h"
#include "client/skillctl/goal_options.h"
#include "client/skillctl/text_files.h"
#include "client/trajectory_io.h"
#include "core/angles.h"
#include "core/error.h"
#include "vision/goal_drawing.h"
#include "vision/goal_generalisation.h"
#include "vision/keyframes.h"
#include "vision/vsl.h"
#include "vision/media/media.h"
#include "codec/skill_codec.h"
#include "codec/task_codec.h"

namespace skill::skillctl {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

struct LearnOptions {
  std::vector<std::string> keyframes;
  std::string video;
  std::string calibration;
  std::string out;
  std::string name;
  GoalParameterOptions goal;
};

struct GeneralizeOptions {
  std::string task;
  std::string image;
  std::string calibration;
  bool json = false;
  std::string draw;
};

// Reads the video frame by frame into the keyframe extractor, with progress on a terminal.
learning::ExtractedKeyframes ExtractFromVideo(const std::string& path, const learning::CameraCalibration& calibration,
                                              const learning::GoalLearningParams& params) {
  if (!std::filesystem::is_regular_file(path)) throw client::InputError(path + ": no such video file");
  const std::unique_ptr<media::VideoReader> capture = media::OpenVideo(path);
  if (!capture) throw client::InputError(path + ": cannot open as a video (unknown format or corrupt)");
  const double total = capture->FrameCount();
  learning::KeyframeParams kp;
  kp.change = params;
  learning::KeyframeExtractor extractor(kp);
  const bool terminal = isatty(fileno(stderr)) != 0;
  cv::Mat frame;
  while (capture->Read(&frame)) {
    if (frame.cols != calibration.width || frame.rows != calibration.height) {
      throw client::InputError(path + ": frame " + std::to_string(extractor.frames()) + " is " +
                               std::to_string(frame.cols) + "x" + std::to_string(frame.rows) +
                               ", the calibration's size is " + std::to_string(calibration.width) + "x" +
                               std::to_string(calibration.height));
    }
    try {
      extractor.Add(frame);
    } catch (const learning::LearningError& e) {
      throw client::InputError(path + ": " + e.what());
    }
    if (terminal && extractor.frames() % 10 == 0) {
      if (total > 0) {
        std::fprintf(stderr, "\rreading %s: frame %d of %.0f", path.c_str(), extractor.frames(), total);
      } else {
        std::fprintf(stderr, "\rreading %s: frame %d", path.c_str(), extractor.frames());
      }
    }
  }
  if (terminal) std::fprintf(stderr, "\n");
  if (extractor.frames() == 0) throw client::InputError(path + ": no frames could be read");
  try {
    return extractor.Finish();
  } catch (const learning::LearningError& e) {
    throw client::InputError(path + ": " + e.what());
  }
}

void RunLearn(const LearnOptions& o) {
  if (o.keyframes.empty() == o.video.empty()) {
    throw client::InputError("give the keyframes (--keyframes K0 K1 ...) or a video (--video FILE), one of them");
  }
  const auto start = Clock::now();
  const learning::CameraCalibration calibration = client::ReadCalibration(o.calibration);
  const learning::GoalLearningParams params = o.goal.Params();
  const cv::Size size(calibration.width, calibration.height);

  std::vector<cv::Mat> frames;
  std::vector<std::string> names;
  learning::ExtractedKeyframes extracted;
  if (!o.video.empty()) {
    extracted = ExtractFromVideo(o.video, calibration, params);
    frames = extracted.keyframes;
    for (std::size_t i = 0; i < frames.size(); ++i) {
      names.push_back(o.video + " keyframe k" + std::to_string(i) + " (frame " +
                      std::to_string(extracted.frame_indices[i]) + ")");
    }
    std::printf("video %s: %d frames, %d static scenes (%d with a hand in view), %zu keyframes\n", o.video.c_str(),
                extracted.frames, extracted.static_scenes, extracted.hand_scenes, frames.size());
  } else {
    if (o.keyframes.size() < 3 || o.keyframes.size() % 2 == 0) {
      throw client::InputError("--keyframes: got " + std::to_string(o.keyframes.size()) +
                               " images, expected 2 * eta + 1 >= 3 (k0, then for each operation the scene after the "
                               "pick and after the place)");
    }
    for (const std::string& f : o.keyframes) {
      frames.push_back(client::ReadImage(f, size));
      names.push_back(f);
    }
  }
  const double read_s = Seconds(start);
  const auto learn_start = Clock::now();
  learning::TaskModel model;
  try {
    model = learning::LearnGoals(frames, names, calibration, params);
  } catch (const learning::LearningError& e) {
    throw client::InputError(e.what());
  }
  const double learn_s = Seconds(learn_start);

  const std::string name = !o.name.empty() ? o.name : std::filesystem::path(o.out).stem().string();
  v1::Task task = codec::EncodeTask(model, name);
  task.set_source(o.video.empty() ? "keyframes" : "video");
  for (int index : extracted.frame_indices) task.add_video_keyframes(static_cast<std::uint32_t>(index));
  v1::Timing* t = task.add_timings();
  t->set_stage(o.video.empty() ? "read keyframes" : "read video and extract keyframes");
  t->set_seconds(read_s);
  t = task.add_timings();
  t->set_stage("learn goals");
  t->set_seconds(learn_s);
  WriteFile(o.out, codec::ToJson(task));

  // The whole command's time with its parts: reading (a video's decoding and keyframe extraction is most of it)
  // and learning (issue 18: "goals learn --video says 0.269 s after a 5.3 s run").
  std::printf("task %s: %zu operations learned in %.3f s (%s %.3f s, learn goals %.3f s), written to %s\n",
              name.c_str(), model.operations.size(), Seconds(start),
              o.video.empty() ? "read keyframes" : "read video and extract keyframes", read_s, learn_s, o.out.c_str());
  for (const learning::LearnedOperation& op : model.operations) {
    std::printf("  operation %d: pick (%.2f, %.2f) px, place (%.2f, %.2f) px, turn while carrying %.1f deg\n",
                op.operation, op.pick_px.x, op.pick_px.y, op.place_px.x, op.place_px.y,
                op.transport_rotation_rad * 180.0 / core::kPi);
  }
}

nlohmann::json Pair(const cv::Point2d& p) { return {p.x, p.y}; }
nlohmann::json Triple(const Eigen::Vector3d& p) { return {p.x(), p.y(), p.z()}; }

void AddGoal(const char* prefix, const learning::GoalResult& g, nlohmann::json* out) {
  const std::string p(prefix);
  (*out)[p + "_found"] = g.found;
  if (g.found) {
    (*out)[p + "_px"] = Pair(g.pixel);
    (*out)[p + "_m"] = Triple(g.point);
  } else {
    (*out)[p + "_px"] = nullptr;
    (*out)[p + "_m"] = nullptr;
    (*out)[p + "_rejection"] = g.rejection;
  }
  (*out)[p + "_inliers"] = g.inliers;
  (*out)[p + "_matches"] = g.matches;
  (*out)[p + "_quality"] = g.quality;
  (*out)[p + "_rms_px"] = g.inlier_rms_px;
  (*out)[p + "_rotation_rad"] = g.rotation_rad;
}

// Exit status when the command ran but some goal could not be found reliably.
constexpr int kGoalsRejected = 3;

void RunGeneralize(const GeneralizeOptions& o) {
  const learning::CameraCalibration calibration = client::ReadCalibration(o.calibration);
  v1::Task message;
  codec::ParseJson(ReadFile(o.task), &message, o.task);
  learning::TaskModel task;
  try {
    task = codec::DecodeTask(message);
  } catch (const learning::LearningError& e) {
    throw client::InputError(o.task + ": " + e.what());
  }
  const cv::Mat image = client::ReadImage(o.image, cv::Size(calibration.width, calibration.height));

  const auto start = Clock::now();
  const learning::GoalGeneraliser generaliser(std::move(task));
  const std::vector<learning::OperationGoals> goals = generaliser.Generalise(image, calibration);
  const double seconds = Seconds(start);
  if (!o.draw.empty()) {
    // Written before the exit status says whether every goal was found: the picture shows why not.
    client::WritePng(o.draw, learning::DrawGeneralisation(image, generaliser.task(), goals));
  }

  bool all_found = true;
  nlohmann::json out;
  out["operations"] = nlohmann::json::array();
  for (const learning::OperationGoals& g : goals) {
    nlohmann::json op;
    op["operation"] = g.operation;
    AddGoal("pick", g.pick, &op);
    AddGoal("place", g.place, &op);
    op["gripper_rotation_rad"] = g.gripper_rotation_rad;
    out["operations"].push_back(std::move(op));
    all_found = all_found && g.pick.found && g.place.found;
  }
  out["seconds"] = seconds;
  if (o.json) {
    std::printf("%s\n", out.dump(2).c_str());
  } else {
    std::printf("%s in %s (%.3f s):\n", o.task.c_str(), o.image.c_str(), seconds);
    for (const learning::OperationGoals& g : goals) {
      const learning::GoalResult* parts[2] = {&g.pick, &g.place};
      const char* names[2] = {"pick ", "place"};
      for (int k = 0; k < 2; ++k) {
        const learning::GoalResult& r = *parts[k];
        if (r.found) {
          std::printf("  operation %d %s: (%8.2f, %8.2f) px -> (%.4f, %.4f, %.4f) m, %d inliers of %d, turn %.1f deg\n",
                      g.operation, names[k], r.pixel.x, r.pixel.y, r.point.x(), r.point.y(), r.point.z(), r.inliers,
                      r.matches, r.rotation_rad * 180.0 / core::kPi);
        } else {
          std::printf("  operation %d %s: NOT FOUND: %s\n", g.operation, names[k], r.rejection.c_str());
        }
      }
    }
  }
  if (!all_found) {
    std::fprintf(stderr, "skillctl: error: %s: some goals were not found reliably in %s (see above)\n",
                 o.task.c_str(), o.image.c_str());
    throw ExitStatus{kGoalsRejected};
  }
}

}  // namespace

void AddGoalsCommands(CLI::App& app) {
  CLI::App* goals = app.add_subcommand("goals", "learn goal configurations from a demonstration, find them in an image");
  goals->require_subcommand(1);

  auto learn = std::make_shared<LearnOptions>();
  CLI::App* l = goals->add_subcommand(
      "learn",
      "learn a task's goal configurations (paper 2.5, Algorithm 2) from the keyframes of one demonstration under "
      "the top camera: k0 the initial scene, then per operation the scene after the object was lifted away and "
      "after it was seated (2 * eta + 1 images), or from a video of the demonstration");
  l->add_option("--keyframes", learn->keyframes, "keyframe images k0 k1 ... (PNG or JPEG)");
  l->add_option("--video", learn->video, "a video of the demonstration (keyframes are extracted from it)");
  l->add_option("--calibration", learn->calibration, "calibration YAML (camera_matrix, distortion_coefficients, "
                                                     "base_T_camera, table_z)")
      ->required();
  l->add_option("--out", learn->out, "task file to write (protobuf JSON)")->required();
  l->add_option("--name", learn->name, "task name (default: the output file's stem)");
  learn->goal.Add(l);
  l->callback([learn] { RunLearn(*learn); });

  auto gen = std::make_shared<GeneralizeOptions>();
  CLI::App* g = goals->add_subcommand(
      "generalize",
      "find a learned task's pick and place points in a new image: SIFT + MSAC homography per observation, "
      "back-projected into the robot base frame. Exit status 3 if some goal was not found reliably");
  g->add_option("task", gen->task, "task file (from goals learn)")->required();
  g->add_option("--image", gen->image, "the new scene (PNG or JPEG, the calibration's size)")->required();
  g->add_option("--calibration", gen->calibration, "calibration YAML")->required();
  g->add_flag("--json", gen->json, "print JSON: {\"operations\": [{\"operation\", \"pick_px\", \"place_px\", "
                                   "\"pick_m\", \"place_m\", \"pick_inliers\", \"place_inliers\", ...}]}");
  g->add_option("--draw", gen->draw,
                "also write a PNG picture: the image with each observation's matches, its mapped outline, the found "
                "centres (P1.. picks, H1.. places), the task order as arrows and each refusal's reason where it "
                "happened");
  g->callback([gen] { RunGeneralize(*gen); });
}

}  // namespace skill::skillctl
