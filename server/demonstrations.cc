// SkillServiceImpl: demonstrations (upload, list, get, delete).
#include "server/service.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "learning/operations.h"
#include "learning/segment.h"
#include "core/error.h"
#include "server/call_reactors.h"
#include "server/conversions.h"
#include "server/request_fields.h"

namespace skill::server {

namespace {

// ---- UploadDemonstration: header, then sample chunks ---------------------------------------------------------
class UploadReactor final : public grpc::ServerReadReactor<v1::UploadDemonstrationRequest> {
 public:
  UploadReactor(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, v1::DemonstrationInfo* response)
      : service_(service), response_(response), log_(service->log(), "UploadDemonstration", ctx) {
    try {
      service->Authorize(ctx, "UploadDemonstration", log_.caller());
    } catch (const std::exception& e) {
      Finish(ToStatus(e));
      return;
    }
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      Complete();
      return;
    }
    try {
      Accept();
    } catch (const std::exception& e) {
      Finish(ToStatus(e));
      return;
    }
    request_.Clear();
    StartRead(&request_);
  }

  void OnDone() override {
    log_.Done(final_);
    delete this;
  }
  void OnCancel() override {}

 private:
  void Finish(const grpc::Status& status) {
    final_ = status;
    grpc::ServerReadReactor<v1::UploadDemonstrationRequest>::Finish(status);
  }

  void Accept() {
    ++messages_;
    const Limits& limits = service_->config().limits;
    if (request_.has_header()) {
      if (have_header_) InvalidArgument("header: given twice (message " + std::to_string(messages_) + ")");
      have_header_ = true;
      const v1::DemonstrationHeader& h = request_.header();
      CheckName(h.skill(), "header.skill", limits.max_name_length);
      if (h.frame() != v1::FRAME_BASE && h.frame() != v1::FRAME_CAMERA) {
        InvalidArgument("header.frame: " + std::to_string(static_cast<int>(h.frame())) +
                        " is not FRAME_BASE or FRAME_CAMERA");
      }
      if (!h.units().empty() && h.units() != "m") InvalidArgument("header.units: '" + h.units() + "', only \"m\" is accepted");
      if (!std::isfinite(h.rate_hz()) || h.rate_hz() < 0) InvalidArgument("header.rate_hz: " + std::to_string(h.rate_hz()) + " must be finite and >= 0");
      if (h.has_up()) {
        const v1::Vector3& up = h.up();
        // (0, 0, 0) means "not known": the splitter estimates it from the data, with a warning.
        if (!std::isfinite(up.x()) || !std::isfinite(up.y()) || !std::isfinite(up.z())) {
          InvalidArgument("header.up: (" + std::to_string(up.x()) + ", " + std::to_string(up.y()) + ", " +
                          std::to_string(up.z()) + ") is not a finite direction (0,0,0: not known)");
        }
      }
      if (h.expected_samples() > limits.max_samples) {
        Fail(StatusCode::RESOURCE_EXHAUSTED, "header.expected_samples: " + std::to_string(h.expected_samples()) +
                                                 " over the limit of " + std::to_string(limits.max_samples));
      }
      header_ = h;
      return;
    }
    if (!request_.has_samples()) InvalidArgument("message " + std::to_string(messages_) + ": neither header nor samples");
    if (!have_header_) InvalidArgument("samples: message " + std::to_string(messages_) + " came before the header");
    const v1::Samples& s = request_.samples();
    const int n = s.t_size();
    if (s.x_size() != n || s.y_size() != n || s.z_size() != n) {
      InvalidArgument("samples: chunk " + std::to_string(messages_ - 1) + " has " + std::to_string(n) + " t, " +
                      std::to_string(s.x_size()) + " x, " + std::to_string(s.y_size()) + " y, " +
                      std::to_string(s.z_size()) + " z values");
    }
    if (samples_.t_size() + static_cast<std::int64_t>(n) > limits.max_samples) {
      Fail(StatusCode::RESOURCE_EXHAUSTED, "samples: more than the limit of " + std::to_string(limits.max_samples));
    }
    for (int i = 0; i < n; ++i) {
      const int index = samples_.t_size();
      const double t = s.t(i), x = s.x(i), y = s.y(i), z = s.z(i);
      if (!std::isfinite(t) || !std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) {
        InvalidArgument("samples[" + std::to_string(index) + "]: (" + std::to_string(t) + ", " + std::to_string(x) +
                        ", " + std::to_string(y) + ", " + std::to_string(z) + ") is not finite");
      }
      if (index > 0 && !(t > samples_.t(index - 1))) {
        InvalidArgument("samples[" + std::to_string(index) + "].t: " + std::to_string(t) +
                        " s does not increase (previous " + std::to_string(samples_.t(index - 1)) + " s)");
      }
      samples_.add_t(t);
      samples_.add_x(x);
      samples_.add_y(y);
      samples_.add_z(z);
    }
  }

