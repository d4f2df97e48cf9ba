#include "client/paper_tables.h"

#include <cmath>
#include <map>
#include <sstream>
#include <vector>

#include "learning/evaluation.h"

namespace skill::paper {

const double kTable2Similarity[4][6] = {{0.9147, 0.9181, 0.9054, 0.9095, 0.9166, 0.9115},
                                        {0.9066, 0.9008, 0.9081, 0.9025, 0.9067, 0.9054},
                                        {0.9007, 0.9004, 0.9088, 0.8992, 0.8997, 0.9007},
                                        {0.9042, 0.9111, 0.9119, 0.9112, 0.8853, 0.8928}};
const double kTable3Smoothness[4][6] = {{0.1003, 0.1027, 0.1084, 0.1219, 0.1117, 0.1117},
                                        {0.1246, 0.1300, 0.1348, 0.1099, 0.1140, 0.1371},
                                        {0.1422, 0.1395, 0.1478, 0.1341, 0.1317, 0.1285},
                                        {0.1182, 0.1119, 0.1202, 0.1334, 0.1502, 0.1342}};
const double kTable4QuinticSimilarity[4][6] = {{0.8620, 0.8693, 0.8553, 0.8697, 0.8731, 0.8639},
                                               {0.8687, 0.8637, 0.8683, 0.8561, 0.8662, 0.8690},
                                               {0.8714, 0.8681, 0.8780, 0.8618, 0.8653, 0.8625},
                                               {0.8600, 0.8654, 0.8698, 0.8768, 0.8424, 0.8499}};
const double kTable5QuinticSmoothness[4][6] = {{0.0044, 0.0043, 0.0048, 0.0044, 0.0046, 0.0053},
                                               {0.0048, 0.0052, 0.0117, 0.0048, 0.0046, 0.0052},
                                               {0.0064, 0.0064, 0.0132, 0.0129, 0.0063, 0.0067},
                                               {0.0059, 0.0056, 0.0062, 0.0057, 0.0054, 0.0058}};

namespace {

using nlohmann::json;

learning::MeanSd PaperStats(const double table[4][6]) {
  std::vector<double> v;
  for (int s = 0; s < 4; ++s) {
    for (int e = 0; e < 6; ++e) v.push_back(table[s][e]);
  }
  return learning::MeanAndSd(v);
}

json Stats(const learning::MeanSd& m) { return {{"mean", m.mean}, {"sd", m.sd}, {"count", m.count}}; }

std::string Fixed(double v, int digits = 4) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", digits, v);
  return b;
}

std::string Sci(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%.3e", v);
  return b;
}

// The measured value of a subtask field, or null.
json Field(const json& experiment, int subtask, const char* name) {
  const json& subs = experiment.at("subtasks");
  if (subtask >= static_cast<int>(subs.size())) return nullptr;
  const json& s = subs[static_cast<std::size_t>(subtask)];
  return s.contains(name) && s[name].is_number() ? s[name] : json(nullptr);
}

// The per-phase figures of a subtask (skill-demo's phase_similarity, ...): three numbers, or null.
json PhaseField(const json& experiment, int subtask, const char* name) {
  const json& subs = experiment.at("subtasks");
  if (subtask >= static_cast<int>(subs.size())) return nullptr;
  const json& s = subs[static_cast<std::size_t>(subtask)];
  if (!s.contains(name) || !s[name].is_array() || s[name].size() != 3) return nullptr;
  for (const json& v : s[name]) {
    if (!v.is_number()) return nullptr;
  }
  return s[name];
}

constexpr const char* kPhaseNames[3] = {"approach-pick", "arrive-place", "withdraw"};

}  // namespace

