# Conversions between the domain's values (learning, vision) and the contract's messages (proto/). proto/ holds
# the contract only.

# Skills, demonstrations, calibrations <-> skill.v1.
add_library(skill_proto_codec STATIC skill_codec.cc)
add_library(skill::proto_codec ALIAS skill_proto_codec)
target_include_directories(skill_proto_codec PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_proto_codec PUBLIC skill::proto skill::learning PRIVATE skill::options)

# Tasks (goal configurations): observation patches travel as PNG.
add_library(skill_task_codec STATIC task_codec.cc)
add_library(skill::task_codec ALIAS skill_task_codec)
target_include_directories(skill_task_codec PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_task_codec PUBLIC skill::proto skill::vision PRIVATE skill::media skill::options)

# The trajectory stream's column chunks and a plan's stored one-message-per-point form (the stream's readers).
add_library(skill_plan_codec STATIC plan_codec.cc)
add_library(skill::plan_codec ALIAS skill_plan_codec)
target_include_directories(skill_plan_codec PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_plan_codec PUBLIC skill::service_proto skill::core PRIVATE skill::options)