  void Complete() {
    try {
      if (!have_header_) InvalidArgument("header: missing (the stream was empty or held only samples)");
      if (samples_.t_size() < 3) {
        InvalidArgument("samples: " + std::to_string(samples_.t_size()) + ", a demonstration needs at least 3");
      }
      if (header_.expected_samples() != 0 && header_.expected_samples() != static_cast<std::uint32_t>(samples_.t_size())) {
        InvalidArgument("samples: " + std::to_string(samples_.t_size()) + " received, the header announced " +
                        std::to_string(header_.expected_samples()));
      }
      v1::DemonstrationInfo info;
      info.set_skill(header_.skill());
      info.set_frame(header_.frame());
      info.set_units("m");
      info.set_rate_hz(header_.rate_hz());
      info.set_source(header_.source());
      if (header_.has_up()) *info.mutable_up() = header_.up();
      // Duplicates (issue 15): the same content uploaded again is answered with the stored demonstration and
      // `duplicate` set, not stored twice: a retried upload is idempotent.
      *response_ = service_->library().demonstrations().AddUnlessDuplicate(info, samples_);
      // What the recording holds, in its own frame with its own up: the operations the splitter finds and
      // whether the data's gravity axis agrees with the up given.
      if (samples_.t_size() >= 4) {
        try {
          const learning::Trajectory tr = ToTrajectory(samples_);
          learning::OperationSplitParams split;
          if (header_.rate_hz() > 0.0) split.segmentation.rate_hz = header_.rate_hz();
          const learning::ResolvedUp up = learning::ResolveUp(tr, UpOf(info), split);
          split.up = up.up;
          const learning::RecordingOperations ops = learning::FindOperations(tr, split);
          response_->set_operations(static_cast<std::uint32_t>(ops.operations.size()));
          std::size_t segmented = 0;
          for (const learning::Operation& op : ops.operations) segmented += op.segmentation.ok ? 1 : 0;
          if (segmented < ops.operations.size()) {
            response_->add_warnings(std::to_string(ops.operations.size() - segmented) + " of " +
                                    std::to_string(ops.operations.size()) +
                                    " operations do not segment into three phases (first: " +
                                    std::find_if(ops.operations.begin(), ops.operations.end(),
                                                 [](const learning::Operation& op) { return !op.segmentation.ok; })
                                        ->segmentation.problem +
                                    ")");
          }
          if (!up.warning.empty()) response_->add_warnings(up.warning);
        } catch (const learning::LearningError& e) {
          response_->add_warnings(std::string("not analysed: ") + e.what());
        }
      }
      Finish(grpc::Status::OK);
    } catch (const std::exception& e) {
      Finish(ToStatus(e));
    }
  }

  SkillServiceImpl* service_;
  v1::DemonstrationInfo* response_;
  CallLog log_;
  v1::UploadDemonstrationRequest request_;
  v1::DemonstrationHeader header_;
  v1::Samples samples_;
  bool have_header_ = false;
  int messages_ = 0;
  grpc::Status final_;
};

}  // namespace

// ---- demonstrations --------------------------------------------------------------------------------------------

grpc::ServerReadReactor<v1::UploadDemonstrationRequest>* SkillServiceImpl::UploadDemonstration(
    grpc::CallbackServerContext* ctx, v1::DemonstrationInfo* response) {
  return new UploadReactor(this, ctx, response);
}

grpc::ServerUnaryReactor* SkillServiceImpl::ListDemonstrations(grpc::CallbackServerContext* ctx,
                                                               const v1::ListDemonstrationsRequest* req,
                                                               v1::ListDemonstrationsResponse* resp) {
  return Unary(this, ctx, "ListDemonstrations", [&](const Caller&) {
    for (auto& d : library_.demonstrations().List(req->skill())) *resp->add_demonstrations() = std::move(d);
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::GetDemonstration(grpc::CallbackServerContext* ctx,
                                                             const v1::GetDemonstrationRequest* req,
                                                             v1::Demonstration* resp) {
  return Unary(this, ctx, "GetDemonstration", [&](const Caller&) { *resp = library_.demonstrations().Get(req->id()); });
}

grpc::ServerUnaryReactor* SkillServiceImpl::DeleteDemonstration(grpc::CallbackServerContext* ctx,
                                                                const v1::DeleteDemonstrationRequest* req,
                                                                v1::DeleteResponse* resp) {
  return Unary(this, ctx, "DeleteDemonstration", [&](const Caller&) {
    library_.demonstrations().Delete({req->id()});
    resp->set_deleted(1);
  });
}

}  // namespace skill::server
