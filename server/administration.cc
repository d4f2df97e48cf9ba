// SkillServiceImpl: administration (tokens, backup).
#include "server/service.h"

#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "core/error.h"
#include "storage/validation.h"
#include "server/call_reactors.h"
#include "server/conversions.h"
#include "server/request_fields.h"

namespace skill::server {

namespace {

// Bytes per streamed chunk of a backup.
constexpr std::size_t kBackupChunkBytes = 1 << 20;

// `t` as storage::NowRfc3339 writes the present ("2026-12-18T10:39:09.123Z"), so that the two compare as strings.
std::string Rfc3339(std::chrono::system_clock::time_point t) {
  const std::time_t seconds = std::chrono::system_clock::to_time_t(t);
  const auto millis = std::chrono::duration_cast<std::chrono::milliseconds>(t.time_since_epoch()).count() % 1000;
  std::tm utc{};
  gmtime_r(&seconds, &utc);
  char text[64];
  std::snprintf(text, sizeof text, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", utc.tm_year + 1900, utc.tm_mon + 1,
                utc.tm_mday, utc.tm_hour, utc.tm_min, utc.tm_sec, static_cast<int>(millis));
  return text;
}

// Whether token `t` still lets its holder in (not revoked, not expired).
bool Usable(const v1::TokenInfo& t, const std::string& now) {
  return !t.revoked() && (t.expires_at().empty() || now < t.expires_at());
}

}  // namespace

grpc::ServerUnaryReactor* SkillServiceImpl::CreateToken(grpc::CallbackServerContext* ctx,
                                                        const v1::CreateTokenRequest* req, v1::CreateTokenResponse* resp) {
  return Unary(this, ctx, "CreateToken", [&](const Caller&) {
    if (req->role() != v1::ROLE_DEMONSTRATOR && req->role() != v1::ROLE_CELL && req->role() != v1::ROLE_OPERATOR) {
      InvalidArgument("role: " + std::to_string(static_cast<int>(req->role())) + " is not demonstrator, cell or operator");
    }
    if (req->label().size() > 256) InvalidArgument("label: " + std::to_string(req->label().size()) + " bytes, the limit is 256");
    for (unsigned char c : req->label()) {
      // Control characters (terminal escapes) would reach every operator's terminal that lists tokens.
      if (c < 0x20 || c == 0x7f) InvalidArgument("label: '" + EscapeForLog(req->label()) + "' has a control character");
    }
    const Limits& limits = config_.limits;
    if (req->lifetime_s() > static_cast<std::uint64_t>(limits.max_token_lifetime_s)) {
      InvalidArgument("lifetime_s: " + std::to_string(req->lifetime_s()) + ", over max_token_lifetime_s = " +
                      std::to_string(limits.max_token_lifetime_s) + " (0: a token that never expires)");
    }
    if (!req->cell().empty()) {
      if (req->role() != v1::ROLE_CELL) InvalidArgument("cell: only cell tokens are bound to a cell");
      CheckName(req->cell(), "cell", limits.max_name_length);
    }
    const std::string secret = NewTokenSecret();
    v1::TokenInfo info;
    const auto now = std::chrono::system_clock::now();
    info.set_created_at(Rfc3339(now));
    if (req->lifetime_s() > 0) info.set_expires_at(Rfc3339(now + std::chrono::seconds(req->lifetime_s())));
    info.set_cell(req->cell());
    // The public id is drawn on its own: no part of it is a part of the secret.
    info.set_id(std::string(RoleName(req->role())) + "-" + NewTokenSecret().substr(0, 8));
    info.set_role(req->role());
    info.set_label(req->label());
    *resp->mutable_info() = library_.tokens().Add(secret, info);
    resp->set_token(secret);
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ListTokens(grpc::CallbackServerContext* ctx, const v1::ListTokensRequest*,
                                                       v1::ListTokensResponse* resp) {
  return Unary(this, ctx, "ListTokens", [&](const Caller&) {
    for (auto& t : library_.tokens().List()) *resp->add_tokens() = std::move(t);
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::RevokeToken(grpc::CallbackServerContext* ctx,
                                                        const v1::RevokeTokenRequest* req, v1::TokenInfo* resp) {
  return Unary(this, ctx, "RevokeToken", [&](const Caller& caller) {
    const v1::TokenInfo target = library_.tokens().Get(req->id());
    if (target.role() == v1::ROLE_OPERATOR && !target.revoked()) {
      int operators = 0;  // that still let their holder in: an expired one does not count
      const std::string now = storage::NowRfc3339();
      for (const v1::TokenInfo& t : library_.tokens().List()) operators += t.role() == v1::ROLE_OPERATOR && Usable(t, now);
      if (operators <= 1) {
        Fail(StatusCode::FAILED_PRECONDITION, "id: '" + req->id() + "' is the last operator token" +
                                                  (caller.token_id == req->id() ? " (the caller's own)" : "") +
                                                  "; create another operator token first");
      }
    }
    library_.tokens().Revoke(req->id());
    *resp = library_.tokens().Get(req->id());
  });
}

void SkillServiceImpl::Backup(grpc::CallbackServerContext* ctx, const v1::BackupRequest*,
                              std::shared_ptr<QueueWriter<v1::FileChunk>> writer) {
  Stream(learning_pool_, ctx, std::move(writer), [this](const Caller&, QueueWriter<v1::FileChunk>* out) {
    const std::filesystem::path path = std::filesystem::path(config_.data_dir) /
                                       ("backup-" + std::to_string(std::random_device{}()) + ".sqlite3");
    const RemoveOnExit remove{path};
    library_.Backup(path.string());
    std::ifstream in(path, std::ios::binary);
    if (!in) Fail(StatusCode::INTERNAL, "cannot read the backup back");
    std::string buffer(kBackupChunkBytes, '\0');
    for (;;) {
      in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
      const std::streamsize n = in.gcount();
      v1::FileChunk chunk;
      chunk.set_data(buffer.data(), static_cast<std::size_t>(n));
      chunk.set_last(!in);
      out->Push(std::move(chunk));
      if (!in) break;
      if (out->cancelled()) Fail(StatusCode::CANCELLED, "cancelled");
    }
  });
}

}  // namespace skill::server
