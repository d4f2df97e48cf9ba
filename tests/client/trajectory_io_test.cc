#include "client/trajectory_io.h"

#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace skill::client {
namespace {

namespace fs = std::filesystem;
using Format = ReadOptions::Format;

int EnvInt(const char* name, int fallback) {
  const char* value = std::getenv(name);
  return value != nullptr ? std::atoi(value) : fallback;
}

ReadOptions HumanAssembly(const std::string& column, double rate_hz = 15.0) {
  ReadOptions options;
  options.format = Format::kHumanAssembly;
  options.column = column;
  options.rate_hz = rate_hz;
  return options;
}

// A fresh directory per test for fixture files written by the test itself.
class TrajectoryIoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("skill_trajectory_io_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string WriteFile(const std::string& name, const std::string& contents) const {
    const std::string path = (dir_ / name).string();
    std::ofstream(path, std::ios::binary) << contents;
    return path;
  }

  fs::path dir_;
};

// Reads `path` expecting an InputError whose one-line message contains every one of `parts`.
void ExpectInputError(const std::string& path, const ReadOptions& options,
                      std::initializer_list<std::string> parts) {
  try {
    ReadTrajectory(path, options);
    ADD_FAILURE() << "no InputError for " << path;
  } catch (const InputError& error) {
    const std::string message = error.what();
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    for (const std::string& part : parts) {
      EXPECT_NE(message.find(part), std::string::npos) << "message: " << message << "\nlacks: " << part;
    }
  }
}

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// Verifies that writing and reading back returns bit-identical doubles, including values whose shortest
// decimal form is long (1/3), tiny, huge, subnormal and negative zero.
TEST_F(TrajectoryIoTest, WriteThenReadRoundTripsExactly) {
  std::mt19937_64 generator(static_cast<std::uint64_t>(EnvInt("SKILL_PROPERTY_SEED", 7)));
  std::uniform_real_distribution<double> step(1e-9, 0.1);
  std::uniform_real_distribution<double> exponent(-300.0, 300.0);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const int count = EnvInt("SKILL_PROPERTY_COUNT", 20);
  for (int trial = 0; trial < count; ++trial) {
    const int n = 2 + trial * 7;
    learning::Trajectory written;
    written.t.resize(n);
    written.x.resize(n, 3);
    double time = unit(generator) * 100.0;
    for (int i = 0; i < n; ++i) {
      written.t(i) = time;
      time += step(generator);
      for (int j = 0; j < 3; ++j) written.x(i, j) = unit(generator) * std::pow(10.0, exponent(generator));
    }
    written.x(0, 0) = 1.0 / 3.0;
    written.x(0, 1) = -0.0;
    written.x(0, 2) = std::numeric_limits<double>::denorm_min();
    written.x(n - 1, 0) = std::numeric_limits<double>::max();
    written.x(n - 1, 1) = -std::numeric_limits<double>::min();
    const std::string path = (dir_ / "round_trip.csv").string();
    WriteTrajectoryCsv(path, written);
    const learning::Trajectory read = ReadTrajectory(path);
    ASSERT_EQ(read.size(), n);
    for (int i = 0; i < n; ++i) {
      ASSERT_TRUE(SameBits(read.t(i), written.t(i))) << "trial " << trial << " row " << i;
      for (int j = 0; j < 3; ++j) {
        ASSERT_TRUE(SameBits(read.x(i, j), written.x(i, j)))
            << "trial " << trial << " row " << i << " column " << j << ": wrote " << written.x(i, j)
            << ", read " << read.x(i, j);
      }
    }
  }
  EXPECT_FALSE(fs::exists(dir_ / ("round_trip.csv.tmp-" + std::to_string(::getpid()))));
}

