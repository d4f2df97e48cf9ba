#include "cli/conventions.h"

#include <algorithm>
#include <cstdio>

#ifndef SKILL_VERSION
#error "SKILL_VERSION is set by cli/CMakeLists.txt"
#endif

namespace skill::cli {
namespace {

// Optimal string alignment distance (Levenshtein with adjacent transpositions).
std::size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<std::vector<std::size_t>> d(a.size() + 1, std::vector<std::size_t>(b.size() + 1));
  for (std::size_t i = 0; i <= a.size(); ++i) d[i][0] = i;
  for (std::size_t j = 0; j <= b.size(); ++j) d[0][j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t cost = a[i - 1] == b[j - 1] ? 0 : 1;
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
    }
  }
  return d[a.size()][b.size()];
}

// The subcommand being parsed when the error came: the deepest parsed one.
CLI::App* Deepest(CLI::App& app) {
  CLI::App* at = &app;
  for (;;) {
    const std::vector<CLI::App*> parsed = at->get_subcommands();
    if (parsed.empty()) return at;
    at = parsed.back();
  }
}

std::string CommandPath(const CLI::App* app) {
  std::string path;
  for (const CLI::App* a = app; a != nullptr; a = a->get_parent()) {
    if (a->get_name().empty()) continue;
    path = path.empty() ? a->get_name() : a->get_name() + " " + path;
  }
  return path;
}

std::vector<std::string> SubcommandNames(CLI::App* app) {
  std::vector<std::string> names;
  for (const CLI::App* s : app->get_subcommands([](CLI::App*) { return true; })) {
    if (!s->get_name().empty()) names.push_back(s->get_name());
  }
  return names;
}

// The option names valid at `app`: its own and, since subcommands fall through, its parents'.
std::vector<std::string> OptionNames(CLI::App* app) {
  std::vector<std::string> names;
  for (CLI::App* a = app; a != nullptr; a = a->get_parent()) {
    for (const CLI::Option* o : a->get_options()) {
      for (const std::string& l : o->get_lnames()) names.push_back("--" + l);
      for (const std::string& s : o->get_snames()) names.push_back("-" + s);
    }
  }
  return names;
}

std::string Quoted(const std::vector<std::string>& words) {
  std::string s;
  for (std::size_t i = 0; i < words.size(); ++i) {
    if (i > 0) s += i + 1 == words.size() ? " or " : ", ";
    s += "'" + words[i] + "'";
  }
  return s;
}

int UsageError(const std::string& program, const CLI::App* at, const std::string& message,
               const std::vector<std::string>& suggestions) {
  std::fprintf(stderr, "%s: error: %s\n", program.c_str(), message.c_str());
  if (!suggestions.empty()) std::fprintf(stderr, "%s: did you mean %s?\n", program.c_str(), Quoted(suggestions).c_str());
  std::fprintf(stderr, "Run '%s --help' for usage.\n", CommandPath(at).c_str());
  return kExitUsage;
}

}  // namespace

const char* Version() { return SKILL_VERSION; }

void Prepare(CLI::App& app, const std::string& program) {
  app.name(program);
  app.set_version_flag("--version", program + " " + SKILL_VERSION, "print the version and exit");
  app.fallthrough();
}

std::vector<std::string> Closest(const std::string& word, const std::vector<std::string>& candidates) {
  // Distances between the names without their dashes: "--up" is no suggestion for "--out".
  const auto bare = [](const std::string& s) { return s.substr(std::min(s.find_first_not_of('-'), s.size())); };
  const std::size_t limit = std::max<std::size_t>(1, bare(word).size() / 3);
  std::vector<std::pair<std::size_t, std::string>> scored;
  for (const std::string& c : candidates) {
    std::size_t d = EditDistance(bare(word), bare(c));
    // "--cal" for "--calibration": a prefix is as good as a near miss.
    if (word.size() >= 3 && c.compare(0, word.size(), word) == 0) d = std::min<std::size_t>(d, 1);
    if (d <= limit && d < c.size()) scored.emplace_back(d, c);
  }
  std::sort(scored.begin(), scored.end());
  scored.erase(std::unique(scored.begin(), scored.end()), scored.end());
  std::vector<std::string> best;
  for (const auto& [d, c] : scored) {
    if (d != scored.front().first || best.size() == 3) break;
    best.push_back(c);
  }
  return best;
}

std::optional<int> Parse(CLI::App& app, int argc, char** argv) {
  const std::string program = app.get_name().empty() ? std::string(argv[0]) : app.get_name();
  try {
    app.parse(argc, argv);
    return std::nullopt;
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::Success& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    CLI::App* at = Deepest(app);
    const std::vector<std::string> remaining = app.remaining(true);
    const std::string name = e.get_name();
    const std::string where = CommandPath(at);
    if (!remaining.empty()) {
      const std::string& word = remaining.front();
      if (word.size() > 1 && word[0] == '-') {
        const std::string flag = word.substr(0, word.find('='));
        return UsageError(program, at, "unknown option '" + flag + "' for '" + where + "'", Closest(flag, OptionNames(at)));
      }
      const std::vector<std::string> commands = SubcommandNames(at);
      if (!commands.empty() && (name == "RequiredError" || name == "ExtrasError")) {
        std::vector<std::string> close = Closest(word, commands);
        return UsageError(program, at,
                          "unknown command '" + word + "' for '" + where + "' (commands: " + Quoted(commands) + ")",
                          close);
      }
      if (name == "ExtrasError") return UsageError(program, at, "unexpected argument '" + word + "' for '" + where + "'", {});
    }
    if (name == "RequiredError" && at->get_require_subcommand_min() > 0 && at->get_subcommands().empty() &&
        std::string(e.what()).find("subcommand") != std::string::npos) {
      return UsageError(program, at, "'" + where + "' needs a command: " + Quoted(SubcommandNames(at)), {});
    }
    return UsageError(program, at, e.what(), {});
  }
}

}  // namespace skill::cli
