// SkillServiceImpl: tasks (learn from keyframes or a video, get, list, export, import, delete, pin).
#include "server/service.h"

#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/videoio.hpp>

#include "codec/skill_codec.h"
#include "codec/stored_record.h"
#include "codec/task_codec.h"
#include "vision/image_codec.h"
#include "vision/keyframes.h"
#include "vision/vsl.h"
#include "core/error.h"
#include "robot/arm_check.h"
#include "server/call_reactors.h"
#include "server/conversions.h"
#include "server/request_fields.h"

namespace skill::server {

namespace {

// ---- LearnTask: header, then keyframe images or a video in chunks ---------------------------------------------

class LearnTaskReactor final : public grpc::ServerReadReactor<v1::LearnTaskRequest> {
 public:
  LearnTaskReactor(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, v1::Task* response)
      : service_(service), ctx_(ctx), response_(response), log_(service->log(), "LearnTask", ctx) {
    try {
      service->Authorize(ctx, "LearnTask", log_.caller());
    } catch (const std::exception& e) {
      Finish(ToStatus(e));
      return;
    }
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      // Decoding and learning take a second: off the RPC thread.
      if (!service_->learning_pool().TryPost([this] { Complete(); })) Finish(QueueFull(service_->learning_pool()));
      return;
    }
    try {
      Accept();
    } catch (const std::exception& e) {
      Finish(ToStatus(e));
      return;
    }
    request_.Clear();
    StartRead(&request_);
  }
  void OnDone() override {
    log_.Done(final_);
    delete this;
  }
  void OnCancel() override {}

 private:
  void Finish(const grpc::Status& status) {
    final_ = status;
    grpc::ServerReadReactor<v1::LearnTaskRequest>::Finish(status);
  }

  void Accept() {
    const Limits& limits = service_->config().limits;
    if (request_.has_header()) {
      if (have_header_) InvalidArgument("header: given twice");
      have_header_ = true;
      header_ = request_.header();
      CheckName(header_.task(), "header.task", limits.max_name_length);
      if (header_.source() == v1::LearnTaskHeader::SOURCE_KEYFRAMES) {
        const std::uint32_t k = header_.keyframes();
        if (k < 3 || k % 2 == 0 || static_cast<int>(k) > limits.max_keyframes) {
          InvalidArgument("header.keyframes: " + std::to_string(k) + ", expected 2 * eta + 1 in [3, " +
                          std::to_string(limits.max_keyframes) + "]");
        }
        files_.resize(k);
        complete_.assign(k, false);
      } else if (header_.source() == v1::LearnTaskHeader::SOURCE_VIDEO) {
        files_.resize(1);
        complete_.assign(1, false);
      } else {
        InvalidArgument("header.source: " + std::to_string(static_cast<int>(header_.source())) +
                        " is not SOURCE_KEYFRAMES or SOURCE_VIDEO");
      }
      return;
    }
    if (!have_header_) InvalidArgument("chunk: came before the header");
    const v1::FileChunk& c = request_.chunk();
    if (c.index() >= files_.size()) {
      InvalidArgument("chunk.index: " + std::to_string(c.index()) + ", the header announced " +
                      std::to_string(files_.size()) + " file(s)");
    }
    if (complete_[c.index()]) InvalidArgument("chunk.index: file " + std::to_string(c.index()) + " was already complete");
    std::string& f = files_[c.index()];
    const std::int64_t limit = header_.source() == v1::LearnTaskHeader::SOURCE_VIDEO ? limits.max_video_bytes
                                                                                     : limits.max_image_bytes;
    if (static_cast<std::int64_t>(f.size() + c.data().size()) > limit) {
      Fail(StatusCode::RESOURCE_EXHAUSTED, "file " + std::to_string(c.index()) + ": over the limit of " +
                                               std::to_string(limit) + " bytes");
    }
    f += c.data();
    if (c.last()) complete_[c.index()] = true;
  }

