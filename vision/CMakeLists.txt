# vision: the paper's section 2.5 on OpenCV: the camera model and its calibration, image decoding with limits,
# keyframes, visual skill learning (goals from video), goal matching, generalisation and drawing. On core and
# OpenCV; image and video files only through the media module (vision/media), never imgcodecs or videoio.
add_subdirectory(media)

file(GLOB vision_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(skill_vision STATIC ${vision_sources})
add_library(skill::vision ALIAS skill_vision)
# libjpeg directly for JPEG (image_codec.cc refuses the data libjpeg only warns about; imgcodecs hides them).
find_package(JPEG REQUIRED)
target_include_directories(skill_vision PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_vision PUBLIC skill::core opencv_core opencv_calib3d opencv_imgproc opencv_features2d
                      opencv_flann opencv_video PRIVATE skill::media skill::options JPEG::JPEG)
