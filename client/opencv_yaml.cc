#include "client/opencv_yaml.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <set>
#include <system_error>

#include "client/trajectory_io.h"

namespace skill::client {
namespace {

[[noreturn]] void Fail(const std::string& path, const std::string& why) { throw InputError(path + ": " + why); }

// The map `node`'s keys: each a plain scalar, none twice (yaml-cpp's lookup would take the first of two, OpenCV's the
// last, so a repeated key is refused rather than read either way).
void CheckKeys(const YAML::Node& node, const std::string& path, const std::string& where) {
  std::set<std::string> seen;
  for (const auto& entry : node) {
    if (!entry.first.IsScalar()) Fail(path, where + " has a key that is not a plain name");
    if (!seen.insert(entry.first.Scalar()).second) {
      Fail(path, where + " has the key '" + entry.first.Scalar() + "' twice");
    }
  }
}

// The scalar text of `node`, refusing sequences, maps, nulls and quoted strings (OpenCV reads "3" as a string).
const std::string& PlainScalar(const YAML::Node& node, const std::string& path, const std::string& where,
                               const char* what) {
  if (!node.IsDefined()) Fail(path, "missing " + where);
  if (!node.IsScalar() || node.Tag() == "!") Fail(path, where + " is not " + what);
  return node.Scalar();
}

// from_chars takes no leading '+'; YAML and OpenCV allow one.
const char* SkipPlus(const std::string& s) {
  return s.size() > 1 && s[0] == '+' && s[1] != '-' && s[1] != '+' ? s.data() + 1 : s.data();
}

bool IsNonFiniteSpelling(std::string s) {  // YAML's and OpenCV's spellings: .inf, -.Inf, .NaN, .nan...
  for (char& ch : s) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  if (!s.empty() && (s[0] == '+' || s[0] == '-')) s.erase(0, 1);
  return s == ".inf" || s == ".nan";
}

std::string Shape(int rows, int cols) { return std::to_string(rows) + "x" + std::to_string(cols); }

struct ElementType {
  char code;
  double min, max;  // integer types: the values must be integers in [min, max]; f and d: any finite value
  bool integer;
};

constexpr ElementType kTypes[] = {
    {'u', 0, 255, true},           {'c', -128, 127, true}, {'w', 0, 65535, true},
    {'s', -32768, 32767, true},    {'i', -2147483648.0, 2147483647.0, true},
    {'f', 0, 0, false},            {'d', 0, 0, false},
};

}  // namespace

YAML::Node LoadOpenCvYaml(const std::string& path, const std::string& what, std::size_t max_bytes) {
  std::ifstream in(path, std::ios::binary);
  if (!in) Fail(path, "cannot open " + what);
  // At most max_bytes + 1 are read: a larger file (or a device that never ends) is refused without reading it all.
  std::string text(max_bytes + 1, '\0');
  in.read(text.data(), static_cast<std::streamsize>(text.size()));
  if (in.bad()) Fail(path, "cannot read " + what);
  text.resize(static_cast<std::size_t>(in.gcount()));
  if (text.size() > max_bytes) {
    Fail(path, "larger than " + std::to_string(max_bytes) + " bytes: not a " + what);
  }
  // OpenCV's header `%YAML:1.0` is not a YAML directive (the standard form is `%YAML 1.x`). Either form of version 1
  // is taken and blanked, keeping the line, so that yaml-cpp's line numbers stay those of the file.
  std::size_t start = text.compare(0, 3, "\xEF\xBB\xBF") == 0 ? 3 : 0;  // a UTF-8 byte order mark
  if (text.compare(start, 5, "%YAML") == 0) {
    const std::size_t end = std::min(text.find('\n', start), text.size());
    std::string header = text.substr(start, end - start);
    while (!header.empty() && (header.back() == '\r' || header.back() == ' ' || header.back() == '\t')) {
      header.pop_back();
    }
    std::size_t i = 5;
    const bool opencv_form = i < header.size() && header[i] == ':';
    if (opencv_form) {
      ++i;
    } else {
      while (i < header.size() && (header[i] == ' ' || header[i] == '\t')) ++i;
    }
    const bool separated = opencv_form || i > 5;
    bool version_1 = separated && header.compare(i, 2, "1.") == 0 && header.size() > i + 2;
    for (std::size_t j = i + 2; version_1 && j < header.size(); ++j) {
      version_1 = std::isdigit(static_cast<unsigned char>(header[j])) != 0;
    }
    if (!version_1) {
      std::string shown = header.substr(0, 40);
      for (char& ch : shown) {
        if (static_cast<unsigned char>(ch) < 0x20 || static_cast<unsigned char>(ch) >= 0x7f) ch = '?';
      }
      Fail(path, "the header '" + shown + "' is not %YAML:1.x (OpenCV's) or %YAML 1.x: not a " + what);
    }
    text.replace(start, end - start, "");
  }
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    Fail(path, "not a " + what + " (YAML): line " + std::to_string(e.mark.line + 1) + ", column " +
                   std::to_string(e.mark.column + 1) + ": " + e.msg);
  } catch (const std::bad_alloc&) {
    Fail(path, "not a " + what + " (YAML): it asks for more memory than there is");
  }
  if (!root.IsMap()) Fail(path, "not a " + what + ": the top level of the document is not a mapping of keys");
  CheckKeys(root, path, "the top level");
  return root;
}