// Verifies that CRLF line endings, a byte-order mark, spaces and tabs around fields, a leading '+' and
// blank lines at the end are accepted and give the same values as the plain file.
TEST_F(TrajectoryIoTest, ReadsCrlfWhitespaceAndTrailingBlankLines) {
  const std::string plain = WriteFile("plain.csv", "t,x,y,z\n0,1,2,3\n0.5,-1.5,2e-3,4\n");
  const std::string crlf = WriteFile(
      "crlf.csv", "\xEF\xBB\xBF t , x,y ,\tz \r\n 0 ,1,\t2, 3\r\n0.5 , -1.5 ,+2e-3,4.0\r\n\r\n \r\n\n");
  const learning::Trajectory expected = ReadTrajectory(plain);
  const learning::Trajectory read = ReadTrajectory(crlf);
  ASSERT_EQ(expected.size(), 2);
  EXPECT_EQ(expected.t, (Eigen::Vector2d(0.0, 0.5)));
  EXPECT_EQ(expected.x.row(1), Eigen::RowVector3d(-1.5, 2e-3, 4.0));
  EXPECT_EQ(read.t, expected.t);
  EXPECT_EQ(read.x, expected.x);
}

// Verifies that every kind of bad CSV gives an InputError naming the file, the line and the offending text.
TEST_F(TrajectoryIoTest, RejectsBadCsvNamingFileLineAndValue) {
  struct Case {
    std::string name;
    std::string contents;
    std::vector<std::string> parts;  // besides the file name
  };
  const std::string h = "t,x,y,z\n";
  const std::string two = "0,1,2,3\n0.1,1,2,3\n";
  const std::vector<Case> cases = {
      {"empty", "", {":1:", "empty"}},
      {"blank_only", "\n \r\n", {":1:", "empty"}},
      {"no_header", "0,1,2,3\n0.1,1,2,3\n", {":1:", "missing header", "'0,1,2,3'"}},
      {"wrong_header", "t,x,y\n0,1,2\n", {":1:", "wrong header", "'t,x,y'"}},
      {"upper_header", "T,X,Y,Z\n" + two, {":1:", "'T,X,Y,Z'"}},
      {"header_only", h, {":1:", "no samples"}},
      {"one_sample", h + "0,1,2,3\n\n", {":2:", "only 1 sample"}},
      {"too_few_fields", h + two + "0.2,1,2\n", {":4:", "3 fields", "'0.2,1,2'"}},
      {"too_many_fields", h + two + "0.2,1,2,3,4\n", {":4:", "trailing", "',4'"}},
      {"trailing_comma", h + two + "0.2,1,2,3,\n", {":4:", "trailing", "','"}},
      {"not_a_number", h + "0,1,abc,3\n0.1,1,2,3\n", {":2:", "field 'y' is not a number", "'abc'"}},
      {"trailing_garbage", h + two + "0.2,1,2,3x\n", {":4:", "field 'z'", "'3x'"}},
      {"space_inside_field", h + two + "0.2,1,2,3 4\n", {":4:", "field 'z'", "'3 4'"}},
      {"empty_field", h + two + "0.2,,2,3\n", {":4:", "field 'x' is empty"}},
      {"nan", h + two + "0.2,nan,2,3\n", {":4:", "field 'x' is not finite", "'nan'"}},
      {"inf", h + two + "0.2,1,-inf,3\n", {":4:", "field 'y' is not finite", "'-inf'"}},
      {"overflow", h + two + "1e400,1,2,3\n", {":4:", "field 't'", "'1e400'"}},
      {"double_sign", h + two + "0.2,+-1,2,3\n", {":4:", "field 'x'", "'+-1'"}},
      {"repeated_time", h + two + "0.1,1,2,3\n", {":4:", "time 0.1 s does not increase", "previous sample 0.1 s"}},
      {"decreasing_time",
       h + "0,1,2,3\n0.46667,1,2,3\n0.4,1,2,3\n",
       {":4:", "time 0.4 s does not increase (previous sample 0.46667 s)"}},
      {"blank_inside", h + "0,1,2,3\n\n0.1,1,2,3\n", {":3:", "blank line"}},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const std::string file = c.name + ".csv";
    const std::string path = WriteFile(file, c.contents);
    std::vector<std::string> parts = c.parts;
    for (std::string& part : parts) {
      if (part.front() == ':') part = file + part;  // "file.csv:4:" rather than just ":4:"
    }
    try {
      ReadTrajectory(path);
      ADD_FAILURE() << "no InputError";
    } catch (const InputError& error) {
      const std::string message = error.what();
      EXPECT_EQ(message.find('\n'), std::string::npos) << message;
      for (const std::string& part : parts) {
        EXPECT_NE(message.find(part), std::string::npos) << "message: " << message << "\nlacks: " << part;
      }
    }
  }
}

