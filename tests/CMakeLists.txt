include(GoogleTest)

# One test program per part of the architecture, mirroring the source tree; every *_test.cc in the folder belongs
# to it. IMAGE_FILES: the tests read and write images and videos with OpenCV directly (the programs go through
# skill::media); without it a program links only what it names. LABEL (unit, integration, e2e, soak; default
# unit) and TIMEOUT (seconds per test, default 120: several times a test's time on a loaded 2-core machine) go on
# every test the program holds:
#   ctest --preset release -L unit     # the in-process tests only, for a pre-commit run
function(skill_add_test_program name folder)
  cmake_parse_arguments(T "IMAGE_FILES" "LABEL;TIMEOUT" "" ${ARGN})
  if(NOT T_LABEL)
    set(T_LABEL unit)
  endif()
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 120)
  endif()
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*_test.cc)
  add_executable(${name} ${sources})
  target_link_libraries(${name} PRIVATE ${T_UNPARSED_ARGUMENTS} GTest::gtest GTest::gtest_main skill::options)
  if(T_IMAGE_FILES)
    target_link_libraries(${name} PRIVATE opencv_imgcodecs opencv_videoio)
  endif()
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE
    SKILL_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    SKILL_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${T_LABEL} TIMEOUT ${T_TIMEOUT})
endfunction()

skill_add_test_program(core_tests core skill::core)
# The learning tests draw demonstrations from the simulator without physics (no MuJoCo: tests/deps checks).
skill_add_test_program(learning_tests learning TIMEOUT 180 skill::learning skill::sim skill::proto_codec)
skill_add_test_program(vision_tests vision IMAGE_FILES skill::vision skill::sim)
skill_add_test_program(robot_tests robot skill::robot skill::arm_check skill::vision skill::sim)
skill_add_test_program(codec_tests codec skill::plan_codec skill::proto_codec skill::learning)
skill_add_test_program(planning_tests planning skill::planning skill::sim)
# A streaming client for the test that SIGKILLs one mid-motion (a process of its own: gRPC does not survive fork).
add_executable(scara-stream-probe tools/scara_stream_probe.cc)
target_link_libraries(scara-stream-probe PRIVATE skill::scara_proto skill::options)
skill_add_test_program(sim_tests sim IMAGE_FILES LABEL integration TIMEOUT 300 skill::sim skill::sim_physics skill::scara_proto skill::scara_sim_proto skill::client_process)
add_dependencies(sim_tests scara-sim scara-stream-probe)
skill_add_test_program(storage_tests storage TIMEOUT 180 skill::storage)
# The storage tests create their PostgreSQL schemas themselves (storage_test_util.h).
target_link_libraries(storage_tests PRIVATE PkgConfig::LIBPQ)

# The same storage and server tests on PostgreSQL (issue 20): one private cluster for the whole run (the fixture
# `postgres`: tests/tools/postgres_cluster.sh starts it on 127.0.0.1 and a free port and writes its connection
# string to a file; every test makes its own schema in it): the storage tests named <name>.postgres, the server
# tests in two shards (below).
set(SKILL_TEST_POSTGRES_DSN_FILE ${PROJECT_BINARY_DIR}/test-postgres.dsn)
add_test(NAME postgres_cluster_start
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/postgres_cluster.sh start ${SKILL_TEST_POSTGRES_DSN_FILE})
set_tests_properties(postgres_cluster_start PROPERTIES FIXTURES_SETUP postgres TIMEOUT 120 LABELS postgres)
add_test(NAME postgres_cluster_stop
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/postgres_cluster.sh stop ${SKILL_TEST_POSTGRES_DSN_FILE})
set_tests_properties(postgres_cluster_stop PROPERTIES FIXTURES_CLEANUP postgres TIMEOUT 60 LABELS postgres)
function(skill_discover_on_postgres target)
  gtest_discover_tests(${target} DISCOVERY_TIMEOUT 60 TEST_SUFFIX .postgres
    PROPERTIES FIXTURES_REQUIRED postgres LABELS postgres TIMEOUT 180
               ENVIRONMENT SKILL_TEST_POSTGRES_DSN_FILE=${SKILL_TEST_POSTGRES_DSN_FILE})
