// skillctl's online commands on demonstrations: upload recordings, list them, show one's content, delete.
#include <algorithm>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "client/skillctl/online.h"
#include "client/skillctl/online_library.h"
#include "client/trajectory_io.h"
#include "core/error.h"

namespace skill::skillctl::online {
namespace {

// Samples per UploadDemonstration message: ~32 kB, far below any message limit.
constexpr int kSamplesPerChunk = 1000;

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


struct DemoShowOptions {
  std::uint64_t id = 0;
  bool json = false;
  std::string csv;  // "-": stdout
};

// A stored demonstration's content: its record, and its samples as a summary, a CSV (as demo upload reads it) or
// protobuf JSON.
int RunDemoShow(Client& c, const DemoShowOptions& o) {
  v1::GetDemonstrationRequest req;
  req.set_id(o.id);
  v1::Demonstration d;
  client::CheckStatus(c.stub().GetDemonstration(c.LongCall().get(), req, &d));
  const v1::Samples& s = d.samples();
  const int n = s.t_size();
  if (s.x_size() != n || s.y_size() != n || s.z_size() != n) {
    client::CheckStatus(grpc::Status(grpc::StatusCode::DATA_LOSS,
                                     "demonstration " + std::to_string(o.id) + ": columns of different lengths"));
  }
  learning::Trajectory tr;
  tr.t.resize(n);
  tr.x.resize(n, 3);
  for (int i = 0; i < n; ++i) {
    tr.t(i) = s.t(i);
    tr.x(i, 0) = s.x(i);
    tr.x(i, 1) = s.y(i);
    tr.x(i, 2) = s.z(i);
  }
  if (o.json) {
    PrintJson(d);
    return kExitOk;
  }
  if (o.csv == "-") {
    std::printf("t,x,y,z\n");
    for (int i = 0; i < n; ++i) std::printf("%.17g,%.17g,%.17g,%.17g\n", tr.t(i), tr.x(i, 0), tr.x(i, 1), tr.x(i, 2));
    return kExitOk;
  }
  if (!o.csv.empty()) {
    client::WriteTrajectoryCsv(o.csv, tr);
    std::fprintf(stderr, "wrote demonstration %" PRIu64 " (%d samples) to %s\n", o.id, n, o.csv.c_str());
  }
  const v1::DemonstrationInfo& info = d.info();
  std::printf("demonstration %" PRIu64 " of skill %s: %d samples over %.3f s (nominal rate %s), frame %s, stored %s\n",
              info.id(), info.skill().c_str(), n, tr.duration(),
              info.rate_hz() > 0.0 ? (std::to_string(info.rate_hz()) + " Hz").c_str() : "unknown",
              FrameName(info.frame()), Or(info.created_at(), "?").c_str());
  std::printf("  source %s, up (%g, %g, %g), sha256 %s\n", Or(info.source(), "?").c_str(),
              info.has_up() ? info.up().x() : 0.0, info.has_up() ? info.up().y() : 0.0,
              info.has_up() ? info.up().z() : 1.0, Or(info.content_sha256(), "?").c_str());
  if (n == 0) return kExitOk;
  double path = 0.0, peak = 0.0;
  for (int i = 1; i < n; ++i) {
    const double step = (tr.x.row(i) - tr.x.row(i - 1)).norm();
    path += step;
    const double dt = tr.t(i) - tr.t(i - 1);
    if (dt > 0.0) peak = std::max(peak, step / dt);
  }
  const char* axes[] = {"x", "y", "z"};
  std::printf("  extent:");
  for (int k = 0; k < 3; ++k) {
    std::printf(" %s [%.4f, %.4f] m", axes[k], tr.x.col(k).minCoeff(), tr.x.col(k).maxCoeff());
  }
  std::printf("\n  path %.4f m, peak speed %.4f m/s (between consecutive samples)\n", path, peak);
  std::printf("  first sample t %.4f s (%.4f, %.4f, %.4f) m, last t %.4f s (%.4f, %.4f, %.4f) m\n", tr.t(0),
              tr.x(0, 0), tr.x(0, 1), tr.x(0, 2), tr.t(n - 1), tr.x(n - 1, 0), tr.x(n - 1, 1), tr.x(n - 1, 2));
  return kExitOk;
}

}  // namespace

void AddDemoCommands(CLI::App& app, const Options& g) {
  // demo
  CLI::App* demo = Group(app, "demo", "Demonstrations on the skill server: upload, list, show, delete");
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

    auto sh = std::make_shared<DemoShowOptions>();
    CLI::App* show = demo->add_subcommand("show", "show a stored demonstration's content: its record and a summary of "
                                                  "its samples, or the samples as CSV or JSON");
    show->add_option("id", sh->id, "demonstration id (demo list shows them)")->required();
    show->add_option("--csv", sh->csv, "write the samples as CSV t,x,y,z (as demo upload reads them) to FILE; - for "
                                      "stdout");
    show->add_flag("--json", sh->json, "print the whole skill.v1.Demonstration as JSON (samples as columns t, x, y, z)");
    show->callback(Online(g, [sh](Client& c) { return RunDemoShow(c, *sh); }));
  }
}

}  // namespace skill::skillctl::online
