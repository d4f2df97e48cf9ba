# Fuzz targets for every decoder of untrusted input that stands alone, in two builds:
#  - SKILL_FUZZ=ON (clang only; fuzz/run.sh): libFuzzer programs. Each compiles the sources it fuzzes with ASan,
#    UBSan and libFuzzer's coverage; system libraries (OpenCV, yaml-cpp, gRPC, libjpeg) are not instrumented.
#  - the normal build with tests (any compiler): each target's regression mode, fuzz_T_replay, the same
#    LLVMFuzzerTestOneInput linked against the project's libraries with fuzz/replay_main.cc. Its ctest entry
#    (label fuzz) replays the committed corpus (tests/data/fuzz/corpus/T: seeds from real files and what the
#    campaigns kept) and every input a campaign found (tests/data/fuzz/PREFIX_*), in a second or two.
set(skill_fuzz_data ${PROJECT_SOURCE_DIR}/tests/data/fuzz)
if(SKILL_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "SKILL_FUZZ needs clang (cmake -DCMAKE_CXX_COMPILER=clang++-14 -DSKILL_FUZZ=ON)")
  endif()
  find_package(JPEG REQUIRED)
  set(skill_fuzz_flags -fsanitize=fuzzer,address,undefined -fno-omit-frame-pointer -g -O1)
endif()

# skill_fuzz_target(NAME SOURCES <fuzzed sources> LIBS <their libraries> REPLAY_LIBS <the project libraries that
# hold those sources in the normal build>)
function(skill_fuzz_target name)
  cmake_parse_arguments(F "" "" "SOURCES;LIBS;REPLAY_LIBS" ${ARGN})
  if(SKILL_FUZZ)
    add_executable(${name} ${name}.cc ${F_SOURCES})
    target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
    target_compile_features(${name} PRIVATE cxx_std_20)
    target_compile_options(${name} PRIVATE ${skill_fuzz_flags})
    target_link_options(${name} PRIVATE ${skill_fuzz_flags})
    target_link_libraries(${name} PRIVATE ${F_LIBS})
  elseif(SKILL_BUILD_TESTS)
    add_executable(${name}_replay ${name}.cc replay_main.cc)
    target_include_directories(${name}_replay PRIVATE ${PROJECT_SOURCE_DIR})
    target_link_libraries(${name}_replay PRIVATE ${F_REPLAY_LIBS} skill::options)
    string(REGEX REPLACE "^fuzz_([^_]+).*$" "\\1" prefix ${name})
    add_test(NAME fuzz.${name}.replay
             COMMAND ${name}_replay ${skill_fuzz_data}/corpus/${name} --prefix ${prefix}_ ${skill_fuzz_data})
    # A replay takes a second or two; the timeout turns a reader that hangs (as OpenCV's YAML parser did on
    # tests/data/fuzz/calibration_opencv_parser_hang.yaml) into a failed test.
    set_tests_properties(fuzz.${name}.replay PROPERTIES LABELS "unit;fuzz" TIMEOUT 60)
  endif()
endfunction()

# Demonstration recordings: CSV (t,x,y,z) and the human-assembly reader.
skill_fuzz_target(fuzz_trajectory_reader
  SOURCES ${PROJECT_SOURCE_DIR}/client/trajectory_io.cc ${PROJECT_SOURCE_DIR}/core/trajectory.cc
  LIBS Eigen3::Eigen
  REPLAY_LIBS skill::client_io)
# Calibration YAML (OpenCV FileStorage's form, read with yaml-cpp; written with FileStorage for the round trip).
skill_fuzz_target(fuzz_calibration_yaml
  SOURCES ${PROJECT_SOURCE_DIR}/client/calibration_io.cc ${PROJECT_SOURCE_DIR}/client/opencv_yaml.cc
          ${PROJECT_SOURCE_DIR}/client/trajectory_io.cc ${PROJECT_SOURCE_DIR}/core/trajectory.cc
          ${PROJECT_SOURCE_DIR}/vision/camera.cc
  LIBS Eigen3::Eigen opencv_core opencv_calib3d opencv_imgproc yaml-cpp
  REPLAY_LIBS skill::client_image_io skill::client_io)
# Images: the header peek (size before decoding) and the decoder with its limits (libjpeg directly for JPEG).
skill_fuzz_target(fuzz_image_decode
  SOURCES ${PROJECT_SOURCE_DIR}/vision/image_codec.cc
  LIBS Eigen3::Eigen opencv_core skill::media JPEG::JPEG
  REPLAY_LIBS skill::vision)
# skill-server's configuration file (YAML, every key's range).
skill_fuzz_target(fuzz_server_config
  SOURCES ${PROJECT_SOURCE_DIR}/server/config.cc
  LIBS yaml-cpp skill::arm_check
  REPLAY_LIBS skill::server_core)
# Request checks without service state: the uploaded video's container check, log escaping.
skill_fuzz_target(fuzz_request_checks
  SOURCES ${PROJECT_SOURCE_DIR}/server/request_checks.cc ${PROJECT_SOURCE_DIR}/server/status.cc
  LIBS gRPC::grpc++ skill::storage
  REPLAY_LIBS skill::server_core)
# ImportSkill's JSON: protobuf's JSON parser and DecodeSkill's checks of every field.
skill_fuzz_target(fuzz_skill_import
  SOURCES ${PROJECT_SOURCE_DIR}/codec/skill_codec.cc
  LIBS skill::proto skill::learning
  REPLAY_LIBS skill::proto_codec)
# ImportTask's JSON: declared observation sizes before decoding, then DecodeTask (PNG observations).
skill_fuzz_target(fuzz_task_import
  SOURCES ${PROJECT_SOURCE_DIR}/codec/task_codec.cc ${PROJECT_SOURCE_DIR}/codec/skill_codec.cc
  LIBS skill::proto skill::learning skill::vision skill::media JPEG::JPEG
  REPLAY_LIBS skill::task_codec skill::proto_codec skill::vision)
# The request-field validators every call runs before its work (names, points, LearningParameters, imported DMPs,
# request images against the byte, size and calibration limits).
skill_fuzz_target(fuzz_request_fields
  SOURCES ${PROJECT_SOURCE_DIR}/server/request_fields.cc ${PROJECT_SOURCE_DIR}/server/status.cc
          ${PROJECT_SOURCE_DIR}/vision/image_codec.cc
  LIBS skill::service_proto skill::storage skill::learning opencv_core skill::media JPEG::JPEG
  REPLAY_LIBS skill::server_core)