endfunction()
skill_discover_on_postgres(storage_tests)
skill_add_test_program(client_tests client IMAGE_FILES LABEL integration TIMEOUT 300 skill::client_io skill::client_image_io skill::learning
                       skill::sim skill::robot_agent_core)
add_dependencies(client_tests skillctl)
skill_add_test_program(server_tests server IMAGE_FILES LABEL integration TIMEOUT 300 skill::service_proto skill::learning skill::vision skill::sim
                       skill::proto_codec skill::plan_codec skill::task_codec skill::server_core skill::client_rpc)
add_dependencies(server_tests skill-server skillctl)
# The crash test reads the library file itself (PRAGMA integrity_check after each SIGKILL).
find_package(SQLite3 REQUIRED)
target_link_libraries(server_tests PRIVATE SQLite::SQLite3 PkgConfig::LIBPQ)  # libpq: the harness makes its schema
# On PostgreSQL the server tests run as two gtest shards, each one process: a suite's SetUpTestSuite (a server, a
# learned skill) then runs once per shard rather than once per test, which keeps the second engine's CI time small.
foreach(shard RANGE 1)
  add_test(NAME server_tests.postgres.shard${shard} COMMAND server_tests)
  set_tests_properties(server_tests.postgres.shard${shard} PROPERTIES FIXTURES_REQUIRED postgres LABELS postgres
    TIMEOUT 900 ENVIRONMENT
    "SKILL_TEST_POSTGRES_DSN_FILE=${SKILL_TEST_POSTGRES_DSN_FILE};GTEST_TOTAL_SHARDS=2;GTEST_SHARD_INDEX=${shard}")
endforeach()

# The whole product end to end through the main job's program (skill-demo and every process it starts).
skill_add_test_program(end_to_end_tests end_to_end LABEL e2e TIMEOUT 600 skill::client_process nlohmann_json::nlohmann_json)
add_dependencies(end_to_end_tests skill-demo skill-server skillctl scara-sim robot-agent)