json Tables2To6Json(const json& experiments) {
  struct Spec {
    const char* key;
    const char* field;
    const char* title;
    const double (*paper)[6];
  };
  const Spec specs[] = {
      {"table2", "similarity", "Table 2: similarity (eq. 13, normalised (1 + cos) / 2), DMP", kTable2Similarity},
      {"table3", "smoothness", "Table 3: smoothness (eq. 14), DMP", kTable3Smoothness},
      {"table4", "quintic_similarity", "Table 4: similarity (eq. 13, normalised), quintic baseline",
       kTable4QuinticSimilarity},
      {"table5", "quintic_smoothness", "Table 5: smoothness (eq. 14), quintic baseline", kTable5QuinticSmoothness},
  };
  json out = json::object();
  out["similarity_normalisation"] = learning::kSimilarityNormalisation;
  out["smoothness_unit"] = learning::kSmoothnessUnit;
  std::map<std::string, std::vector<double>> values;
  for (const Spec& spec : specs) {
    json t = {{"title", spec.title}, {"rows", json::array()}};
    for (int s = 0; s < 4; ++s) {
      json row = {{"subtask", s + 1}, {"cells", json::array()}};
      for (const json& e : experiments) {
        const int ex = e.at("experiment").get<int>();
        const json ours = Field(e, s, spec.field);
        json cell = {{"experiment", ex}, {"ours", ours},
                     {"paper", ex >= 1 && ex <= 6 ? json(spec.paper[s][ex - 1]) : json(nullptr)}};
        if (spec.field == std::string("similarity") || spec.field == std::string("quintic_similarity")) {
          cell["ours_raw"] = Field(e, s, (std::string(spec.field) + "_raw").c_str());
        }
        if (ours.is_number()) values[spec.field].push_back(ours.get<double>());
        row["cells"].push_back(cell);
      }
      t["rows"].push_back(row);
    }
    out[spec.key] = t;
  }
  // The demonstration's own smoothness: the concatenated GMR reference (the same in every subtask).
  for (const json& e : experiments) {
    for (int s = 0; s < 4; ++s) {
      const json r = Field(e, s, "reference_smoothness");
      if (r.is_number()) values["reference_smoothness"].push_back(r.get<double>());
    }
  }
  json within = nullptr;
  for (const json& e : experiments) {
    for (int s = 0; s < 4 && within.is_null(); ++s) within = Field(e, s, "reference_phase_smoothness");
  }
  out["demonstration_smoothness"] = {
      {"ours", values["reference_smoothness"].empty() ? json(nullptr) : json(values["reference_smoothness"][0])},
      {"ours_within_phases", within},
      {"paper", kDemonstrationSmoothness}};
  const auto ours = [&](const char* field) { return learning::MeanAndSd(values[field]); };
  out["table6"] = {
      {"similarity",
       {{"quintic", Stats(ours("quintic_similarity"))},
        {"dmp", Stats(ours("similarity"))},
        {"paper", {{"quintic", {{"mean", kTable6Similarity.quintic_mean}, {"sd", kTable6Similarity.quintic_sd}}},
                   {"dmp", {{"mean", kTable6Similarity.ours_mean}, {"sd", kTable6Similarity.ours_sd}}}}},
        {"paper_tables_recomputed",
         {{"quintic", Stats(PaperStats(kTable4QuinticSimilarity))}, {"dmp", Stats(PaperStats(kTable2Similarity))}}}}},
      {"smoothness",
       {{"quintic", Stats(ours("quintic_smoothness"))},
        {"dmp", Stats(ours("smoothness"))},
        {"paper", {{"quintic", {{"mean", kTable6Smoothness.quintic_mean}, {"sd", kTable6Smoothness.quintic_sd}}},
                   {"dmp", {{"mean", kTable6Smoothness.ours_mean}, {"sd", kTable6Smoothness.ours_sd}}}}},
        {"paper_tables_recomputed",
         {{"quintic", Stats(PaperStats(kTable5QuinticSmoothness))}, {"dmp", Stats(PaperStats(kTable3Smoothness))}}}}}};

  // The paper's findings, checked cell by cell, and its ambiguities.
  int measured = 0, dmp_more_similar = 0, quintic_smoother = 0;
  std::vector<double> displacements;
  std::string exceptions;
  double max_exception = 0.0;
  // The phases of the exceptions where the quintic is the more similar, and whether each is a short new leg (under
  // half the demonstrated one's length).
  int losing_phases = 0, short_losing_phases = 0;
  // Over every measured phase: how many have a short new leg, and in how many of each kind the quintic wins.
  int short_phases = 0, short_quintic_wins = 0, long_phases = 0, long_quintic_wins = 0;
  for (const json& e : experiments) {
    for (int s = 0; s < 4; ++s) {
      const json a = Field(e, s, "similarity"), b = Field(e, s, "quintic_similarity");
      const json c = Field(e, s, "smoothness"), d = Field(e, s, "quintic_smoothness");
      if (!a.is_number() || !b.is_number() || !c.is_number() || !d.is_number()) continue;
      ++measured;
      const json disp = Field(e, s, "displacement_m");
      if (disp.is_number()) displacements.push_back(disp.get<double>());
      {
        const json ps = PhaseField(e, s, "phase_similarity"), pq = PhaseField(e, s, "phase_quintic_similarity");
        const json leg = PhaseField(e, s, "leg_m"), demo_leg = PhaseField(e, s, "demonstrated_leg_m");
        for (int k = 0; k < 3 && !ps.is_null() && !pq.is_null() && !leg.is_null() && !demo_leg.is_null(); ++k) {
          const bool quintic_wins = pq[k].get<double>() >= ps[k].get<double>();
          if (leg[k].get<double>() < 0.5 * demo_leg[k].get<double>()) {
            ++short_phases;
            short_quintic_wins += quintic_wins ? 1 : 0;
          } else {
            ++long_phases;
            long_quintic_wins += quintic_wins ? 1 : 0;
          }
        }
      }
      if (a.get<double>() <= b.get<double>()) {
        exceptions += std::string(exceptions.empty() ? "" : "; ") + "experiment " +
                      std::to_string(e.at("experiment").get<int>()) + " subtask " + std::to_string(s + 1) + " (" +
                      Fixed(a.get<double>()) + " against " + Fixed(b.get<double>()) +
                      (disp.is_number() ? ", its points up to " + Fixed(100.0 * disp.get<double>(), 1) + " cm from the demonstrated ones" : "");
        const json ps = PhaseField(e, s, "phase_similarity"), pq = PhaseField(e, s, "phase_quintic_similarity");
        const json leg = PhaseField(e, s, "leg_m"), demo_leg = PhaseField(e, s, "demonstrated_leg_m");
        if (!ps.is_null() && !pq.is_null() && !leg.is_null() && !demo_leg.is_null()) {
          for (int k = 0; k < 3; ++k) {
            const double dk = ps[k].get<double>(), qk = pq[k].get<double>();
            const double l = leg[k].get<double>(), dl = demo_leg[k].get<double>();
            exceptions += std::string("; ") + kPhaseNames[k] + " alone " + Fixed(dk) + " against " + Fixed(qk);
            if (qk >= dk) {
              exceptions += " (a " + Fixed(100.0 * l, 1) + " cm leg, the demonstrated one " + Fixed(100.0 * dl, 1) + " cm)";
              ++losing_phases;
              short_losing_phases += l < 0.5 * dl ? 1 : 0;
            }
          }
        }
        exceptions += ")";
        if (disp.is_number()) max_exception = std::max(max_exception, disp.get<double>());
      }
      dmp_more_similar += a.get<double>() > b.get<double>() ? 1 : 0;
      quintic_smoother += d.get<double>() < c.get<double>() ? 1 : 0;
    }
  }
  out["findings"] = {{"subtasks_measured", measured},
                     {"dmp_more_similar_than_quintic", dmp_more_similar},
                     {"quintic_smoother_than_dmp", quintic_smoother}};
  const learning::MeanSd p5 = PaperStats(kTable5QuinticSmoothness), p3 = PaperStats(kTable3Smoothness);
  const learning::MeanSd p2 = PaperStats(kTable2Similarity), p4 = PaperStats(kTable4QuinticSimilarity);
  json notes = json::array();
  notes.push_back("Similarity: the paper's eq. 13 is a mean of cosines in [-1, 1], yet its text says the results are "
                  "\"normalised to [0, 1]\" without saying how; this project prints (1 + cos) / 2 (the normalised "
                  "figure, comparable with the paper's) and the raw mean cosine beside it.");
  notes.push_back("Smoothness: eq. 14 gives no unit or step; here it is the mean norm of the third difference of "
                  "positions in metres, per step of the concatenated subtask (" +
                  std::string("the GMR reference's resolution, 100 steps per phase") +
                  "). The paper's values are about 10^3-10^4 times ours: a different length unit or resolution "
                  "(e.g. millimetres, or fewer steps per phase), which the paper does not state; compare ratios "
                  "(DMP / quintic, DMP / demonstration), not magnitudes.");
  notes.push_back("Table 6 disagrees with the paper's own Tables 4-5: the mean of Table 5's 24 quintic smoothness "
                  "values is " + Fixed(p5.mean) + " (sd " + Fixed(p5.sd) + "), Table 6 prints 0.0161 (sd 0.0123). "
                  "Recomputed from Tables 2-4: DMP similarity mean " + Fixed(p2.mean) + " sd " + Fixed(p2.sd) +
                  " (Table 6: 0.9055, 0.0026), quintic similarity mean " + Fixed(p4.mean) + " sd " + Fixed(p4.sd) +
                  " (0.8648, 0.0026), DMP smoothness mean " + Fixed(p3.mean) + " sd " + Fixed(p3.sd) +
                  " (0.1250, 0.0035). Ours are computed from our own tables.");
  notes.push_back("Table 3's caption gives the human demonstration's smoothness (0.0648) without saying which "
                  "trajectory; here it is the concatenated GMR reference (the trajectory Tables 2-5 compare with), "
                  "and beside it the same within each phase only: where the phases' references meet they need not "
                  "join smoothly (each is the mean of its own segments), and those junctions dominate eq. 14. The "
                  "paper found its DMP less smooth than the demonstration (0.1250 against 0.0648); compare our DMP "
                  "with the within-phase figure.");
  if (measured > 0) {
    std::string finding = "The paper's finding \"higher similarity but lower smoothness than the quintic\": the DMP "
                          "is more similar in " + std::to_string(dmp_more_similar) + " of " + std::to_string(measured) +
                          " subtasks and the quintic smoother in " + std::to_string(quintic_smoother) + " of " +
                          std::to_string(measured) + ".";
    if (!exceptions.empty()) {
      const learning::MeanSd d = learning::MeanAndSd(displacements);
      finding += " Not where: " + exceptions + ". Eq. 13 compares step directions with the demonstrated path (the "
                 "GMR reference between the demonstrated points), not with a path to the new points. The DMP carries "
                 "the demonstrated shape (the lift, the swoop) over to the new points; the quintic is a straight "
                 "rest-to-rest leg between them.";
      if (losing_phases > 0 && short_losing_phases == losing_phases) {
        finding += " In every phase the quintic wins there, the new leg is less than half as long as the "
                   "demonstrated one (e.g. a place close to P_final leaves the withdraw a few centimetres): the DMP "
                   "then keeps the demonstrated lift and swing over a short distance, so its steps turn away from "
                   "the reference's, while the quintic's straight steps still point the demonstrated way.";
      } else {
        finding += " In these subtasks the quintic's legs happen to run along the demonstrated directions.";
      }
      if (short_phases + long_phases > 0) {
        finding += " Over all " + std::to_string(short_phases + long_phases) + " phases measured, the quintic is the "
                   "more similar in " + std::to_string(short_quintic_wins) + " of the " + std::to_string(short_phases) +
                   " whose new leg is under half the demonstrated one and in " + std::to_string(long_quintic_wins) +
                   " of the " + std::to_string(long_phases) + " longer ones.";
      }
      finding += " Distance alone does not explain it: the new points of all subtasks lie " + Fixed(100.0 * d.mean, 1) +
                 " cm from the demonstrated ones on average.";
    }
    notes.push_back(finding);
  }
  out["notes"] = notes;
  return out;
}

