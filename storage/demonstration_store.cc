#include "storage/demonstration_store.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "storage/blob.h"
#include "storage/database.h"
#include "storage/error.h"
#include "storage/sha256.h"
#include "storage/sql.h"
#include "storage/validation.h"

namespace skill::storage {
namespace {

using Session = internal::SqlSession;
using Query = internal::SqlQuery;

constexpr const char* kInfoColumns =
    "id, skill, frame, units, rate_hz, source, sample_count, created_at, content_sha256, up_x, up_y, up_z";
constexpr int kSamplesColumn = 12;

std::string Named(std::uint64_t id) { return "demonstration " + std::to_string(id); }

v1::DemonstrationInfo InfoOfRow(const Query& row) {
  v1::DemonstrationInfo info;
  info.set_id(static_cast<std::uint64_t>(row.Int(0)));
  info.set_skill(row.Text(1));
  info.set_frame(static_cast<v1::Frame>(row.Int(2)));
  info.set_units(row.Text(3));
  info.set_rate_hz(row.Real(4));
  info.set_source(row.Text(5));
  info.set_samples(static_cast<std::uint32_t>(row.Int(6)));
  info.set_created_at(row.Text(7));
  info.set_content_sha256(row.Text(8));
  if (row.Real(9) != 0.0 || row.Real(10) != 0.0 || row.Real(11) != 0.0) {
    info.mutable_up()->set_x(row.Real(9));
    info.mutable_up()->set_y(row.Real(10));
    info.mutable_up()->set_z(row.Real(11));
  }
  return info;
}

void ReadSamples(const Query& row, int column, v1::Demonstration& demonstration) {
  const std::string what = Named(demonstration.info().id());
  internal::ParseRecord(row.Blob(column), *demonstration.mutable_samples(), what);
  if (static_cast<std::uint64_t>(demonstration.samples().t_size()) != demonstration.info().samples()) {
    throw StorageError(ErrorCode::kCorrupt, what + ": its samples blob holds " +
                                                std::to_string(demonstration.samples().t_size()) +
                                                " samples, its row says " +
                                                std::to_string(demonstration.info().samples()));
  }
}

// ids beyond int64 cannot be in the table (SQLite rowids are signed).
bool Representable(std::uint64_t id) {
  return id <= static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max());
}

}  // namespace

std::string DemonstrationStore::ContentHash(v1::Frame frame, const std::string& samples_blob) {
  std::string content = "frame " + std::to_string(static_cast<int>(frame)) + "\n";
  content += samples_blob;
  return ToHex(Sha256(content));
}

v1::DemonstrationInfo DemonstrationStore::Add(const v1::DemonstrationInfo& info, const v1::Samples& samples) {
  return Insert(info, samples, false);
}

v1::DemonstrationInfo DemonstrationStore::AddUnlessDuplicate(const v1::DemonstrationInfo& info,
                                                             const v1::Samples& samples) {
  return Insert(info, samples, true);
}

