// skillctl's online commands on the skill library: demo, skill, task, calibration, token, backup.
#include <unistd.h>

#include <chrono>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "client/calibration_io.h"
#include "client/skillctl/commands.h"
#include "client/skillctl/goal_options.h"
#include "client/skillctl/online.h"
#include "client/skillctl/text_files.h"
#include "client/trajectory_io.h"
#include "core/angles.h"
#include "core/error.h"
#include "learning/skill_learner.h"
#include "vision/vsl.h"
#include "codec/skill_codec.h"
#include "codec/task_codec.h"

namespace skill::skillctl::online {
namespace {

using Clock = std::chrono::steady_clock;
using Options = std::shared_ptr<const GlobalOptions>;

using skill::core::kPi;
// Samples per UploadDemonstration message: ~32 kB, far below any message limit.
constexpr int kSamplesPerChunk = 1000;
// Bytes per LearnTask chunk.
constexpr std::size_t kFileChunkBytes = 1 << 20;

double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

std::string Or(const std::string& s, const char* fallback) { return s.empty() ? fallback : s; }

// A group that may also be an offline command with required options of its own (`task SKILL.json --initial ...`):
// its required options become optional when one of our subcommands is given, and stay required otherwise. The
// online subcommands end the program (RunOnline throws ExitStatus) before the offline callback would run.
CLI::App* Group(CLI::App& app, const std::string& name, const std::string& description) {
  CLI::App* group = FindSubcommand(app, name);
  if (group == nullptr) {
    group = app.add_subcommand(name, description);
    group->require_subcommand(1);
    return group;
  }
  group->description(group->get_description() + "; or, with a subcommand, " + description);
  std::vector<CLI::Option*> required = group->get_options([](CLI::Option* o) { return o->get_required(); });
  for (CLI::Option* o : required) o->required(false);
  group->parse_complete_callback([group, required] {
    if (!group->get_subcommands().empty()) return;
    for (CLI::Option* o : required) {
      if (o->count() == 0) throw CLI::RequiredError(o->get_name());
    }
  });
  return group;
}

// ---- demo -----------------------------------------------------------------------------------------------------

struct DemoUploadOptions {
  std::string skill;
  std::vector<std::string> files;
  std::string format = "csv";
  std::string column = "right-wrist";
  double rate_hz = 0.0;
  std::string frame = "base";
  std::string up;  // X,Y,Z of the positions' frame; empty: unset (+z)
  bool json = false;
};

v1::Frame ParseFrame(const std::string& name) {
  if (name == "base") return v1::FRAME_BASE;
  if (name == "camera") return v1::FRAME_CAMERA;
  throw client::InputError("--frame: '" + name + "', expected base or camera");
}

const char* FrameName(v1::Frame frame) {
  switch (frame) {
    case v1::FRAME_BASE: return "base";
    case v1::FRAME_CAMERA: return "camera";
    default: return "?";
  }
}

int RunDemoUpload(Client& c, const DemoUploadOptions& o) {
  client::ReadOptions read;
  if (o.format == "csv") {
    read.format = client::ReadOptions::Format::kCsv;
  } else if (o.format == "human-assembly") {
    read.format = client::ReadOptions::Format::kHumanAssembly;
    read.column = o.column;
    read.rate_hz = o.rate_hz > 0.0 ? o.rate_hz : 15.0;
  } else {
    throw client::InputError("--format: unknown format '" + o.format + "' (expected csv or human-assembly)");
  }
  if (!(o.rate_hz >= 0.0) || !std::isfinite(o.rate_hz)) {
    throw client::InputError("--rate: " + std::to_string(o.rate_hz) + ", must be finite and >= 0");
  }
  const v1::Frame frame = ParseFrame(o.frame);
  // Every file is read and checked before the first upload: a bad file leaves nothing half-uploaded.
  std::vector<learning::Trajectory> recordings;
  for (const std::string& f : o.files) recordings.push_back(client::ReadTrajectory(f, read));

  v1::ListDemonstrationsResponse stored;
  try {
    for (std::size_t k = 0; k < recordings.size(); ++k) {
      const learning::Trajectory& tr = recordings[k];
      ShowProgress("uploading " + std::to_string(k + 1) + " of " + std::to_string(recordings.size()) + ": " +
                   o.files[k]);
      auto ctx = c.Call();
      v1::DemonstrationInfo info;
      auto writer = c.stub().UploadDemonstration(ctx.get(), &info);
      v1::UploadDemonstrationRequest header;
      v1::DemonstrationHeader* h = header.mutable_header();
      h->set_skill(o.skill);
      h->set_frame(frame);
      h->set_units("m");
      h->set_rate_hz(o.rate_hz);
      h->set_source(o.files[k]);
      h->set_expected_samples(static_cast<std::uint32_t>(tr.size()));
      if (!o.up.empty()) {
        const Eigen::Vector3d up = client::ParseVector3(o.up, "--up");
        h->mutable_up()->set_x(up.x());
        h->mutable_up()->set_y(up.y());
        h->mutable_up()->set_z(up.z());
      }
      // A failed Write means the server already ended the call: Finish says why.
      bool open = writer->Write(header);
      for (Eigen::Index start = 0; open && start < tr.size(); start += kSamplesPerChunk) {
        v1::UploadDemonstrationRequest chunk;
        v1::Samples* s = chunk.mutable_samples();
        const Eigen::Index end = std::min<Eigen::Index>(tr.size(), start + kSamplesPerChunk);
        for (Eigen::Index i = start; i < end; ++i) {
          s->add_t(tr.t(i));
          s->add_x(tr.x(i, 0));
          s->add_y(tr.x(i, 1));
          s->add_z(tr.x(i, 2));
        }
        open = writer->Write(chunk);
      }
      if (open) writer->WritesDone();
      client::CheckStatus(writer->Finish());
      *stored.add_demonstrations() = info;
      if (!o.json) {
        EndProgress();
        std::printf("demonstration %" PRIu64 ": %s, %u samples, %u operation%s, skill %s%s\n", info.id(),
                    o.files[k].c_str(), info.samples(), info.operations(), info.operations() == 1 ? "" : "s",
                    info.skill().c_str(),
                    info.duplicate() ? " (already stored: the same content, not stored again)" : "");
        for (const std::string& w : info.warnings()) std::printf("  warning: %s\n", w.c_str());
      }
    }
  } catch (const client::RpcError&) {
    if (o.json) PrintJson(stored);  // what was stored before the failure
    throw;
  }
  EndProgress();
  if (o.json) PrintJson(stored);
  return kExitOk;
}

struct DemoListOptions {
  std::string skill;
  bool json = false;
};

int RunDemoList(Client& c, const DemoListOptions& o) {
  v1::ListDemonstrationsRequest req;
  req.set_skill(o.skill);
  v1::ListDemonstrationsResponse resp;
  client::CheckStatus(c.stub().ListDemonstrations(c.Call().get(), req, &resp));
  if (o.json) {
    PrintJson(resp);
    return kExitOk;
  }
  std::printf("%d demonstration(s) of skill %s\n", resp.demonstrations_size(), o.skill.c_str());
  if (resp.demonstrations_size() == 0) return kExitOk;
  std::printf("%8s %8s %8s %-6s %-20s %s\n", "ID", "SAMPLES", "RATE_HZ", "FRAME", "CREATED", "SOURCE");
  for (const v1::DemonstrationInfo& d : resp.demonstrations()) {
    std::printf("%8" PRIu64 " %8u %8.2f %-6s %-20s %s\n", d.id(), d.samples(), d.rate_hz(), FrameName(d.frame()),
                d.created_at().c_str(), d.source().c_str());
  }
  return kExitOk;
}

int RunDemoDelete(Client& c, const std::vector<std::uint64_t>& ids) {
  for (std::uint64_t id : ids) {
    v1::DeleteDemonstrationRequest req;
    req.set_id(id);
    v1::DeleteResponse resp;
    client::CheckStatus(c.stub().DeleteDemonstration(c.Call().get(), req, &resp));
    std::printf("deleted demonstration %" PRIu64 "\n", id);
  }
  return kExitOk;
}

// ---- skill ----------------------------------------------------------------------------------------------------

void PrintSkillSummary(const v1::Skill& s) {
  std::printf("skill %s version %u (%s): learned from %u demonstrations\n", s.name().c_str(), s.version(),
              Or(s.created_at(), "?").c_str(), s.report().demonstrations());
  for (const v1::Primitive& p : s.primitives()) {
    const v1::PrimitiveReport& r = p.report();
    std::printf("  %-13s %5.2f s, K = %u, %u DMP basis functions: reproduction %.3f%% of range (%.2f mm)\n",
                PhaseName(p.phase()), r.duration_s(), r.chosen_k(), r.basis_count(),
                100.0 * r.reproduction().fraction_of_range(), 1000.0 * r.reproduction().max_abs_m());
  }
  int refused = 0;
  for (const v1::DemonstrationVerdict& v : s.report().verdicts()) refused += v.used() ? 0 : 1;
  if (s.report().verdicts_size() > 0) {
    std::printf("  %d of %d demonstrations used, %d refused%s\n", s.report().verdicts_size() - refused,
                s.report().verdicts_size(), refused, refused > 0 ? ":" : "");
    for (const v1::DemonstrationVerdict& v : s.report().verdicts()) {
      if (!v.used()) std::printf("    %s: %s\n", v.source().c_str(), v.reason().c_str());
    }
  }
  for (const std::string& w : s.report().warnings()) std::printf("  WARNING: %s\n", w.c_str());
  if (s.report().timings_size() > 0) {
    double total = 0.0;
    std::printf("  timings:");
    for (const v1::Timing& t : s.report().timings()) {
      std::printf(" %s %.2f ms", t.stage().c_str(), 1000.0 * t.seconds());
      total += t.seconds();
    }
    std::printf(" (total %.2f ms)\n", 1000.0 * total);
  }
}

// The learned skill without its models: what a script wants after learning (skill show --json has it all).
nlohmann::json SkillSummaryJson(const v1::Skill& s) {
  nlohmann::json j;
  j["name"] = s.name();
  j["version"] = s.version();
  j["created_at"] = s.created_at();
  j["demonstrations"] = s.report().demonstrations();
  j["primitives"] = nlohmann::json::array();
  for (const v1::Primitive& p : s.primitives()) {
    j["primitives"].push_back({{"phase", PhaseName(p.phase())}, {"report", nlohmann::json::parse(codec::ToJson(p.report()))}});
  }
  j["timings"] = nlohmann::json::array();
  for (const v1::Timing& t : s.report().timings()) j["timings"].push_back({{"stage", t.stage()}, {"seconds", t.seconds()}});
  j["verdicts"] = nlohmann::json::array();
  for (const v1::DemonstrationVerdict& v : s.report().verdicts()) {
    j["verdicts"].push_back(nlohmann::json::parse(codec::ToJson(v)));
  }
  j["warnings"] = std::vector<std::string>(s.report().warnings().begin(), s.report().warnings().end());
  return j;
}

struct SkillLearnOptions {
  std::string skill;
  std::vector<std::uint64_t> demonstrations;
  int basis = 0;
  std::uint64_t seed = 1;
  const CLI::Option* basis_option = nullptr;
  const CLI::Option* seed_option = nullptr;
  bool json = false;
};

int RunSkillLearn(Client& c, const SkillLearnOptions& o) {
  v1::LearnSkillRequest req;
  req.set_skill(o.skill);
  for (std::uint64_t id : o.demonstrations) req.add_demonstrations(id);
  if (o.basis_option->count() > 0 || o.seed_option->count() > 0) {
    // Unset parameters mean the server's defaults; given ones start from the library's defaults, which are
    // the same.
    learning::SkillLearningParams p;
    if (o.basis_option->count() > 0) {
      if (o.basis < 0) throw client::InputError("--basis: " + std::to_string(o.basis) + ", must be >= 0");
      p.dmp.basis_count = o.basis;
    }
    if (o.seed_option->count() > 0) p.gmm.seed = o.seed;
    *req.mutable_parameters() = codec::EncodeLearningParameters(p);
  }
  const auto start = Clock::now();
  auto ctx = c.LongCall();
  auto reader = c.stub().LearnSkill(ctx.get(), req);
  v1::LearnSkillEvent event;
  v1::Skill skill;
  bool learned = false;
  while (reader->Read(&event)) {
    if (event.has_progress()) {
      char line[256];
      std::snprintf(line, sizeof line, "learning %s: [%3.0f%%] %s", o.skill.c_str(),
                    100.0 * event.progress().fraction(), event.progress().stage().c_str());
      ShowProgress(line);
    } else if (event.has_skill()) {
      skill = event.skill();
      learned = true;
    }
  }
  EndProgress();
  client::CheckStatus(reader->Finish());
  if (!learned) {
    client::CheckStatus(grpc::Status(grpc::StatusCode::INTERNAL, "the server ended LearnSkill without the skill"));
  }
  if (o.json) {
    std::printf("%s\n", SkillSummaryJson(skill).dump(2).c_str());
  } else {
    PrintSkillSummary(skill);
    std::printf("  %.3f s in all\n", Seconds(start));
  }
  return kExitOk;
}

int RunSkillList(Client& c, bool json) {
  v1::ListSkillsResponse resp;
  client::CheckStatus(c.stub().ListSkills(c.Call().get(), v1::ListSkillsRequest(), &resp));
  if (json) {
    PrintJson(resp);
    return kExitOk;
  }
  std::printf("%-32s %6s %6s %8s %6s %s\n", "NAME", "LATEST", "PINNED", "VERSIONS", "DEMOS", "UPDATED");
  for (const v1::SkillSummary& s : resp.skills()) {
    std::printf("%-32s %6u %6s %8u %6u %s\n", s.name().c_str(), s.latest_version(),
                s.pinned_version() ? std::to_string(s.pinned_version()).c_str() : "-", s.versions(),
                s.demonstrations(), s.updated_at().c_str());
  }
  return kExitOk;
}

struct NameVersionOptions {
  std::string name;
  std::uint32_t version = 0;
  bool json = false;
  std::string out;
};

v1::Skill GetSkill(Client& c, const NameVersionOptions& o) {
  v1::GetSkillRequest req;
  req.set_skill(o.name);
  req.set_version(o.version);
  v1::Skill skill;
  client::CheckStatus(c.stub().GetSkill(c.Call().get(), req, &skill));
  return skill;
}

int RunSkillShow(Client& c, const NameVersionOptions& o) {
  const v1::Skill skill = GetSkill(c, o);
  if (o.json) {
    PrintJson(skill);
  } else {
    PrintSkillSummary(skill);
  }
  return kExitOk;
}

// Writes an export to the file or stdout.
void WriteExport(const std::string& json, const std::string& out, const std::string& what) {
  if (out.empty()) {
    std::printf("%s\n", json.c_str());
  } else {
    WriteFile(out, json + "\n");
    std::fprintf(stderr, "wrote %s to %s\n", what.c_str(), out.c_str());
  }
}

int RunSkillExport(Client& c, const NameVersionOptions& o) {
  v1::GetSkillRequest req;
  req.set_skill(o.name);
  req.set_version(o.version);
  v1::ExportResponse resp;
  client::CheckStatus(c.stub().ExportSkill(c.Call().get(), req, &resp));
  WriteExport(resp.json(), o.out, "skill " + o.name);
  return kExitOk;
}

struct ImportOptions {
  std::string file;
  std::string rename;
  bool json = false;
};

int RunSkillImport(Client& c, const ImportOptions& o) {
  v1::ImportSkillRequest req;
  req.set_json(ReadFile(o.file));
  req.set_rename(o.rename);
  v1::Skill skill;
  client::CheckStatus(c.stub().ImportSkill(c.Call().get(), req, &skill));
  if (o.json) {
    std::printf("%s\n", SkillSummaryJson(skill).dump(2).c_str());
  } else {
    std::printf("imported %s as skill %s version %u\n", o.file.c_str(), skill.name().c_str(), skill.version());
  }
  return kExitOk;
}

int RunSkillDelete(Client& c, const std::string& name) {
  v1::DeleteSkillRequest req;
  req.set_skill(name);
  v1::DeleteResponse resp;
  client::CheckStatus(c.stub().DeleteSkill(c.Call().get(), req, &resp));
  std::printf("deleted skill %s (every version)\n", name.c_str());
  return kExitOk;
}

struct PinOptions {
  std::string name;
  std::uint32_t version = 0;
  bool json = false;
};

void PrintPinned(const char* what, const std::string& name, std::uint32_t pinned, std::uint32_t latest) {
  if (pinned == 0) {
    std::printf("%s %s: unpinned, the latest version (%u) serves\n", what, name.c_str(), latest);
  } else {
    std::printf("%s %s: version %u pinned (latest %u)\n", what, name.c_str(), pinned, latest);
  }
}

int RunSkillPin(Client& c, const PinOptions& o) {
  v1::PinRequest req;
  req.set_name(o.name);
  req.set_version(o.version);
  v1::SkillSummary resp;
  client::CheckStatus(c.stub().PinSkill(c.Call().get(), req, &resp));
  if (o.json) {
    PrintJson(resp);
  } else {
    PrintPinned("skill", resp.name(), resp.pinned_version(), resp.latest_version());
  }
  return kExitOk;
}

// ---- task -----------------------------------------------------------------------------------------------------

void PrintTaskSummary(const v1::Task& t) {
  std::printf("task %s version %u (%s): %d operations from %s, image %ux%u\n", t.name().c_str(), t.version(),
              Or(t.created_at(), "?").c_str(), t.operations_size(), Or(t.source(), "?").c_str(), t.image_width(),
              t.image_height());
  for (const v1::TaskOperation& op : t.operations()) {
    std::printf("  operation %u: pick (%.2f, %.2f) px, place (%.2f, %.2f) px, turn while carrying %.1f deg\n",
                op.operation(), op.pick_px().u(), op.pick_px().v(), op.place_px().u(), op.place_px().v(),
                op.transport_rotation_rad() * 180.0 / kPi);
  }
}

struct TaskLearnOptions {
  std::string task;
  std::vector<std::string> keyframes;
  std::string video;
  std::string calibration;
  bool json = false;
  GoalParameterOptions goal;  // as in `goals learn`; sent only if one is given
};

int RunTaskLearn(Client& c, const TaskLearnOptions& o) {
  if (o.keyframes.empty() == o.video.empty()) {
    throw client::InputError("give the keyframes (--keyframes K0 K1 ...) or a video (--video FILE), one of them");
  }
  if (!o.keyframes.empty() && (o.keyframes.size() < 3 || o.keyframes.size() % 2 == 0)) {
    throw client::InputError("--keyframes: got " + std::to_string(o.keyframes.size()) +
                             " images, expected 2 * eta + 1 >= 3 (k0, then for each operation the scene after the "
                             "pick and after the place)");
  }
  const std::vector<std::string> files = o.video.empty() ? o.keyframes : std::vector<std::string>{o.video};
  const char* flag = o.video.empty() ? "--keyframes" : "--video";
  double total = 0.0;
  for (const std::string& f : files) {
    std::error_code ec;
    const auto size = std::filesystem::file_size(f, ec);
    if (ec || !std::filesystem::is_regular_file(f)) throw client::InputError(std::string(flag) + ": " + f + ": no such file");
    if (size == 0) throw client::InputError(std::string(flag) + ": " + f + ": empty");
    total += static_cast<double>(size);
  }
  v1::LearnTaskRequest header;
  v1::LearnTaskHeader* h = header.mutable_header();
  h->set_task(o.task);
  h->set_calibration(o.calibration);
  if (o.video.empty()) {
    h->set_source(v1::LearnTaskHeader::SOURCE_KEYFRAMES);
    h->set_keyframes(static_cast<std::uint32_t>(files.size()));
  } else {
    h->set_source(v1::LearnTaskHeader::SOURCE_VIDEO);
  }
  if (o.goal.AnyGiven()) *h->mutable_parameters() = codec::EncodeGoalParameters(o.goal.Params());

  const auto start = Clock::now();
  auto ctx = c.LongCall();
  v1::Task task;
  auto writer = c.stub().LearnTask(ctx.get(), &task);
  bool open = writer->Write(header);
  double sent = 0.0;
  std::string buffer(kFileChunkBytes, '\0');
  for (std::size_t k = 0; open && k < files.size(); ++k) {
    std::ifstream in(files[k], std::ios::binary);
    if (!in) throw client::InputError(std::string(flag) + ": " + files[k] + ": cannot open");
    bool last = false;
    while (open && !last) {
      in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
      const std::streamsize n = in.gcount();
      if (in.bad()) throw client::InputError(std::string(flag) + ": " + files[k] + ": read error");
      last = !in || in.peek() == std::char_traits<char>::eof();
      v1::LearnTaskRequest chunk;
      chunk.mutable_chunk()->set_index(static_cast<std::uint32_t>(k));
      chunk.mutable_chunk()->set_data(buffer.data(), static_cast<std::size_t>(n));
      chunk.mutable_chunk()->set_last(last);
      open = writer->Write(chunk);
      sent += static_cast<double>(n);
      ShowProgress("sending " + std::string(o.video.empty() ? "keyframes" : "the video") + ": " + Bytes(sent) +
                   " of " + Bytes(total) + " (" + files[k] + ")");
    }
  }
  if (open) {
    writer->WritesDone();
    ShowProgress("learning task " + o.task + " on the server ...");
  }
  const grpc::Status status = writer->Finish();
  EndProgress();
  client::CheckStatus(status);
  if (o.json) {
    PrintJson(task);
  } else {
    PrintTaskSummary(task);
    std::printf("  %s sent and learned in %.3f s\n", Bytes(total).c_str(), Seconds(start));
  }
  return kExitOk;
}

int RunTaskList(Client& c, bool json) {
  v1::ListTasksResponse resp;
  client::CheckStatus(c.stub().ListTasks(c.Call().get(), v1::ListTasksRequest(), &resp));
  if (json) {
    PrintJson(resp);
    return kExitOk;
  }
  std::printf("%-32s %6s %6s %8s %10s %s\n", "NAME", "LATEST", "PINNED", "VERSIONS", "OPERATIONS", "UPDATED");
  for (const v1::TaskSummary& t : resp.tasks()) {
    std::printf("%-32s %6u %6s %8u %10u %s\n", t.name().c_str(), t.latest_version(),
                t.pinned_version() ? std::to_string(t.pinned_version()).c_str() : "-", t.versions(), t.operations(),
                t.updated_at().c_str());
  }
  return kExitOk;
}

int RunTaskShow(Client& c, const NameVersionOptions& o) {
  v1::GetTaskRequest req;
  req.set_task(o.name);
  req.set_version(o.version);
  v1::Task task;
  client::CheckStatus(c.stub().GetTask(c.Call().get(), req, &task));
  if (o.json) {
    PrintJson(task);
  } else {
    PrintTaskSummary(task);
  }
  return kExitOk;
}

int RunTaskExport(Client& c, const NameVersionOptions& o) {
  v1::GetTaskRequest req;
  req.set_task(o.name);
  req.set_version(o.version);
  v1::ExportResponse resp;
  client::CheckStatus(c.stub().ExportTask(c.Call().get(), req, &resp));
  WriteExport(resp.json(), o.out, "task " + o.name);
  return kExitOk;
}

int RunTaskImport(Client& c, const ImportOptions& o) {
  v1::ImportTaskRequest req;
  req.set_json(ReadFile(o.file));
  req.set_rename(o.rename);
  v1::Task task;
  client::CheckStatus(c.stub().ImportTask(c.Call().get(), req, &task));
  if (o.json) {
    PrintJson(task);
  } else {
    std::printf("imported %s as task %s version %u\n", o.file.c_str(), task.name().c_str(), task.version());
  }
  return kExitOk;
}

int RunTaskDelete(Client& c, const std::string& name) {
  v1::DeleteTaskRequest req;
  req.set_task(name);
  v1::DeleteResponse resp;
  client::CheckStatus(c.stub().DeleteTask(c.Call().get(), req, &resp));
  std::printf("deleted task %s (every version)\n", name.c_str());
  return kExitOk;
}

int RunTaskPin(Client& c, const PinOptions& o) {
  v1::PinRequest req;
  req.set_name(o.name);
  req.set_version(o.version);
  v1::TaskSummary resp;
  client::CheckStatus(c.stub().PinTask(c.Call().get(), req, &resp));
  if (o.json) {
    PrintJson(resp);
  } else {
    PrintPinned("task", resp.name(), resp.pinned_version(), resp.latest_version());
  }
  return kExitOk;
}

// ---- calibration ----------------------------------------------------------------------------------------------

void PrintCalibrationSummary(const v1::Calibration& m) {
  const learning::CameraCalibration c = codec::DecodeCalibration(m);
  const Eigen::Vector3d camera = c.base_T_camera.translation();
  std::printf("calibration %s (%s): %dx%d px, fx %.2f fy %.2f cx %.2f cy %.2f, distortion", m.name().c_str(),
              Or(m.created_at(), "?").c_str(), c.width, c.height, c.camera_matrix(0, 0), c.camera_matrix(1, 1),
              c.camera_matrix(0, 2), c.camera_matrix(1, 2));
  for (int i = 0; i < c.distortion.size(); ++i) std::printf(" %g", c.distortion(i));
  std::printf(", camera at (%.4f, %.4f, %.4f) m in the base frame, table_z %.4f m\n", camera.x(), camera.y(),
              camera.z(), c.table_z);
}

struct CalibrationOptions {
  std::string file;
  std::string name = "default";
  std::string out;
  bool json = false;
};

int RunCalibrationPut(Client& c, const CalibrationOptions& o) {
  const learning::CameraCalibration calibration = client::ReadCalibration(o.file);
  v1::PutCalibrationRequest req;
  *req.mutable_calibration() = codec::EncodeCalibration(calibration, o.name);
  v1::Calibration stored;
  client::CheckStatus(c.stub().PutCalibration(c.Call().get(), req, &stored));
  if (o.json) {
    PrintJson(stored);
  } else {
    std::printf("stored ");
    PrintCalibrationSummary(stored);
  }
  return kExitOk;
}

int RunCalibrationGet(Client& c, const CalibrationOptions& o) {
  v1::GetCalibrationRequest req;
  req.set_name(o.name);
  v1::Calibration stored;
  client::CheckStatus(c.stub().GetCalibration(c.Call().get(), req, &stored));
  if (!o.out.empty()) {
    client::WriteCalibration(o.out, codec::DecodeCalibration(stored));
    std::fprintf(stderr, "wrote calibration %s to %s\n", stored.name().c_str(), o.out.c_str());
  }
  if (o.json) {
    PrintJson(stored);
  } else if (o.out.empty()) {
    PrintCalibrationSummary(stored);
  }
  return kExitOk;
}

// ---- token ----------------------------------------------------------------------------------------------------

v1::Role ParseRole(const std::string& name) {
  if (name == "demonstrator") return v1::ROLE_DEMONSTRATOR;
  if (name == "cell") return v1::ROLE_CELL;
  if (name == "operator") return v1::ROLE_OPERATOR;
  throw client::InputError("ROLE: '" + name + "', expected demonstrator, cell or operator");
}

const char* RoleName(v1::Role role) {
  switch (role) {
    case v1::ROLE_DEMONSTRATOR: return "demonstrator";
    case v1::ROLE_CELL: return "cell";
    case v1::ROLE_OPERATOR: return "operator";
    default: return "?";
  }
}

struct TokenOptions {
  std::string role;
  std::string label;
  std::string id;
  std::uint64_t lifetime_s = 0;
  std::string cell;
  bool json = false;
};

int RunTokenCreate(Client& c, const TokenOptions& o) {
  v1::CreateTokenRequest req;
  req.set_role(ParseRole(o.role));
  req.set_label(o.label);
  req.set_lifetime_s(o.lifetime_s);
  req.set_cell(o.cell);
  v1::CreateTokenResponse resp;
  client::CheckStatus(c.stub().CreateToken(c.Call().get(), req, &resp));
  if (o.json) {
    PrintJson(resp);
  } else {
    // The secret alone on stdout (TOKEN=$(skillctl token create cell)); what it is on stderr.
    const v1::TokenInfo& info = resp.info();
    std::fprintf(stderr, "created token %s (role %s%s%s%s%s%s%s); its secret is shown only this once:\n",
                 info.id().c_str(), RoleName(info.role()), o.label.empty() ? "" : ", label ", o.label.c_str(),
                 info.cell().empty() ? "" : ", bound to cell ", info.cell().c_str(),
                 info.expires_at().empty() ? ", never expires" : ", expires at ", info.expires_at().c_str());
    std::printf("%s\n", resp.token().c_str());
  }
  return kExitOk;
}

int RunTokenList(Client& c, bool json) {
  v1::ListTokensResponse resp;
  client::CheckStatus(c.stub().ListTokens(c.Call().get(), v1::ListTokensRequest(), &resp));
  if (json) {
    PrintJson(resp);
    return kExitOk;
  }
  std::printf("%-24s %-12s %-8s %-24s %-24s %-16s %s\n", "ID", "ROLE", "REVOKED", "CREATED", "EXPIRES", "CELL",
              "LABEL");
  for (const v1::TokenInfo& t : resp.tokens()) {
    std::printf("%-24s %-12s %-8s %-24s %-24s %-16s %s\n", t.id().c_str(), RoleName(t.role()),
                t.revoked() ? "yes" : "no", t.created_at().c_str(),
                t.expires_at().empty() ? "never" : t.expires_at().c_str(), t.cell().empty() ? "-" : t.cell().c_str(),
                t.label().c_str());
  }
  return kExitOk;
}

int RunTokenRevoke(Client& c, const std::string& id) {
  v1::RevokeTokenRequest req;
  req.set_id(id);
  v1::TokenInfo info;
  client::CheckStatus(c.stub().RevokeToken(c.Call().get(), req, &info));
  std::printf("revoked token %s (role %s)\n", info.id().c_str(), RoleName(info.role()));
  return kExitOk;
}

// ---- backup ---------------------------------------------------------------------------------------------------

int RunBackup(Client& c, const std::string& out) {
  std::error_code ec;
  if (std::filesystem::exists(out, ec)) throw client::InputError("--out: " + out + " exists; not overwriting it");
  // Received into OUT.partial, made durable, then renamed: OUT appears only complete.
  const std::string partial = out + ".partial";
  std::FILE* f = std::fopen(partial.c_str(), "wbx");
  if (f == nullptr) throw client::InputError("--out: cannot create " + partial);
  struct Cleanup {
    std::FILE* f;
    std::string path;
    bool done = false;
    ~Cleanup() {
      if (f != nullptr) std::fclose(f);
      if (!done) std::remove(path.c_str());
    }
  } cleanup{f, partial};

  auto ctx = c.LongCall();
  auto reader = c.stub().Backup(ctx.get(), v1::BackupRequest());
  v1::FileChunk chunk;
  double received = 0.0;
  bool complete = false;
  while (reader->Read(&chunk)) {
    if (!chunk.data().empty() && std::fwrite(chunk.data().data(), 1, chunk.data().size(), f) != chunk.data().size()) {
      ctx->TryCancel();
      reader->Finish();
      throw client::InputError("--out: " + partial + ": write error");
    }
    received += static_cast<double>(chunk.data().size());
    complete = chunk.last();
    ShowProgress("backup: " + Bytes(received) + " received");
  }
  EndProgress();
  client::CheckStatus(reader->Finish());
  if (!complete) {
    client::CheckStatus(grpc::Status(grpc::StatusCode::DATA_LOSS, "the backup stream ended before its last chunk"));
  }
  if (std::fflush(f) != 0 || ::fsync(fileno(f)) != 0) throw client::InputError("--out: " + partial + ": write error");
  std::fclose(cleanup.f);
  cleanup.f = nullptr;
  if (std::filesystem::exists(out, ec)) throw client::InputError("--out: " + out + " appeared meanwhile; not overwriting it");
  std::filesystem::rename(partial, out, ec);
  if (ec) throw client::InputError("--out: cannot rename " + partial + " to " + out + ": " + ec.message());
  cleanup.done = true;
  std::printf("backup of the skill library: %s written to %s\n", Bytes(received).c_str(), out.c_str());
  return kExitOk;
}

}  // namespace

void AddLibraryCommands(CLI::App& app, const Options& g) {
  // demo
  CLI::App* demo = Group(app, "demo", "Demonstrations on the skill server: upload, list, delete");
  {
    auto o = std::make_shared<DemoUploadOptions>();
    CLI::App* up = demo->add_subcommand("upload", "upload recordings (CSV t,x,y,z) as demonstrations of SKILL; "
                                                  "prints each stored id");
    up->add_option("skill", o->skill, "the skill they demonstrate (created on the first upload)")->required();
    up->add_option("files", o->files, "recordings")->required();
    up->add_option("--format", o->format, "csv or human-assembly")->capture_default_str();
    up->add_option("--column", o->column, "human-assembly joint: right-wrist, left-wrist, ...")->capture_default_str();
    up->add_option("--rate", o->rate_hz, "nominal sampling rate in Hz sent with each (0 = unknown; "
                                         "human-assembly: the timestamps' rate, 15 when 0)")
        ->capture_default_str();
    up->add_option("--frame", o->frame, "frame of the positions: base or camera (the server maps camera-frame "
                                        "positions with its calibration 'default')")
        ->capture_default_str();
    up->add_option("--up", o->up, "the up direction X,Y,Z of the positions' frame (default 0,0,1; for "
                                  "human-assembly's camera frame 0,-1,0, see the README)");
    up->add_flag("--json", o->json, "print {\"demonstrations\": [...]} (the stored infos)");
    up->callback(Online(g, [o](Client& c) { return RunDemoUpload(c, *o); }));

    auto l = std::make_shared<DemoListOptions>();
    CLI::App* list = demo->add_subcommand("list", "list the demonstrations of SKILL");
    list->add_option("skill", l->skill, "skill name")->required();
    list->add_flag("--json", l->json, "print {\"demonstrations\": [...]}");
    list->callback(Online(g, [l](Client& c) { return RunDemoList(c, *l); }));

    auto ids = std::make_shared<std::vector<std::uint64_t>>();
    CLI::App* del = demo->add_subcommand("delete", "delete demonstrations by id (operator)");
    del->add_option("ids", *ids, "demonstration ids")->required();
    del->callback(Online(g, [ids](Client& c) { return RunDemoDelete(c, *ids); }));
  }

  // skill
  CLI::App* skill = Group(app, "skill", "Skills on the skill server: learn, list, show, export, import, pin, delete");
  {
    auto o = std::make_shared<SkillLearnOptions>();
    CLI::App* learn = skill->add_subcommand(
        "learn", "learn SKILL (a new version) from its stored demonstrations on the server; shows progress on a "
                 "terminal, then the learned phases");
    learn->add_option("skill", o->skill, "skill name")->required();
    learn->add_option("--demos", o->demonstrations, "only these demonstration ids (default: all of the skill's)");
    o->basis_option = learn->add_option("--basis", o->basis, "DMP basis functions; 0 chooses them from the data "
                                                             "(default: the server's)");
    o->seed_option = learn->add_option("--seed", o->seed, "seed of the k-means initialisation (default: the server's)");
    learn->add_flag("--json", o->json, "print {\"name\", \"version\", \"demonstrations\", \"primitives\": [{\"phase\", "
                                       "\"report\"}], \"timings\"}");
    learn->callback(Online(g, [o](Client& c) { return RunSkillLearn(c, *o); }));

    auto json = std::make_shared<bool>(false);
    CLI::App* list = skill->add_subcommand("list", "list the skills");
    list->add_flag("--json", *json, "print {\"skills\": [...]}");
    list->callback(Online(g, [json](Client& c) { return RunSkillList(c, *json); }));

    auto show = std::make_shared<NameVersionOptions>();
    CLI::App* s = skill->add_subcommand("show", "show a skill's learning report");
    s->add_option("skill", show->name, "skill name")->required();
    s->add_option("--version", show->version, "version (default: the pinned, else the latest)");
    s->add_flag("--json", show->json, "print the whole skill.v1.Skill as JSON");
    s->callback(Online(g, [show](Client& c) { return RunSkillShow(c, *show); }));

    auto ex = std::make_shared<NameVersionOptions>();
    CLI::App* e = skill->add_subcommand("export", "export a skill as protobuf JSON (to stdout or --out)");
    e->add_option("skill", ex->name, "skill name")->required();
    e->add_option("--version", ex->version, "version (default: the pinned, else the latest)");
    e->add_option("--out", ex->out, "file to write");
    e->callback(Online(g, [ex](Client& c) { return RunSkillExport(c, *ex); }));

    auto im = std::make_shared<ImportOptions>();
    CLI::App* i = skill->add_subcommand("import", "import an exported skill as a new version (operator)");
    i->add_option("file", im->file, "SKILL.json (from skill export, or the offline learn)")->required();
    i->add_option("--rename", im->rename, "store it under this name");
    i->add_flag("--json", im->json, "print the stored skill's summary as JSON");
    i->callback(Online(g, [im](Client& c) { return RunSkillImport(c, *im); }));

    auto pin = std::make_shared<PinOptions>();
    CLI::App* pn = skill->add_subcommand("pin", "serve VERSION of a skill instead of the latest; 0 unpins (operator)");
    pn->add_option("skill", pin->name, "skill name")->required();
    pn->add_option("version", pin->version, "version to serve, 0 for the latest")->required();
    pn->add_flag("--json", pin->json, "print the skill's summary as JSON");
    pn->callback(Online(g, [pin](Client& c) { return RunSkillPin(c, *pin); }));

    auto name = std::make_shared<std::string>();
    CLI::App* d = skill->add_subcommand("delete", "delete a skill, every version (operator)");
    d->add_option("skill", *name, "skill name")->required();
    d->callback(Online(g, [name](Client& c) { return RunSkillDelete(c, *name); }));
  }

  // task: shares its name with the offline `task SKILL.json --initial ...`
  CLI::App* task = Group(app, "task", "learn, list, show, export, import, pin or delete a task on the skill server");
  {
    auto o = std::make_shared<TaskLearnOptions>();
    CLI::App* learn = task->add_subcommand(
        "learn", "learn TASK's goal configurations on the server from the keyframes of one demonstration (k0, then "
                 "per operation the scene after the pick and after the place) or from its video; the files are "
                 "streamed in 1 MiB chunks, with progress on a terminal");
    learn->add_option("task", o->task, "task name")->required();
    learn->add_option("--keyframes", o->keyframes, "keyframe images k0 k1 ... (PNG or JPEG)");
    learn->add_option("--video", o->video, "a video of the demonstration");
    learn->add_option("--calibration", o->calibration, "name of the stored calibration (default: \"default\")");
    learn->add_flag("--json", o->json, "print the learned skill.v1.Task as JSON");
    o->goal.Add(learn);
    learn->callback(Online(g, [o](Client& c) { return RunTaskLearn(c, *o); }));

    auto json = std::make_shared<bool>(false);
    CLI::App* list = task->add_subcommand("list", "list the tasks");
    list->add_flag("--json", *json, "print {\"tasks\": [...]}");
    list->callback(Online(g, [json](Client& c) { return RunTaskList(c, *json); }));

    auto show = std::make_shared<NameVersionOptions>();
    CLI::App* s = task->add_subcommand("show", "show a task's operations");
    s->add_option("name", show->name, "task name")->required();
    s->add_option("--version", show->version, "version (default: the pinned, else the latest)");
    s->add_flag("--json", show->json, "print the whole skill.v1.Task as JSON");
    s->callback(Online(g, [show](Client& c) { return RunTaskShow(c, *show); }));

    auto ex = std::make_shared<NameVersionOptions>();
    CLI::App* e = task->add_subcommand("export", "export a task as protobuf JSON (to stdout or --out)");
    e->add_option("name", ex->name, "task name")->required();
    e->add_option("--version", ex->version, "version (default: the pinned, else the latest)");
    e->add_option("--out", ex->out, "file to write (usable by the offline goals generalize)");
    e->callback(Online(g, [ex](Client& c) { return RunTaskExport(c, *ex); }));

    auto im = std::make_shared<ImportOptions>();
    CLI::App* i = task->add_subcommand("import", "import an exported task as a new version (operator)");
    i->add_option("file", im->file, "TASK.json (from task export, or the offline goals learn)")->required();
    i->add_option("--rename", im->rename, "store it under this name");
    i->add_flag("--json", im->json, "print the stored skill.v1.Task as JSON");
    i->callback(Online(g, [im](Client& c) { return RunTaskImport(c, *im); }));

    auto pin = std::make_shared<PinOptions>();
    CLI::App* pn = task->add_subcommand("pin", "serve VERSION of a task instead of the latest; 0 unpins (operator)");
    pn->add_option("name", pin->name, "task name")->required();
    pn->add_option("version", pin->version, "version to serve, 0 for the latest")->required();
    pn->add_flag("--json", pin->json, "print the task's summary as JSON");
    pn->callback(Online(g, [pin](Client& c) { return RunTaskPin(c, *pin); }));

    auto name = std::make_shared<std::string>();
    CLI::App* d = task->add_subcommand("delete", "delete a task, every version (operator)");
    d->add_option("name", *name, "task name")->required();
    d->callback(Online(g, [name](Client& c) { return RunTaskDelete(c, *name); }));
  }

  // calibration
  CLI::App* calibration = Group(app, "calibration", "The top camera's calibration on the skill server: put, get");
  {
    auto put = std::make_shared<CalibrationOptions>();
    CLI::App* p = calibration->add_subcommand("put", "store a calibration YAML (from calibrate or simulate scenes) "
                                                     "on the server (operator)");
    p->add_option("file", put->file, "calibration YAML")->required();
    p->add_option("--name", put->name, "the camera's name")->capture_default_str();
    p->add_flag("--json", put->json, "print the stored skill.v1.Calibration as JSON");
    p->callback(Online(g, [put](Client& c) { return RunCalibrationPut(c, *put); }));

    auto get = std::make_shared<CalibrationOptions>();
    CLI::App* q = calibration->add_subcommand("get", "fetch a stored calibration");
    q->add_option("--name", get->name, "the camera's name")->capture_default_str();
    q->add_option("--out", get->out, "write it as a calibration YAML (as calibration put reads)");
    q->add_flag("--json", get->json, "print the skill.v1.Calibration as JSON");
    q->callback(Online(g, [get](Client& c) { return RunCalibrationGet(c, *get); }));
  }

  // token
  CLI::App* token = Group(app, "token", "Access tokens of the skill server (operator): create, list, revoke");
  {
    auto o = std::make_shared<TokenOptions>();
    CLI::App* create = token->add_subcommand(
        "create", "create a token for ROLE: demonstrator (upload, learn), cell (generalise, plan, generate, report, "
                  "read) or operator (everything); prints its secret once, alone on stdout");
    create->add_option("role", o->role, "demonstrator, cell or operator")->required();
    create->add_option("--label", o->label, "who or what it is for");
    create->add_option("--lifetime", o->lifetime_s, "seconds until it expires (default 0: never; the server's "
                                                    "limits.max_token_lifetime_s bounds it)");
    create->add_option("--cell", o->cell, "cell tokens: the cell name it is bound to (its execution reports may name "
                                          "no other cell)");
    create->add_flag("--json", o->json, "print {\"token\", \"info\"} as JSON");
    create->callback(Online(g, [o](Client& c) { return RunTokenCreate(c, *o); }));

    auto json = std::make_shared<bool>(false);
    CLI::App* list = token->add_subcommand("list", "list the tokens (never their secrets)");
    list->add_flag("--json", *json, "print {\"tokens\": [...]}");
    list->callback(Online(g, [json](Client& c) { return RunTokenList(c, *json); }));

    auto id = std::make_shared<std::string>();
    CLI::App* revoke = token->add_subcommand("revoke", "revoke a token by its id");
    revoke->add_option("id", *id, "token id, as token list shows it")->required();
    revoke->callback(Online(g, [id](Client& c) { return RunTokenRevoke(c, *id); }));
  }

  // backup
  auto out = std::make_shared<std::string>();
  CLI::App* backup = app.add_subcommand("backup", "An online backup of the skill server's library (SQLite) to a file "
                                                  "(operator); never overwrites a file");
  backup->add_option("--out", *out, "file to write (must not exist)")->required();
  backup->callback(Online(g, [out](Client& c) { return RunBackup(c, *out); }));
}

}  // namespace skill::skillctl::online