std::string Tables2To6Markdown(const json& t) {
  std::ostringstream md;
  const bool similarity_table[] = {true, false, true, false};
  const char* keys[] = {"table2", "table3", "table4", "table5"};
  for (int k = 0; k < 4; ++k) {
    const json& table = t.at(keys[k]);
    md << "### " << table.at("title").get<std::string>() << "\n\n";
    md << (similarity_table[k] ? "Each cell: ours normalised (raw mean cosine) / paper.\n\n"
                               : "Each cell: ours in " + t.at("smoothness_unit").get<std::string>() +
                                     " / paper (no unit given).\n\n");
    md << "| subtask |";
    for (const json& c : table.at("rows")[0].at("cells")) md << " exp " << c.at("experiment").get<int>() << " |";
    md << "\n|---|";
    for (std::size_t i = 0; i < table.at("rows")[0].at("cells").size(); ++i) md << "---|";
    md << "\n";
    for (const json& row : table.at("rows")) {
      md << "| " << row.at("subtask").get<int>() << " |";
      for (const json& c : row.at("cells")) {
        std::string ours = "-";
        if (c.at("ours").is_number()) {
          ours = similarity_table[k] ? Fixed(c.at("ours").get<double>()) + " (" + Fixed(c.at("ours_raw").get<double>()) + ")"
                                     : Sci(c.at("ours").get<double>());
        }
        md << " " << ours << " / " << (c.at("paper").is_number() ? Fixed(c.at("paper").get<double>()) : "-") << " |";
      }
      md << "\n";
    }
    md << "\n";
  }
  const json& d = t.at("demonstration_smoothness");
  md << "The demonstration's own smoothness (the concatenated GMR reference): ours "
     << (d.at("ours").is_number() ? Sci(d.at("ours").get<double>()) : "-") << " (within its phases only: "
     << (d.at("ours_within_phases").is_number() ? Sci(d.at("ours_within_phases").get<double>()) : "-")
     << "), the paper 0.0648.\n\n";
  md << "### Table 6: mean +/- sample standard deviation over the subtasks\n\n";
  md << "| | quintic, ours | DMP, ours | quintic, paper (Table 6) | DMP, paper (Table 6) | quintic, paper's Tables 4-5 "
        "recomputed | DMP, paper's Tables 2-3 recomputed |\n|---|---|---|---|---|---|---|\n";
  for (const char* what : {"similarity", "smoothness"}) {
    const json& r = t.at("table6").at(what);
    const bool sim = std::string(what) == "similarity";
    const auto f = [&](const json& s) {
      return sim ? Fixed(s.at("mean").get<double>()) + " +/- " + Fixed(s.at("sd").get<double>())
                 : Sci(s.at("mean").get<double>()) + " +/- " + Sci(s.at("sd").get<double>());
    };
    const auto p = [&](const json& s) {
      return Fixed(s.at("mean").get<double>()) + " +/- " + Fixed(s.at("sd").get<double>());
    };
    md << "| " << what << " | " << f(r.at("quintic")) << " | " << f(r.at("dmp")) << " | " << p(r.at("paper").at("quintic"))
       << " | " << p(r.at("paper").at("dmp")) << " | " << p(r.at("paper_tables_recomputed").at("quintic")) << " | "
       << p(r.at("paper_tables_recomputed").at("dmp")) << " |\n";
  }
  md << "\nNotes (where the paper is ambiguous or inconsistent, and whether its findings hold here):\n\n";
  for (const json& n : t.at("notes")) md << "- " << n.get<std::string>() << "\n";
  return md.str();
}

