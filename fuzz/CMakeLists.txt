# libFuzzer targets for every decoder of untrusted input that stands alone (SKILL_FUZZ=ON, clang only; the normal
# gcc build never sees this folder). Each target compiles the sources it fuzzes with ASan, UBSan and libFuzzer's
# coverage; system libraries (OpenCV, yaml-cpp, gRPC) are not instrumented. fuzz/run.sh builds and runs them.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "SKILL_FUZZ needs clang (cmake -DCMAKE_CXX_COMPILER=clang++-14 -DSKILL_FUZZ=ON)")
endif()
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
set(skill_fuzz_flags -fsanitize=fuzzer,address,undefined -fno-omit-frame-pointer -g -O1)

function(skill_fuzz_target name)
  cmake_parse_arguments(F "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${name}.cc ${F_SOURCES})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_features(${name} PRIVATE cxx_std_20)
  target_compile_options(${name} PRIVATE ${skill_fuzz_flags})
  target_link_options(${name} PRIVATE ${skill_fuzz_flags})
  target_link_libraries(${name} PRIVATE ${F_LIBS})
endfunction()

# Demonstration recordings: CSV (t,x,y,z) and the human-assembly reader.
skill_fuzz_target(fuzz_trajectory_reader
  SOURCES ${PROJECT_SOURCE_DIR}/client/trajectory_io.cc ${PROJECT_SOURCE_DIR}/core/trajectory.cc
  LIBS Eigen3::Eigen)
# Calibration YAML (OpenCV FileStorage).
skill_fuzz_target(fuzz_calibration_yaml
  SOURCES ${PROJECT_SOURCE_DIR}/client/calibration_io.cc ${PROJECT_SOURCE_DIR}/client/trajectory_io.cc
          ${PROJECT_SOURCE_DIR}/core/trajectory.cc ${PROJECT_SOURCE_DIR}/vision/camera.cc
  LIBS Eigen3::Eigen opencv_core opencv_calib3d opencv_imgproc)
# Images: the header peek (size before decoding) and the decoder with its limits.
skill_fuzz_target(fuzz_image_decode
  SOURCES ${PROJECT_SOURCE_DIR}/vision/image_codec.cc
  LIBS Eigen3::Eigen opencv_core opencv_imgcodecs)
# skill-server's configuration file (YAML, every key's range).
skill_fuzz_target(fuzz_server_config
  SOURCES ${PROJECT_SOURCE_DIR}/server/config.cc
  LIBS yaml-cpp)
# Request checks without service state: the uploaded video's container check, log escaping.
skill_fuzz_target(fuzz_request_checks
  SOURCES ${PROJECT_SOURCE_DIR}/server/request_checks.cc ${PROJECT_SOURCE_DIR}/server/status.cc
  LIBS gRPC::grpc++ skill::storage)
