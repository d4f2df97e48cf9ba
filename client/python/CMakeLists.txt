# The Python client as the package `skill_server`, assembled in ${CMAKE_BINARY_DIR}/python/skill_server: its
# sources (client/python/skill_server/*.py), a _version.py, and the stubs of skill.v1 and grpc.health.v1 generated
# into skill_server/_generated (the package puts that folder on sys.path: the stubs import each other by their
# proto paths). ${CMAKE_BINARY_DIR}/python also gets skill_client.py, the old module name, as an alias.
#   PYTHONPATH=build/release/python /usr/bin/python3 -c "import skill_server"
# The client runs on Debian's python3-grpcio and python3-protobuf, which are installed for /usr/bin/python3 (not for
# any other interpreter on PATH).
set(SKILL_PYTHON /usr/bin/python3 CACHE FILEPATH "Python interpreter with python3-grpcio and python3-protobuf")
set(SKILL_PYTHON_INSTALL_DIR lib/python3/dist-packages CACHE STRING
    "where the skill_server package is installed, relative to the prefix (Debian's python3 reads /usr/lib/python3/dist-packages)")
find_program(SKILL_GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(NOT SKILL_GRPC_PYTHON_PLUGIN)
  message(STATUS "grpc_python_plugin not found (protobuf-compiler-grpc): no Python stubs, no Python client test")
  return()
endif()

set(proto_dir ${PROJECT_SOURCE_DIR}/proto)
set(package_dir ${CMAKE_BINARY_DIR}/python/skill_server)
set(out_dir ${package_dir}/_generated)
set(skill_protos ${proto_dir}/skill/v1/skill.proto ${proto_dir}/skill/v1/service.proto)
set(health_proto ${proto_dir}/grpc/health/v1/health.proto)
set(python_stubs
    ${out_dir}/skill/v1/skill_pb2.py ${out_dir}/skill/v1/skill_pb2_grpc.py ${out_dir}/skill/v1/service_pb2.py
    ${out_dir}/skill/v1/service_pb2_grpc.py
    ${out_dir}/health_pb2.py ${out_dir}/health_pb2_grpc.py)
# skill.v1 keeps its import paths (service_pb2 imports skill.v1.skill_pb2). grpc.health.v1 is generated from its own
# folder, as top-level modules: under grpc/health/v1 it would need to be a part of the installed `grpc` package,
# which is a regular package and so cannot be extended by a folder elsewhere on the path.
add_custom_command(
  OUTPUT ${python_stubs}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${out_dir}
  COMMAND protobuf::protoc -I ${proto_dir} --python_out=${out_dir} --grpc_python_out=${out_dir}
          --plugin=protoc-gen-grpc_python=${SKILL_GRPC_PYTHON_PLUGIN} ${skill_protos}
  COMMAND protobuf::protoc -I ${proto_dir}/grpc/health/v1 --python_out=${out_dir} --grpc_python_out=${out_dir}
          --plugin=protoc-gen-grpc_python=${SKILL_GRPC_PYTHON_PLUGIN} ${health_proto}
  DEPENDS ${skill_protos} ${health_proto}
  COMMENT "Generating the Python stubs of skill.v1 and grpc.health.v1 in ${out_dir}"
  VERBATIM)

# The package's own modules, copied at build time (a new module is picked up at the next configure).
file(GLOB package_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/skill_server/*.py)
set(package_copies)
foreach(source ${package_sources})
  get_filename_component(name ${source} NAME)
  add_custom_command(OUTPUT ${package_dir}/${name}
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${source} ${package_dir}/${name}
    DEPENDS ${source} VERBATIM)
  list(APPEND package_copies ${package_dir}/${name})
endforeach()
file(WRITE ${package_dir}/_version.py "__version__ = \"${PROJECT_VERSION}\"\n")
file(WRITE ${CMAKE_BINARY_DIR}/python/skill_client.py
     "\"\"\"The old name of skill_server.client (kept for scripts that import skill_client).\"\"\"\n"
     "import sys\n\nimport skill_server.client\n\nsys.modules[__name__] = skill_server.client\n")
add_custom_target(python_stubs ALL DEPENDS ${python_stubs} ${package_copies})

install(DIRECTORY ${package_dir} DESTINATION ${SKILL_PYTHON_INSTALL_DIR} COMPONENT runtime
        FILES_MATCHING PATTERN "*.py" PATTERN "__pycache__" EXCLUDE)
