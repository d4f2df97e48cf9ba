// skillctl's online commands on skills (learn, list, show, history, export, import, pin, delete), and the registration
// of the other library commands: demo (online_demos.cc), task and calibration (online_tasks.cc), token, backup and
// execution (online_admin.cc).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "client/skillctl/commands.h"
#include "client/skillctl/online.h"
#include "client/skillctl/online_library.h"
#include "client/skillctl/text_files.h"
#include "client/trajectory_io.h"
#include "core/error.h"
#include "learning/skill_learner.h"
#include "codec/skill_codec.h"

namespace skill::skillctl::online {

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

void WriteExport(const std::string& json, const std::string& out, const std::string& what) {
  if (out.empty()) {
    std::printf("%s\n", json.c_str());
  } else {
    WriteFile(out, json + "\n");
    std::fprintf(stderr, "wrote %s to %s\n", what.c_str(), out.c_str());
  }
}

void PrintPinned(const char* what, const std::string& name, std::uint32_t pinned, std::uint32_t latest) {
  if (pinned == 0) {
    std::printf("%s %s: unpinned, the latest version (%u) serves\n", what, name.c_str(), latest);
  } else {
    std::printf("%s %s: version %u pinned (latest %u)\n", what, name.c_str(), pinned, latest);
  }
}

namespace {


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


// A skill's versions, oldest first, each with its learning report (skill show's summary per version).
int RunSkillHistory(Client& c, const std::string& name, bool json) {
  v1::ListSkillsResponse list;
  client::CheckStatus(c.stub().ListSkills(c.Call().get(), v1::ListSkillsRequest(), &list));
  const v1::SkillSummary* summary = nullptr;
  for (const v1::SkillSummary& s : list.skills()) {
    if (s.name() == name) summary = &s;
  }
  if (summary == nullptr) {
    // The server's own answer for an unknown name.
    NameVersionOptions o;
    o.name = name;
    GetSkill(c, o);
    client::CheckStatus(grpc::Status(grpc::StatusCode::NOT_FOUND, "skill '" + name + "' not found"));
  }
  const std::uint32_t serving = summary->pinned_version() != 0 ? summary->pinned_version() : summary->latest_version();
  nlohmann::json out;
  out["skill"] = name;
  out["latest_version"] = summary->latest_version();
  out["pinned_version"] = summary->pinned_version();
  out["versions"] = nlohmann::json::array();
  if (!json) {
    std::printf("skill %s: %u version%s, ", name.c_str(), summary->versions(), summary->versions() == 1 ? "" : "s");
    if (summary->pinned_version() != 0) {
      std::printf("version %u pinned (latest %u)\n", summary->pinned_version(), summary->latest_version());
    } else {
      std::printf("unpinned: the latest (%u) serves\n", summary->latest_version());
    }
  }
  // Versions are 1..latest and never reused while the name exists (storage/versioned_store.h).
  for (std::uint32_t v = 1; v <= summary->latest_version(); ++v) {
    v1::GetSkillRequest req;
    req.set_skill(name);
    req.set_version(v);
    v1::Skill skill;
    const grpc::Status status = c.stub().GetSkill(c.Call().get(), req, &skill);
    if (status.error_code() == grpc::StatusCode::NOT_FOUND) continue;
    client::CheckStatus(status);
    if (json) {
      nlohmann::json j = SkillSummaryJson(skill);
      j["serves"] = v == serving;
      out["versions"].push_back(std::move(j));
    } else {
      std::printf("\n%s", v == serving ? "* " : "  ");
      PrintSkillSummary(skill);
    }
  }
  if (json) std::printf("%s\n", out.dump(2).c_str());
  return kExitOk;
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

}  // namespace

void AddLibraryCommands(CLI::App& app, const Options& g) {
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

  // skill history: what an operator reads back
  {
    auto name = std::make_shared<std::string>();
    auto json = std::make_shared<bool>(false);
    CLI::App* h = skill->add_subcommand("history", "list a skill's versions, oldest first, each with its learning "
                                                   "report (* marks the version that serves)");
    h->add_option("skill", *name, "skill name")->required();
    h->add_flag("--json", *json, "print {\"skill\", \"latest_version\", \"pinned_version\", \"versions\": [{\"name\", "
                                 "\"version\", \"created_at\", \"demonstrations\", \"primitives\", \"timings\", "
                                 "\"verdicts\", \"warnings\", \"serves\"}]}");
    h->callback(Online(g, [name, json](Client& c) { return RunSkillHistory(c, *name, *json); }));
  }

  AddDemoCommands(app, g);
  AddTaskCommands(app, g);
  AddAdminCommands(app, g);
}

}  // namespace skill::skillctl::online
