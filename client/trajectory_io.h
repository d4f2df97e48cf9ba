// Reading and writing demonstration recordings for the operator CLI (client side: the only place that
// touches files; learning/ stays free of I/O).
#pragma once

#include <stdexcept>
#include <string>

#include <Eigen/Core>

#include "core/trajectory.h"

namespace skill::client {

/// A file or command-line value that cannot be used. The message is one line naming the file (or flag), the
/// 1-based line number where there is one, and the offending text.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// How to read a recording.
struct ReadOptions {
  enum class Format {
    kCsv,            ///< header `t,x,y,z`, one sample a line, seconds and metres
    kHumanAssembly,  ///< Human_Assembly_Data: T x 18 whitespace-separated columns, no timestamps
  };
  Format format = Format::kCsv;
  /// kHumanAssembly only: which joint to read, one of left-wrist, right-wrist, left-elbow, right-elbow,
  /// left-shoulder, right-shoulder.
  std::string column = "right-wrist";
  /// kHumanAssembly only: sampling rate in Hz (finite, > 0); sample i (0-based) gets time i / rate_hz.
  double rate_hz = 15.0;
};

/// Reads one recording, keeping every sample as it is (repeated samples and tracking jumps included: the
/// reader reports, it does not filter).
///
/// CSV: line 1 is the header `t,x,y,z`; fields may be surrounded by spaces or tabs, lines may end in CRLF,
/// a UTF-8 byte-order mark and blank lines at the end are accepted. Human-assembly: every line holds exactly
/// 18 numbers; all must parse. A frame whose selected
/// joint is NaN or Inf (the tracker lost it) is left out; its instant i / rate_hz passes all the same.
///
/// Throws InputError, with a message of the form "demo.csv:3: field 'y' is not a number: 'abc'", for: a
/// missing or unreadable file, an empty file, a missing or wrong header, a line with too few or too many
/// fields, a field that is not a number (including trailing garbage and overflow), NaN or Inf, a time that
/// does not increase, fewer than 2 samples, a blank line followed by more data, an unknown column or a rate
/// that is not finite and > 0. Numbers are parsed locale-independently.
learning::Trajectory ReadTrajectory(const std::string& path, const ReadOptions& options = {});

/// Writes `trajectory` as CSV (header `t,x,y,z`) with the shortest digits that read back to the identical
/// doubles, so ReadTrajectory(path) returns exactly `trajectory`.
/// Throws InputError if `trajectory` is not one ReadTrajectory would accept (see
/// learning::ValidateTrajectory with 2 samples) or if the file cannot be written.
void WriteTrajectoryCsv(const std::string& path, const learning::Trajectory& trajectory);

/// Parses "X,Y,Z" (three finite numbers, spaces around each allowed) given to the command-line flag
/// `flag_name`. Throws InputError naming the flag and the text.
Eigen::Vector3d ParseVector3(const std::string& text, const std::string& flag_name);

}  // namespace skill::client
