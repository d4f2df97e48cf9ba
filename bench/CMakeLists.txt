# Google Benchmark programs (performance figures come from here, never from timed unit tests) and the
# report that reproduces the paper's accuracy figures on the simulator.
add_executable(bench_learning bench_learning.cc)
target_link_libraries(bench_learning PRIVATE skill::learning skill::sim benchmark::benchmark skill::options)

add_executable(skill-report skill_report.cc)
target_link_libraries(skill-report PRIVATE skill::learning skill::sim CLI11::CLI11 skill::options)
