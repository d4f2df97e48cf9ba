// skillctl's online administration commands: access tokens (create, list, revoke), the online backup, and the
// execution reports the cells sent (list, show).
#include <unistd.h>

#include <cinttypes>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "client/skillctl/online.h"
#include "client/skillctl/online_library.h"
#include "client/trajectory_io.h"
#include "core/error.h"

namespace skill::skillctl::online {
namespace {

// ---- token ----------------------------------------------------------------------------------------------------

v1::Role ParseRole(const std::string& name) {
  if (name == "demonstrator") return v1::ROLE_DEMONSTRATOR;
  if (name == "cell") return v1::ROLE_CELL;
  if (name == "operator") return v1::ROLE_OPERATOR;
  throw client::InputError("ROLE: '" + name + "', expected demonstrator, cell or operator");
}

const char* RoleName(v1::Role role) {
  switch (role) {
    case v1::ROLE_DEMONSTRATOR: return "demonstrator";
    case v1::ROLE_CELL: return "cell";
    case v1::ROLE_OPERATOR: return "operator";
    default: return "?";
  }
}

struct TokenOptions {
  std::string role;
  std::string label;
  std::string id;
  std::uint64_t lifetime_s = 0;
  std::string cell;
  bool json = false;
};

int RunTokenCreate(Client& c, const TokenOptions& o) {
  v1::CreateTokenRequest req;
  req.set_role(ParseRole(o.role));
  req.set_label(o.label);
  req.set_lifetime_s(o.lifetime_s);
  req.set_cell(o.cell);
  v1::CreateTokenResponse resp;
  client::CheckStatus(c.stub().CreateToken(c.Call().get(), req, &resp));
  if (o.json) {
    PrintJson(resp);
  } else {
    // The secret alone on stdout (TOKEN=$(skillctl token create cell)); what it is on stderr.
    const v1::TokenInfo& info = resp.info();
    std::fprintf(stderr, "created token %s (role %s%s%s%s%s%s%s); its secret is shown only this once:\n",
                 info.id().c_str(), RoleName(info.role()), o.label.empty() ? "" : ", label ", o.label.c_str(),
                 info.cell().empty() ? "" : ", bound to cell ", info.cell().c_str(),
                 info.expires_at().empty() ? ", never expires" : ", expires at ", info.expires_at().c_str());
    std::printf("%s\n", resp.token().c_str());
  }
  return kExitOk;
}

int RunTokenList(Client& c, bool json) {
  v1::ListTokensResponse resp;
  client::CheckStatus(c.stub().ListTokens(c.Call().get(), v1::ListTokensRequest(), &resp));
  if (json) {
    PrintJson(resp);
    return kExitOk;
  }
  std::printf("%-24s %-12s %-8s %-24s %-24s %-16s %s\n", "ID", "ROLE", "REVOKED", "CREATED", "EXPIRES", "CELL",
              "LABEL");
  for (const v1::TokenInfo& t : resp.tokens()) {
    std::printf("%-24s %-12s %-8s %-24s %-24s %-16s %s\n", t.id().c_str(), RoleName(t.role()),
                t.revoked() ? "yes" : "no", t.created_at().c_str(),
                t.expires_at().empty() ? "never" : t.expires_at().c_str(), t.cell().empty() ? "-" : t.cell().c_str(),
                t.label().c_str());
  }
  return kExitOk;
}

int RunTokenRevoke(Client& c, const std::string& id) {
  v1::RevokeTokenRequest req;
  req.set_id(id);
  v1::TokenInfo info;
  client::CheckStatus(c.stub().RevokeToken(c.Call().get(), req, &info));
  std::printf("revoked token %s (role %s)\n", info.id().c_str(), RoleName(info.role()));
  return kExitOk;
}

// ---- backup ---------------------------------------------------------------------------------------------------

int RunBackup(Client& c, const std::string& out) {
  std::error_code ec;
  if (std::filesystem::exists(out, ec)) throw client::InputError("--out: " + out + " exists; not overwriting it");
  // Received into OUT.partial, made durable, then renamed: OUT appears only complete.
  const std::string partial = out + ".partial";
  std::FILE* f = std::fopen(partial.c_str(), "wbx");
  if (f == nullptr) throw client::InputError("--out: cannot create " + partial);
  struct Cleanup {
    std::FILE* f;
    std::string path;
    bool done = false;
    ~Cleanup() {
      if (f != nullptr) std::fclose(f);
      if (!done) std::remove(path.c_str());
    }
  } cleanup{f, partial};

  auto ctx = c.LongCall();
  auto reader = c.stub().Backup(ctx.get(), v1::BackupRequest());
  v1::FileChunk chunk;
  double received = 0.0;
  bool complete = false;
  while (reader->Read(&chunk)) {
    if (!chunk.data().empty() && std::fwrite(chunk.data().data(), 1, chunk.data().size(), f) != chunk.data().size()) {
      ctx->TryCancel();
      reader->Finish();
      throw client::InputError("--out: " + partial + ": write error");
    }
    received += static_cast<double>(chunk.data().size());
    complete = chunk.last();
    ShowProgress("backup: " + Bytes(received) + " received");
  }
  EndProgress();
  client::CheckStatus(reader->Finish());
  if (!complete) {
    client::CheckStatus(grpc::Status(grpc::StatusCode::DATA_LOSS, "the backup stream ended before its last chunk"));
  }
  if (std::fflush(f) != 0 || ::fsync(fileno(f)) != 0) throw client::InputError("--out: " + partial + ": write error");
  std::fclose(cleanup.f);
  cleanup.f = nullptr;
  if (std::filesystem::exists(out, ec)) throw client::InputError("--out: " + out + " appeared meanwhile; not overwriting it");
  std::filesystem::rename(partial, out, ec);
  if (ec) throw client::InputError("--out: cannot rename " + partial + " to " + out + ": " + ec.message());
  cleanup.done = true;
  std::printf("backup of the skill library: %s written to %s\n", Bytes(received).c_str(), out.c_str());
  return kExitOk;
}


// ---- execution ------------------------------------------------------------------------------------------------

// The reports of one plan, or of every plan when `plan` is empty (the server lists them by plan, then by id).
v1::ListExecutionsResponse ListReports(Client& c, const std::string& plan) {
  v1::ListExecutionsRequest req;
  req.set_plan_id(plan);
  v1::ListExecutionsResponse resp;
  client::CheckStatus(c.stub().ListExecutions(c.Call().get(), req, &resp));
  return resp;
}

int Succeeded(const v1::ExecutionReport& e) {
  int n = 0;
  for (const v1::OperationOutcome& op : e.operations()) n += op.outcome() == v1::OUTCOME_SUCCEEDED ? 1 : 0;
  return n;
}

struct ExecutionOptions {
  std::string plan;
  std::uint64_t id = 0;
  bool json = false;
};

int RunExecutionList(Client& c, const ExecutionOptions& o) {
  const v1::ListExecutionsResponse resp = ListReports(c, o.plan);
  if (o.json) {
    PrintJson(resp);
    return kExitOk;
  }
  std::printf("%d execution report(s)%s%s\n", resp.executions_size(), o.plan.empty() ? "" : " of plan ",
              o.plan.c_str());
  if (resp.executions_size() == 0) return kExitOk;
  std::printf("%8s %-36s %-16s %-20s %s\n", "ID", "PLAN", "CELL", "CREATED", "SUCCEEDED");
  for (const v1::ExecutionReport& e : resp.executions()) {
    std::printf("%8" PRIu64 " %-36s %-16s %-20s %d of %d\n", e.id(), e.plan_id().c_str(), Or(e.cell(), "-").c_str(),
                e.created_at().c_str(), Succeeded(e), e.operations_size());
  }
  return kExitOk;
}

int RunExecutionShow(Client& c, const ExecutionOptions& o) {
  const v1::ListExecutionsResponse resp = ListReports(c, o.plan);
  const v1::ExecutionReport* found = nullptr;
  for (const v1::ExecutionReport& e : resp.executions()) {
    if (e.id() == o.id) found = &e;
  }
  if (found == nullptr) {
    client::CheckStatus(grpc::Status(grpc::StatusCode::NOT_FOUND,
                                     "execution " + std::to_string(o.id) + " not found" +
                                         (o.plan.empty() ? "" : " among the reports of plan '" + o.plan + "'") + " (" +
                                         std::to_string(resp.executions_size()) + " reports listed)"));
  }
  const v1::ExecutionReport& e = *found;
  if (o.json) {
    PrintJson(e);
    return kExitOk;
  }
  std::printf("execution %" PRIu64 " of plan %s by cell %s, reported %s: %d of %d operations succeeded\n", e.id(),
              e.plan_id().c_str(), Or(e.cell(), "?").c_str(), Or(e.created_at(), "?").c_str(), Succeeded(e),
              e.operations_size());
  double total = 0.0;
  for (const v1::OperationOutcome& op : e.operations()) {
    std::printf("  operation %u: %-11s %7.3f s%s%s\n", op.operation(), OutcomeName(op.outcome()), op.seconds(),
                op.reason().empty() ? "" : "  ", op.reason().c_str());
    total += op.seconds();
  }
  std::printf("  %.3f s in all\n", total);
  return kExitOk;
}

}  // namespace

void AddAdminCommands(CLI::App& app, const Options& g) {
  // token
  CLI::App* token = Group(app, "token", "Access tokens of the skill server (operator): create, list, revoke");
  {
    auto o = std::make_shared<TokenOptions>();
    CLI::App* create = token->add_subcommand(
        "create", "create a token for ROLE: demonstrator (upload, learn), cell (generalise, plan, generate, report, "
                  "read) or operator (everything); prints its secret once, alone on stdout");
    create->add_option("role", o->role, "demonstrator, cell or operator")->required();
    create->add_option("--label", o->label, "who or what it is for");
    create->add_option("--lifetime", o->lifetime_s, "seconds until it expires (default 0: never; the server's "
                                                    "limits.max_token_lifetime_s bounds it)");
    create->add_option("--cell", o->cell, "cell tokens: the cell name it is bound to (its execution reports may name "
                                          "no other cell)");
    create->add_flag("--json", o->json, "print {\"token\", \"info\"} as JSON");
    create->callback(Online(g, [o](Client& c) { return RunTokenCreate(c, *o); }));

    auto json = std::make_shared<bool>(false);
    CLI::App* list = token->add_subcommand("list", "list the tokens (never their secrets)");
    list->add_flag("--json", *json, "print {\"tokens\": [...]}");
    list->callback(Online(g, [json](Client& c) { return RunTokenList(c, *json); }));

    auto id = std::make_shared<std::string>();
    CLI::App* revoke = token->add_subcommand("revoke", "revoke a token by its id");
    revoke->add_option("id", *id, "token id, as token list shows it")->required();
    revoke->callback(Online(g, [id](Client& c) { return RunTokenRevoke(c, *id); }));
  }

  // backup
  auto out = std::make_shared<std::string>();
  CLI::App* backup = app.add_subcommand("backup", "An online backup of the skill server's library (SQLite) to a file "
                                                  "(operator); never overwrites a file");
  backup->add_option("--out", *out, "file to write (must not exist)")->required();
  backup->callback(Online(g, [out](Client& c) { return RunBackup(c, *out); }));

  // execution
  CLI::App* execution = Group(app, "execution", "Execution reports the cells sent to the skill server: list, show");
  {
    auto l = std::make_shared<ExecutionOptions>();
    CLI::App* list = execution->add_subcommand("list", "list the execution reports, of one plan or of all");
    list->add_option("--plan", l->plan, "only the reports of this plan (plan --store prints its id)");
    list->add_flag("--json", l->json, "print {\"executions\": [...]}");
    list->callback(Online(g, [l](Client& c) { return RunExecutionList(c, *l); }));

    auto s = std::make_shared<ExecutionOptions>();
    CLI::App* show = execution->add_subcommand("show", "show one execution report: outcome, time and reason per "
                                                       "operation");
    show->add_option("id", s->id, "execution id (execution list shows them)")->required();
    show->add_option("--plan", s->plan, "the plan it belongs to (default: look among all)");
    show->add_flag("--json", s->json, "print the skill.v1.ExecutionReport as JSON");
    show->callback(Online(g, [s](Client& c) { return RunExecutionShow(c, *s); }));
  }
}

}  // namespace skill::skillctl::online
