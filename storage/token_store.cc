#include "storage/token_store.h"

#include "storage/blob.h"
#include "storage/database.h"
#include "storage/error.h"
#include "storage/sha256.h"
#include "storage/sql.h"
#include "storage/validation.h"
#include "storage/write_generation.h"

namespace skill::storage {
namespace {
using Session = internal::SqlSession;
using internal::CountWriteOnExit;
using Query = internal::SqlQuery;

std::string Named(const std::string& id) { return "token " + Quoted(id); }

std::string_view Bytes(const Sha256Digest& digest) {
  return std::string_view(reinterpret_cast<const char*>(digest.data()), digest.size());
}
}  // namespace

std::uint64_t TokenStore::generation() const {
  if (database_.shared()) return generation_.fetch_add(1, std::memory_order_acq_rel) + 1;
  return generation_.load(std::memory_order_acquire);
}

v1::TokenInfo TokenStore::Add(std::string_view secret, v1::TokenInfo info) {
  const CountWriteOnExit count(generation_);
  CheckName("token id", info.id());
  if (secret.size() < kMinTokenSecretBytes) {
    throw StorageError(ErrorCode::kInvalidArgument, Named(info.id()) + ": its secret has " +
                                                        std::to_string(secret.size()) + " bytes, fewer than " +
                                                        std::to_string(kMinTokenSecretBytes));
  }
  CheckTimestamp(Named(info.id()), info.created_at());
  if (info.created_at().empty()) info.set_created_at(NowRfc3339());
  const Sha256Digest digest = Sha256(secret);
  const std::string blob = internal::SerializeRecord(info, Named(info.id()));
  database_.Write([&](Session& c) {
    {
      Query select(c, "SELECT 1 FROM tokens WHERE id = ?1");
      select.BindText(1, info.id());
      if (select.Step()) throw StorageError(ErrorCode::kAlreadyExists, Named(info.id()) + " already exists");
    }
    {
      Query select(c, "SELECT id FROM tokens WHERE digest = ?1");
      select.BindBlob(1, Bytes(digest));
      if (select.Step()) {
        throw StorageError(ErrorCode::kAlreadyExists,
                           Named(info.id()) + ": another token already has the same secret");
      }
    }
    Query insert(c, "INSERT INTO tokens (digest, id, created_at, record) VALUES (?1, ?2, ?3, ?4)");
    insert.BindBlob(1, Bytes(digest)).BindText(2, info.id()).BindText(3, info.created_at()).BindBlob(4, blob).Run();
  });
  return info;
}

std::optional<v1::TokenInfo> TokenStore::Find(std::string_view secret) const {
  const Sha256Digest digest = Sha256(secret);
  std::optional<v1::TokenInfo> info;
  database_.Read([&](Session& c) {
    Query select(c, "SELECT id, record FROM tokens WHERE digest = ?1");
    select.BindBlob(1, Bytes(digest));
    if (select.Step()) internal::ParseRecord(select.Blob(1), info.emplace(), Named(select.Text(0)));
  });
  return info;
}

v1::TokenInfo TokenStore::Get(const std::string& id) const {
  v1::TokenInfo info;
  database_.Read([&](Session& c) {
    Query select(c, "SELECT record FROM tokens WHERE id = ?1");
    select.BindText(1, id);
    if (!select.Step()) throw StorageError(ErrorCode::kNotFound, Named(id) + " not found");
    internal::ParseRecord(select.Blob(0), info, Named(id));
  });
  return info;
}

std::vector<v1::TokenInfo> TokenStore::List() const {
  std::vector<v1::TokenInfo> tokens;
  database_.Read([&](Session& c) {
    Query select(c, "SELECT id, record FROM tokens ORDER BY id");
    while (select.Step()) internal::ParseRecord(select.Blob(1), tokens.emplace_back(), Named(select.Text(0)));
  });
  return tokens;
}

void TokenStore::Revoke(const std::string& id) {
  const CountWriteOnExit count(generation_);
  database_.Write([&](Session& c) {
    v1::TokenInfo info;
    {
      Query select(c, "SELECT record FROM tokens WHERE id = ?1");
      select.BindText(1, id);
      if (!select.Step()) throw StorageError(ErrorCode::kNotFound, Named(id) + " not found");
      internal::ParseRecord(select.Blob(0), info, Named(id));
    }
    info.set_revoked(true);
    const std::string blob = internal::SerializeRecord(info, Named(id));
    Query(c, "UPDATE tokens SET record = ?2 WHERE id = ?1").BindText(1, id).BindBlob(2, blob).Run();
  });
}

void TokenStore::Delete(const std::string& id) {
  const CountWriteOnExit count(generation_);
  database_.Write([&](Session& c) {
    Query remove(c, "DELETE FROM tokens WHERE id = ?1");
    remove.BindText(1, id).Run();
    if (remove.changes() == 0) throw StorageError(ErrorCode::kNotFound, Named(id) + " not found");
  });
}

}  // namespace skill::storage
