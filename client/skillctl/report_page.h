// The pieces of `skillctl report`'s self-contained HTML page, shared by its offline form (report.cc: skill-paper's
// results) and its online form (online_report.cc: a skill, task or execution stored on the server).
#pragma once

#include <filesystem>
#include <string>

namespace skill::skillctl::report {

/// HTML-escapes & < > ".
std::string Escape(const std::string& s);

/// The page up to and including <body>, with the report's style and `title`.
std::string PageStart(const std::string& title);
/// </body></html>.
std::string PageEnd();

/// Every figure that figures.py listed in `figures_dir`/index.json, each embedded as a data: URL (PNG) with its
/// title as caption (`svg_prefix` before the SVG's name, e.g. "figures/"; empty: the SVG is not mentioned).
/// Adds their count to *count. Nothing when there is no index.json.
std::string FiguresHtml(const std::filesystem::path& figures_dir, const std::string& svg_prefix, int* count);

/// Writes the page to `out` and says so on stdout ("Wrote OUT (N figures, B bytes)"); throws client::InputError
/// naming --out if it cannot.
void WritePage(const std::string& out, const std::string& html, int figures);

/// The offline report: RESULTS.md and the figures of skill-paper's output directory `results`.
void RunOffline(const std::string& results, const std::string& out);

}  // namespace skill::skillctl::report
