# Captures `PROGRAM --help` (skillctl-full's root help) into OUT as the C++ string constant kRootHelp, for the light
# skillctl's `skillctl --help` (client/skillctl/front/main.cc). Usage: cmake -DPROGRAM=... -DOUT=... -P root_help.cmake
# The asan preset's skillctl-full: a leak report at exit must not fail the build (the tests run LeakSanitizer).
set(ENV{ASAN_OPTIONS} "$ENV{ASAN_OPTIONS}:detect_leaks=0")
execute_process(COMMAND ${PROGRAM} --help OUTPUT_VARIABLE text RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "${PROGRAM} --help exited ${rc}")
endif()
string(FIND "${text}" ")skillctl_help\"" clash)
if(NOT clash EQUAL -1)
  message(FATAL_ERROR "${PROGRAM} --help contains the raw string's delimiter")
endif()
set(body "// Made by client/skillctl/front/root_help.cmake from `skillctl-full --help`; do not edit.\n")
string(APPEND body "constexpr char kRootHelp[] = R\"skillctl_help(${text})skillctl_help\";\n")
# Rewritten only when changed, so that a rebuild of skillctl-full with the same help relinks nothing more.
if(EXISTS ${OUT})
  file(READ ${OUT} old)
  if(old STREQUAL body)
    return()
  endif()
endif()
file(WRITE ${OUT} "${body}")
