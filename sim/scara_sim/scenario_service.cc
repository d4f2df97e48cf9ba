// scara-sim's Scenario service (scara.sim.v1, the simulator's own API, never a real cell's): load an experiment's
// or a random scene, read the world's truth, inject a fault.
#include "sim/scara_sim/service.h"

#include <cstdint>
#include <string>

#include "core/error.h"
#include "sim/cell.h"
#include "sim/photo_scenes.h"
#include "sim/scara_sim/call_log.h"

namespace skill::sim {

namespace simv1 = ::scara::sim::v1;
using grpc::Status;
using grpc::StatusCode;

namespace {

void FillWorld(const Controller& controller, simv1::WorldState* out) {
  controller.WithWorld([&](const CellWorld& world) {
    const CellScene scene = world.scene();
    out->set_mode(world.mode());
    for (const PegStatus& p : world.pegs()) {
      simv1::PegTruth* t = out->add_pegs();
      t->set_peg(static_cast<std::uint32_t>(p.peg));
      t->set_name(PegName(p.peg));
      t->set_x(p.top_centre.x());
      t->set_y(p.top_centre.y());
      t->set_z(p.top_centre.z());
      t->set_yaw(p.yaw);
      t->set_in_hole(p.in_hole);
      t->set_held(p.held);
      t->set_tilt_rad(p.tilt_rad);
    }
    out->set_base_x(scene.base.x);
    out->set_base_y(scene.base.y);
    out->set_base_yaw(scene.base.yaw);
    out->set_clearance_m(scene.geometry.clearance_m);
    out->set_collisions(world.collisions());
  });
}

}  // namespace

grpc::ServerUnaryReactor* ScenarioServiceImpl::LoadScenario(grpc::CallbackServerContext* ctx,
                                                            const simv1::LoadScenarioRequest* req, simv1::WorldState* resp) {
  CallLog log(*shared_.log, "LoadScenario", ctx);
  CellScene scene;
  std::string what;
  std::uint64_t shot_seed = 0;
  try {
    switch (req->scene_case()) {
      case simv1::LoadScenarioRequest::kExperiment:
        if (req->experiment() < 1 || req->experiment() > 6) {
          return Finish(ctx, log, Status(StatusCode::INVALID_ARGUMENT,
                                         "experiment: " + std::to_string(req->experiment()) + " (1..6)"));
        }
        scene = ExperimentScene(static_cast<int>(req->experiment()), req->seed());
        // The photographic exposure as `skillctl simulate scenes --style photo --seed S` draws experiment e's.
        shot_seed = ExperimentShotSeed(static_cast<int>(req->experiment()), req->seed());
        what = "experiment=" + std::to_string(req->experiment()) + " seed=" + std::to_string(req->seed());
        break;
      case simv1::LoadScenarioRequest::kRandomSeed:
        scene = shared_.RandomLayout(req->random_seed());
        shot_seed = req->random_seed();
        what = "random_seed=" + std::to_string(req->random_seed());
        break;
      case simv1::LoadScenarioRequest::SCENE_NOT_SET:
        return Finish(ctx, log, Status(StatusCode::INVALID_ARGUMENT, "scene: set experiment (1..6) or random_seed"));
    }
  } catch (const learning::LearningError& e) {
    return Finish(ctx, log, Status(StatusCode::INVALID_ARGUMENT, e.what()));
  }
  const double clearance = req->clearance_m() == 0.0 ? CellGeometry{}.clearance_m : req->clearance_m();
  if (!std::isfinite(clearance) || clearance < 0.0 || clearance > 0.01) {
    return Finish(ctx, log, Status(StatusCode::INVALID_ARGUMENT,
                                   "clearance_m: " + std::to_string(req->clearance_m()) + " (0 < clearance <= 0.01 m)"));
  }
  scene.geometry.clearance_m = clearance;
  const ControlResult r = shared_.controller.LoadScene(scene);
  if (r.ok()) {
    try {
      shared_.SetExposure(scene, shot_seed);
    } catch (const learning::LearningError& e) {
      return Finish(ctx, log, Status(StatusCode::INTERNAL, std::string("exposure: ") + e.what()));
    }
    FillWorld(shared_.controller, resp);
  }
  return Finish(ctx, log, ToStatus(r), what + " clearance_m=" + std::to_string(clearance));
}

grpc::ServerUnaryReactor* ScenarioServiceImpl::GetWorld(grpc::CallbackServerContext* ctx, const simv1::GetWorldRequest*,
                                                        simv1::WorldState* resp) {
  CallLog log(*shared_.log, "GetWorld", ctx);
  FillWorld(shared_.controller, resp);
  return Finish(ctx, log, Status::OK);
}

grpc::ServerUnaryReactor* ScenarioServiceImpl::InjectFault(grpc::CallbackServerContext* ctx,
                                                           const simv1::InjectFaultRequest* req,
                                                           simv1::InjectFaultResponse*) {
  CallLog log(*shared_.log, "InjectFault", ctx);
  auto bad_seconds = [](double v) { return !std::isfinite(v) || v < 0.0 || v > 60.0; };
  if (bad_seconds(req->delay_s())) {
    return Finish(ctx, log, Status(StatusCode::INVALID_ARGUMENT, "delay_s: " + std::to_string(req->delay_s()) + " (0..60 s)"));
  }
  if (req->delay_batches() > 0 && req->delay_s() <= 0.0) {
    return Finish(ctx, log, Status(StatusCode::INVALID_ARGUMENT,
                                   "delay_s: must be > 0 with delay_batches = " + std::to_string(req->delay_batches())));
  }
  if (bad_seconds(req->stall_s())) {
    return Finish(ctx, log, Status(StatusCode::INVALID_ARGUMENT, "stall_s: " + std::to_string(req->stall_s()) + " (0..60 s)"));
  }
  if (req->hidden_captures() > 0 && req->hidden_peg() >= static_cast<std::uint32_t>(kPegCount)) {
    return Finish(ctx, log, Status(StatusCode::INVALID_ARGUMENT,
                                   "hidden_peg: " + std::to_string(req->hidden_peg()) + " (0.." +
                                       std::to_string(kPegCount - 1) + ")"));
  }
  if (req->hidden_captures() > 100) {
    return Finish(ctx, log, Status(StatusCode::INVALID_ARGUMENT,
                                   "hidden_captures: " + std::to_string(req->hidden_captures()) + " (0..100)"));
  }
  {
    std::lock_guard<std::recursive_mutex> lock(shared_.mu);
    if (req->hidden_captures() > 0) {
      shared_.capture_faults.hidden_captures = req->hidden_captures();
      shared_.capture_faults.hidden_peg = static_cast<int>(req->hidden_peg());
    }
    StreamFaults& f = shared_.faults;
    f.drop_batches += req->drop_batches();
    if (req->delay_batches() > 0) {
      f.delay_batches += req->delay_batches();
      f.delay_s = req->delay_s();
    }
    if (req->stall_s() > 0.0) f.stall_s = req->stall_s();
  }
  if (req->collision()) shared_.controller.InjectCollision("injected by Scenario.InjectFault");
  std::ostringstream detail;
  detail << "drop_batches=" << req->drop_batches() << " delay_batches=" << req->delay_batches()
         << " delay_s=" << req->delay_s() << " stall_s=" << req->stall_s() << " collision=" << req->collision()
         << " hidden_captures=" << req->hidden_captures() << " hidden_peg=" << req->hidden_peg();
  return Finish(ctx, log, Status::OK, detail.str());
}
}  // namespace skill::sim