// Verifies that a file that does not exist or cannot be read (a directory) gives an InputError naming it.
TEST_F(TrajectoryIoTest, RejectsMissingAndUnreadableFiles) {
  ExpectInputError((dir_ / "absent.csv").string(), {}, {"absent.csv", "cannot open"});
  ExpectInputError(dir_.string(), {}, {dir_.string(), "cannot read"});
}

// Verifies that a human-assembly line with 17 or 19 fields, or a bad number, is rejected naming that line,
// that NaN matters only in the column that is read, and that bad options are reported.
TEST_F(TrajectoryIoTest, RejectsBadHumanAssemblyInput) {
  // One human-assembly line from 18 field texts, field j (0-based) replaced by `replacement` if given.
  const auto make_line = [](int count, int replaced = -1, const std::string& replacement = "") {
    std::string line;
    for (int j = 0; j < count; ++j) {
      line += j == replaced ? replacement : std::to_string(0.01 * (j + 1));
      line += j + 1 < count ? " " : "\n";
    }
    return line;
  };
  const std::string good_line = make_line(18);
  const std::string short_line = make_line(17);
  const std::string path17 = WriteFile("short.txt", good_line + good_line + short_line + good_line);
  ExpectInputError(path17, HumanAssembly("left-wrist"), {"short.txt:3:", "17 fields", "expected 18"});

  const std::string path19 = WriteFile("long.txt", good_line + make_line(19, 18, "7.5"));
  ExpectInputError(path19, HumanAssembly("left-wrist"), {"long.txt:2:", "trailing", "'7.5'"});

  const std::string path_bad = WriteFile("bad_number.txt", good_line + make_line(18, 0, "0.0x1"));
  // A malformed field is an error even when its column is not the one read.
  ExpectInputError(path_bad, HumanAssembly("right-shoulder"), {"bad_number.txt:2:", "field 1", "'0.0x1'"});

  // NaN in the right wrist (fields 4-6): a lost right-wrist frame, left out with its instant skipped;
  // irrelevant for left-wrist.
  const std::string path_nan = WriteFile("nan.txt", good_line + make_line(18, 3, "nan") + good_line);
  const learning::Trajectory right = ReadTrajectory(path_nan, HumanAssembly("right-wrist"));
  ASSERT_EQ(right.size(), 2);
  EXPECT_DOUBLE_EQ(right.t(1), 2.0 / 15.0);
  const learning::Trajectory left = ReadTrajectory(path_nan, HumanAssembly("left-wrist"));
  EXPECT_EQ(left.size(), 3);
  EXPECT_TRUE(left.x.allFinite());

  ExpectInputError(WriteFile("one.txt", good_line + "\n"), HumanAssembly("left-wrist"),
                   {"one.txt:1:", "only 1 sample"});
  ExpectInputError(WriteFile("empty.txt", ""), HumanAssembly("left-wrist"), {"empty.txt:1:", "empty"});

  const std::string fine = WriteFile("fine.txt", good_line + good_line);
  ExpectInputError(fine, HumanAssembly("left-hand"), {"fine.txt", "unknown column", "'left-hand'"});
  ExpectInputError(fine, HumanAssembly("left-wrist", 0.0), {"fine.txt", "rate", "'0'"});
  ExpectInputError(fine, HumanAssembly("left-wrist", -15.0), {"fine.txt", "rate", "'-15'"});
  ExpectInputError(fine, HumanAssembly("left-wrist", std::numeric_limits<double>::infinity()),
                   {"fine.txt", "rate", "'inf'"});
  ExpectInputError(fine, HumanAssembly("left-wrist", std::nan("")), {"fine.txt", "rate", "nan"});
  // Options are checked first: a bad rate is named even when the file does not exist.
  ExpectInputError((dir_ / "absent.txt").string(), HumanAssembly("left-wrist", -1.0), {"rate", "'-1'"});
}

