# robot: the arm (the SCARA's joints, limits, kinematics, joint-trajectory checks, time scaling). On core only:
# no learning, no OpenCV, no gRPC. Used by robot-agent and the simulator.
add_library(skill_robot STATIC scara.cc joint_timing.cc)
add_library(skill::robot ALIAS skill_robot)
target_include_directories(skill_robot PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_robot PUBLIC skill::core PRIVATE skill::options)

# The arm as part of the plan: a learned task's plan checked (and shaped) on the arm. The one target that joins
# the arm and the learned skills (robot + learning), so that robot itself stays on core.
add_library(skill_arm_check STATIC arm_check.cc arm_shaping.cc arm_homes.cc)
add_library(skill::arm_check ALIAS skill_arm_check)
target_include_directories(skill_arm_check PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_arm_check PUBLIC skill::robot skill::learning PRIVATE skill::options)
