#include "client/skillctl/front/handover.h"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>

#ifndef SKILLCTL_FULL_RELATIVE_PATH
#error "SKILLCTL_FULL_RELATIVE_PATH is set by client/CMakeLists.txt"
#endif

namespace skill::skillctl::front {

std::vector<std::string> FullProgramCandidates() {
  std::error_code ec;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return {};
  const std::filesystem::path dir = self.parent_path();
  return {(dir / "skillctl-full").string(), (dir / SKILLCTL_FULL_RELATIVE_PATH).lexically_normal().string()};
}

void HandOver(char** argv) {
  std::fflush(stdout);  // nothing is printed before a hand-over; flushed all the same, so nothing is lost
  std::string tried;
  for (const std::string& path : FullProgramCandidates()) {
    ::execv(path.c_str(), argv);
    tried += "\n  " + path + ": " + std::strerror(errno);
  }
  std::fprintf(stderr,
               "skillctl: error: this command needs skillctl-full (online and image commands), which cannot be run "
               "(reinstall the package); tried:%s\n",
               tried.empty() ? " (/proc/self/exe cannot be read)" : tried.c_str());
  std::exit(1);
}

}  // namespace skill::skillctl::front
