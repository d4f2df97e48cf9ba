// Requests to the running skill-server shared by the robustness tests (malformed_test, roles_test, crash_test):
// client streams sent message by message whatever the server answers, server streams drained, and the
// fixtures (calibration, demonstrations, keyframes) those tests set up.
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <type_traits>
#include <vector>

#include <grpcpp/grpcpp.h>
#include <opencv2/imgcodecs.hpp>

#include "vision/camera.h"
#include "core/trajectory.h"
#include "sim/cell.h"
#include "skill/v1/service.grpc.pb.h"
#include "tests/server/server_harness.h"

#include "codec/status_names.h"

namespace skill::testing {

/// The name of a status code ("INVALID_ARGUMENT"), for messages and reports.
inline const char* StatusName(grpc::StatusCode code) { return codec::StatusCodeName(code); }

/// The image as PNG bytes.
inline std::string Png(const cv::Mat& image) {
  std::vector<std::uint8_t> bytes;
  cv::imencode(".png", image, bytes);
  return std::string(bytes.begin(), bytes.end());
}

/// The calibration the server tests store: the simulated top camera with a little distortion.
inline learning::CameraCalibration TestCalibration() {
  learning::CameraCalibration c = sim::SimulatedCameraCalibration();
  return c;
}

/// The samples of `tr` as their message.
inline v1::Samples ToSamples(const learning::Trajectory& tr) {
  v1::Samples s;
  for (Eigen::Index i = 0; i < tr.size(); ++i) {
    s.add_t(tr.t(i));
    s.add_x(tr.x(i, 0));
    s.add_y(tr.x(i, 1));
    s.add_z(tr.x(i, 2));
  }
  return s;
}

/// A well-formed upload header (base frame, metres, 15 Hz) announcing `expected` samples (0: not announced).
inline v1::UploadDemonstrationRequest UploadHeader(const std::string& skill, std::uint32_t expected,
                                                   const std::string& source = "") {
  v1::UploadDemonstrationRequest m;
  v1::DemonstrationHeader* h = m.mutable_header();
  h->set_skill(skill);
  h->set_frame(v1::FRAME_BASE);
  h->set_units("m");
  h->set_rate_hz(15.0);
  h->set_source(source);
  h->set_expected_samples(expected);
  return m;
}

/// Samples [begin, end) of `s` as one upload chunk.
inline v1::UploadDemonstrationRequest SampleChunk(const v1::Samples& s, int begin, int end) {
  v1::UploadDemonstrationRequest m;
  v1::Samples* out = m.mutable_samples();
  for (int i = begin; i < end; ++i) {
    out->add_t(s.t(i));
    out->add_x(s.x(i));
    out->add_y(s.y(i));
    out->add_z(s.z(i));
  }
  return m;
}

/// A well-formed upload: the header, then `samples` in chunks of `chunk`.
inline std::vector<v1::UploadDemonstrationRequest> UploadMessages(const std::string& skill, const v1::Samples& samples,
                                                                  int chunk = 40, const std::string& source = "") {
  std::vector<v1::UploadDemonstrationRequest> messages{
      UploadHeader(skill, static_cast<std::uint32_t>(samples.t_size()), source)};
  for (int start = 0; start < samples.t_size(); start += chunk) {
    messages.push_back(SampleChunk(samples, start, std::min(samples.t_size(), start + chunk)));
  }
  return messages;
}

/// Sends `messages` as one UploadDemonstration stream (stopping early if the server has already answered) and
/// returns the status; `info` gets the acknowledged demonstration.
inline grpc::Status Upload(v1::SkillService::Stub& stub, const std::string& token,
                           const std::vector<v1::UploadDemonstrationRequest>& messages,
                           v1::DemonstrationInfo* info = nullptr, int deadline_s = 60) {
  auto ctx = Authorized(token, deadline_s);
  v1::DemonstrationInfo response;
  auto writer = stub.UploadDemonstration(ctx.get(), &response);
  for (const auto& m : messages) {
    if (!writer->Write(m)) break;
  }
  writer->WritesDone();
  const grpc::Status status = writer->Finish();
  if (info != nullptr) *info = response;
  return status;
}

/// Sends `messages` as one LearnTask stream and returns the status; `task` gets the learned task.
inline grpc::Status LearnTask(v1::SkillService::Stub& stub, const std::string& token,
                              const std::vector<v1::LearnTaskRequest>& messages, v1::Task* task = nullptr) {
  auto ctx = Authorized(token);
  v1::Task response;
  auto writer = stub.LearnTask(ctx.get(), &response);
  for (const auto& m : messages) {
    if (!writer->Write(m)) break;
  }
  writer->WritesDone();
  const grpc::Status status = writer->Finish();
  if (task != nullptr) *task = response;
  return status;
}

/// A LearnTask header for `source` announcing `keyframes` files (SOURCE_KEYFRAMES).
inline v1::LearnTaskRequest TaskHeader(const std::string& task, v1::LearnTaskHeader::Source source,
                                       std::uint32_t keyframes, const std::string& calibration = "") {
  v1::LearnTaskRequest m;
  m.mutable_header()->set_task(task);
  m.mutable_header()->set_source(source);
  m.mutable_header()->set_keyframes(keyframes);
  m.mutable_header()->set_calibration(calibration);
  return m;
}

/// One file chunk of a LearnTask stream.
inline v1::LearnTaskRequest FilePart(std::uint32_t index, std::string data, bool last) {
  v1::LearnTaskRequest m;
  m.mutable_chunk()->set_index(index);
  m.mutable_chunk()->set_data(std::move(data));
  m.mutable_chunk()->set_last(last);
  return m;
}

/// The files of a LearnTask stream after its header, each in 1 MiB chunks, the last one marked.
inline void AppendFiles(const std::vector<std::string>& files, std::vector<v1::LearnTaskRequest>* messages) {
  constexpr std::size_t kChunk = 1 << 20;
  for (std::size_t k = 0; k < files.size(); ++k) {
    for (std::size_t at = 0; at == 0 || at < files[k].size(); at += kChunk) {
      const bool last = at + kChunk >= files[k].size();
      messages->push_back(FilePart(static_cast<std::uint32_t>(k), files[k].substr(at, kChunk), last));
    }
  }
}

/// Reads the server stream of a call to its end and returns its status (the messages are dropped; `last` gets
/// the last one if given).
template <typename Message, typename Reader>
grpc::Status ReadAll(Reader& reader, Message* last = nullptr, int* count = nullptr) {
  Message m;
  int n = 0;
  while (reader->Read(&m)) {
    ++n;
    if (last != nullptr) *last = m;
  }
  if (count != nullptr) *count = n;
  return reader->Finish();
}

/// Learns `skill` from its stored demonstrations; `learned` gets the skill.
inline grpc::Status LearnSkill(v1::SkillService::Stub& stub, const std::string& token, const std::string& skill,
                               v1::Skill* learned = nullptr) {
  v1::LearnSkillRequest req;
  req.set_skill(skill);
  auto ctx = Authorized(token);
  auto reader = stub.LearnSkill(ctx.get(), req);
  v1::LearnSkillEvent last;
  const grpc::Status status = ReadAll(reader, &last);
  if (learned != nullptr) *learned = last.skill();
  return status;
}

/// A new token of `role`, created with the operator's `operator_token`; empty if the server refused.
inline std::string CreateToken(v1::SkillService::Stub& stub, const std::string& operator_token, v1::Role role,
                               std::string* id = nullptr) {
  v1::CreateTokenRequest req;
  req.set_role(role);
  req.set_label("test");
  v1::CreateTokenResponse resp;
  auto ctx = Authorized(operator_token);
  if (!stub.CreateToken(ctx.get(), req, &resp).ok()) return "";
  if (id != nullptr) *id = resp.info().id();
  return resp.token();
}

}  // namespace skill::testing