void PrintTables2To6(const json& experiments, bool chained, std::FILE* out) {
  const json t = Tables2To6Json(experiments);
  std::fprintf(out,
               "\nTables 2-5: each subtask over its three phases concatenated (%s), against the skill's concatenated "
               "GMR reference\n  similarity: eq. 13 normalised %s (raw mean cosine in brackets); smoothness: eq. 14 "
               "in %s\n  each cell: ours / the paper's\n",
               chained ? "chained: operations 2-4 from P_final, beyond the paper"
                       : "every operation from P_initial, paper Algorithm 2",
               learning::kSimilarityNormalisation, learning::kSmoothnessUnit);
  for (const char* key : {"table2", "table3", "table4", "table5"}) {
    const json& table = t.at(key);
    const bool sim = std::string(key) == "table2" || std::string(key) == "table4";
    std::fprintf(out, "\n%s\n  %-8s", table.at("title").get<std::string>().c_str(), "subtask");
    for (const json& c : table.at("rows")[0].at("cells")) {
      std::fprintf(out, "  %-24s", ("exp " + std::to_string(c.at("experiment").get<int>())).c_str());
    }
    std::fprintf(out, "\n");
    for (const json& row : table.at("rows")) {
      std::fprintf(out, "  %-8d", row.at("subtask").get<int>());
      for (const json& c : row.at("cells")) {
        std::string ours = "-";
        if (c.at("ours").is_number()) {
          ours = sim ? Fixed(c.at("ours").get<double>()) + " (" + Fixed(c.at("ours_raw").get<double>(), 3) + ")"
                     : Sci(c.at("ours").get<double>());
        }
        const std::string cell = ours + " / " + (c.at("paper").is_number() ? Fixed(c.at("paper").get<double>()) : "-");
        std::fprintf(out, "  %-24s", cell.c_str());
      }
      std::fprintf(out, "\n");
    }
  }
  const json& d = t.at("demonstration_smoothness");
  std::fprintf(out, "\nThe demonstration's own smoothness (concatenated GMR reference): %s, within its phases %s "
               "(the paper: 0.0648)\n", d.at("ours").is_number() ? Sci(d.at("ours").get<double>()).c_str() : "-",
               d.at("ours_within_phases").is_number() ? Sci(d.at("ours_within_phases").get<double>()).c_str() : "-");
  std::fprintf(out, "\nTable 6: mean +/- sd          ours quintic            ours DMP                "
                    "paper quintic     paper DMP\n");
  for (const char* what : {"similarity", "smoothness"}) {
    const json& r = t.at("table6").at(what);
    const bool sim = std::string(what) == "similarity";
    const auto f = [&](const json& s) {
      return sim ? Fixed(s.at("mean").get<double>()) + " +/- " + Fixed(s.at("sd").get<double>())
                 : Sci(s.at("mean").get<double>()) + " +/- " + Sci(s.at("sd").get<double>());
    };
    const auto p = [&](const json& s) { return Fixed(s.at("mean").get<double>()) + " +/- " + Fixed(s.at("sd").get<double>()); };
    std::fprintf(out, "  %-26s %-23s %-23s %-17s %s\n", what, f(r.at("quintic")).c_str(), f(r.at("dmp")).c_str(),
                 p(r.at("paper").at("quintic")).c_str(), p(r.at("paper").at("dmp")).c_str());
  }
  std::fprintf(out, "\nNotes:\n");
  for (const json& n : t.at("notes")) std::fprintf(out, "  - %s\n", n.get<std::string>().c_str());
}

