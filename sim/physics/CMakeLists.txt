# The physics world of scara-sim's physics mode: the cell as a MuJoCo model driven by the controller's joint
# targets. The only target linked with MuJoCo.
add_library(skill_sim_physics STATIC physics_world.cc cell_model.cc)
add_library(skill::sim_physics ALIAS skill_sim_physics)
target_include_directories(skill_sim_physics PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_sim_physics PUBLIC skill::sim PRIVATE mujoco::mujoco skill::options)
