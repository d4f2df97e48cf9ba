# The simulated cell: the human demonstrator and the top camera over the cell.
file(GLOB sim_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(skill_sim STATIC ${sim_sources})
add_library(skill::sim ALIAS skill_sim)
target_include_directories(skill_sim PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_sim PUBLIC skill::learning opencv_imgproc
                        PRIVATE mujoco::mujoco skill::options)

# scara-sim, the controller process (its sources are not part of the library).
add_subdirectory(scara_sim)
