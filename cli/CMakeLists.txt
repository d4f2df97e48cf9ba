# The command-line conventions of every program (--version, global flags anywhere, usage errors exit 2 with a
# suggestion) and the logging flags of the long-running ones (--log-level, --log-format).
add_library(skill_cli STATIC conventions.cc)
add_library(skill::cli ALIAS skill_cli)
target_include_directories(skill_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(skill_cli PRIVATE SKILL_VERSION="${PROJECT_VERSION}")
target_link_libraries(skill_cli PUBLIC CLI11::CLI11 PRIVATE skill::options)

add_library(skill_cli_logging STATIC logging.cc)
add_library(skill::cli_logging ALIAS skill_cli_logging)
target_include_directories(skill_cli_logging PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_cli_logging PUBLIC CLI11::CLI11 spdlog::spdlog PRIVATE skill::options)
