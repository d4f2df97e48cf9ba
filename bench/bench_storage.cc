// bench_storage: the cost of one store call on each engine (issue 20: round trips per read on PostgreSQL). A read is
// VersionedStore::Resolve (one indexed query: the call every plan makes per skill and task); a write is a plan
// record added (what every plan stores). Wall time per call and this process's CPU per call; on PostgreSQL the
// wall time is mostly the round trips to the server (BEGIN, the query, COMMIT), over loopback here.
//   bench_storage                                  # SQLite in a temporary directory
//   SKILL_BENCH_POSTGRES_DSN_FILE=F bench_storage  # and PostgreSQL: F's first line (tests/tools/postgres_cluster.sh)
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>

#include <benchmark/benchmark.h>
#include <libpq-fe.h>

#include "storage/database.h"
#include "storage/skill_library.h"

namespace {

using namespace skill;

std::string PostgresDsn() {
  const char* file = std::getenv("SKILL_BENCH_POSTGRES_DSN_FILE");
  if (file == nullptr || *file == '\0') return "";
  std::ifstream in(file);
  std::string dsn;
  std::getline(in, dsn);
  return dsn;
}

// A library on `engine` with one skill "peg"; PostgreSQL: a new schema of the cluster.
std::unique_ptr<storage::SkillLibrary> Library(bool postgres) {
  static int counter = 0;
  const std::string key = "bench_storage_" + std::to_string(::getpid()) + "_" + std::to_string(++counter);
  std::unique_ptr<storage::SkillLibrary> library;
  if (postgres) {
    const std::string dsn = PostgresDsn();
    PGconn* conn = PQconnectdb(dsn.c_str());
    PQclear(PQexec(conn, ("CREATE SCHEMA " + key).c_str()));
    PQfinish(conn);
    library = std::make_unique<storage::SkillLibrary>(
        storage::OpenPostgres(dsn + " options='-c search_path=" + key + "'"));
  } else {
    const auto dir = std::filesystem::temp_directory_path() / key;
    std::filesystem::create_directories(dir);
    library = std::make_unique<storage::SkillLibrary>(storage::SkillLibrary::PathIn(dir.string()));
  }
  v1::Skill skill;
  skill.set_name("peg");
  library->skills().Add(skill);
  return library;
}

void BM_Read(benchmark::State& state) {
  const bool postgres = state.range(0) == 1;
  if (postgres && PostgresDsn().empty()) {
    state.SkipWithError("SKILL_BENCH_POSTGRES_DSN_FILE not set");
    return;
  }
  auto library = Library(postgres);
  for (auto _ : state) benchmark::DoNotOptimize(library->skills().Resolve("peg"));
  state.SetLabel(postgres ? "postgres" : "sqlite");
}
BENCHMARK(BM_Read)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond)->MeasureProcessCPUTime()->UseRealTime();

void BM_Write(benchmark::State& state) {
  const bool postgres = state.range(0) == 1;
  if (postgres && PostgresDsn().empty()) {
    state.SkipWithError("SKILL_BENCH_POSTGRES_DSN_FILE not set");
    return;
  }
  auto library = Library(postgres);
  long n = 0;
  for (auto _ : state) {
    v1::Plan plan;
    plan.mutable_header()->set_plan_id("plan-" + std::to_string(++n));
    benchmark::DoNotOptimize(library->plans().Add(plan));
  }
  state.SetLabel(postgres ? "postgres" : "sqlite");
}
BENCHMARK(BM_Write)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond)->MeasureProcessCPUTime()->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