json Table7Json(const json& experiments) {
  json rows = json::array();
  int ours_total = 0, ours_ok = 0;
  for (int s = 0; s < 4; ++s) {
    json row = {{"subtask", s + 1}, {"cells", json::array()}};
    int ok = 0, n = 0;
    for (const json& e : experiments) {
      const json& subs = e.at("subtasks");
      const int ex = e.at("experiment").get<int>();
      json cell = {{"experiment", ex}, {"paper", kTable7FailedExperiment[s] != ex}};
      if (s < static_cast<int>(subs.size())) {
        const bool success = subs[static_cast<std::size_t>(s)].at("success").get<bool>();
        cell["ours"] = success;
        cell["reason"] = subs[static_cast<std::size_t>(s)].value("reason", "");
        ok += success ? 1 : 0;
        ++n;
      } else {
        cell["ours"] = nullptr;
      }
      row["cells"].push_back(cell);
    }
    row["ours_correct"] = ok;
    row["ours_total"] = n;
    row["paper_correct"] = 5;
    row["paper_total"] = 6;
    ours_ok += ok;
    ours_total += n;
    rows.push_back(row);
  }
  return {{"rows", rows},
          {"ours_correct", ours_ok},
          {"ours_total", ours_total},
          {"ours_rate", ours_total > 0 ? static_cast<double>(ours_ok) / ours_total : 0.0},
          {"paper_correct", 20},
          {"paper_total", 24},
          {"paper_rate", 20.0 / 24.0}};
}

