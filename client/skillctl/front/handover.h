// The light skillctl's hand-over to skillctl-full (git-style): the same arguments, the same process (exec), so the
// user sees skillctl-full's output, messages and exit status as if it had been run directly.
#pragma once

#include <string>
#include <vector>

namespace skill::skillctl::front {

/// Where skillctl-full is looked for, in order: beside this program (the build tree: client/skillctl and
/// client/skillctl-full), then BINDIR/../LIBEXECDIR/skillctl-full (the installed layout, /usr/libexec).
std::vector<std::string> FullProgramCandidates();

/// Replaces this process by skillctl-full with `argv` (argv[0] kept, so usage lines still say skillctl). Returns
/// only if no candidate could be executed: then prints "skillctl: error: ..." naming the paths tried and exits 1.
[[noreturn]] void HandOver(char** argv);

}  // namespace skill::skillctl::front