double ReadOpenCvNumber(const YAML::Node& node, const std::string& path, const std::string& where) {
  const std::string& s = PlainScalar(node, path, where, "a number");
  const char* first = SkipPlus(s);
  const char* last = s.data() + s.size();
  double value = 0.0;
  const auto [end, error] = std::from_chars(first, last, value, std::chars_format::general);
  if (error == std::errc::result_out_of_range) Fail(path, where + " is out of range: " + s);
  if (IsNonFiniteSpelling(s) || (error == std::errc() && end == last && !std::isfinite(value))) {
    Fail(path, where + " is not finite: " + s);
  }
  if (error != std::errc() || end != last || s.empty()) Fail(path, where + " is not a number: '" + s.substr(0, 40) + "'");
  return value;
}

long long ReadOpenCvInteger(const YAML::Node& node, const std::string& path, const std::string& where, long long min,
                            long long max) {
  const std::string& s = PlainScalar(node, path, where, "an integer");
  const char* first = SkipPlus(s);
  const char* last = s.data() + s.size();
  long long value = 0;
  const auto [end, error] = std::from_chars(first, last, value, 10);
  if (error != std::errc() || end != last || s.empty()) {
    Fail(path, where + " is not an integer: '" + s.substr(0, 40) + "'");
  }
  if (value < min || value > max) {
    Fail(path, where + " is " + s + ", outside [" + std::to_string(min) + ", " + std::to_string(max) + "]");
  }
  return value;
}

OpenCvMatrix ReadOpenCvMatrix(const YAML::Node& node, const std::string& path, const std::string& where,
                              const std::vector<std::pair<int, int>>& shapes) {
  if (!node.IsDefined()) Fail(path, "missing " + where);
  if (!node.IsMap()) Fail(path, where + " is not a matrix (an !!opencv-matrix with rows, cols, dt and data)");
  CheckKeys(node, path, where);
  std::string expected;
  for (const auto& [r, c] : shapes) expected += (expected.empty() ? "" : " or ") + Shape(r, c);
  // The declared shape before anything is allocated (OpenCV's reader allocated it first: 48 GiB for a crafted file).
  const YAML::Node rows_node = node["rows"], cols_node = node["cols"];
  if (!rows_node.IsDefined() || !cols_node.IsDefined()) Fail(path, where + " has no rows or no cols");
  const std::string rows_where = where + ": rows", cols_where = where + ": cols";
  if (!rows_node.IsScalar() || !cols_node.IsScalar() || rows_node.Tag() == "!" || cols_node.Tag() == "!") {
    Fail(path, where + ": its rows and cols are not both integers");
  }
  long long rows = 0, cols = 0;
  try {
    rows = ReadOpenCvInteger(rows_node, path, rows_where, 0, std::numeric_limits<int>::max());
    cols = ReadOpenCvInteger(cols_node, path, cols_where, 0, std::numeric_limits<int>::max());
  } catch (const InputError&) {
    Fail(path, where + ": its rows and cols are not both integers of 0 or more (rows '" +
                   rows_node.Scalar().substr(0, 20) + "', cols '" + cols_node.Scalar().substr(0, 20) + "')");
  }
  bool known = false;
  for (const auto& [r, c] : shapes) known = known || (rows == r && cols == c);
  if (!known) Fail(path, where + " is " + Shape(static_cast<int>(rows), static_cast<int>(cols)) + ", expected " + expected);
  const std::string& dt = PlainScalar(node["dt"], path, where + ": dt", "a type");
  const ElementType* type = nullptr;
  for (const ElementType& t : kTypes) {
    if (dt.size() == 1 && dt[0] == t.code) type = &t;
  }
  if (type == nullptr) {
    Fail(path, where + ": dt '" + dt.substr(0, 20) + "' is not a single-channel type (one of u c w s i f d)");
  }
  const YAML::Node data = node["data"];
  if (!data.IsDefined()) Fail(path, "missing " + where + ": data");
  if (!data.IsSequence()) Fail(path, where + ": data is not a sequence of numbers");
  const std::size_t count = static_cast<std::size_t>(rows * cols);
  if (data.size() != count) {
    Fail(path, where + ": data has " + std::to_string(data.size()) + " values, rows x cols is " + std::to_string(count));
  }
  OpenCvMatrix m;
  m.rows = static_cast<int>(rows);
  m.cols = static_cast<int>(cols);
  m.data.reserve(count);
  std::size_t i = 0;
  for (const YAML::Node& value : data) {
    const std::string at = where + ": data[" + std::to_string(i++) + "]";
    double v = ReadOpenCvNumber(value, path, at);
    if (type->integer) {
      if (v != std::floor(v) || v < type->min || v > type->max) {
        Fail(path, at + " is " + value.Scalar().substr(0, 40) + ", not a value of dt '" + dt + "'");
      }
    } else if (type->code == 'f') {
      const float f = static_cast<float>(v);
      if (!std::isfinite(f)) Fail(path, at + " is " + value.Scalar().substr(0, 40) + ", out of range for dt 'f'");
      v = f;
    }
    m.data.push_back(v);
  }
  return m;
}

}  // namespace skill::client