// The 18 numbers of every line of a human-assembly file, parsed independently of the reader (strtod).
std::vector<std::array<double, 18>> ParseReference(const std::string& path) {
  std::vector<std::array<double, 18>> rows;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream fields(line);
    std::array<double, 18> row;
    std::string field;
    int count = 0;
    while (fields >> field) {
      char* end = nullptr;
      if (count < 18) row[count] = std::strtod(field.c_str(), &end);
      ++count;
    }
    EXPECT_EQ(count, 18) << path << " line " << rows.size() + 1;
    rows.push_back(row);
  }
  return rows;
}

// Verifies that every one of the 20 real trials reads with every column: all lines kept (repeated samples
// included), the right three columns, finite values and t(i) = i / rate; where the reference parse finds a
// non-finite value in the column (a lost frame), that frame is left out.
TEST_F(TrajectoryIoTest, ReadsEveryRealHumanAssemblyTrialAndColumn) {
  const std::array<std::string, 6> columns = {"left-wrist",  "right-wrist",   "left-elbow",
                                              "right-elbow", "left-shoulder", "right-shoulder"};
  const std::array<double, 3> rates = {15.0, 30.0, 29.97};
  int files = 0;
  int refused = 0;
  int repeated = 0;
  for (int task = 1; task <= 5; ++task) {
    for (int human = 1; human <= 2; ++human) {
      for (int trial = 1; trial <= 2; ++trial) {
        const std::string relative = "Task" + std::to_string(task) + "/Human" + std::to_string(human) +
                                     "/trial" + std::to_string(trial) + ".txt";
        const std::string path = std::string(SKILL_TEST_DATA_DIR) + "/human-assembly/" + relative;
        SCOPED_TRACE(relative);
        ASSERT_TRUE(fs::exists(path));
        ++files;
        const std::vector<std::array<double, 18>> reference = ParseReference(path);
        ASSERT_GT(reference.size(), 100u);
        for (int c = 0; c < 6; ++c) {
          SCOPED_TRACE(columns[c]);
          const double rate = rates[(task + c) % rates.size()];
          std::size_t first_bad_line = 0;
          for (std::size_t i = 0; i < reference.size() && first_bad_line == 0; ++i) {
            for (int j = 0; j < 3; ++j) {
              if (!std::isfinite(reference[i][3 * c + j])) first_bad_line = i + 1;
            }
          }
          if (first_bad_line != 0) ++refused;
          const learning::Trajectory read = ReadTrajectory(path, HumanAssembly(columns[c], rate));
          ASSERT_TRUE(read.x.allFinite());
          // Lost frames (non-finite in this column) are left out; every other line is a sample, in order.
          Eigen::Index row = 0;
          for (std::size_t i = 0; i < reference.size(); ++i) {
            bool finite = true;
            for (int j = 0; j < 3; ++j) finite = finite && std::isfinite(reference[i][3 * c + j]);
            if (!finite) continue;
            ASSERT_LT(row, read.size());
            ASSERT_EQ(read.t(row), static_cast<double>(i) / rate) << "line " << i + 1;
            for (int j = 0; j < 3; ++j) ASSERT_EQ(read.x(row, j), reference[i][3 * c + j]) << "line " << i + 1;
            if (row > 0 && read.x.row(row) == read.x.row(row - 1)) ++repeated;
            ++row;
          }
          ASSERT_EQ(row, read.size());
        }
      }
    }
  }
  EXPECT_EQ(files, 20);
  // The data's known tracking loss, read with its frames left out: NaN right wrist and right elbow in
  // Task3/Human2/trial2 (lines 212-213).
  EXPECT_EQ(refused, 2);
  // Repeated samples are data, not filtered away (thousands of them, shoulders are nearly constant).
  EXPECT_GT(repeated, 1000);
}

