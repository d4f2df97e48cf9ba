// The offline trajectory commands: segment, split, learn, rollout, task.
#include <cstdio>
#include <filesystem>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "client/skillctl/camera_frame.h"
#include "client/skillctl/commands.h"
#include "client/skillctl/text_files.h"
#include "client/trajectory_io.h"
#include "robot/arm_check.h"
#include "core/error.h"
#include "learning/operations.h"
#include "learning/segment.h"
#include "learning/skill_learner.h"
#include "codec/skill_codec.h"

namespace skill::skillctl {
namespace {

using learning::Phase;
using learning::PhaseName;

// Options shared by every command that reads recordings.
struct InputOptions {
  std::vector<std::string> files;
  std::string format = "csv";
  std::string column = "right-wrist";
  double rate_hz = 15.0;
  std::string frame = "base";  // the frame the positions are in: base, or camera (mapped with --calibration)
  std::string calibration;     // the camera calibration file (base_T_camera), for --frame camera
  std::string up;              // the frame's up direction X,Y,Z; empty: +z of the base frame

  client::ReadOptions Read() const {
    client::ReadOptions r;
    if (format == "csv") {
      r.format = client::ReadOptions::Format::kCsv;
    } else if (format == "human-assembly") {
      r.format = client::ReadOptions::Format::kHumanAssembly;
    } else {
      throw client::InputError("--format: unknown format '" + format + "' (expected csv or human-assembly)");
    }
    r.column = column;
    r.rate_hz = rate_hz;
    return r;
  }
};

void AddInputOptions(CLI::App* cmd, InputOptions* in) {
  cmd->add_option("files", in->files, "recordings (CSV with header t,x,y,z), each of one or more operations")
      ->required();
  cmd->add_option("--format", in->format, "csv or human-assembly")->capture_default_str();
  cmd->add_option("--column", in->column, "human-assembly joint: right-wrist, left-wrist, ...")->capture_default_str();
  cmd->add_option("--rate", in->rate_hz, "sampling rate in Hz (timestamps of human-assembly files)")
      ->capture_default_str();
  cmd->add_option("--frame", in->frame, "frame of the positions: base, or camera (mapped into the base frame with "
                                        "--calibration's base_T_camera, paper 2.1)")
      ->capture_default_str();
  cmd->add_option("--calibration", in->calibration, "camera calibration YAML (base_T_camera) for --frame camera");
  cmd->add_option("--up", in->up, "the up direction X,Y,Z of the positions' frame (default 0,0,1; pick and place "
                                  "pauses are the lowest; 0,0,0: every pause counts; auto: estimated from the data, "
                                  "with a warning naming it)");
}

// One recording in the frame learning works in, with its up direction and what the reader noticed.
struct Recording {
  std::string file;
  learning::Trajectory trajectory;
  Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  std::string warning;  // the data's gravity axis disagrees with `up`
};

std::vector<Recording> ReadRecordings(const InputOptions& in) {
  if (in.frame != "base" && in.frame != "camera") {
    throw client::InputError("--frame: '" + in.frame + "', expected base or camera");
  }
  if (in.frame == "camera" && in.calibration.empty()) {
    throw client::InputError("--frame camera: needs --calibration FILE (its base_T_camera maps the positions into the "
                             "base frame); or leave --frame base and give the camera's own up axis with --up");
  }
  if (in.frame == "base" && !in.calibration.empty()) {
    throw client::InputError("--calibration " + in.calibration + ": given with --frame base; add --frame camera");
  }
  Eigen::Isometry3d base_T_camera = Eigen::Isometry3d::Identity();
  if (in.frame == "camera") base_T_camera = BaseTCameraOf(in.calibration);
  // --up is in the positions' own frame; mapped positions have the base +z up unless --up says otherwise.
  Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  const bool estimate_up = in.up == "auto";
  if (!in.up.empty() && !estimate_up) up = base_T_camera.linear() * client::ParseVector3(in.up, "--up");
  std::vector<Recording> out;
  for (const std::string& f : in.files) {
    Recording r;
    r.file = f;
    r.trajectory = client::ReadTrajectory(f, in.Read());
    if (in.frame == "camera") r.trajectory = learning::Transformed(r.trajectory, learning::RigidTransform{base_T_camera});
    r.up = up;
    if (r.trajectory.size() >= 4 && estimate_up) {
      // The data's own gravity axis (learning::ResolveUp), already in the frame learning works in.
      const learning::ResolvedUp resolved = learning::ResolveUp(r.trajectory, Eigen::Vector3d::Zero());
      r.up = resolved.up;
      r.warning = resolved.warning;
    } else if (r.trajectory.size() >= 4) {
      r.warning = learning::CheckUp(r.trajectory, up);
    }
    if (!r.warning.empty()) std::fprintf(stderr, "warning: %s: %s\n", f.c_str(), r.warning.c_str());
    out.push_back(std::move(r));
  }
  return out;
}

learning::OperationSplitParams SplitParams(double rate_hz, const Eigen::Vector3d& up) {
  learning::OperationSplitParams p;
  p.segmentation.rate_hz = rate_hz;
  p.up = up;
  return p;
}

// "<stem>_opNN.csv" for operation k (1-based) of `file`.
std::string OperationFileName(const std::string& file, std::size_t k) {
  std::string stem = file.substr(file.find_last_of('/') + 1);
  const std::size_t dot = stem.find_last_of('.');
  if (dot != std::string::npos && dot > 0) stem = stem.substr(0, dot);
  char suffix[32];
  std::snprintf(suffix, sizeof suffix, "_op%02zu.csv", k);
  return stem + suffix;
}

nlohmann::json SpanJson(const learning::PhaseSpan& s) {
  return {{"name", PhaseName(s.phase)}, {"start_index", s.start_index}, {"end_index", s.end_index},
          {"start_s", s.start_s}, {"end_s", s.end_s}};
}

std::string Join(const std::vector<Eigen::Index>& v) {
  std::ostringstream o;
  for (std::size_t i = 0; i < v.size(); ++i) o << (i ? " " : "") << v[i];
  return o.str();
}

// ---- segment ----------------------------------------------------------------------------------------

struct SegmentOptions {
  InputOptions in;
  bool json = false;
  bool zcv = false;
  double threshold = 0.1;
};

// A phase of operation `op` with its seconds from the recording's first sample.
nlohmann::json OperationSpanJson(const learning::PhaseSpan& span, const learning::Operation& op) {
  learning::PhaseSpan shifted = span;
  shifted.start_s += op.start_s;
  shifted.end_s += op.start_s;
  return SpanJson(shifted);
}

nlohmann::json OperationJson(const learning::Operation& op, std::size_t k) {
  nlohmann::json j;
  j["operation"] = k;
  j["first_sample"] = op.first_sample;
  j["last_sample"] = op.last_sample;
  j["start_s"] = op.start_s;
  j["end_s"] = op.end_s;
  j["segmented"] = op.segmentation.ok;
  j["phases"] = nlohmann::json::array();
  if (op.segmentation.ok) {
    for (const auto& p : op.segmentation.phases) j["phases"].push_back(OperationSpanJson(p, op));
  } else {
    j["problem"] = op.segmentation.problem;
  }
  return j;
}

// Why a recording the splitter found no operations in cannot be segmented, and what to try.
std::string SegmentHint(const Recording& r, const learning::RecordingOperations& ops) {
  std::ostringstream hint;
  hint << " (the splitter found " << ops.details.pauses.size() << " pauses at the work surface";
  if (!ops.details.rests.empty()) hint << " and " << ops.details.rests.size() << " above it";
  hint << " with up " << r.up.x() << "," << r.up.y() << "," << r.up.z();
  if (!r.warning.empty()) hint << "; " << r.warning;
  hint << "; see `skillctl split --json` for the pauses, and --up for a recording in the camera frame)";
  return hint.str();
}

void RunSegment(const SegmentOptions& o) {
  learning::SegmentationParams params;
  params.rate_hz = o.in.rate_hz;
  params.threshold = o.threshold;
  nlohmann::json out;
  out["method"] = o.zcv ? "zcv" : "algorithm-1";
  out["demos"] = nlohmann::json::array();
  for (const Recording& r : ReadRecordings(o.in)) {
    const std::string& file = r.file;
    const learning::Trajectory& tr = r.trajectory;
    nlohmann::json demo;
    demo["source"] = file;
    demo["samples"] = tr.size();
    demo["duration_s"] = tr.duration();
    demo["phases"] = nlohmann::json::array();
    if (!r.warning.empty()) demo["warnings"] = {r.warning};
    if (o.zcv) {
      const learning::ZcvSegmentation z = learning::SegmentZcv(tr, params);
      if (!z.ok) throw client::InputError(file + ": cannot segment (ZCV): " + z.problem);
      for (const auto& p : z.phases) demo["phases"].push_back(SpanJson(p));
      demo["threshold"] = params.threshold;
      demo["speed"] = std::vector<double>(z.speed.data(), z.speed.data() + z.speed.size());
      demo["rising_edges"] = z.rising_edges;
      demo["falling_edges"] = z.falling_edges;
    } else {
      // A recording is a recording: one operation or many, split first.
      learning::OperationSplitParams split_params = SplitParams(o.in.rate_hz, r.up);
      split_params.segmentation = params;
      const learning::RecordingOperations ops = learning::FindOperations(tr, split_params);
      demo["operations"] = nlohmann::json::array();
      for (std::size_t k = 0; k < ops.operations.size(); ++k) {
        demo["operations"].push_back(OperationJson(ops.operations[k], k + 1));
      }
      if (!ops.split) {
        const learning::Segmentation& s = ops.operations.front().segmentation;
        if (!s.ok) {
          throw client::InputError(file + ": cannot segment into approach-pick, arrive-place and withdraw: " +
                                   s.problem + SegmentHint(r, ops));
        }
        for (const auto& p : s.phases) demo["phases"].push_back(SpanJson(p));
        // Figure 6: the normalised squared speed (Algorithm 1 line 6) on its timeline, and every set of lines 8-14.
        demo["threshold"] = params.threshold;
        demo["speed"] = std::vector<double>(s.speed.data(), s.speed.data() + s.speed.size());
        demo["timeline_s"] = std::vector<double>(s.timeline_s.data(), s.timeline_s.data() + s.timeline_s.size());
        demo["minima"] = s.minima;
        demo["refined_boundaries"] = s.refined;
        demo["local_minima"] = s.local_minima;
        demo["eliminated_minima"] = s.eliminated_minima;
        demo["intersections"] = s.intersections;
        demo["first_intersection_deleted"] = s.first_intersection_deleted;
        demo["chosen"] = s.chosen;
        if (!o.json) {
          std::printf("%s: %lld samples, %.2f s, one operation\n  minima %s | eliminated %s | intersections %s%s | "
                      "chosen %s\n",
                      file.c_str(), static_cast<long long>(tr.size()), tr.duration(), Join(s.minima).c_str(),
                      Join(s.eliminated_minima).c_str(), Join(s.intersections).c_str(),
                      s.first_intersection_deleted ? " (first deleted)" : "", Join(s.chosen).c_str());
        }
      } else {
        std::size_t segmented = 0;
        for (const auto& op : ops.operations) segmented += op.segmentation.ok ? 1 : 0;
        if (segmented == 0) {
          throw client::InputError(file + ": " + std::to_string(ops.operations.size()) +
                                   " operations found but none segments into three phases (first: " +
                                   ops.operations.front().segmentation.problem + ")");
        }
        if (!o.json) {
          std::printf("%s: %lld samples, %.2f s, %zu operations, %zu segmented into three phases\n", file.c_str(),
                      static_cast<long long>(tr.size()), tr.duration(), ops.operations.size(), segmented);
          for (const auto& j : demo["operations"]) {
            std::printf(" operation %d: samples %d..%d, %.2f..%.2f s%s\n", j["operation"].get<int>(),
                        j["first_sample"].get<int>(), j["last_sample"].get<int>(), j["start_s"].get<double>(),
                        j["end_s"].get<double>(),
                        j["segmented"].get<bool>() ? "" : (": " + j["problem"].get<std::string>()).c_str());
            for (const auto& p : j["phases"]) {
              std::printf("  %-13s steps %3d..%3d   %6.3f..%6.3f s\n", p["name"].get<std::string>().c_str(),
                          p["start_index"].get<int>(), p["end_index"].get<int>(), p["start_s"].get<double>(),
                          p["end_s"].get<double>());
            }
          }
        }
      }
    }
    if (!o.json) {
      for (const auto& p : demo["phases"]) {
        std::printf("  %-13s steps %3d..%3d   %6.3f..%6.3f s\n", p["name"].get<std::string>().c_str(),
                    p["start_index"].get<int>(), p["end_index"].get<int>(), p["start_s"].get<double>(),
                    p["end_s"].get<double>());
      }
    }
    out["demos"].push_back(std::move(demo));
  }
  if (o.json) std::printf("%s\n", out.dump(2).c_str());
}

// ---- split ------------------------------------------------------------------------------------------

struct SplitOptions {
  InputOptions in;
  bool json = false;
  std::string out;
};

void RunSplit(const SplitOptions& o) {
  nlohmann::json out;
  out["recordings"] = nlohmann::json::array();
  if (!o.out.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(o.out, ec);
    if (ec) throw client::InputError("--out " + o.out + ": cannot create the directory: " + ec.message());
  }
  for (const Recording& r : ReadRecordings(o.in)) {
    const std::string& file = r.file;
    const learning::Trajectory& tr = r.trajectory;
    const learning::OperationSplit split = learning::SplitOperations(tr, SplitParams(o.in.rate_hz, r.up));
    nlohmann::json rec;
    rec["source"] = file;
    rec["samples"] = tr.size();
    rec["duration_s"] = tr.duration();
    rec["pauses"] = split.pauses.size();
    rec["rests"] = split.rests.size();
    if (!r.warning.empty()) rec["warnings"] = {r.warning};
    rec["operations"] = nlohmann::json::array();
    int segmented = 0;
    for (std::size_t k = 0; k < split.operations.size(); ++k) {
      const learning::Operation& op = split.operations[k];
      nlohmann::json j = OperationJson(op, k + 1);
      if (op.segmentation.ok) ++segmented;
      if (!o.out.empty()) {
        // The operation's samples as recorded (timestamps unchanged): `segment` on this file gives the phases
        // above, exactly.
        const std::string path = (std::filesystem::path(o.out) / OperationFileName(file, k + 1)).string();
        client::WriteTrajectoryCsv(path, learning::OperationSamples(tr, op));
        j["file"] = path;
      }
      rec["operations"].push_back(std::move(j));
    }
    if (!o.json) {
      std::printf("%s: %lld samples, %.1f s: %zu pauses, %zu operations, %d segmented into three phases%s\n",
                  file.c_str(), static_cast<long long>(tr.size()), tr.duration(), split.pauses.size(),
                  split.operations.size(), segmented, o.out.empty() ? "" : (", written to " + o.out).c_str());
    }
    out["recordings"].push_back(std::move(rec));
  }
  if (o.json) std::printf("%s\n", out.dump(2).c_str());
}

// ---- learn ------------------------------------------------------------------------------------------

struct LearnOptions {
  InputOptions in;
  std::string out;
  std::string name = "skill";
  bool json = false;
  int basis = 0;
  std::uint64_t seed = 1;
  int min_demos = 2;
};

void PrintReport(const learning::SkillModel& m, const std::vector<std::string>& names) {
  std::printf("Learned a three-phase skill from %zu of %zu demonstrations\n", m.used.size(), names.size());
  std::printf("Segmentation (steps of 100):\n");
  for (std::size_t i = 0; i < m.segmentations.size(); ++i) {
    const auto& ph = m.segmentations[i].phases;
    const std::string& name = i < m.used.size() && m.used[i] < names.size() ? names[m.used[i]] : names[i];
    std::printf("  %-28s approach-pick %lld..%lld  arrive-place %lld..%lld  withdraw %lld..%lld\n", name.c_str(),
                static_cast<long long>(ph[0].start_index), static_cast<long long>(ph[0].end_index),
                static_cast<long long>(ph[1].start_index), static_cast<long long>(ph[1].end_index),
                static_cast<long long>(ph[2].start_index), static_cast<long long>(ph[2].end_index));
  }
  bool any_refused = false;
  for (const auto& v : m.verdicts) any_refused = any_refused || !v.used;
  if (any_refused) {
    std::printf("Refused:\n");
    for (const auto& v : m.verdicts) {
      if (!v.used) std::printf("  %s: %s\n", v.name.c_str(), v.reason.c_str());
    }
  }
  std::printf("Phases:\n");
  for (Phase p : learning::kPhases) {
    const learning::Primitive& pr = m.primitive(p);
    const auto& sel = pr.selection;
    std::printf("  %-13s %5.2f s, %3lld steps after DTW, K = %d (BIC %.1f), DMP %d basis functions: "
                "reproduction %.3f%% of range (%.2f mm); fixed %d: %.3f%%\n",
                PhaseName(p), pr.duration_s, static_cast<long long>(pr.aligned_steps), sel.k, sel.chosen_bic(),
                pr.dmp.basis_count(), 100.0 * pr.reproduction.fraction_of_range, 1000.0 * pr.reproduction.max_abs_m,
                m.params.fixed_basis_count, 100.0 * pr.reproduction_fixed.fraction_of_range);
  }
  for (const std::string& w : m.warnings) std::printf("Warning: %s\n", w.c_str());
  std::printf("Timings:");
  double total = 0.0;
  for (const auto& t : m.timings) {
    std::printf(" %s %.2f ms", t.stage.c_str(), 1000.0 * t.seconds);
    total += t.seconds;
  }
  std::printf(" (total %.2f ms)\n", 1000.0 * total);
}

void RunLearn(const LearnOptions& o) {
  // A recording is a recording: each operation of a multi-operation recording becomes a demonstration, named
  // by its recording and sample range.
  std::vector<learning::Trajectory> demos;
  std::vector<std::string> names;
  for (const Recording& r : ReadRecordings(o.in)) {
    const learning::RecordingOperations ops = learning::FindOperations(r.trajectory, SplitParams(o.in.rate_hz, r.up));
    if (!ops.split) {
      demos.push_back(r.trajectory);
      names.push_back(r.file);
      continue;
    }
    for (std::size_t k = 0; k < ops.operations.size(); ++k) {
      const learning::Operation& op = ops.operations[k];
      demos.push_back(learning::OperationSamples(r.trajectory, op));
      names.push_back(r.file + " operation " + std::to_string(k + 1) + " (samples " + std::to_string(op.first_sample) +
                      ".." + std::to_string(op.last_sample) + ")");
    }
  }
  learning::SkillLearningParams params;
  params.segmentation.rate_hz = o.in.rate_hz;
  params.dmp.basis_count = o.basis;
  params.gmm.seed = o.seed;
  if (o.min_demos < 2) throw client::InputError("--min-demos: " + std::to_string(o.min_demos) + ", must be >= 2");
  params.quality.min_demonstrations = o.min_demos;
  const learning::SkillModel model = learning::LearnSkill(demos, params, names);
  const v1::Skill proto = codec::EncodeSkill(model, o.name, names);
  WriteFile(o.out, codec::ToJson(proto) + "\n");
  if (o.json) {
    std::printf("%s\n", codec::ToJson(proto.report()).c_str());
  } else {
    PrintReport(model, names);
    std::printf("Wrote %s\n", o.out.c_str());
  }
}

}  // namespace

void AddTrajectoryCommands(CLI::App& app) {
  auto seg = std::make_shared<SegmentOptions>();
  CLI::App* s = app.add_subcommand("segment", "Segment demonstrations into approach-pick, arrive-place, withdraw");
  AddInputOptions(s, &seg->in);
  s->add_flag("--json", seg->json, "print one JSON object");
  s->add_flag("--zcv", seg->zcv, "use the ZCV-like baseline of the paper's section 4.1");
  s->add_option("--threshold", seg->threshold, "theta on the normalised squared speed")->capture_default_str();
  s->callback([seg] { RunSegment(*seg); });

  auto split = std::make_shared<SplitOptions>();
  CLI::App* sp = app.add_subcommand("split", "Split long multi-operation recordings into pick-and-place operations");
  AddInputOptions(sp, &split->in);
  sp->add_flag("--json", split->json, "print one JSON object");
  sp->add_option("--out", split->out, "write each operation to DIR/<recording stem>_opNN.csv (t,x,y,z, the "
                                      "recording's timestamps)");
  sp->callback([split] { RunSplit(*split); });

  auto learn = std::make_shared<LearnOptions>();
  CLI::App* l = app.add_subcommand("learn", "Learn a three-phase skill (GMM-GMR + DMP) from demonstrations");
  AddInputOptions(l, &learn->in);
  l->add_option("--out", learn->out, "where to write the skill (protobuf JSON of skill.v1.Skill)")->required();
  l->add_option("--name", learn->name, "skill name")->capture_default_str();
  l->add_option("--basis", learn->basis, "DMP basis functions; 0 chooses them from the data (paper: 10)")
      ->capture_default_str();
  l->add_option("--seed", learn->seed, "seed of the k-means initialisation")->capture_default_str();
  l->add_option("--min-demos", learn->min_demos, "learn when at least this many demonstrations pass the quality "
                                                 "gates (the others are left out with their reasons)")
      ->capture_default_str();
  l->add_flag("--json", learn->json, "print the learning report as JSON");
  l->callback([learn] { RunLearn(*learn); });

  AddGenerationCommands(app);
}

}  // namespace skill::skillctl
