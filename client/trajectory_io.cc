#include "client/trajectory_io.h"

#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <string_view>
#include <system_error>
#include <vector>

#include "core/error.h"

namespace skill::client {
namespace {

constexpr std::string_view kUtf8Bom = "\xEF\xBB\xBF";
// Longest text quoted in a message, so that a 456-character line still gives a readable one-line message.
constexpr std::size_t kMaxQuoted = 60;

constexpr std::array<std::string_view, 4> kCsvFields = {"t", "x", "y", "z"};
constexpr std::array<std::string_view, 6> kHumanAssemblyColumns = {
    "left-wrist", "right-wrist", "left-elbow", "right-elbow", "left-shoulder", "right-shoulder"};
constexpr int kHumanAssemblyFields = 3 * static_cast<int>(kHumanAssemblyColumns.size());

// Spaces and tabs around fields; '\r' so that CRLF files read like LF files. (A plain test, because
// string_view::find_first_of calls memchr once per character and dominated the reading time.)
bool IsBlank(char c) { return c == ' ' || c == '\t' || c == '\r'; }

std::string_view Trim(std::string_view text) {
  std::size_t begin = 0;
  std::size_t end = text.size();
  while (begin < end && IsBlank(text[begin])) ++begin;
  while (end > begin && IsBlank(text[end - 1])) --end;
  return text.substr(begin, end - begin);
}

// `text` in single quotes, shortened, with control characters replaced so the message stays on one line.
std::string Quoted(std::string_view text) {
  std::string out = "'";
  const std::size_t shown = std::min(text.size(), kMaxQuoted);
  for (std::size_t i = 0; i < shown; ++i) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    out += (c < 0x20 || c == 0x7f) ? '?' : static_cast<char>(c);
  }
  if (shown < text.size()) out += "...";
  out += "'";
  return out;
}

// Shortest text that reads back as the same double.
std::string FormatDouble(double value) {
  std::array<char, 32> buffer;
  const auto result = std::to_chars(buffer.data(), buffer.data() + buffer.size(), value);
  SKILL_DEMAND(result.ec == std::errc());
  return std::string(buffer.data(), result.ptr);
}

[[noreturn]] void FailAt(const std::string& path, std::size_t line, const std::string& what) {
  throw InputError(path + ":" + std::to_string(line) + ": " + what);
}

[[noreturn]] void FailFile(const std::string& path, const std::string& what) {
  throw InputError(path + ": " + what);
}

enum class NumberStatus { kOk, kEmpty, kNotANumber, kOutOfRange, kNotFinite };

// Parses all of `text` as a double, locale-independently. A leading '+' is accepted (std::from_chars
// rejects it, strtod and spreadsheets do not).
NumberStatus ParseNumber(std::string_view text, double* value) {
  if (text.empty()) return NumberStatus::kEmpty;
  std::string_view digits = text;
  if (digits.front() == '+') {
    digits.remove_prefix(1);
    if (digits.empty() || digits.front() == '+' || digits.front() == '-') return NumberStatus::kNotANumber;
  }
  const char* end = digits.data() + digits.size();
  const auto result = std::from_chars(digits.data(), end, *value);
  if (result.ec == std::errc::result_out_of_range) return NumberStatus::kOutOfRange;
  if (result.ec != std::errc() || result.ptr != end) return NumberStatus::kNotANumber;
  if (!std::isfinite(*value)) return NumberStatus::kNotFinite;
  return NumberStatus::kOk;
}

// Why `text`, the field called `field`, is not usable; empty if it is.
std::string NumberProblem(NumberStatus status, std::string_view field, std::string_view text,
                          bool finite_required) {
  const std::string name = std::string(field);
  switch (status) {
    case NumberStatus::kOk:
      return {};
    case NumberStatus::kEmpty:
      return name + " is empty";
    case NumberStatus::kNotANumber:
      return name + " is not a number: " + Quoted(text);
    case NumberStatus::kOutOfRange:
      return name + " is out of the range of double: " + Quoted(text);
    case NumberStatus::kNotFinite:
      return finite_required ? name + " is not finite: " + Quoted(text) : std::string();
  }
  SKILL_DEMAND(false);
  return {};
}

std::string ReadFileText(const std::string& path) {
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> file(std::fopen(path.c_str(), "rb"), &std::fclose);
  if (file == nullptr) FailFile(path, std::string("cannot open: ") + std::strerror(errno));
  std::string text;
  // Reserved up front: growing by appends cost a quarter of the reading time.
  struct stat status;
  if (::fstat(::fileno(file.get()), &status) == 0 && status.st_size > 0) {
    text.reserve(static_cast<std::size_t>(status.st_size));
  }
  std::array<char, 1 << 16> buffer;
  std::size_t count = 0;
  errno = 0;
  while ((count = std::fread(buffer.data(), 1, buffer.size(), file.get())) > 0) text.append(buffer.data(), count);
  if (std::ferror(file.get())) FailFile(path, std::string("cannot read: ") + std::strerror(errno));
  return text;
}

// Lines of a text held in memory, numbered from 1, without their '\n'.
class LineReader {
 public:
  explicit LineReader(std::string_view text) : rest_(text) {}