// Verifies that ParseVector3 accepts three finite numbers with spaces and rejects everything else with a
// message naming the flag and the text.
TEST(ParseVector3Test, AcceptsThreeFiniteNumbersAndRejectsTheRest) {
  EXPECT_EQ(ParseVector3("1,2,3", "--goal"), Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(ParseVector3(" 0.5 , -2e-3 ,+4 ", "--goal"), Eigen::Vector3d(0.5, -2e-3, 4));
  EXPECT_EQ(ParseVector3("0,0,0", "--goal"), Eigen::Vector3d::Zero());
  for (const std::string bad : {"", "1,2", "1,2,3,4", "1,,3", "a,b,c", "1,2,nan", "1,2,inf", "1;2;3",
                                "1,2,3,", "1,2,3x", "1e999,0,0", "1 2 3"}) {
    SCOPED_TRACE(bad);
    try {
      ParseVector3(bad, "--start");
      ADD_FAILURE() << "no InputError";
    } catch (const InputError& error) {
      const std::string message = error.what();
      EXPECT_NE(message.find("--start"), std::string::npos) << message;
      EXPECT_NE(message.find("'" + bad + "'"), std::string::npos) << message;
    }
  }
}

// Verifies that writing refuses a trajectory the reader would refuse and a path that cannot be written,
// naming the path, and leaves no file behind.
TEST_F(TrajectoryIoTest, WriteRejectsInvalidTrajectoryAndUnwritablePath) {
  learning::Trajectory good;
  good.t = Eigen::Vector2d(0.0, 1.0);
  good.x = learning::Positions::Zero(2, 3);

  const std::string absent_dir = (dir_ / "no_such_dir" / "out.csv").string();
  EXPECT_THROW(WriteTrajectoryCsv(absent_dir, good), InputError);

  learning::Trajectory with_nan = good;
  with_nan.x(1, 2) = std::nan("");
  learning::Trajectory backwards = good;
  backwards.t(1) = -1.0;
  learning::Trajectory mismatched = good;
  mismatched.x = learning::Positions::Zero(3, 3);
  learning::Trajectory single;
  single.t = Eigen::VectorXd::Zero(1);
  single.x = learning::Positions::Zero(1, 3);
  for (const learning::Trajectory* bad : {&with_nan, &backwards, &mismatched, &single}) {
    const std::string path = (dir_ / "bad.csv").string();
    try {
      WriteTrajectoryCsv(path, *bad);
      ADD_FAILURE() << "no InputError";
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what()).find(path), std::string::npos) << error.what();
    }
    EXPECT_FALSE(fs::exists(path));
  }
  EXPECT_TRUE(fs::is_empty(dir_));
}

// Verifies that the committed example file reads (it documents the CSV format for skillctl users).
TEST(TrajectoryIoDataTest, ReadsCommittedExample) {
  const learning::Trajectory read = ReadTrajectory(std::string(SKILL_TEST_DATA_DIR) + "/io/demo.csv");
  ASSERT_EQ(read.size(), 4);
  EXPECT_DOUBLE_EQ(read.duration(), 0.2);
  EXPECT_EQ(read.x.row(3), Eigen::RowVector3d(0.4, 0.01, 0.2));
}

}  // namespace
}  // namespace skill::client
