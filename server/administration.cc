// SkillServiceImpl: administration (tokens, backup).
#include "server/service.h"

#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "core/error.h"
#include "server/call_reactors.h"
#include "server/conversions.h"
#include "server/request_fields.h"

namespace skill::server {

namespace {

// Bytes per streamed chunk of a backup.
constexpr std::size_t kBackupChunkBytes = 1 << 20;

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
    const std::string secret = NewTokenSecret();
    v1::TokenInfo info;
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
      int operators = 0;
      for (const v1::TokenInfo& t : library_.tokens().List()) operators += t.role() == v1::ROLE_OPERATOR && !t.revoked();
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

grpc::ServerWriteReactor<v1::FileChunk>* SkillServiceImpl::Backup(grpc::CallbackServerContext* ctx,
                                                                  const v1::BackupRequest*) {
  return Stream<v1::FileChunk>(this, learning_pool_, ctx, "Backup", [this](const Caller&, QueueWriter<v1::FileChunk>* out) {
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
