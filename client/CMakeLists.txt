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

file(GLOB skillctl_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/skillctl/*.cc)
add_executable(skillctl ${skillctl_sources})
# skill::sim is the simulator without physics (simulate demos|scenes); skillctl links no MuJoCo (tests/deps).
target_link_libraries(skillctl PRIVATE skill::client_io skill::client_image_io skill::learning skill::vision
                      skill::arm_check skill::sim skill::proto_codec skill::plan_codec
                      skill::task_codec skill::client_rpc skill::service_proto skill::media
                      skill::cli CLI11::CLI11 nlohmann_json::nlohmann_json skill::figure_data skill::options)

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

add_executable(skill-demo demo/main.cc)
target_link_libraries(skill-demo PRIVATE skill::learning skill::vision skill::proto_codec skill::service_proto skill::scara_proto skill::scara_sim_proto
                      skill::client_process skill::cli skill::paper_tables CLI11::CLI11 nlohmann_json::nlohmann_json skill::options)

# The Python client's generated stubs.
add_subdirectory(python)
