# planning: a whole task's plan composed from its parts (paper 2.5 end to end): the task's goals (found in an
# image or given), its home points, the skill's rollouts, the tool yaw and the arm check. On learning, vision
# (the goal generaliser) and arm_check; no gRPC, SQLite or protobuf: the server converts, validates, calls and
# encodes (tests/deps checks the link line).
add_library(skill_planning STATIC task_planner.cc)
add_library(skill::planning ALIAS skill_planning)
target_include_directories(skill_planning PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_planning PUBLIC skill::learning skill::vision skill::arm_check PRIVATE skill::options)
