# learning: the paper's sections 2.1-2.4 and the planner (preprocessing, segmentation, DTW, GMM/GMR, DMPs, the
# skill learner, evaluation). Pure algorithms on Eigen values, on core only: no OpenCV, gRPC, SQLite, logging or
# file I/O (tests/deps checks the link line).
file(GLOB learning_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(skill_learning STATIC ${learning_sources})
add_library(skill::learning ALIAS skill_learning)
target_include_directories(skill_learning PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_learning PUBLIC skill::core PRIVATE skill::options)
