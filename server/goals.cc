// SkillServiceImpl: calibrations and goal generalisation.
#include "server/service.h"

#include <chrono>
#include <string>

#include "codec/stored_record.h"
#include "codec/task_codec.h"
#include "core/error.h"
#include "server/call_reactors.h"
#include "server/conversions.h"
#include "server/request_fields.h"

namespace skill::server {

// ---- calibration -------------------------------------------------------------------------------------------------

grpc::ServerUnaryReactor* SkillServiceImpl::PutCalibration(grpc::CallbackServerContext* ctx,
                                                           const v1::PutCalibrationRequest* req, v1::Calibration* resp) {
  return Unary(this, ctx, "PutCalibration", [&](const Caller&) {
    v1::Calibration c = req->calibration();
    if (c.name().empty()) c.set_name("default");
    CheckName(c.name(), "calibration.name", config_.limits.max_name_length);
    try {
      codec::DecodeCalibration(c);
    } catch (const learning::LearningError& e) {
      InvalidArgument(std::string("calibration.") + e.what());
    }
    c.clear_created_at();  // the server's clock, not the client's
    *resp = library_.calibrations().Put(std::move(c));
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::GetCalibration(grpc::CallbackServerContext* ctx,
                                                           const v1::GetCalibrationRequest* req, v1::Calibration* resp) {
  return Unary(this, ctx, "GetCalibration", [&](const Caller&) {
    *resp = library_.calibrations().Get(req->name().empty() ? "default" : req->name());
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ListCalibrations(grpc::CallbackServerContext* ctx,
                                                             const v1::ListCalibrationsRequest*,
                                                             v1::ListCalibrationsResponse* resp) {
  return Unary(this, ctx, "ListCalibrations", [&](const Caller&) {
    for (v1::Calibration& c : library_.calibrations().List()) *resp->add_calibrations() = std::move(c);
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::GeneralizeGoals(grpc::CallbackServerContext* ctx,
                                                            const v1::GeneralizeGoalsRequest* req,
                                                            v1::GeneralizedGoals* resp) {
  return UnaryOnPool(this, compute_pool_, ctx, "GeneralizeGoals", [this, req, resp](const Caller&) {
    const std::string calibration_name = req->calibration().empty() ? "default" : req->calibration();
    const learning::CameraCalibration calibration = codec::DecodeStored(
        "calibration '" + calibration_name + "'",
        [&] { return codec::DecodeCalibration(library_.calibrations().Get(calibration_name)); });
    const auto task = Task(req->task(), req->task_version(), nullptr);
    const cv::Mat image = DecodeRequestImage(req->image(), config_.limits, calibration);
    const auto start = Clock::now();
    *resp = codec::EncodeGoals(task->Generalise(image, calibration));
    v1::Timing* t = resp->add_timings();
    t->set_stage("generalise");
    t->set_seconds(std::chrono::duration<double>(Clock::now() - start).count());
  });
}

}  // namespace skill::server