std::string Table7Markdown(const json& t) {
  std::ostringstream md;
  md << "| subtask |";
  for (const json& c : t.at("rows")[0].at("cells")) md << " exp " << c.at("experiment").get<int>() << " |";
  md << " ours | paper |\n|---|";
  for (std::size_t i = 0; i < t.at("rows")[0].at("cells").size(); ++i) md << "---|";
  md << "---|---|\n";
  const char* colours[] = {"blue", "orange", "green", "red"};
  for (const json& row : t.at("rows")) {
    const int s = row.at("subtask").get<int>();
    md << "| " << s << " (" << colours[s - 1] << ") |";
    for (const json& c : row.at("cells")) {
      const std::string ours = c.at("ours").is_null() ? "-" : (c.at("ours").get<bool>() ? "ok" : "FAILED");
      md << " " << ours << " / " << (c.at("paper").get<bool>() ? "ok" : "failed") << " |";
    }
    md << " " << row.at("ours_correct").get<int>() << " of " << row.at("ours_total").get<int>() << " | 5 of 6 |\n";
  }
  char total[160];
  std::snprintf(total, sizeof total, "| total | %d of %d (%.1f%%) | 20 of 24 (83.3%%) |\n", t.at("ours_correct").get<int>(),
                t.at("ours_total").get<int>(), 100.0 * t.at("ours_rate").get<double>());
  md << "\nEach cell: ours / the paper's.\n\n| | ours | paper |\n|---|---|---|\n" << total;
  for (const json& row : t.at("rows")) {
    for (const json& c : row.at("cells")) {
      if (c.at("ours").is_boolean() && !c.at("ours").get<bool>()) {
        md << "\n- subtask " << row.at("subtask").get<int>() << ", experiment " << c.at("experiment").get<int>() << ": "
           << c.at("reason").get<std::string>();
      }
    }
  }
  md << "\n";
  return md.str();
}

}  // namespace skill::paper
