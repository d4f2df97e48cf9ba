# core: what every part shares: the error type and its macros, angles, trajectory values, the allocator tuning
# of the main()s. Eigen only: no OpenCV, gRPC, SQLite, logging or file I/O.
add_library(skill_core STATIC error.cc trajectory.cc)
add_library(skill::core ALIAS skill_core)
target_include_directories(skill_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_core PUBLIC Eigen3::Eigen PRIVATE skill::options)