  bool Next(std::string_view* line) {
    if (rest_.empty()) return false;
    const std::size_t newline = rest_.find('\n');
    *line = rest_.substr(0, newline);
    rest_ = newline == std::string_view::npos ? std::string_view() : rest_.substr(newline + 1);
    ++number_;
    return true;
  }

  std::size_t number() const { return number_; }

 private:
  std::string_view rest_;
  std::size_t number_ = 0;
};

// Collects samples line by line and enforces what every recording must satisfy.
class SampleCollector {
 public:
  SampleCollector(const std::string& path, std::string_view text) : path_(path) {
    const std::size_t lines = static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n')) + 1;
    t_.reserve(lines);
    xyz_.reserve(3 * lines);
  }

  // Blank lines are allowed only at the end, so one is remembered until data follows it.
  void NoteBlankLine(std::size_t line) {
    if (first_blank_line_ == 0) first_blank_line_ = line;
  }

  void CheckNoBlankBefore(std::size_t line) const {
    if (first_blank_line_ != 0) {
      FailAt(path_, first_blank_line_,
             "blank line inside the data (samples follow on line " + std::to_string(line) + "): ''");
    }
  }

  // `time_text` is the time as written in the file (a view into it) or empty for a computed time; it only
  // serves a message, so nothing is formatted or copied while all is well.
  void Add(std::size_t line, double time, std::string_view time_text, const Eigen::Vector3d& position) {
    if (!t_.empty() && !(time > t_.back())) {
      const auto shown = [](std::string_view text, double value) {
        return text.empty() ? FormatDouble(value) : std::string(text);
      };
      FailAt(path_, line,
             "time " + shown(time_text, time) + " s does not increase (previous sample " +
                 shown(previous_time_text_, t_.back()) + " s)");
    }
    t_.push_back(time);
    xyz_.insert(xyz_.end(), position.data(), position.data() + 3);
    previous_time_text_ = time_text;
    last_sample_line_ = line;
  }

  learning::Trajectory Finish() && {
    if (t_.empty()) FailAt(path_, 1, "no samples after the header, at least 2 needed");
    if (t_.size() < 2) FailAt(path_, last_sample_line_, "only 1 sample, at least 2 needed");
    const auto n = static_cast<Eigen::Index>(t_.size());
    learning::Trajectory trajectory;
    trajectory.t = Eigen::Map<const Eigen::VectorXd>(t_.data(), n);
    trajectory.x = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>>(xyz_.data(), n, 3);
    return trajectory;
  }

