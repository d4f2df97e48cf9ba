# Reading demonstration files (CSV, human-assembly) and the client-wide InputError: on core only, so that
# robot-agent (through client_rpc) links no vision.
add_library(skill_client_io STATIC trajectory_io.cc)
add_library(skill::client_io ALIAS skill_client_io)
target_include_directories(skill_client_io PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_client_io PUBLIC skill::core PRIVATE skill::options)

# Calibration files (OpenCV FileStorage YAML, read with yaml-cpp) and images: skillctl's, on vision.
add_library(skill_client_image_io STATIC calibration_io.cc opencv_yaml.cc image_io.cc)
add_library(skill::client_image_io ALIAS skill_client_image_io)
target_include_directories(skill_client_image_io PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_client_image_io PUBLIC skill::client_io skill::vision yaml-cpp PRIVATE skill::media
                      skill::options)

# The online client: channel, bearer token, deadlines, cancellation and status names (skillctl, the robot agent).
add_library(skill_client_rpc STATIC skill_client.cc)
add_library(skill::client_rpc ALIAS skill_client_rpc)
target_include_directories(skill_client_rpc PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_client_rpc PUBLIC skill::service_proto skill::client_io PRIVATE skill::plan_codec
                      skill::options)

# The data of the paper's figures (JSON for client/python/skill_server/figures.py) and the way to draw them: one
# place for skill-paper and `skillctl report`.
add_library(skill_figure_data STATIC figure_data.cc)
add_library(skill::figure_data ALIAS skill_figure_data)
target_include_directories(skill_figure_data PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_figure_data PUBLIC skill::learning skill::vision nlohmann_json::nlohmann_json PRIVATE skill::media
                      skill::client_process skill::options)
target_compile_definitions(skill_figure_data PRIVATE SKILL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# skillctl is two programs (issue 18, start-up): skillctl, what users run, holds the offline trajectory commands
# (segment, split, learn, rollout, task) and links neither gRPC nor OpenCV; every other command line it hands to
# skillctl-full (the whole CLI) by exec, with the same arguments (client/skillctl/front). skillctl-full lives beside
# it in the build tree and in LIBEXECDIR when installed. tests/deps checks both link lines.
set(skillctl_offline_sources skillctl/trajectory.cc skillctl/generate.cc skillctl/text_files.cc skillctl/exit.cc)
add_library(skillctl_offline STATIC ${skillctl_offline_sources})
target_include_directories(skillctl_offline PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skillctl_offline PUBLIC CLI11::CLI11 Eigen3::Eigen PRIVATE skill::client_io skill::learning
                      skill::arm_check skill::proto_codec nlohmann_json::nlohmann_json skill::options)

file(GLOB skillctl_full_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/skillctl/*.cc)
list(TRANSFORM skillctl_offline_sources PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
list(REMOVE_ITEM skillctl_full_sources ${skillctl_offline_sources})
add_executable(skillctl-full ${skillctl_full_sources})
# skill::sim is the simulator without physics (simulate demos|scenes); skillctl links no MuJoCo (tests/deps).
target_link_libraries(skillctl-full PRIVATE skillctl_offline skill::client_io skill::client_image_io skill::learning
                      skill::vision skill::arm_check skill::sim skill::proto_codec skill::plan_codec
                      skill::task_codec skill::client_rpc skill::service_proto skill::media
                      skill::cli CLI11::CLI11 nlohmann_json::nlohmann_json skill::figure_data skill::options)

# skillctl --help is skillctl-full's root help, captured at build time (front/root_help.cmake).
set(skillctl_root_help ${CMAKE_CURRENT_BINARY_DIR}/skillctl_front/client/skillctl/front/root_help.inc)
add_custom_command(OUTPUT ${skillctl_root_help}
  COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:skillctl-full> -DOUT=${skillctl_root_help}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/skillctl/front/root_help.cmake
  DEPENDS skillctl-full ${CMAKE_CURRENT_SOURCE_DIR}/skillctl/front/root_help.cmake
  COMMENT "skillctl-full --help for skillctl's root help"
  VERBATIM)
file(RELATIVE_PATH skillctl_full_relative ${CMAKE_INSTALL_FULL_BINDIR} ${CMAKE_INSTALL_FULL_LIBEXECDIR}/skillctl-full)
add_executable(skillctl skillctl/front/main.cc skillctl/front/handover.cc skillctl/front/camera_frame.cc
               ${skillctl_root_help})
target_include_directories(skillctl PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/skillctl_front)
target_compile_definitions(skillctl PRIVATE SKILLCTL_FULL_RELATIVE_PATH="${skillctl_full_relative}")
target_link_libraries(skillctl PRIVATE skillctl_offline skill::cli CLI11::CLI11 skill::options)

# The cell controller's client (issue 5).
add_subdirectory(robot_agent)

# The README's main job (deploy/demo.sh).
add_library(skill_client_process STATIC process.cc)
add_library(skill::client_process ALIAS skill_client_process)
target_include_directories(skill_client_process PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_client_process PRIVATE skill::options)

# The paper's published tables and ours beside them (skill-demo and skill-paper).
add_library(skill_paper_tables STATIC paper_tables.cc)
add_library(skill::paper_tables ALIAS skill_paper_tables)
target_include_directories(skill_paper_tables PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_paper_tables PUBLIC skill::learning nlohmann_json::nlohmann_json PRIVATE skill::options)

add_executable(skill-demo demo/main.cc demo/judge.cc)
target_link_libraries(skill-demo PRIVATE skill::learning skill::vision skill::proto_codec skill::service_proto skill::scara_proto skill::scara_sim_proto
                      skill::client_process skill::cli skill::paper_tables CLI11::CLI11 nlohmann_json::nlohmann_json skill::options)

# The Python client's generated stubs.
add_subdirectory(python)
