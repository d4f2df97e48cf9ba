# robot-agent, the cell controller's client: capture, plan, check, stream, report.
# The pure core (plan -> checked joint stream, flow control, outcomes) is a library so that tests link it. On robot,
# learning (the plan's trajectory values), the online client and the plan codec: no OpenCV (tests/deps).
add_library(skill_robot_agent_core STATIC plan.cc execution.cc flow.cc)
add_library(skill::robot_agent_core ALIAS skill_robot_agent_core)
target_include_directories(skill_robot_agent_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_robot_agent_core PUBLIC skill::robot skill::learning skill::client_rpc skill::service_proto skill::plan_codec
                      PRIVATE skill::options)

# The agent's parts around the core: the controller's calls, the motion streamer, the rounds, the report, the run
# (main.cc is only the command line). A library, so that tests can drive a round against in-process services.
find_package(Threads REQUIRED)
add_library(skill_robot_agent STATIC controller_client.cc motion_streamer.cc report.cc round.cc agent.cc log.cc)
add_library(skill::robot_agent ALIAS skill_robot_agent)
target_include_directories(skill_robot_agent PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_robot_agent PUBLIC skill::robot_agent_core skill::client_rpc skill::scara_proto skill::cli_logging
                      spdlog::spdlog Threads::Threads PRIVATE nlohmann_json::nlohmann_json skill::options)

add_executable(robot-agent main.cc)
target_link_libraries(robot-agent PRIVATE skill::robot_agent skill::cli CLI11::CLI11 skill::options)