 private:
  const std::string& path_;
  std::vector<double> t_;
  std::vector<double> xyz_;  // row-major N x 3
  std::string_view previous_time_text_;
  std::size_t first_blank_line_ = 0;
  std::size_t last_sample_line_ = 0;
};

// Splits `line` at commas into exactly `fields.size()` trimmed fields. Returns the number of fields in the
// line; when it differs, `fields` is incomplete and `*trailing` points at the text after the last wanted one.
template <std::size_t N>
std::size_t SplitCommas(std::string_view line, std::array<std::string_view, N>* fields,
                        std::string_view* trailing) {
  std::size_t count = 0;
  std::size_t begin = 0;
  while (true) {
    const std::size_t comma = line.find(',', begin);
    if (count == N) {
      *trailing = line.substr(begin - 1);  // from the comma that opens the extra field
      return count + 1 + static_cast<std::size_t>(std::count(line.begin() + begin, line.end(), ','));
    }
    (*fields)[count++] = Trim(line.substr(begin, comma == std::string_view::npos ? comma : comma - begin));
    if (comma == std::string_view::npos) return count;
    begin = comma + 1;
  }
}

bool IsCsvHeader(std::string_view line) {
  std::array<std::string_view, 4> fields;
  std::string_view trailing;
  return SplitCommas(line, &fields, &trailing) == fields.size() && fields == kCsvFields;
}

learning::Trajectory ReadCsv(const std::string& path, std::string_view text) {
  LineReader lines(text);
  std::string_view line;
  lines.Next(&line);
  if (!IsCsvHeader(line)) {
    double number = 0.0;
    const std::string_view first = Trim(line.substr(0, line.find(',')));
    if (ParseNumber(first, &number) != NumberStatus::kNotANumber && !first.empty()) {
      FailAt(path, 1, "missing header 't,x,y,z' (the line holds data): " + Quoted(Trim(line)));
    }
    FailAt(path, 1, "wrong header: expected 't,x,y,z', got " + Quoted(Trim(line)));
  }

  SampleCollector samples(path, text);
  std::array<std::string_view, 4> fields;
  std::array<double, 4> values;
  while (lines.Next(&line)) {
    const std::size_t number = lines.number();
    if (Trim(line).empty()) {
      samples.NoteBlankLine(number);
      continue;
    }
    samples.CheckNoBlankBefore(number);
    std::string_view trailing;
    const std::size_t count = SplitCommas(line, &fields, &trailing);
    if (count < fields.size()) {
      FailAt(path, number,
             "line has " + std::to_string(count) + " fields, expected 4 (t,x,y,z): " + Quoted(Trim(line)));
    }
    if (count > fields.size()) FailAt(path, number, "trailing text after field 'z': " + Quoted(trailing));
    for (std::size_t j = 0; j < fields.size(); ++j) {
      const std::string problem =
          NumberProblem(ParseNumber(fields[j], &values[j]), "field '" + std::string(kCsvFields[j]) + "'",
                        fields[j], /*finite_required=*/true);
      if (!problem.empty()) FailAt(path, number, problem);
    }
    samples.Add(number, values[0], fields[0], Eigen::Vector3d(values[1], values[2], values[3]));
  }
  return std::move(samples).Finish();
}

learning::Trajectory ReadHumanAssembly(const std::string& path, std::string_view text, int column,
                                       double rate_hz) {
  SampleCollector samples(path, text);
  LineReader lines(text);
  std::string_view line;
  std::array<std::string_view, kHumanAssemblyFields> fields;
  std::array<double, kHumanAssemblyFields> values;
  std::size_t sample = 0;
  while (lines.Next(&line)) {
    const std::size_t number = lines.number();
    // Whitespace-separated tokens; '\r' counts as whitespace so CRLF files read too.
    std::size_t count = 0;
    std::string_view trailing;
    std::size_t position = 0;
    while (true) {
      while (position < line.size() && IsBlank(line[position])) ++position;
      if (position == line.size()) break;
      if (count == fields.size()) {
        trailing = Trim(line.substr(position));
        break;
      }
      const std::size_t begin = position;
      while (position < line.size() && !IsBlank(line[position])) ++position;
      fields[count++] = line.substr(begin, position - begin);
    }
    if (count == 0) {
      samples.NoteBlankLine(number);
      continue;
    }
    samples.CheckNoBlankBefore(number);
    if (count < fields.size()) {
      FailAt(path, number,
             "line has " + std::to_string(count) + " fields, expected " + std::to_string(kHumanAssemblyFields) +
                 " (left and right wrist, elbow, shoulder XYZ): " + Quoted(Trim(line)));
    }
    if (!trailing.empty()) {
      FailAt(path, number,
             "trailing text after " + std::to_string(kHumanAssemblyFields) + " fields: " + Quoted(trailing));
    }
    bool lost = false;
    for (int j = 0; j < kHumanAssemblyFields; ++j) {
      const NumberStatus status = ParseNumber(fields[j], &values[j]);
      if (status == NumberStatus::kOk) continue;
      const std::string name = "field " + std::to_string(j + 1) + " (" +
                               std::string(kHumanAssemblyColumns[j / 3]) + " " + "xyz"[j % 3] + ")";
      // OpenPose writes NaN for a joint it did not detect in a frame: a lost frame of that joint, not a
      // malformed file. Such a frame is left out (its instant still passes); anything else is an error.
      const std::string problem = NumberProblem(status, name, fields[j], /*finite_required=*/false);
      if (!problem.empty()) FailAt(path, number, problem);
      if (j / 3 == column) lost = true;
    }
    if (lost) {
      ++sample;
      continue;
    }
    const double time = static_cast<double>(sample) / rate_hz;
    if (!std::isfinite(time)) {
      FailAt(path, number,
             "time " + std::to_string(sample) + " / " + FormatDouble(rate_hz) + " Hz is not finite: '" +
                 FormatDouble(time) + "' (rate too small)");
    }
    samples.Add(number, time, {},
                Eigen::Vector3d(values[3 * column], values[3 * column + 1], values[3 * column + 2]));
    ++sample;
  }
  return std::move(samples).Finish();
}

int HumanAssemblyColumn(const std::string& path, const std::string& name) {
  const auto found = std::find(kHumanAssemblyColumns.begin(), kHumanAssemblyColumns.end(), name);
  if (found == kHumanAssemblyColumns.end()) {
    std::string known;
    for (const std::string_view column : kHumanAssemblyColumns) {
      known += known.empty() ? "" : ", ";
      known += column;
    }
    FailFile(path, "unknown column " + Quoted(name) + " (expected one of " + known + ")");
  }
  return static_cast<int>(found - kHumanAssemblyColumns.begin());
}

}  // namespace

