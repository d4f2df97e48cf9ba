// `skillctl report` online: one self-contained HTML page of what the server stores, in the offline page's style.
//   --skill NAME [--version V]: the quality report (`skill show`) as tables, and Figures 5, 6 and 7 drawn from the
//       stored skill and the stored demonstrations it was learned from (GetSkill, GetDemonstration), built by
//       client/figure_data.h as skill-paper builds them;
//   --task NAME [--version V]: the operations as a table, and Figure 8 (the learned observations);
//   --plan ID [--execution N]: the execution reports of a stored plan (ListExecutions), outcome per operation.
// The figures are drawn by figures.py (client::DrawFigures); without matplotlib the page says so and the
// command still succeeds with the tables.
#include <stdlib.h>

#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "core/angles.h"
#include "client/figure_data.h"
#include "client/skillctl/online.h"
#include "client/skillctl/report_page.h"
#include "client/trajectory_io.h"
#include "learning/operations.h"
#include "codec/skill_codec.h"
#include "codec/task_codec.h"

namespace skill::skillctl::online {
namespace {

namespace fs = std::filesystem;
using report::Escape;

using core::kPi;

struct ReportOnlineOptions {
  std::string skill;
  std::string task;
  std::string plan;
  std::uint64_t execution = 0;
  std::uint32_t version = 0;
  std::string python = client::kDefaultFiguresPython;
  const CLI::Option* execution_option = nullptr;
};

std::string Fmt(const char* format, double v) {
  char b[64];
  std::snprintf(b, sizeof b, format, v);
  return b;
}

std::string Or(const std::string& s, const char* fallback) { return s.empty() ? fallback : s; }

// A scratch directory for the figures' data and drawings, removed with this object.
class ScratchDir {
 public:
  ScratchDir() {
    std::string pattern = (fs::temp_directory_path() / "skillctl-report-XXXXXX").string();
    if (mkdtemp(pattern.data()) == nullptr) throw client::InputError("cannot create a directory in " + fs::temp_directory_path().string());
    path_ = pattern;
    fs::create_directories(path_ / "data");
  }
  ~ScratchDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// Draws what figure data `scratch`/data holds; the figures as HTML, or a note saying why there are none.
std::string DrawnFigures(const ScratchDir& scratch, const std::string& python, const std::string& which, int* count) {
  const client::FigureDrawing d = client::DrawFigures(python, client::DefaultFiguresScript(), scratch.path() / "data",
                                                      scratch.path() / "figures", scratch.path() / "figures.log",
                                                      /*with_svg=*/false);
  if (d.outcome == client::FigureDrawing::Outcome::kDrawn) {
    return report::FiguresHtml(scratch.path() / "figures", "", count);
  }
  std::fprintf(stderr, "skillctl: %s %s\n", which.c_str(), d.message.c_str());
  return "<p class=\"note\" id=\"figures-not-drawn\">" + Escape(which) + " " + Escape(d.message) +
         ". The tables above are complete without them.</p>\n";
}

learning::Trajectory ToTrajectory(const v1::Samples& s) {
  learning::Trajectory t;
  const int n = s.t_size();
  if (s.x_size() != n || s.y_size() != n || s.z_size() != n) {
    client::CheckStatus(grpc::Status(grpc::StatusCode::DATA_LOSS, "demonstration samples of different lengths"));
  }
  t.t.resize(n);
  t.x.resize(n, 3);
  for (int i = 0; i < n; ++i) {
    t.t(i) = s.t(i);
    t.x.row(i) << s.x(i), s.y(i), s.z(i);
  }
  return t;
}

// ---- skill ----------------------------------------------------------------------------------------------------

std::string SkillTables(const v1::Skill& s) {
  std::ostringstream html;
  const v1::LearningReport& r = s.report();
  int refused = 0;
  for (const v1::DemonstrationVerdict& v : r.verdicts()) refused += v.used() ? 0 : 1;
  html << "<h1>Skill " << Escape(s.name()) << " version " << s.version() << "</h1>\n<p>Learned "
       << Escape(Or(s.created_at(), "?")) << " from " << r.demonstrations() << " demonstrations";
  if (r.verdicts_size() > 0) {
    html << " (" << r.verdicts_size() - refused << " of " << r.verdicts_size() << " offered used, " << refused
         << " refused)";
  }
  html << ". What <code>skillctl skill show " << Escape(s.name()) << "</code> prints, as tables.</p>\n";
  html << "<h2>Quality per phase</h2>\n<table id=\"quality\">\n<tr><th>phase</th><th>duration (s)</th><th>K (GMM "
          "components, by BIC)</th><th>aligned steps</th><th>DMP basis functions</th><th>reproduction max (mm)</th>"
          "<th>reproduction rms (mm)</th><th>reproduction (% of range)</th><th>with the paper's fixed basis count"
          "</th></tr>\n";
  for (const v1::Primitive& p : s.primitives()) {
    const v1::PrimitiveReport& q = p.report();
    html << "<tr><td>" << PhaseName(p.phase()) << "</td><td>" << Fmt("%.2f", q.duration_s()) << "</td><td>"
         << q.chosen_k() << "</td><td>" << q.aligned_steps() << "</td><td>" << q.basis_count() << "</td><td>"
         << Fmt("%.2f", 1000.0 * q.reproduction().max_abs_m()) << "</td><td>"
         << Fmt("%.2f", 1000.0 * q.reproduction().rms_m()) << "</td><td>"
         << Fmt("%.3f", 100.0 * q.reproduction().fraction_of_range()) << "</td><td>" << q.fixed_basis_count()
         << " bases: " << Fmt("%.3f", 100.0 * q.reproduction_fixed_basis().fraction_of_range()) << "%</td></tr>\n";
  }
  html << "</table>\n";
  if (r.verdicts_size() > 0) {
    html << "<h2>Demonstrations used and refused</h2>\n<table id=\"verdicts\">\n<tr><th>demonstration</th><th>stored "
            "id</th><th>operation</th><th>samples</th><th>used</th><th>why not</th></tr>\n";
    for (const v1::DemonstrationVerdict& v : r.verdicts()) {
      html << "<tr><td class=\"text\">" << Escape(v.source()) << "</td><td>"
           << (v.demonstration() ? std::to_string(v.demonstration()) : "-") << "</td><td>" << v.operation()
           << "</td><td>" << v.first_sample() << ".." << v.last_sample() << "</td><td>" << (v.used() ? "yes" : "no")
           << "</td><td class=\"text\">" << Escape(v.reason()) << "</td></tr>\n";
    }
    html << "</table>\n";
  }
  if (r.warnings_size() > 0) {
    html << "<h2>Warnings</h2>\n<ul id=\"warnings\">\n";
    for (const std::string& w : r.warnings()) html << "<li>" << Escape(w) << "</li>\n";
    html << "</ul>\n";
  }
  if (r.timings_size() > 0) {
    html << "<h2>Timings</h2>\n<table id=\"timings\">\n<tr><th>stage</th><th>ms</th></tr>\n";
    double total = 0.0;
    for (const v1::Timing& t : r.timings()) {
      html << "<tr><td>" << Escape(t.stage()) << "</td><td>" << Fmt("%.2f", 1000.0 * t.seconds()) << "</td></tr>\n";
      total += t.seconds();
    }
    html << "<tr><td>total</td><td>" << Fmt("%.2f", 1000.0 * total) << "</td></tr>\n</table>\n";
  }
  return html.str();
}

// The recordings the skill learned from, as learning saw them: each used verdict's stored demonstration (mapped
// into the base frame with the stored calibration "default" when it was uploaded in the camera frame, as the
// server does), cut to the operation's samples. nullopt, with *why, when one of them is not there any more.
std::optional<std::vector<learning::Trajectory>> UsedRecordings(Client& c, const v1::Skill& s,
                                                                const learning::SkillModel& model, std::string* why) {
  std::map<std::uint64_t, learning::Trajectory> recordings;
  std::optional<Eigen::Isometry3d> base_T_camera;
  std::vector<learning::Trajectory> used;
  for (std::size_t i : model.used) {
    const v1::DemonstrationVerdict& v = s.report().verdicts(static_cast<int>(i));
    if (v.demonstration() == 0) {
      *why = "'" + v.source() + "' names no stored demonstration (the skill was learned offline or imported)";
      return std::nullopt;
    }
    auto it = recordings.find(v.demonstration());
    if (it == recordings.end()) {
      v1::GetDemonstrationRequest req;
      req.set_id(v.demonstration());
      v1::Demonstration d;
      const grpc::Status status = c.stub().GetDemonstration(c.LongCall().get(), req, &d);
      if (status.error_code() == grpc::StatusCode::NOT_FOUND) {
        *why = "demonstration " + std::to_string(v.demonstration()) + " is no longer stored (" +
               client::FormatStatus(status) + ")";
        return std::nullopt;
      }
      client::CheckStatus(status);
      learning::Trajectory tr = ToTrajectory(d.samples());
      if (d.info().frame() == v1::FRAME_CAMERA) {
        if (!base_T_camera) {
          v1::GetCalibrationRequest creq;
          creq.set_name("default");
          v1::Calibration cal;
          client::CheckStatus(c.stub().GetCalibration(c.Call().get(), creq, &cal));
          base_T_camera = codec::DecodeCalibration(cal).base_T_camera;
        }
        for (Eigen::Index k = 0; k < tr.size(); ++k) tr.x.row(k) = (*base_T_camera * Eigen::Vector3d(tr.x.row(k).transpose())).transpose();
      }
      it = recordings.emplace(v.demonstration(), std::move(tr)).first;
    }
    const learning::Trajectory& tr = it->second;
    if (v.last_sample() < v.first_sample() || static_cast<Eigen::Index>(v.last_sample()) >= tr.size()) {
      *why = "'" + v.source() + "': samples " + std::to_string(v.first_sample()) + ".." + std::to_string(v.last_sample()) +
             " are outside the stored recording's " + std::to_string(tr.size());
      return std::nullopt;
    }
    learning::Operation op{};
    op.first_sample = v.first_sample();
    op.last_sample = v.last_sample();
    used.push_back(learning::OperationSamples(tr, op));
  }
  return used;
}

int RunSkillReport(Client& c, const ReportOnlineOptions& o, const std::string& out) {
  v1::GetSkillRequest req;
  req.set_skill(o.skill);
  req.set_version(o.version);
  v1::Skill s;
  client::CheckStatus(c.stub().GetSkill(c.Call().get(), req, &s));
  const learning::SkillModel model = codec::DecodeSkill(s);

  std::string html = report::PageStart("skill " + s.name() + " version " + std::to_string(s.version()));
  html += SkillTables(s);
  html += "<h2>Figures</h2>\n";
  int figures = 0;
  std::string why;
  const std::optional<std::vector<learning::Trajectory>> used = UsedRecordings(c, s, model, &why);
  if (used && used->empty()) {
    why = s.report().verdicts_size() == 0 ? "the skill's report names none of its demonstrations (learned offline, "
                                            "or imported)"
                                          : "no demonstration was used";
  }
  const ScratchDir scratch;
  if (used && !used->empty()) {
    try {
      client::WriteSkillFigures(*used, model, {}, /*with_zcv=*/false, scratch.path() / "data");
    } catch (const std::exception& e) {  // a figure the data cannot make must not cost the tables
      why = std::string("their data cannot be made from the stored demonstrations: ") + e.what();
    }
  }
  if (!why.empty()) {
    std::fprintf(stderr, "skillctl: Figures 5-7 not drawn: %s\n", why.c_str());
    html += "<p class=\"note\" id=\"figures-not-drawn\">Figures 5-7 are not drawn: " + Escape(why) + ".</p>\n";
  } else {
    html += "<p>Figures 5 and 6 show the first demonstration used (" +
            Escape(s.report().verdicts(static_cast<int>(model.used.front())).source()) +
            "); no truth is known for a stored recording, so none is drawn.</p>\n";
    html += DrawnFigures(scratch, o.python, "Figures 5-7", &figures);
  }
  html += report::PageEnd();
  report::WritePage(out, html, figures);
  return kExitOk;
}

// ---- task -----------------------------------------------------------------------------------------------------

std::string Degrees(double rad) { return std::isfinite(rad) ? Fmt("%.1f", rad * 180.0 / kPi) : "unknown"; }

std::string Point(const v1::Vector3& p) {
  char b[96];
  std::snprintf(b, sizeof b, "(%.3f, %.3f, %.3f)", p.x(), p.y(), p.z());
  return b;
}

int RunTaskReport(Client& c, const ReportOnlineOptions& o, const std::string& out) {
  v1::GetTaskRequest req;
  req.set_task(o.task);
  req.set_version(o.version);
  v1::Task t;
  client::CheckStatus(c.stub().GetTask(c.Call().get(), req, &t));
  const learning::TaskModel model = codec::DecodeTask(t);

  std::ostringstream html;
  html << report::PageStart("task " + t.name() + " version " + std::to_string(t.version())) << "<h1>Task "
       << Escape(t.name()) << " version " << t.version() << "</h1>\n<p>Learned " << Escape(Or(t.created_at(), "?"))
       << " from " << Escape(Or(t.source(), "?")) << ", image " << t.image_width() << "x" << t.image_height() << ", "
       << t.operations_size() << " operations; every operation from P_initial " << Point(t.parameters().initial_point())
       << " to P_final " << Point(t.parameters().final_point()) << " m"
       << (t.parameters().chain_operations() ? " (chained: operations 2-4 from P_final)" : "") << ".</p>\n";
  html << "<h2>Operations</h2>\n<table id=\"operations\">\n<tr><th>operation</th><th>pick (px)</th><th>place (px)"
          "</th><th>pick change (px&sup2;)</th><th>place change (px&sup2;)</th><th>turn while carrying (deg)</th>"
          "<th>pick yaw (deg)</th><th>place yaw (deg)</th><th>pre-pick observation</th><th>peg-in-hole observation"
          "</th></tr>\n";
  for (const v1::TaskOperation& op : t.operations()) {
    html << "<tr><td>" << op.operation() << "</td><td>(" << Fmt("%.1f", op.pick_px().u()) << ", "
         << Fmt("%.1f", op.pick_px().v()) << ")</td><td>(" << Fmt("%.1f", op.place_px().u()) << ", "
         << Fmt("%.1f", op.place_px().v()) << ")</td><td>" << Fmt("%.0f", op.pick_area_px()) << "</td><td>"
         << Fmt("%.0f", op.place_area_px()) << "</td><td>" << Degrees(op.transport_rotation_rad()) << "</td><td>"
         << Degrees(op.pick_yaw_rad()) << "</td><td>" << Degrees(op.place_yaw_rad()) << "</td><td>"
         << op.pre_pick().width() << "x" << op.pre_pick().height() << " from keyframe " << op.pre_pick().keyframe()
         << "</td><td>" << op.peg_in_hole().width() << "x" << op.peg_in_hole().height() << " from keyframe "
         << op.peg_in_hole().keyframe() << "</td></tr>\n";
  }
  html << "</table>\n<h2>Figures</h2>\n";
  int figures = 0;
  {
    const ScratchDir scratch;
    std::string why;
    try {
      client::WriteFigureJson(client::Figure8Json(model, scratch.path() / "data", ""), scratch.path() / "data",
                              "fig8.json");
    } catch (const std::exception& e) {  // e.g. the media module cannot be loaded: the table stands
      why = e.what();
    }
    if (why.empty()) {
      html << DrawnFigures(scratch, o.python, "Figure 8", &figures);
    } else {
      std::fprintf(stderr, "skillctl: Figure 8 not drawn: %s\n", why.c_str());
      html << "<p class=\"note\" id=\"figures-not-drawn\">Figure 8 is not drawn: " << Escape(why) << ".</p>\n";
    }
  }
  html << report::PageEnd();
  report::WritePage(out, html.str(), figures);
  return kExitOk;
}

// ---- executions -----------------------------------------------------------------------------------------------


int RunExecutionReport(Client& c, const ReportOnlineOptions& o, const std::string& out) {
  v1::ListExecutionsRequest req;
  req.set_plan_id(o.plan);
  v1::ListExecutionsResponse resp;
  client::CheckStatus(c.stub().ListExecutions(c.Call().get(), req, &resp));
  std::vector<const v1::ExecutionReport*> shown;
  for (const v1::ExecutionReport& e : resp.executions()) {
    if (o.execution_option->count() == 0 || e.id() == o.execution) shown.push_back(&e);
  }
  if (o.execution_option->count() > 0 && shown.empty()) {
    client::CheckStatus(grpc::Status(grpc::StatusCode::NOT_FOUND,
                                     "execution " + std::to_string(o.execution) + " not found for plan '" + o.plan +
                                         "' (it has " + std::to_string(resp.executions_size()) + " execution reports)"));
  }
  std::ostringstream html;
  html << report::PageStart("executions of plan " + o.plan) << "<h1>Plan " << Escape(o.plan) << ": "
       << (o.execution_option->count() > 0 ? "execution " + std::to_string(o.execution)
                                           : std::to_string(shown.size()) + (shown.size() == 1 ? " execution" : " executions"))
       << "</h1>\n";
  if (shown.empty()) html << "<p>No cell has reported an execution of this plan yet.</p>\n";
  for (const v1::ExecutionReport* e : shown) {
    int succeeded = 0;
    for (const v1::OperationOutcome& op : e->operations()) succeeded += op.outcome() == v1::OUTCOME_SUCCEEDED ? 1 : 0;
    html << "<h2>Execution " << e->id() << "</h2>\n<p>Cell " << Escape(Or(e->cell(), "?")) << ", reported "
         << Escape(Or(e->created_at(), "?")) << ": " << succeeded << " of " << e->operations_size()
         << " operations succeeded.</p>\n<table class=\"outcomes\" id=\"execution-" << e->id()
         << "\">\n<tr><th>operation</th><th>outcome</th><th>seconds</th><th>why</th></tr>\n";
    for (const v1::OperationOutcome& op : e->operations()) {
      html << "<tr><td>" << op.operation() << "</td><td>" << OutcomeName(op.outcome()) << "</td><td>"
           << Fmt("%.2f", op.seconds()) << "</td><td class=\"text\">" << Escape(op.reason()) << "</td></tr>\n";
    }
    html << "</table>\n";
  }
  html << "<h2>Figure 10</h2>\n<p class=\"note\" id=\"figure10-not-drawn\">Figure 10 (planned against executed paths) "
          "is not drawn: the server keeps the plan's points, but no call reads a stored plan back yet, and an "
          "execution report holds each operation's outcome, not the path the arm took. <code>skill-paper</code> "
          "draws Figure 10 from the cell's own measurements.</p>\n"
       << report::PageEnd();
  report::WritePage(out, html.str(), 0);
  return kExitOk;
}

}  // namespace

void AddReportOnline(CLI::App& app, const std::shared_ptr<const GlobalOptions>& g) {
  CLI::App* r = FindSubcommand(app, "report");
  if (r == nullptr) return;
  auto o = std::make_shared<ReportOnlineOptions>();
  CLI::Option* results = r->get_option("--results");
  CLI::Option* out = r->get_option("--out");
  const std::string group = "Online (a report of what skill-server stores)";
  CLI::Option* skill = r->add_option("--skill", o->skill, "a stored skill: its quality report and Figures 5-7")->group(group);
  CLI::Option* task = r->add_option("--task", o->task, "a stored task: its operations and Figure 8")->group(group);
  CLI::Option* plan = r->add_option("--plan", o->plan, "a stored plan's id (plan --store prints it): its executions' "
                                                       "outcome per operation")->group(group);
  CLI::Option* execution = r->add_option("--execution", o->execution, "only this execution report of --plan")
                               ->group(group)
                               ->needs(plan);
  o->execution_option = execution;
  CLI::Option* version = r->add_option("--version", o->version, "version of --skill or --task (default: the pinned, "
                                                                "else the latest)")
                             ->group(group)
                             ->excludes(plan);
  r->add_option("--python", o->python, "the Python that draws the figures (needs matplotlib)")->capture_default_str();
  for (CLI::Option* online : {skill, task, plan}) online->excludes(results);
  skill->excludes(task);
  skill->excludes(plan);
  task->excludes(plan);
  r->callback([o, g, results, out, skill, task, plan, version] {
    if (results->count() > 0) {
      report::RunOffline(results->as<std::string>(), out->as<std::string>());
      return;
    }
    if (skill->count() + task->count() + plan->count() == 0) {
      throw CLI::RequiredError("--results (offline) or --skill, --task or --plan (online)");
    }
    if (version->count() > 0 && skill->count() + task->count() == 0) {
      throw CLI::ValidationError("--version", "needs --skill or --task");
    }
    const std::string page = out->as<std::string>();
    RunOnline(*g, [o, page](Client& c) {
      if (!o->skill.empty()) return RunSkillReport(c, *o, page);
      if (!o->task.empty()) return RunTaskReport(c, *o, page);
      return RunExecutionReport(c, *o, page);
    });
  });
}

}  // namespace skill::skillctl::online
