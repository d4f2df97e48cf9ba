// Reading the files skillctl takes in OpenCV FileStorage's YAML form (`%YAML:1.0` header, `!!opencv-matrix` maps
// with rows, cols, dt and data) with yaml-cpp instead of OpenCV's own parser: OpenCV 4.6's FileStorage YAML parser
// never returns on some 140-byte files (fuzz/fuzz_calibration_yaml found one:
// tests/data/fuzz/calibration_opencv_parser_hang.yaml), and it allocates a matrix's declared shape before it reads
// the data. Here the size of the file is capped before it is read, and a matrix's shape and type are checked before
// anything is allocated for it. Every error is a client::InputError naming the file and the key.
#pragma once

#include <cstddef>
#include <string>
#include <utility>
#include <vector>

#include <yaml-cpp/yaml.h>

namespace skill::client {

/// The top-level mapping of an OpenCV FileStorage YAML file. Refused: a file larger than `max_bytes`, a `%YAML`
/// header that is not version 1.x (OpenCV writes `%YAML:1.0`, the standard form is `%YAML 1.x`), text yaml-cpp
/// cannot parse, a top level that is not a mapping, and a top-level key that is not a plain name or appears twice.
/// `what` names the kind of file in the errors ("calibration file").
YAML::Node LoadOpenCvYaml(const std::string& path, const std::string& what, std::size_t max_bytes);

/// A matrix read from an `!!opencv-matrix` map, as doubles in row-major order.
struct OpenCvMatrix {
  int rows = 0, cols = 0;
  std::vector<double> data;
};

/// Reads the matrix `node` (named `where` in errors, e.g. "key 'camera_matrix'") of one of the `shapes` (rows, cols).
/// Its rows and cols must be decimal integers giving one of them (checked before anything is allocated), dt
/// one single-channel OpenCV type (u c w s i f d; the values must fit it, as OpenCV's reader would store them), and
/// data a sequence of exactly rows*cols finite numbers. Values of type f are rounded to float, as OpenCV stores them.
OpenCvMatrix ReadOpenCvMatrix(const YAML::Node& node, const std::string& path, const std::string& where,
                              const std::vector<std::pair<int, int>>& shapes);

/// A finite number (int or real, in the forms OpenCV writes: `0.`, `1.5e-03`, `-2`) from a scalar node.
double ReadOpenCvNumber(const YAML::Node& node, const std::string& path, const std::string& where);

/// A decimal integer in [min, max] from a scalar node.
long long ReadOpenCvInteger(const YAML::Node& node, const std::string& path, const std::string& where, long long min,
                            long long max);

}  // namespace skill::client
