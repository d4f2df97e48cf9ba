// Helpers of the storage tests: a temporary directory, the library on the engine of the run, deterministic
// records, and error expectations.
#pragma once

#include <stdlib.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "skill/v1/skill.pb.h"
#include "storage/error.h"
#include "storage/postgres.h"
#include "storage/skill_library.h"

namespace skill::storage::testing {

/// A fresh directory under the test's temporary directory, removed with its contents at the end.
class TempDir {
 public:
  TempDir() {
    std::string pattern = ::testing::TempDir() + "skill_storage_XXXXXX";
    if (::mkdtemp(pattern.data()) == nullptr) ADD_FAILURE() << "mkdtemp failed for " << pattern;
    path_ = pattern;
  }
  ~TempDir() {
    std::error_code ignored;
    std::filesystem::remove_all(path_, ignored);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  const std::string& path() const { return path_; }
  std::string File(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

/// The connection string of the PostgreSQL server this run of the tests uses: the first line of the file that
/// SKILL_TEST_POSTGRES_DSN_FILE names (ctest's `postgres` fixture writes it); "" when the run is on SQLite.
inline std::string TestPostgresDsn() {
  const char* file = std::getenv("SKILL_TEST_POSTGRES_DSN_FILE");
  if (file == nullptr || *file == '\0') return "";
  std::ifstream in(file);
  std::string dsn;
  std::getline(in, dsn);
  if (dsn.empty()) ADD_FAILURE() << "SKILL_TEST_POSTGRES_DSN_FILE=" << file << " holds no connection string";
  return dsn;
}

inline bool OnPostgres() { return !TestPostgresDsn().empty(); }

/// A connection string to the PostgreSQL schema of its own that `key` names (created if absent): the same key
/// gives the same library, another key an empty one.
inline std::string TestSchemaDsn(const std::string& key) {
  const std::string schema = "t_" + std::to_string(std::hash<std::string>{}(key));
  const std::string dsn = TestPostgresDsn();
  {
    internal::PgSession admin(internal::ParseTarget(dsn, {}));
    admin.Execute(("CREATE SCHEMA IF NOT EXISTS " + schema).c_str());  // our own identifier, digits only
  }
  return dsn + " options='-c search_path=" + schema + "'";
}

/// Opens the library `name` in `dir` on the engine of the run: the SQLite file dir/name, or a PostgreSQL schema
/// named after dir/name, so that opening the same name again opens the same library.
inline std::unique_ptr<SkillLibrary> OpenTestLibrary(const TempDir& dir, const std::string& name,
                                                     const DatabaseOptions& options = {}) {
  if (!OnPostgres()) return std::make_unique<SkillLibrary>(dir.File(name), options);
  return std::make_unique<SkillLibrary>(OpenPostgres(TestSchemaDsn(dir.File(name)), options));
}

/// `n` samples of a smooth hand-like trajectory with seeded noise; every value distinct, so a mixed-up
/// sample shows.
inline v1::Samples MakeSamples(int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 1e-3);
  v1::Samples s;
  for (int i = 0; i < n; ++i) {
    const double t = i / 15.0;
    s.add_t(t);
    s.add_x(0.25 + 0.1 * std::sin(t) + noise(rng));
    s.add_y(-0.05 + 0.1 * std::cos(0.7 * t) + noise(rng));
    s.add_z(0.02 + 0.05 * t + noise(rng));
  }
  return s;
}

inline v1::DemonstrationInfo MakeInfo(const std::string& skill, const std::string& source = "tracker-1") {
  v1::DemonstrationInfo info;
  info.set_skill(skill);
  info.set_frame(v1::FRAME_CAMERA);
  info.set_rate_hz(15.0);
  info.set_source(source);
  info.set_units("m");
  return info;
}

/// A skill with a little of everything: primitives with matrices, parameters and a report.
inline v1::Skill MakeSkill(const std::string& name, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  v1::Skill skill;
  skill.set_name(name);
  for (const v1::Phase phase : {v1::PHASE_APPROACH_PICK, v1::PHASE_ARRIVE_PLACE, v1::PHASE_WITHDRAW}) {
    v1::Primitive* p = skill.add_primitives();
    p->set_phase(phase);
    p->mutable_gmm()->set_dimension(4);
    for (int k = 0; k < 3; ++k) {
      v1::GaussianComponent* g = p->mutable_gmm()->add_components();
      g->set_prior(1.0 / 3);
      for (int d = 0; d < 4; ++d) g->add_mean(u(rng));
      g->mutable_covariance()->set_rows(4);
      g->mutable_covariance()->set_cols(4);
      for (int d = 0; d < 16; ++d) g->mutable_covariance()->add_data(u(rng));
    }
    v1::Dmp* dmp = p->mutable_dmp();
    dmp->set_tau(1.5 + u(rng));
    dmp->mutable_weights()->set_rows(10);
    dmp->mutable_weights()->set_cols(3);
    for (int i = 0; i < 30; ++i) dmp->mutable_weights()->add_data(u(rng) * 100);
    for (int i = 0; i < 10; ++i) {
      dmp->add_centers(std::exp(-0.3 * i));
      dmp->add_widths(10.0 + i);
    }
    p->mutable_report()->set_chosen_k(3);
    p->mutable_report()->add_bic(-1234.5 + u(rng));
  }
  skill.mutable_parameters()->set_steps(100);
  skill.mutable_parameters()->set_threshold(0.1);
  skill.mutable_report()->set_demonstrations(10);
  v1::Timing* timing = skill.mutable_report()->add_timings();
  timing->set_stage("gmm");
  timing->set_seconds(0.0123);
  return skill;
}

/// A task whose observations carry `png_bytes` pseudo-random bytes each (stand-ins for PNG patches: the
/// store must not care what the bytes are).
inline v1::Task MakeTask(const std::string& name, std::uint64_t seed, int png_bytes = 2000) {
  std::mt19937_64 rng(seed);
  v1::Task task;
  task.set_name(name);
  task.set_image_width(1920);
  task.set_image_height(1080);
  task.set_source("keyframes");
  for (int op = 1; op <= 2; ++op) {
    v1::TaskOperation* o = task.add_operations();
    o->set_operation(op);
    std::string png(png_bytes, '\0');
    for (char& c : png) c = static_cast<char>(rng());
    o->mutable_pre_pick()->set_png(png);
    o->mutable_pre_pick()->set_width(120);
    o->mutable_peg_in_hole()->set_png(png.substr(0, png.size() / 2));
    o->mutable_pick_px()->set_u(100.25 * op);
    o->mutable_place_px()->set_v(200.5 * op);
    o->set_transport_rotation_rad(0.1 * op);
  }
  task.mutable_parameters()->set_pick_frame_px(120);
  task.mutable_parameters()->set_place_frame_px(300);
  return task;
}

/// Expects `call` to throw StorageError with `code` and a message containing `needle`.
template <typename Call>
void ExpectStorageError(Call call, ErrorCode code, const std::string& needle) {
  try {
    call();
    ADD_FAILURE() << "no StorageError thrown (expected " << ErrorCodeName(code) << " naming \"" << needle << "\")";
  } catch (const StorageError& e) {
    EXPECT_EQ(e.code(), code) << "got " << ErrorCodeName(e.code()) << ": " << e.what();
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << "message: " << e.what();
  }
}

/// Byte-for-byte equality of two messages' serializations, with both printed on failure.
inline ::testing::AssertionResult SameBytes(const google::protobuf::Message& a, const google::protobuf::Message& b) {
  if (a.SerializeAsString() == b.SerializeAsString()) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "serializations differ:\n" << a.DebugString() << "\nvs\n" << b.DebugString();
}

}  // namespace skill::storage::testing
