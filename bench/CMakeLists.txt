# Google Benchmark programs (performance figures come from here, never from timed unit tests) and the
# report that reproduces the paper's accuracy figures on the simulator.
add_executable(bench_learning bench_learning.cc)
target_link_libraries(bench_learning PRIVATE skill::learning skill::arm_check skill::sim benchmark::benchmark skill::options)

add_executable(skill-report skill_report.cc)
target_link_libraries(skill-report PRIVATE skill::learning skill::sim CLI11::CLI11 skill::options)

add_executable(bench_vision bench_vision.cc)
target_link_libraries(bench_vision PRIVATE skill::learning skill::vision benchmark::benchmark skill::options)

add_executable(bench_goals bench_goals.cc)
target_link_libraries(bench_goals PRIVATE skill::learning skill::vision skill::sim benchmark::benchmark skill::options)

# The MuJoCo physics world's cost per 500 Hz control period.
add_executable(bench_physics bench_physics.cc)
target_link_libraries(bench_physics PRIVATE skill::learning skill::sim skill::sim_physics benchmark::benchmark skill::options)

add_executable(goal-report goal_report.cc)
target_link_libraries(goal-report PRIVATE skill::learning skill::vision skill::sim CLI11::CLI11 skill::options)

# The service under load: whole-task planning against the empty RPC, N concurrent channels (starts its own server).
add_executable(bench_server_load bench_server_load.cc)
target_link_libraries(bench_server_load PRIVATE skill::service_proto skill::learning skill::vision skill::sim skill::proto_codec skill::plan_codec
                      skill::task_codec CLI11::CLI11 skill::options PkgConfig::LIBPQ)  # libpq: a schema per run
