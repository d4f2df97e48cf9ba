# The learning core: pure algorithms on Eigen values and OpenCV images (camera model, calibration, VSL). No gRPC,
# SQLite, logging or file I/O here.
file(GLOB learning_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(skill_learning STATIC ${learning_sources})
add_library(skill::learning ALIAS skill_learning)
target_include_directories(skill_learning PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_learning PUBLIC Eigen3::Eigen opencv_core opencv_calib3d opencv_imgproc opencv_features2d
                      opencv_flann opencv_video PRIVATE skill::media skill::options)
