# The contract only: one generated-code library per package, linked by server, clients and tests (the
# conversions to and from the domain's values are in codec/).
add_library(skill_proto STATIC skill/v1/skill.proto)
add_library(skill::proto ALIAS skill_proto)
target_link_libraries(skill_proto PUBLIC protobuf::libprotobuf)
target_include_directories(skill_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET skill_proto LANGUAGE cpp
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})


# The gRPC service (skill.v1.SkillService) and the vendored grpc.health.v1, with their stubs.
add_library(skill_service_proto STATIC skill/v1/service.proto grpc/health/v1/health.proto)
add_library(skill::service_proto ALIAS skill_service_proto)
target_link_libraries(skill_service_proto PUBLIC skill::proto gRPC::grpc++)
target_include_directories(skill_service_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET skill_service_proto LANGUAGE cpp
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET skill_service_proto LANGUAGE grpc
                  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
                  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})


# scara.v1: the SCARA controller's API (robot-agent -> scara-sim or a bridge to the real arm), with stubs.
add_library(scara_proto STATIC scara/v1/controller.proto)
add_library(skill::scara_proto ALIAS scara_proto)
target_link_libraries(scara_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
target_include_directories(scara_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET scara_proto LANGUAGE cpp
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET scara_proto LANGUAGE grpc
                  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
                  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})


# scara.sim.v1: the simulator's own service (Scenario: load a scene, the world's truth, faults), with stubs;
# scara-sim, skill-demo and the sim tests. Not part of the controller API a real arm implements.
add_library(scara_sim_proto STATIC scara/sim/v1/scenario.proto)
add_library(skill::scara_sim_proto ALIAS scara_sim_proto)
target_link_libraries(scara_sim_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
target_include_directories(scara_sim_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET scara_sim_proto LANGUAGE cpp
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET scara_sim_proto LANGUAGE grpc
                  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
                  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