# The Python client against the real server (client/python; needs the generated stubs, skill-server and skillctl).
if(TARGET python_stubs)
  add_test(NAME python_client_test COMMAND ${SKILL_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/server/python_client_test.py)
  set_tests_properties(python_client_test PROPERTIES TIMEOUT 60 LABELS integration ENVIRONMENT
    "SKILL_BINARY_DIR=${PROJECT_BINARY_DIR};PYTHONPATH=${PROJECT_BINARY_DIR}/python")
endif()

# skillctl report online (a stored skill, task and execution) against the real server, and the skill page in
# headless Chromium where it is installed (issue 17); its pages and screenshot stay in online-report/.
if(TARGET python_stubs)
  add_test(NAME online_report_test COMMAND ${SKILL_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/report/online_report_test.py
           ${PROJECT_BINARY_DIR}/online-report)
  set_tests_properties(online_report_test PROPERTIES TIMEOUT 120 ENVIRONMENT
    "SKILL_BINARY_DIR=${PROJECT_BINARY_DIR};PYTHONPATH=${PROJECT_BINARY_DIR}/python")
endif()

# The Debian package, built by cpack, unpacked into a scratch root and run from its unit's command line (label
# `package`; ~15 s, most of it cpack and learning a skill).
if(TARGET python_stubs)
  add_test(NAME package_test COMMAND ${SKILL_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/package_test.py)
  set_tests_properties(package_test PROPERTIES TIMEOUT 180 LABELS "e2e;package" RUN_SERIAL ON
    ENVIRONMENT "SKILL_BINARY_DIR=${PROJECT_BINARY_DIR}")
endif()

# The command-line conventions and the common mistakes' messages and exit statuses (issue 18).
add_test(NAME cli_conventions_test COMMAND ${SKILL_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/cli_test.py)
set_tests_properties(cli_conventions_test PROPERTIES TIMEOUT 120 LABELS integration ENVIRONMENT "SKILL_BINARY_DIR=${PROJECT_BINARY_DIR}")

# What an operator reads back (demo show, skill history, executions, calibrations), restore, the metrics endpoint
# (issue 18).
if(TARGET python_stubs)
  add_test(NAME operator_test COMMAND ${SKILL_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/operator_test.py)
  set_tests_properties(operator_test PROPERTIES TIMEOUT 120 LABELS integration ENVIRONMENT
    "SKILL_BINARY_DIR=${PROJECT_BINARY_DIR};PYTHONPATH=${PROJECT_BINARY_DIR}/python")
endif()

# The README's commands exactly as written, in order, in a scratch directory, the online ones against a real
# skill-server and scara-sim on free ports; the others listed with the reason they are not run there (issue 18,
# acceptance 1). About 60 s of CPU, most of it `simulate scenes` and learning goals from its video.
add_test(NAME readme_test COMMAND ${SKILL_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/readme_test.py)
set_tests_properties(readme_test PROPERTIES TIMEOUT 600 LABELS e2e ENVIRONMENT "SKILL_BINARY_DIR=${PROJECT_BINARY_DIR}")

# examples/ as written, with the build tree's programs on PATH (issue 18).
if(TARGET python_stubs)
  add_test(NAME examples_test COMMAND bash ${PROJECT_SOURCE_DIR}/examples/run-all.sh)
  set_tests_properties(examples_test PROPERTIES TIMEOUT 180 LABELS e2e ENVIRONMENT
    "PATH=${PROJECT_BINARY_DIR}/client:${PROJECT_BINARY_DIR}/server:${PROJECT_BINARY_DIR}/client/robot_agent:${PROJECT_BINARY_DIR}/sim/scara_sim:/usr/bin:/bin;PYTHONPATH=${PROJECT_BINARY_DIR}/python;SKILL_SERVER=;SKILL_TOKEN=")
endif()

# skill-paper --quick end to end (Tables 1-7, the figures' data, the figures where matplotlib is installed), then
# its HTML report in headless Chromium (skipped, saying why, where Chromium or the figures are absent).
if(SKILL_BUILD_BENCHMARKS)  # skill-paper is a bench/ program
  add_test(NAME skill_paper_quick COMMAND ${SKILL_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/report/skill_paper_test.py
           ${PROJECT_BINARY_DIR} ${PROJECT_BINARY_DIR}/paper-quick)
  set_tests_properties(skill_paper_quick PROPERTIES TIMEOUT 300 LABELS e2e FIXTURES_SETUP paper_quick)
  add_test(NAME report_browser_test COMMAND ${SKILL_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/report/report_browser_test.py
           ${PROJECT_BINARY_DIR}/paper-quick)
  set_tests_properties(report_browser_test PROPERTIES TIMEOUT 180 LABELS e2e FIXTURES_REQUIRED paper_quick SKIP_RETURN_CODE 77)
endif()

# The dependency rule (README, "Architecture"): every library's and program's link closure, the programs' NEEDED
# entries and the static libraries' undefined symbols against what the design forbids (tests/deps).
include(${CMAKE_CURRENT_SOURCE_DIR}/deps/link_closure.cmake)
set(skill_checked_targets skill_core skill_learning skill_robot skill_arm_check skill_planning skill_vision skill_sim
    skill_robot_agent_core robot-agent skillctl skill-server core_tests learning_tests)
skill_write_link_closures(${CMAKE_CURRENT_BINARY_DIR}/link_closures.txt ${skill_checked_targets})
add_test(NAME dependency_test COMMAND ${SKILL_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deps/dependency_test.py
         ${CMAKE_CURRENT_BINARY_DIR}/link_closures.txt
         robot-agent=$<TARGET_FILE:robot-agent> skillctl=$<TARGET_FILE:skillctl> skill-server=$<TARGET_FILE:skill-server>
         core_tests=$<TARGET_FILE:core_tests> learning_tests=$<TARGET_FILE:learning_tests>
         skill_core=$<TARGET_FILE:skill_core> skill_learning=$<TARGET_FILE:skill_learning>
         skill_robot=$<TARGET_FILE:skill_robot> skill_sim=$<TARGET_FILE:skill_sim>
         skill_planning=$<TARGET_FILE:skill_planning>)
set_tests_properties(dependency_test PROPERTIES TIMEOUT 60 LABELS unit)
# The server on the supported gRPC and protobuf API only: no gRPC internals, no run-time symbol look-ups, no
# hand-written wire format in server/ (tests/deps/supported_api_test.py).
add_test(NAME supported_api_test COMMAND ${SKILL_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deps/supported_api_test.py
         ${PROJECT_SOURCE_DIR})
set_tests_properties(supported_api_test PROPERTIES TIMEOUT 30 LABELS unit)
