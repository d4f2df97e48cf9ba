// skillctl's online commands on tasks (learn, list, show, export, import, pin, delete: goal configurations, paper
// 2.5) and on the top camera's calibrations (put, get, list).
#include <cinttypes>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "client/calibration_io.h"
#include "client/skillctl/goal_options.h"
#include "client/skillctl/online.h"
#include "client/skillctl/online_library.h"
#include "client/skillctl/text_files.h"
#include "client/trajectory_io.h"
#include "core/angles.h"
#include "core/error.h"
#include "vision/vsl.h"
#include "codec/task_codec.h"

namespace skill::skillctl::online {
namespace {

using skill::core::kPi;
// Bytes per LearnTask chunk.
constexpr std::size_t kFileChunkBytes = 1 << 20;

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
  // Issue 14: a home point near the arm's limits (trailing metadata "skill-warning", one value each).
  for (auto [it, end] = ctx->GetServerTrailingMetadata().equal_range("skill-warning"); it != end; ++it) {
    std::fprintf(stderr, "WARNING: %.*s\n", static_cast<int>(it->second.size()), it->second.data());
  }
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

int RunCalibrationList(Client& c, bool json) {
  v1::ListCalibrationsResponse resp;
  const grpc::Status status = c.stub().ListCalibrations(c.Call().get(), v1::ListCalibrationsRequest(), &resp);
  if (status.error_code() == grpc::StatusCode::UNIMPLEMENTED) {
    // A server from before ListCalibrations: the one calibration every command uses by default.
    std::fprintf(stderr, "skillctl: note: this server cannot list its calibrations (ListCalibrations: UNIMPLEMENTED); "
                         "showing 'default' (calibration get --name N for another)\n");
    v1::GetCalibrationRequest req;
    req.set_name("default");
    client::CheckStatus(c.stub().GetCalibration(c.Call().get(), req, resp.add_calibrations()));
  } else {
    client::CheckStatus(status);
  }
  if (json) {
    PrintJson(resp);
    return kExitOk;
  }
  std::printf("%d calibration(s)\n", resp.calibrations_size());
  for (const v1::Calibration& m : resp.calibrations()) {
    std::printf("  ");
    PrintCalibrationSummary(m);
  }
  return kExitOk;
}

}  // namespace

void AddTaskCommands(CLI::App& app, const Options& g) {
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
  CLI::App* calibration = Group(app, "calibration", "The top camera's calibrations on the skill server: put, get, list");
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

    auto json = std::make_shared<bool>(false);
    CLI::App* l = calibration->add_subcommand("list", "list the stored calibrations (every camera's latest)");
    l->add_flag("--json", *json, "print {\"calibrations\": [...]}");
    l->callback(Online(g, [json](Client& c) { return RunCalibrationList(c, *json); }));
  }
}

}  // namespace skill::skillctl::online