v1::DemonstrationInfo DemonstrationStore::Insert(const v1::DemonstrationInfo& info, const v1::Samples& samples,
                                                 bool unless_duplicate) {
  CheckName("demonstration skill name", info.skill());
  const std::string what = "demonstration of skill " + Quoted(info.skill());
  const int n = samples.t_size();
  if (samples.x_size() != n || samples.y_size() != n || samples.z_size() != n) {
    std::ostringstream message;
    message << what << ": t, x, y, z must have the same length, got " << n << ", " << samples.x_size() << ", "
            << samples.y_size() << ", " << samples.z_size();
    throw StorageError(ErrorCode::kInvalidArgument, message.str());
  }
  if (static_cast<std::size_t>(n) > kMaxSamples) {
    throw StorageError(ErrorCode::kInvalidArgument, what + ": " + std::to_string(n) + " samples, more than " +
                                                        std::to_string(kMaxSamples));
  }
  // SQLite would store a NaN REAL as NULL.
  if (!std::isfinite(info.rate_hz()) || info.rate_hz() < 0) {
    std::ostringstream message;
    message << what << ": rate_hz must be finite and >= 0, got " << info.rate_hz();
    throw StorageError(ErrorCode::kInvalidArgument, message.str());
  }
  const v1::Vector3& up = info.up();
  if (!std::isfinite(up.x()) || !std::isfinite(up.y()) || !std::isfinite(up.z())) {
    throw StorageError(ErrorCode::kInvalidArgument, what + ": up is not finite");
  }
  CheckTimestamp(what, info.created_at());
  const std::string blob = internal::SerializeRecord(samples, what);
  internal::SerializeRecord(info, what);  // only to check that its strings would parse back

  v1::DemonstrationInfo prepared = info;
  prepared.set_samples(static_cast<std::uint32_t>(n));
  prepared.set_content_sha256(ContentHash(info.frame(), blob));
  prepared.clear_duplicate();
  prepared.clear_operations();
  prepared.clear_warnings();
  if (prepared.created_at().empty()) prepared.set_created_at(NowRfc3339());
  v1::DemonstrationInfo stored;
  database_.Write([&](Session& c) {
    // The body may run again (Database::Write): it starts from `prepared` every time.
    stored = prepared;
    if (unless_duplicate) {
      // Two identical uploads at once (through two replicas) must not both pass the check.
      c.SerializeOn("demonstration content " + stored.skill() + "\n" + stored.content_sha256());
      Query select(c, std::string("SELECT ") + kInfoColumns +
                          " FROM demonstrations WHERE skill = ?1 AND content_sha256 = ?2 ORDER BY id LIMIT 1");
      select.BindText(1, stored.skill()).BindText(2, stored.content_sha256());
      if (select.Step()) {
        stored = InfoOfRow(select);
        stored.set_duplicate(true);
        return;
      }
    }
    Query insert(c,
                 "INSERT INTO demonstrations (skill, frame, units, rate_hz, source, sample_count, created_at, samples, "
                 "content_sha256, up_x, up_y, up_z) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12) "
                 "RETURNING id");
    insert.BindText(1, stored.skill())
        .BindInt(2, stored.frame())
        .BindText(3, stored.units())
        .BindReal(4, stored.rate_hz())
        .BindText(5, stored.source())
        .BindInt(6, n)
        .BindText(7, stored.created_at())
        .BindBlob(8, blob)
        .BindText(9, stored.content_sha256())
        .BindReal(10, up.x())
        .BindReal(11, up.y())
        .BindReal(12, up.z());
    if (!insert.Step()) throw StorageError(ErrorCode::kInternal, what + ": the insert returned no id");
    stored.set_id(static_cast<std::uint64_t>(insert.Int(0)));
    insert.Run();
  });
  return stored;
}

v1::Demonstration DemonstrationStore::Get(std::uint64_t id) const {
  v1::Demonstration demonstration;
  bool found = false;
  if (Representable(id)) {
    database_.Read([&](Session& c) {
      Query select(c, std::string("SELECT ") + kInfoColumns + ", samples FROM demonstrations WHERE id = ?1");
      select.BindInt(1, static_cast<std::int64_t>(id));
      if (!select.Step()) return;
      found = true;
      *demonstration.mutable_info() = InfoOfRow(select);
      ReadSamples(select, kSamplesColumn, demonstration);
    });
  }
  if (!found) throw StorageError(ErrorCode::kNotFound, Named(id) + " not found");
  return demonstration;
}

std::vector<v1::DemonstrationInfo> DemonstrationStore::List(const std::string& skill) const {
  std::vector<v1::DemonstrationInfo> infos;
  database_.Read([&](Session& c) {
    if (skill.empty()) {
      Query select(c, std::string("SELECT ") + kInfoColumns + " FROM demonstrations ORDER BY id");
      while (select.Step()) infos.push_back(InfoOfRow(select));
    } else {
      Query select(c, std::string("SELECT ") + kInfoColumns + " FROM demonstrations WHERE skill = ?1 ORDER BY id");
      select.BindText(1, skill);
      while (select.Step()) infos.push_back(InfoOfRow(select));
    }
  });
  return infos;
}

std::vector<v1::Demonstration> DemonstrationStore::GetAll(const std::string& skill) const {
  std::vector<v1::Demonstration> demonstrations;
  database_.Read([&](Session& c) {
    Query select(c, std::string("SELECT ") + kInfoColumns +
                        ", samples FROM demonstrations WHERE skill = ?1 ORDER BY id");
    select.BindText(1, skill);
    while (select.Step()) {
      v1::Demonstration& demonstration = demonstrations.emplace_back();
      *demonstration.mutable_info() = InfoOfRow(select);
      ReadSamples(select, kSamplesColumn, demonstration);
    }
  });
  return demonstrations;
}

void DemonstrationStore::Delete(const std::vector<std::uint64_t>& ids) {
  std::vector<std::uint64_t> unique = ids;
  std::sort(unique.begin(), unique.end());
  unique.erase(std::unique(unique.begin(), unique.end()), unique.end());
  database_.Write([&](Session& c) {
    for (const std::uint64_t id : unique) {
      int changed = 0;
      if (Representable(id)) {
        Query remove(c, "DELETE FROM demonstrations WHERE id = ?1");
        remove.BindInt(1, static_cast<std::int64_t>(id));
        remove.Run();
        changed = remove.changes();
      }
      if (changed == 0) throw StorageError(ErrorCode::kNotFound, Named(id) + " not found (nothing deleted)");
    }
  });
}

}  // namespace skill::storage
