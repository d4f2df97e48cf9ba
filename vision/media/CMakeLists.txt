# Image and video files: a loader linked by whoever reads or writes them, and the module it opens on first use,
# the only target linked with OpenCV's imgcodecs and videoio (see media.h: they cost every program that links
# them ~0.3 s and ~80 MB at start-up).
add_library(skill_media_module MODULE module.cc)
set_target_properties(skill_media_module PROPERTIES OUTPUT_NAME skill-media PREFIX lib CXX_VISIBILITY_PRESET hidden)
target_include_directories(skill_media_module PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_media_module PRIVATE opencv_core opencv_imgcodecs opencv_videoio skill::options)

# Installed as LIBDIR/skill-server/libskill-media.so; programs in BINDIR find it by this relative path.
set(SKILL_MEDIA_INSTALL_DIR ${CMAKE_INSTALL_LIBDIR}/skill-server CACHE INTERNAL "")
file(RELATIVE_PATH media_relative ${CMAKE_INSTALL_FULL_BINDIR} ${CMAKE_INSTALL_FULL_LIBDIR}/skill-server/libskill-media.so)

add_library(skill_media STATIC loader.cc)
add_library(skill::media ALIAS skill_media)
target_include_directories(skill_media PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(skill_media PRIVATE SKILL_MEDIA_RELATIVE_PATH="${media_relative}"
                           SKILL_MEDIA_BUILD_PATH="$<TARGET_FILE:skill_media_module>")
target_link_libraries(skill_media PUBLIC opencv_core PRIVATE ${CMAKE_DL_LIBS} skill::options)
# Whoever links the loader gets the module built.
add_dependencies(skill_media skill_media_module)

install(TARGETS skill_media_module LIBRARY DESTINATION ${SKILL_MEDIA_INSTALL_DIR} COMPONENT runtime)