learning::Trajectory ReadTrajectory(const std::string& path, const ReadOptions& options) {
  // Options are checked before the file is touched, so a bad flag is reported even for a bad file.
  int column = 0;
  if (options.format == ReadOptions::Format::kHumanAssembly) {
    column = HumanAssemblyColumn(path, options.column);
    if (!(std::isfinite(options.rate_hz) && options.rate_hz > 0.0)) {
      FailFile(path, "rate must be a finite number > 0 Hz, got '" + FormatDouble(options.rate_hz) + "'");
    }
  }
  const std::string contents = ReadFileText(path);
  std::string_view text = contents;
  if (text.substr(0, kUtf8Bom.size()) == kUtf8Bom) text.remove_prefix(kUtf8Bom.size());
  if (text.find_first_not_of(" \t\r\n") == std::string_view::npos) {
    FailAt(path, 1, options.format == ReadOptions::Format::kCsv ? "file is empty (expected header 't,x,y,z')"
                                                                : "file is empty");
  }
  switch (options.format) {
    case ReadOptions::Format::kCsv:
      return ReadCsv(path, text);
    case ReadOptions::Format::kHumanAssembly:
      return ReadHumanAssembly(path, text, column, options.rate_hz);
  }
  SKILL_DEMAND(false);
  return {};
}

void WriteTrajectoryCsv(const std::string& path, const learning::Trajectory& trajectory) {
  // A file written here must read back, so refuse what ReadTrajectory would refuse.
  try {
    learning::ValidateTrajectory(trajectory, 2, path.c_str());
  } catch (const learning::LearningError& error) {
    throw InputError(std::string(error.what()) + " (not written)");
  }

  std::string out = "t,x,y,z\n";
  out.reserve(out.size() + static_cast<std::size_t>(trajectory.size()) * 4 * 25);
  std::array<char, 32> buffer;
  for (Eigen::Index i = 0; i < trajectory.size(); ++i) {
    const std::array<double, 4> row = {trajectory.t(i), trajectory.x(i, 0), trajectory.x(i, 1), trajectory.x(i, 2)};
    for (std::size_t j = 0; j < row.size(); ++j) {
      // Shortest round-trip form: never more than max_digits10 significant digits, and exact on reading.
      const auto result = std::to_chars(buffer.data(), buffer.data() + buffer.size(), row[j]);
      SKILL_DEMAND(result.ec == std::errc());
      out.append(buffer.data(), result.ptr);
      out += j + 1 < row.size() ? ',' : '\n';
    }
  }

  // Written beside the target and renamed over it, so a failed write never leaves a truncated file that
  // would read back as a shorter, valid demonstration.
  const std::string temporary = path + ".tmp-" + std::to_string(::getpid());
  std::FILE* file = std::fopen(temporary.c_str(), "wb");
  if (file == nullptr) FailFile(path, std::string("cannot write: ") + std::strerror(errno));
  const bool written = std::fwrite(out.data(), 1, out.size(), file) == out.size();
  const int write_errno = errno;
  const bool closed = std::fclose(file) == 0;
  const int close_errno = errno;
  if (!written || !closed) {
    std::remove(temporary.c_str());
    FailFile(path, std::string("cannot write: ") + std::strerror(!written ? write_errno : close_errno));
  }
  std::error_code error;
  std::filesystem::rename(temporary, path, error);
  if (error) {
    std::remove(temporary.c_str());
    FailFile(path, "cannot write: " + error.message());
  }
}

Eigen::Vector3d ParseVector3(const std::string& text, const std::string& flag_name) {
  const auto fail = [&](const std::string& why) -> void {
    throw InputError(flag_name + ": expected three finite numbers X,Y,Z, got " + Quoted(text) + " (" + why +
                     ")");
  };
  std::array<std::string_view, 3> fields;
  std::string_view trailing;
  const std::size_t count = SplitCommas(std::string_view(text), &fields, &trailing);
  if (count != fields.size()) fail(std::to_string(count) + " values");
  Eigen::Vector3d value;
  for (int j = 0; j < 3; ++j) {
    const std::string problem = NumberProblem(ParseNumber(fields[j], &value[j]), std::string(1, "XYZ"[j]),
                                              fields[j], /*finite_required=*/true);
    if (!problem.empty()) fail(problem);
  }
  return value;
}

}  // namespace skill::client
