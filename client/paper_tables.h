// The paper's published results (Tables 1-7) and this project's tables beside them: shared by skill-demo, which
// prints Tables 2-7 of one run, and skill-paper, which writes RESULTS.md and results.json.
#pragma once

#include <cstdio>
#include <string>

#include <nlohmann/json.hpp>

namespace skill::paper {

/// Tables 2-5 as published: [subtask][experiment].
extern const double kTable2Similarity[4][6];
extern const double kTable3Smoothness[4][6];
extern const double kTable4QuinticSimilarity[4][6];
extern const double kTable5QuinticSmoothness[4][6];
/// Table 3's caption: "the calculated smooth measure of human demonstration is 0.0648".
inline constexpr double kDemonstrationSmoothness = 0.0648;
/// Table 6 as published: mean and standard deviation, quintic and "our method".
struct Table6Row {
  double quintic_mean, quintic_sd, ours_mean, ours_sd;
};
inline constexpr Table6Row kTable6Similarity{0.8648, 0.0026, 0.9055, 0.0026};
inline constexpr Table6Row kTable6Smoothness{0.0161, 0.0123, 0.1250, 0.0035};
/// Table 1 as published: segmentation of 10 demonstrations, seconds (total, average, standard deviation).
struct Table1Row {
  const char* method;
  double total_s, average_s, sd_s;
};
inline constexpr Table1Row kTable1[3] = {{"similar to ZCV", 0.0127, 0.00127, 0.0015},
                                         {"BP-AR-HMM", 3551.0065, 355.10065, 3.5492},
                                         {"Algorithm 1 (the paper's method)", 2.6574, 0.26574, 0.0350}};
/// Table 7 as published: the experiment in which subtask i failed (each failed once): 20 of 24.
inline constexpr int kTable7FailedExperiment[4] = {5, 3, 2, 6};

/// Tables 2-6 of one run from skill-demo's experiments array (each experiment's "experiment" and "subtasks",
/// each subtask with similarity, similarity_raw, quintic_similarity(_raw), smoothness, quintic_smoothness,
/// reference_smoothness; null where its goals were not found): ours and the paper's per cell, Table 6's mean
/// and sample standard deviation over the measured subtasks, the paper's own tables' means recomputed, and
/// notes that state where the paper is ambiguous or inconsistent and whether the paper's findings hold here.
nlohmann::json Tables2To6Json(const nlohmann::json& experiments);

/// The same as text tables (skill-demo's output).
void PrintTables2To6(const nlohmann::json& experiments, bool chained, std::FILE* out);

/// Tables 2-6 (from Tables2To6Json) as Markdown.
std::string Tables2To6Markdown(const nlohmann::json& tables);

/// Table 7 of skill-demo's experiments array: success per subtask and experiment, ours beside the paper's.
nlohmann::json Table7Json(const nlohmann::json& experiments);
std::string Table7Markdown(const nlohmann::json& table7);

}  // namespace skill::paper
