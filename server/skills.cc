// SkillServiceImpl: skills (learn, get, list, export, import, delete, pin).
#include "server/service.h"

#include <algorithm>
#include <optional>
#include <string>
#include <vector>

#include "codec/skill_codec.h"
#include "codec/stored_record.h"
#include "codec/task_codec.h"
#include "learning/operations.h"
#include "learning/segment.h"
#include "storage/error.h"
#include "core/error.h"
#include "server/call_reactors.h"
#include "server/conversions.h"
#include "server/request_fields.h"

namespace skill::server {

// ---- skills ----------------------------------------------------------------------------------------------------

void SkillServiceImpl::LearnSkill(grpc::CallbackServerContext* ctx, const v1::LearnSkillRequest* req,
                                  std::shared_ptr<QueueWriter<v1::LearnSkillEvent>> writer) {
  const v1::LearnSkillRequest request = *req;
  Stream(
      learning_pool_, ctx, std::move(writer), [this, request, ctx](const Caller&, QueueWriter<v1::LearnSkillEvent>* out) {
        CheckName(request.skill(), "skill", config_.limits.max_name_length);
        if (request.has_parameters()) CheckLearningParameters(request.parameters(), config_.limits);
        const auto progress = [out](const char* stage, double fraction) {
          v1::LearnSkillEvent e;
          e.mutable_progress()->set_stage(stage);
          e.mutable_progress()->set_fraction(fraction);
          out->Push(std::move(e));
        };
        progress("reading demonstrations", 0.0);
        std::vector<v1::Demonstration> demos = library_.demonstrations().GetAll(request.skill());
        if (!request.demonstrations().empty()) {
          std::vector<v1::Demonstration> chosen;
          for (std::uint64_t id : request.demonstrations()) {
            const auto it = std::find_if(demos.begin(), demos.end(), [id](const v1::Demonstration& d) { return d.info().id() == id; });
            if (it == demos.end()) Fail(StatusCode::NOT_FOUND, "demonstrations: " + std::to_string(id) + " is not a demonstration of skill '" + request.skill() + "'");
            chosen.push_back(*it);
          }
          demos = std::move(chosen);
        }
        if (demos.empty()) {
          Fail(StatusCode::FAILED_PRECONDITION, "skill '" + request.skill() + "' has 0 demonstrations; learning needs at "
                                                    "least 2 (operations of one or more recordings)");
        }
        std::vector<learning::Trajectory> trajectories;
        std::vector<std::string> names;
        // Where each demonstration learned from comes from: the stored recording and its operation's samples.
        struct Origin {
          std::uint64_t id;
          std::uint32_t operation, first, last;
        };
        std::vector<Origin> origins;
        std::vector<std::string> frame_warnings;
        learning::SkillLearningParams params;
        if (request.has_parameters()) params = codec::DecodeLearningParameters(request.parameters());
        // Paper 2.1: tracked hand positions in the camera frame are mapped into the robot base frame with the
        // hand-eye calibration (base_T_camera of the stored "default" calibration).
        std::optional<Eigen::Isometry3d> base_T_camera;
        for (const v1::Demonstration& d : demos) {
          learning::Trajectory tr = ToTrajectory(d.samples());
          Eigen::Vector3d up = UpOf(d.info());
          if (d.info().frame() == v1::FRAME_CAMERA) {
            if (!base_T_camera) {
              try {
                base_T_camera = codec::DecodeStored("calibration 'default'", [&] {
                                  return codec::DecodeCalibration(library_.calibrations().Get("default"));
                                }).base_T_camera;
              } catch (const storage::StorageError& e) {
                if (e.code() != storage::ErrorCode::kNotFound) throw;
                Fail(StatusCode::FAILED_PRECONDITION, "demonstration " + std::to_string(d.info().id()) +
                                                          " is in the camera frame and no calibration 'default' is "
                                                          "stored to map it into the base frame");
              }
            }
            for (Eigen::Index i = 0; i < tr.size(); ++i) {
              tr.x.row(i) = (*base_T_camera * Eigen::Vector3d(tr.x.row(i).transpose())).transpose();
            }
            // The camera's up as uploaded, in the base frame; unset: the base's own +z.
            up = d.info().has_up() ? Eigen::Vector3d(base_T_camera->linear() * up) : Eigen::Vector3d::UnitZ();
          }
          const std::string name = "demonstration " + std::to_string(d.info().id());
          // A recording is a recording: each operation of a multi-operation recording is a demonstration.
          learning::OperationSplitParams split;
          split.segmentation = params.segmentation;
          split.up = up;
          if (tr.size() < 4) {  // too short to split; the learner names it
            trajectories.push_back(std::move(tr));
            names.push_back(name);
            origins.push_back({d.info().id(), 1, 0, static_cast<std::uint32_t>(d.samples().t_size()) - 1});
            continue;
          }
          const learning::ResolvedUp resolved = learning::ResolveUp(tr, up, split);
          split.up = resolved.up;
          if (!resolved.warning.empty()) frame_warnings.push_back(name + ": " + resolved.warning);
          const learning::RecordingOperations ops = learning::FindOperations(tr, split);
          for (std::size_t k = 0; k < ops.operations.size(); ++k) {
            const learning::Operation& op = ops.operations[k];
            const auto first = static_cast<std::uint32_t>(op.first_sample), last = static_cast<std::uint32_t>(op.last_sample);
            if (ops.split) {
              trajectories.push_back(learning::OperationSamples(tr, op));
              names.push_back(name + " operation " + std::to_string(k + 1) + " (samples " + std::to_string(first) + ".." +
                              std::to_string(last) + ")");
            } else {
              trajectories.push_back(tr);
              names.push_back(name);
            }
            origins.push_back({d.info().id(), static_cast<std::uint32_t>(k + 1), first, last});
          }
        }
        if (trajectories.size() < 2) {
          Fail(StatusCode::FAILED_PRECONDITION, "skill '" + request.skill() + "' has " + std::to_string(demos.size()) +
                                                    " demonstration(s) holding " + std::to_string(trajectories.size()) +
                                                    " operation(s); learning needs at least 2");
        }
        if (ctx->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled");
        progress("segmenting, aligning, fitting GMM-GMR and DMPs", 0.1);
        // Learning stops inside its work when the client goes (cancels, or its deadline passes): issue 19.
        learning::SkillModel model = learning::LearnSkill(trajectories, params, names, [ctx] {
          if (ctx->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled during learning (the client cancelled or its deadline passed)");
        });
        model.warnings.insert(model.warnings.end(), frame_warnings.begin(), frame_warnings.end());
        if (ctx->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled");
        progress("storing", 0.95);
        v1::Skill skill = codec::EncodeSkill(model, request.skill(), names);
        for (int i = 0; i < skill.report().verdicts_size() && i < static_cast<int>(origins.size()); ++i) {
          v1::DemonstrationVerdict* v = skill.mutable_report()->mutable_verdicts(i);
          v->set_demonstration(origins[static_cast<std::size_t>(i)].id);
          v->set_operation(origins[static_cast<std::size_t>(i)].operation);
          v->set_first_sample(origins[static_cast<std::size_t>(i)].first);
          v->set_last_sample(origins[static_cast<std::size_t>(i)].last);
        }
        v1::LearnSkillEvent done;
        *done.mutable_skill() = library_.skills().Add(std::move(skill));
        models_.StoredSkill(done.skill().name(), done.skill().version());
        out->Push(std::move(done));
      });
}

grpc::ServerUnaryReactor* SkillServiceImpl::GetSkill(grpc::CallbackServerContext* ctx, const v1::GetSkillRequest* req,
                                                     v1::Skill* resp) {
  return Unary(this, ctx, "GetSkill", [&](const Caller&) { *resp = library_.skills().Get(req->skill(), req->version()); });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ListSkills(grpc::CallbackServerContext* ctx, const v1::ListSkillsRequest*,
                                                       v1::ListSkillsResponse* resp) {
  return Unary(this, ctx, "ListSkills", [&](const Caller&) {
    for (const storage::VersionSummary& s : library_.skills().List()) {
      v1::SkillSummary* out = resp->add_skills();
      out->set_name(s.name);
      out->set_latest_version(s.latest_version);
      out->set_pinned_version(s.pinned_version);
      out->set_versions(s.version_count);
      out->set_updated_at(s.latest_created_at);
      out->set_demonstrations(static_cast<std::uint32_t>(library_.demonstrations().List(s.name).size()));
    }
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ExportSkill(grpc::CallbackServerContext* ctx, const v1::GetSkillRequest* req,
                                                        v1::ExportResponse* resp) {
  return Unary(this, ctx, "ExportSkill", [&](const Caller&) {
    resp->set_json(codec::ToJson(library_.skills().Get(req->skill(), req->version())));
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ImportSkill(grpc::CallbackServerContext* ctx,
                                                        const v1::ImportSkillRequest* req, v1::Skill* resp) {
  // On the compute pool: the skill is decoded and checked (DecodeSkill) and the record written durably.
  return UnaryOnPool(this, compute_pool_, ctx, "ImportSkill", [this, req, resp](const Caller&) {
    v1::Skill skill;
    codec::ParseJson(req->json(), &skill, "json");
    if (!req->rename().empty()) skill.set_name(req->rename());
    CheckName(skill.name(), "name", config_.limits.max_name_length);
    CheckImportedDmps(skill, config_.limits);
    codec::DecodeSkill(skill);  // validates every field before it is stored
    skill.clear_created_at();  // stored now (storage stamps it), not when it was exported
    *resp = library_.skills().Add(std::move(skill));
    models_.StoredSkill(resp->name(), resp->version());
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::DeleteSkill(grpc::CallbackServerContext* ctx,
                                                        const v1::DeleteSkillRequest* req, v1::DeleteResponse* resp) {
  return Unary(this, ctx, "DeleteSkill", [&](const Caller&) {
    library_.skills().Delete(req->skill());
    models_.ForgetSkill(req->skill());
    resp->set_deleted(1);
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::PinSkill(grpc::CallbackServerContext* ctx, const v1::PinRequest* req,
                                                     v1::SkillSummary* resp) {
  return Unary(this, ctx, "PinSkill", [&](const Caller&) {
    const storage::VersionSummary s = PinAndSummarise(library_.skills(), *req);
    resp->set_name(s.name);
    resp->set_latest_version(s.latest_version);
    resp->set_pinned_version(s.pinned_version);
    resp->set_versions(s.version_count);
    resp->set_updated_at(s.latest_created_at);
  });
}

}  // namespace skill::server
