# scara-sim: the simulated SCARA cell behind scara.v1 (kinematic or MuJoCo physics world).
add_executable(scara-sim main.cc service.cc scenario_service.cc)
target_include_directories(scara-sim PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(scara-sim PRIVATE skill::sim skill::sim_physics skill::scara_proto skill::scara_sim_proto gRPC::grpc++ spdlog::spdlog skill::cli skill::cli_logging CLI11::CLI11
                      opencv_imgcodecs skill::options)
