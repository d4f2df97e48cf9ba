// How skillctl's mains (main.cc, front/main.cc) end: one message and an exit status for every way a command fails.
#include <cstdio>
#include <exception>

#include "client/skillctl/commands.h"

namespace skill::skillctl {

int RunReportingErrors(const std::function<int()>& body) {
  try {
    return body();
  } catch (const ExitStatus& e) {
    std::fflush(stdout);
    return e.code;
  } catch (const std::exception& e) {  // client::InputError, learning::LearningError and the rest
    std::fprintf(stderr, "skillctl: error: %s\n", e.what());
    return 1;
  }
}

}  // namespace skill::skillctl
