#include "storage/calibration_store.h"

#include "storage/blob.h"
#include "storage/database.h"
#include "storage/error.h"
#include "storage/sql.h"
#include "storage/validation.h"

namespace skill::storage {
namespace {
using Session = internal::SqlSession;
using Query = internal::SqlQuery;

std::string Named(const std::string& name) { return "calibration " + Quoted(name); }
}  // namespace

v1::Calibration CalibrationStore::Put(v1::Calibration calibration) {
  CheckName("calibration name", calibration.name());
  CheckTimestamp(Named(calibration.name()), calibration.created_at());
  if (calibration.created_at().empty()) calibration.set_created_at(NowRfc3339());
  const std::string blob = internal::SerializeRecord(calibration, Named(calibration.name()));
  database_.Write([&](Session& c) {
    Query insert(c, "INSERT INTO calibrations (name, created_at, record) VALUES (?1, ?2, ?3)");
    insert.BindText(1, calibration.name()).BindText(2, calibration.created_at()).BindBlob(3, blob).Run();
  });
  return calibration;
}

v1::Calibration CalibrationStore::Get(const std::string& name) const {
  v1::Calibration calibration;
  database_.Read([&](Session& c) {
    Query select(c, "SELECT record FROM calibrations WHERE name = ?1 ORDER BY id DESC LIMIT 1");
    select.BindText(1, name);
    if (!select.Step()) throw StorageError(ErrorCode::kNotFound, Named(name) + " not found");
    internal::ParseRecord(select.Blob(0), calibration, Named(name));
  });
  return calibration;
}

std::vector<v1::Calibration> CalibrationStore::History(const std::string& name) const {
  std::vector<v1::Calibration> history;
  database_.Read([&](Session& c) {
    Query select(c, "SELECT id, record FROM calibrations WHERE name = ?1 ORDER BY id DESC");
    select.BindText(1, name);
    while (select.Step()) {
      internal::ParseRecord(select.Blob(1), history.emplace_back(),
                            Named(name) + " (history row " + std::to_string(select.Int(0)) + ")");
    }
  });
  if (history.empty()) throw StorageError(ErrorCode::kNotFound, Named(name) + " not found");
  return history;
}

std::vector<v1::Calibration> CalibrationStore::List() const {
  std::vector<v1::Calibration> newest;
  database_.Read([&](Session& c) {
    Query select(c,
                 "SELECT name, record FROM calibrations WHERE id IN "
                 "(SELECT max(id) FROM calibrations GROUP BY name) ORDER BY name");
    while (select.Step()) internal::ParseRecord(select.Blob(1), newest.emplace_back(), Named(select.Text(0)));
  });
  return newest;
}

void CalibrationStore::Delete(const std::string& name) {
  database_.Write([&](Session& c) {
    Query remove(c, "DELETE FROM calibrations WHERE name = ?1");
    remove.BindText(1, name).Run();
    if (remove.changes() == 0) throw StorageError(ErrorCode::kNotFound, Named(name) + " not found");
  });
}

}  // namespace skill::storage
