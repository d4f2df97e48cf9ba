# skill-server: the gRPC service over the skill library.
add_library(skill_server_core STATIC config.cc model_cache.cc request_checks.cc roles.cc status.cc service.cc
            call_reactors.cc conversions.cc request_fields.cc demonstrations.cc skills.cc tasks.cc goals.cc plans.cc
            executions.cc administration.cc)
add_library(skill::server_core ALIAS skill_server_core)
target_include_directories(skill_server_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_server_core PUBLIC skill::service_proto skill::storage skill::learning skill::vision skill::arm_check skill::planning skill::proto_codec
                      skill::plan_codec skill::task_codec spdlog::spdlog yaml-cpp opencv_videoio PRIVATE skill::options)

add_executable(skill-server main.cc)
target_link_libraries(skill-server PRIVATE skill::server_core skill::media skill::cli skill::cli_logging gRPC::grpc++_reflection CLI11::CLI11 skill::options ${CMAKE_DL_LIBS})

# The metrics registry, its call interceptor and its HTTP endpoint (cpp-httplib), only in skill-server.
add_library(skill_server_metrics STATIC metrics.cc)
target_include_directories(skill_server_metrics PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_server_metrics PRIVATE gRPC::grpc++ skill::options)
target_link_libraries(skill-server PRIVATE skill_server_metrics)
find_package(PkgConfig REQUIRED)
pkg_check_modules(CPP_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
target_sources(skill-server PRIVATE host.cc metrics_endpoint.cc metrics_interceptor.cc restore.cc)
target_link_libraries(skill-server PRIVATE PkgConfig::CPP_HTTPLIB)