  void Complete() {
    try {
      if (!have_header_) InvalidArgument("header: missing");
      for (std::size_t i = 0; i < files_.size(); ++i) {
        if (!complete_[i]) InvalidArgument("file " + std::to_string(i) + ": truncated (no chunk with last = true)");
      }
      if (ctx_->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled");
      learning::GoalLearningParams params;
      if (header_.has_parameters()) params = codec::DecodeGoalParameters(header_.parameters());
      // Issue 14: the home points against the cell's arm, before any image is decoded: one the arm cannot reach
      // refuses the task (before the calibration is read); one near a limit is a warning in the answer.
      std::vector<std::string> home_warnings;
      for (const auto& [field, point] : {std::pair{"parameters.initial_point", params.initial_point},
                                         std::pair{"parameters.final_point", params.final_point}}) {
        learning::HomePointCheck home = learning::CheckHomePoint(field, point, service_->config().robot);
        if (!home.error.empty()) InvalidArgument(home.error + " (robot " + service_->config().robot.model + ")");
        home_warnings.insert(home_warnings.end(), home.warnings.begin(), home.warnings.end());
      }
      const std::string calibration_name = header_.calibration().empty() ? "default" : header_.calibration();
      const learning::CameraCalibration calibration = codec::DecodeStored(
          "calibration '" + calibration_name + "'",
          [&] { return codec::DecodeCalibration(service_->library().calibrations().Get(calibration_name)); });
      const Limits& limits = service_->config().limits;
      learning::ImageLimits image_limits{limits.max_image_width, limits.max_image_height, limits.max_image_bytes};
      std::vector<cv::Mat> frames;
      std::vector<std::string> names;
      v1::Task task;
      if (header_.source() == v1::LearnTaskHeader::SOURCE_KEYFRAMES) {
        for (std::size_t i = 0; i < files_.size(); ++i) {
          const std::string name = "keyframe " + std::to_string(i);
          const std::vector<std::uint8_t> bytes(files_[i].begin(), files_[i].end());
          RefuseOversizedImage(bytes, limits, name);
          int w = 0, h = 0;
          if (learning::PeekImageSize(bytes, &w, &h) && (w != calibration.width || h != calibration.height)) {
            InvalidArgument(name + ": " + std::to_string(w) + "x" + std::to_string(h) +
                            " (from its header), the calibration's size is " + std::to_string(calibration.width) + "x" +
                            std::to_string(calibration.height));
          }
          cv::Mat image = learning::DecodeImage(bytes, name, image_limits);
          if (image.cols != calibration.width || image.rows != calibration.height) {
            InvalidArgument(name + ": " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                            ", the calibration's size is " + std::to_string(calibration.width) + "x" +
                            std::to_string(calibration.height));
          }
          frames.push_back(std::move(image));
          names.push_back(name);
        }
        task.set_source("keyframes");
      } else {
        CheckVideoContainer(files_[0]);
        // OpenCV reads videos from files only: a private temporary file in the data directory.
        const std::filesystem::path path = std::filesystem::path(service_->config().data_dir) /
                                           ("upload-" + std::to_string(std::random_device{}()) + ".video");
        {
          std::ofstream out(path, std::ios::binary);
          out.write(files_[0].data(), static_cast<std::streamsize>(files_[0].size()));
          if (!out) Fail(StatusCode::UNAVAILABLE, "cannot write the video to the data directory");
        }
        files_[0].clear();
        const RemoveOnExit remove{path};
        cv::VideoCapture capture(path.string(), cv::CAP_FFMPEG);
        if (!capture.isOpened()) InvalidArgument("video: cannot be opened as a video (unknown format, truncated or corrupt)");
        learning::KeyframeParams kp;
        kp.change = params;
        learning::KeyframeExtractor extractor(kp);
        cv::Mat frame;
        while (capture.read(frame)) {
          if (frame.cols != calibration.width || frame.rows != calibration.height) {
            InvalidArgument("video: frame " + std::to_string(extractor.frames()) + " is " + std::to_string(frame.cols) +
                            "x" + std::to_string(frame.rows) + ", the calibration's size is " +
                            std::to_string(calibration.width) + "x" + std::to_string(calibration.height));
          }
          if (extractor.frames() >= limits.max_video_frames) {
            Fail(StatusCode::RESOURCE_EXHAUSTED, "video: more than max_video_frames = " +
                                                     std::to_string(limits.max_video_frames) + " frames");
          }
          extractor.Add(frame);
          if (extractor.frames() % 32 == 0 && ctx_->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled");
        }
        if (extractor.frames() == 0) InvalidArgument("video: no frame could be read (truncated or corrupt)");
        learning::ExtractedKeyframes extracted = extractor.Finish();
        frames = std::move(extracted.keyframes);
        for (std::size_t i = 0; i < frames.size(); ++i) names.push_back("video keyframe " + std::to_string(i));
        for (int index : extracted.frame_indices) task.add_video_keyframes(static_cast<std::uint32_t>(index));
        task.set_source("video");
      }
      const learning::TaskModel model = learning::LearnGoals(frames, names, calibration, params);
      v1::Task encoded = codec::EncodeTask(model, header_.task());
      encoded.set_source(task.source());
      *encoded.mutable_video_keyframes() = task.video_keyframes();
      // A client that gave up must not find the task stored after all.
      if (ctx_->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled before the task was stored");
      *response_ = service_->library().tasks().Add(std::move(encoded));
      service_->models().StoredTask(response_->name(), response_->version());
      // The warnings ride in the answer's trailing metadata ("skill-warning", one value each; the Task message
      // is the stored record and has no field for them); skillctl prints them.
      for (const std::string& w : home_warnings) ctx_->AddTrailingMetadata("skill-warning", w);
      Finish(grpc::Status::OK);
    } catch (const std::exception& e) {
      Finish(ToStatus(e));
    }
  }

  SkillServiceImpl* service_;
  grpc::CallbackServerContext* ctx_;
  v1::Task* response_;
  CallLog log_;
  v1::LearnTaskRequest request_;
  v1::LearnTaskHeader header_;
  bool have_header_ = false;
  std::vector<std::string> files_;
  std::vector<bool> complete_;
  grpc::Status final_;
};

}  // namespace

// ---- tasks -----------------------------------------------------------------------------------------------------

grpc::ServerReadReactor<v1::LearnTaskRequest>* SkillServiceImpl::LearnTask(grpc::CallbackServerContext* ctx,
                                                                            v1::Task* resp) {
  return new LearnTaskReactor(this, ctx, resp);
}

grpc::ServerUnaryReactor* SkillServiceImpl::GetTask(grpc::CallbackServerContext* ctx, const v1::GetTaskRequest* req,
                                                    v1::Task* resp) {
  return Unary(this, ctx, "GetTask", [&](const Caller&) { *resp = library_.tasks().Get(req->task(), req->version()); });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ListTasks(grpc::CallbackServerContext* ctx, const v1::ListTasksRequest*,
                                                      v1::ListTasksResponse* resp) {
  // On the compute pool, not the RPC thread: each task's whole record (~1 MB with its observation images) is read
  // to count its operations (a stored count would need a schema change).
  return UnaryOnPool(this, compute_pool_, ctx, "ListTasks", [this, resp](const Caller&) {
    for (const storage::VersionSummary& s : library_.tasks().List()) {
      v1::TaskSummary* out = resp->add_tasks();
      out->set_name(s.name);
      out->set_latest_version(s.latest_version);
      out->set_pinned_version(s.pinned_version);
      out->set_versions(s.version_count);
      out->set_updated_at(s.latest_created_at);
      out->set_operations(static_cast<std::uint32_t>(library_.tasks().Get(s.name).operations_size()));
    }
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ExportTask(grpc::CallbackServerContext* ctx, const v1::GetTaskRequest* req,
                                                       v1::ExportResponse* resp) {
  return Unary(this, ctx, "ExportTask", [&](const Caller&) {
    resp->set_json(codec::ToJson(library_.tasks().Get(req->task(), req->version())));
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ImportTask(grpc::CallbackServerContext* ctx, const v1::ImportTaskRequest* req,
                                                       v1::Task* resp) {
  // On the compute pool: the observation images are decoded (DecodeTask) and the record written durably.
  return UnaryOnPool(this, compute_pool_, ctx, "ImportTask", [this, req, resp](const Caller&) {
    v1::Task task;
    codec::ParseJson(req->json(), &task, "json");
    if (!req->rename().empty()) task.set_name(req->rename());
    CheckName(task.name(), "name", config_.limits.max_name_length);
    const Limits& limits = config_.limits;
    if (task.operations_size() > limits.max_plan_operations) {
      Fail(StatusCode::RESOURCE_EXHAUSTED, "json.operations: " + std::to_string(task.operations_size()) +
                                               ", over max_plan_operations = " + std::to_string(limits.max_plan_operations));
    }
    // Every observation PNG's declared size, before any is decoded (a small PNG can declare a huge image).
    for (int i = 0; i < task.operations_size(); ++i) {
      for (const auto& [name, o] : {std::pair<const char*, const v1::Observation*>{"pre_pick", &task.operations(i).pre_pick()},
                                    {"peg_in_hole", &task.operations(i).peg_in_hole()}}) {
        const std::vector<std::uint8_t> png(o->png().begin(), o->png().end());
        int w = 0, h = 0;
        const std::string f = "json.operations[" + std::to_string(i) + "]." + name + ".png";
        if (!learning::PeekImageSize(png, &w, &h)) InvalidArgument(f + ": not a PNG or JPEG image");
        if (w > limits.max_observation_px || h > limits.max_observation_px) {
          Fail(StatusCode::RESOURCE_EXHAUSTED, f + ": declared size " + std::to_string(w) + "x" + std::to_string(h) +
                                                   " over max_observation_px = " + std::to_string(limits.max_observation_px) +
                                                   " (refused before decoding)");
        }
      }
    }
    codec::DecodeTask(task);
    task.clear_created_at();
    *resp = library_.tasks().Add(std::move(task));
    models_.StoredTask(resp->name(), resp->version());
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::DeleteTask(grpc::CallbackServerContext* ctx, const v1::DeleteTaskRequest* req,
                                                       v1::DeleteResponse* resp) {
  return Unary(this, ctx, "DeleteTask", [&](const Caller&) {
    library_.tasks().Delete(req->task());
    models_.ForgetTask(req->task());
    resp->set_deleted(1);
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::PinTask(grpc::CallbackServerContext* ctx, const v1::PinRequest* req,
                                                    v1::TaskSummary* resp) {
  return Unary(this, ctx, "PinTask", [&](const Caller&) {
    const storage::VersionSummary s = PinAndSummarise(library_.tasks(), *req);
    resp->set_name(s.name);
    resp->set_latest_version(s.latest_version);
    resp->set_pinned_version(s.pinned_version);
    resp->set_versions(s.version_count);
    resp->set_updated_at(s.latest_created_at);
  });
}

}  // namespace skill::server