target_include_directories(bench_server_load PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(bench_server_load PRIVATE SKILL_SERVER_BINARY="$<TARGET_FILE:skill-server>")
add_dependencies(bench_server_load skill-server)
if(SKILL_BUILD_TESTS)
  add_test(NAME bench_server_load_smoke COMMAND bench_server_load --clients 2 --seconds 1 --warmup 0.2 --rpc both)
  set_tests_properties(bench_server_load_smoke PROPERTIES TIMEOUT 60 LABELS integration)
endif()

# One store call on each engine (issue 20: round trips per read on PostgreSQL; SKILL_BENCH_POSTGRES_DSN_FILE).
add_executable(bench_storage bench_storage.cc)
target_link_libraries(bench_storage PRIVATE skill::storage benchmark::benchmark PkgConfig::LIBPQ skill::options)

# The paper's Tables 1-7 and Figures 5-11 in one command (runs skill-demo for the cell's six experiments).
add_executable(skill-paper skill_paper.cc)
target_link_libraries(skill-paper PRIVATE skill::learning skill::vision skill::sim skill::paper_tables skill::client_process
                      skill::figure_data skill::media CLI11::CLI11 nlohmann_json::nlohmann_json skill::options)
target_compile_definitions(skill-paper PRIVATE SKILL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(skill-paper skill-demo skill-server skillctl scara-sim robot-agent)

# The soak: 64 clients mixing every call for N minutes, RSS, open files, p50/p99 per window, a SIGKILL round.
add_executable(skill-soak soak.cc)
target_link_libraries(skill-soak PRIVATE skill::service_proto skill::learning skill::vision skill::sim skill::proto_codec opencv_imgcodecs opencv_videoio
                      skill::task_codec CLI11::CLI11 skill::options PkgConfig::LIBPQ)  # libpq: tests/server's harness
target_include_directories(skill-soak PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(skill-soak PRIVATE SKILL_BINARY_DIR="${PROJECT_BINARY_DIR}")
add_dependencies(skill-soak skill-server)
if(SKILL_BUILD_TESTS)
  # 15 s of CI: 32 clients, a SIGKILL and restart in the middle; nothing acknowledged may be lost.
  # --no-video: the video's set-up takes a minute; learning and imports stay in the mix.
  add_test(NAME skill_soak_smoke COMMAND skill-soak --clients 32 --seconds 12 --window 3 --kill-at 6 --no-video)
  set_tests_properties(skill_soak_smoke PROPERTIES TIMEOUT 120 LABELS soak)
endif()

# The model cache's figure (issue 16, acceptance 4): import, relearn and plan N rounds; the server's RSS stays flat.
add_executable(skill-churn churn.cc)
target_link_libraries(skill-churn PRIVATE skill::service_proto skill::learning skill::vision skill::sim skill::proto_codec
                      skill::task_codec opencv_imgcodecs CLI11::CLI11 skill::options PkgConfig::LIBPQ)
target_include_directories(skill-churn PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(skill-churn PRIVATE SKILL_BINARY_DIR="${PROJECT_BINARY_DIR}")
add_dependencies(skill-churn skill-server)
if(SKILL_BUILD_TESTS)
  # 50 rounds (a relearn every 25): the RSS after 20 warm-up rounds within 10%.
  add_test(NAME skill_churn_smoke COMMAND skill-churn --rounds 50 --warmup 20 --every 10 --relearn-every 25)
  set_tests_properties(skill_churn_smoke PROPERTIES TIMEOUT 120 LABELS soak)
endif()

# Multi-operation recordings split and segmented against the simulator's truth (issue 15, acceptance 3).
add_executable(recording-report recording_report.cc)
target_link_libraries(recording-report PRIVATE skill::learning skill::sim CLI11::CLI11 skill::options)
if(SKILL_BUILD_TESTS)
  # The acceptance run itself (200 recordings take well under a second) with a bar under today's figures
  # (30 Hz: 94.75%, 15 Hz: 77.5% with the surplus shallow dips merged; 93.4% and 75.4% before; 82.6% and 72.2% with
  # the rest band's edge; 33% and 64% before the windows lasted as long at any rate), so that a regression fails.
  # The runs are seeded, so the figures move only with the code.
  add_test(NAME recording_report_smoke COMMAND recording-report --count 200 --min-fraction 0.97)
  add_test(NAME recording_report_smoke_15hz COMMAND recording-report --count 200 --rate 15 --min-fraction 0.93)
  set_tests_properties(recording_report_smoke recording_report_smoke_15hz PROPERTIES TIMEOUT 60 LABELS integration)
endif()

# Issue 14: the agent's pre-motion checks of learned skills' plans over random scenes (kinematic, fast).
add_executable(arm-report arm_report.cc)
target_link_libraries(arm-report PRIVATE skill::robot_agent_core skill::arm_check skill::learning skill::vision skill::sim CLI11::CLI11 skill::options)
if(SKILL_BUILD_TESTS)
  add_test(NAME arm_report_smoke COMMAND arm-report --seeds 77 --scenes 3)
  set_tests_properties(arm_report_smoke PROPERTIES TIMEOUT 60 LABELS integration)
endif()

# Replicas under fire (issue 20, acceptance 3): R replicas on one PostgreSQL library, N clients spread over them,
# one replica SIGKILLed and restarted every few seconds; plans checked against a reference, uploads read back.
add_executable(skill-failover failover.cc)
target_link_libraries(skill-failover PRIVATE skill::service_proto skill::learning skill::vision skill::sim skill::proto_codec
                      skill::task_codec skill::client_rpc opencv_imgcodecs CLI11::CLI11 skill::options PkgConfig::LIBPQ)
target_include_directories(skill-failover PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(skill-failover PRIVATE SKILL_BINARY_DIR="${PROJECT_BINARY_DIR}")
add_dependencies(skill-failover skill-server)
if(SKILL_BUILD_TESTS)
  # ~20 s of CI on the test cluster (the `postgres` fixture of tests/CMakeLists.txt): 3 replicas, 4 clients, two kills.
  add_test(NAME skill_failover_smoke COMMAND skill-failover --dsn-file ${PROJECT_BINARY_DIR}/test-postgres.dsn
           --clients 4 --seconds 8 --every 3.5 --down 0.5)
  set_tests_properties(skill_failover_smoke PROPERTIES TIMEOUT 180 LABELS "soak;postgres" FIXTURES_REQUIRED postgres)
endif()
