// `skillctl report`: one self-contained HTML page of skill-paper's results: RESULTS.md's tables and text, and
// every figure drawn (figures/index.json) embedded as a data: URL, so the page opens anywhere without its folder.
// The online form (a stored skill, task or execution) is online_report.cc; it joins this command.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "client/skillctl/commands.h"
#include "client/skillctl/report_page.h"
#include "client/trajectory_io.h"

namespace skill::skillctl {
namespace report {
namespace {

namespace fs = std::filesystem;

std::string ReadBinary(const fs::path& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw client::InputError(path.string() + ": cannot read");
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

std::string Base64(const std::string& bytes) {
  static const char* kAlphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const unsigned v = (static_cast<unsigned char>(bytes[i]) << 16) | (static_cast<unsigned char>(bytes[i + 1]) << 8) |
                       static_cast<unsigned char>(bytes[i + 2]);
    for (int k = 18; k >= 0; k -= 6) out += kAlphabet[(v >> k) & 63];
  }
  if (i + 1 == bytes.size()) {
    const unsigned v = static_cast<unsigned char>(bytes[i]) << 16;
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += "==";
  } else if (i + 2 == bytes.size()) {
    const unsigned v = (static_cast<unsigned char>(bytes[i]) << 16) | (static_cast<unsigned char>(bytes[i + 1]) << 8);
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += kAlphabet[(v >> 6) & 63];
    out += '=';
  }
  return out;
}

std::string EscapeHtml(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

// Inline Markdown of RESULTS.md: `code` only (the rest is escaped text).
std::string Inline(const std::string& s) {
  std::string out;
  bool code = false;
  std::string run;
  for (char c : s) {
    if (c == '`') {
      out += code ? "<code>" + EscapeHtml(run) + "</code>" : EscapeHtml(run);
      run.clear();
      code = !code;
    } else {
      run += c;
    }
  }
  out += code ? "`" + EscapeHtml(run) : EscapeHtml(run);
  return out;
}

std::vector<std::string> Cells(const std::string& line) {
  std::vector<std::string> cells;
  std::string cell;
  for (std::size_t i = 1; i < line.size(); ++i) {  // the line starts with '|'
    if (line[i] == '|') {
      const auto a = cell.find_first_not_of(' '), b = cell.find_last_not_of(' ');
      cells.push_back(a == std::string::npos ? "" : cell.substr(a, b - a + 1));
      cell.clear();
    } else {
      cell += line[i];
    }
  }
  return cells;
}

// The subset of Markdown that skill-paper writes: headings, tables, lists and paragraphs.
std::string MarkdownToHtml(const std::string& md) {
  std::istringstream in(md);
  std::ostringstream html;
  std::string line;
  std::vector<std::string> table;
  bool list = false;
  std::string paragraph;
  const auto flush = [&] {
    if (!paragraph.empty()) html << "<p>" << Inline(paragraph) << "</p>\n";
    paragraph.clear();
    if (list) html << "</ul>\n";
    list = false;
    if (!table.empty()) {
      html << "<table>\n";
      for (std::size_t r = 0; r < table.size(); ++r) {
        if (r == 1) continue;  // the |---| separator
        html << "<tr>";
        for (const std::string& c : Cells(table[r])) html << (r == 0 ? "<th>" : "<td>") << Inline(c) << (r == 0 ? "</th>" : "</td>");
        html << "</tr>\n";
      }
      html << "</table>\n";
      table.clear();
    }
  };
  while (std::getline(in, line)) {
    if (line.empty()) {
      flush();
    } else if (line[0] == '#') {
      flush();
      const std::size_t level = line.find_first_not_of('#');
      html << "<h" << level << ">" << Inline(line.substr(level + 1)) << "</h" << level << ">\n";
    } else if (line[0] == '|') {
      if (!paragraph.empty() || list) flush();
      table.push_back(line);
    } else if (line.rfind("- ", 0) == 0) {
      if (!paragraph.empty() || !table.empty()) flush();
      if (!list) html << "<ul>\n";
      list = true;
      html << "<li>" << Inline(line.substr(2)) << "</li>\n";
    } else {
      if (!table.empty()) flush();
      paragraph += (paragraph.empty() ? "" : " ") + line;
    }
  }
  flush();
  return html.str();
}

}  // namespace

std::string Escape(const std::string& s) { return EscapeHtml(s); }

std::string PageStart(const std::string& title) {
  std::ostringstream html;
  html << "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>" << Escape(title)
       << "</title>\n<style>\n"
       << "body{font-family:sans-serif;max-width:1300px;margin:1em auto;padding:0 1em;color:#222;line-height:1.4}\n"
       << "table{border-collapse:collapse;margin:0.6em 0;font-size:0.85em}\n"
       << "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}\nth{background:#eee}\n"
       << "td:first-child,th:first-child{text-align:left}\ncode{background:#f3f3f3;padding:0 3px}\n"
       << "td.text{text-align:left}\n.note{background:#fff6d5;border:1px solid #e6c200;padding:4px 8px}\n"
       << "figure{margin:1.5em 0}\nfigure img{max-width:100%;border:1px solid #ddd}\n"
       << "figcaption{font-size:0.9em;color:#444}\n</style>\n</head>\n<body>\n";
  return html.str();
}

std::string PageEnd() { return "</body>\n</html>\n"; }

std::string FiguresHtml(const fs::path& figures_dir, const std::string& svg_prefix, int* count) {
  const fs::path index = figures_dir / "index.json";
  if (!fs::exists(index)) return "";
  std::ostringstream html;
  const nlohmann::json j = nlohmann::json::parse(ReadBinary(index));
  for (const auto& f : j.at("figures")) {
    const fs::path png = figures_dir / f.at("png").get<std::string>();
    html << "<figure id=\"" << Escape(f.at("name").get<std::string>()) << "\"><img alt=\""
         << Escape(f.at("title").get<std::string>()) << "\" src=\"data:image/png;base64," << Base64(ReadBinary(png))
         << "\"><figcaption>" << Escape(f.at("title").get<std::string>());
    if (!svg_prefix.empty()) {
      html << " (<code>" << Escape(svg_prefix + f.at("svg").get<std::string>()) << "</code> beside it)";
    }
    html << "</figcaption></figure>\n";
    ++*count;
  }
  return html.str();
}

void WritePage(const std::string& out, const std::string& html, int figures) {
  std::ofstream f(out, std::ios::binary);
  if (!f) throw client::InputError("--out " + out + ": cannot write");
  f << html;
  f.close();
  if (!f) throw client::InputError("--out " + out + ": cannot write");
  std::printf("Wrote %s (%d figures, %zu bytes)\n", out.c_str(), figures, html.size());
}

void RunOffline(const std::string& results, const std::string& out) {
  const fs::path dir(results);
  const fs::path results_md = dir / "RESULTS.md";
  if (!fs::exists(results_md)) {
    throw client::InputError("--results " + results + ": no RESULTS.md there (write it with skill-paper --out DIR)");
  }
  std::string html = PageStart("skill server: the paper's results reproduced");
  html += MarkdownToHtml(ReadBinary(results_md));
  int figures = 0;
  html += "<h2>Figures</h2>\n";
  html += FiguresHtml(dir / "figures", "figures/", &figures);
  if (figures == 0) {
    html += "<p>No figures: they are drawn by <code>python3 -m skill_server.figures</code> with Debian's "
            "python3-matplotlib, which skill-paper runs when it is installed.</p>\n";
  }
  html += PageEnd();
  WritePage(out, html, figures);
}

}  // namespace report

void AddReportCommand(CLI::App& app) {
  struct Options {
    std::string results;
    std::string out;
  };
  auto o = std::make_shared<Options>();
  CLI::App* r = app.add_subcommand("report", "Write one self-contained HTML page: of skill-paper's results (offline: "
                                             "--results DIR), or of a skill, task or execution stored on the server "
                                             "(online: --skill, --task, --plan)");
  // Required unless an online form is given (online_report.cc checks which).
  r->add_option("--results", o->results, "skill-paper's output directory (RESULTS.md, figures/)");
  r->add_option("--out", o->out, "the HTML file to write")->required();
  r->callback([o] {
    if (o->results.empty()) throw CLI::RequiredError("--results (offline) or --skill, --task or --plan (online)");
    report::RunOffline(o->results, o->out);
  });
}

}  // namespace skill::skillctl
