// scara-sim's gRPC services: scara.v1.Controller over a sim::Controller, and the simulator-only
// scara.sim.v1.Scenario. The handlers validate and convert, then call the controller; no control logic here.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <spdlog/spdlog.h>

#include "vision/camera.h"
#include "scara/sim/v1/scenario.grpc.pb.h"
#include "scara/v1/controller.grpc.pb.h"
#include "sim/controller.h"
#include "sim/top_camera.h"

namespace skill::sim {

class StreamReactor;

/// What the scenario's fault injection asks of the setpoint stream (see scara.sim.v1.InjectFaultRequest).
struct StreamFaults {
  std::uint32_t drop_batches = 0;
  std::uint32_t delay_batches = 0;
  double delay_s = 0.0;
  double stall_s = 0.0;
};

/// What the scenario's fault injection asks of the camera: the next `hidden_captures` captures render the cell
/// without peg `hidden_peg` (see scara.sim.v1.InjectFaultRequest).
struct CaptureFaults {
  std::uint32_t hidden_captures = 0;
  int hidden_peg = 0;
};

/// State shared by the two services and the stream reactor: the controller, the camera, the open stream,
/// the pending fault injections, and a ticker thread that sends the open stream's state every ~20 ms and
/// releases delayed batches and stalls.
class SimShared {
 public:
  SimShared(Controller& controller, std::shared_ptr<spdlog::logger> log);
  ~SimShared();
  SimShared(const SimShared&) = delete;
  SimShared& operator=(const SimShared&) = delete;

  /// Stops the ticker (before the server is destroyed).
  void StopTicker();

  Controller& controller;
  std::shared_ptr<spdlog::logger> log;
  /// Made on first use (its per-pixel caches take a moment and ~40 MB), with look().
  const TopCamera& camera();

  /// How the cell's camera looks (scara-sim --scenes). Set before the services start.
  void set_look(const CameraLook& look) { look_ = look; }
  const CameraLook& look() const { return look_; }
  /// The layout a scenario asks for: a random one is RandomScene, or with the photographic look
  /// PhotoRandomLayout (the base turned no more than 30 deg, as the photographic scenes).
  CellScene RandomLayout(std::uint64_t seed) const;
  /// With the photographic look: draws the exposure of the scene just loaded from `shot_seed` (flicker,
  /// gradient, noise, blur, JPEG, a distractor: sim::PhotoShotOf), kept until the next scene. The camera stays
  /// at its calibrated height (the server knows one calibration). The rendered look keeps the scene's lighting.
  void SetExposure(const CellScene& layout, std::uint64_t shot_seed);
  /// The camera image of `scene` (the world now) with the exposure of the loaded scene, PNG-encoded (8-bit BGR,
  /// width() x height() of the camera). The last image is kept: a capture of an unchanged world (the same
  /// scene, lighting and exposure) returns it without rendering again (a photographic frame takes 2-13 s on a
  /// loaded 2-core machine, and a cell controller captures the scene its operator has just looked at).
  std::shared_ptr<const std::string> CapturePng(const CellScene& scene);

  std::recursive_mutex mu;         // guards active, faults and capture_faults
  StreamReactor* active = nullptr;  // the open setpoint stream
  StreamFaults faults;
  CaptureFaults capture_faults;

 private:
  std::mutex camera_mu_;
  std::unique_ptr<TopCamera> camera_;
  CameraLook look_;
  std::mutex exposure_mu_;
  std::optional<Lighting> exposure_lighting_;  // the photographic look: the loaded scene's draw
  CameraFaults exposure_faults_;
  std::mutex capture_mu_;                      // one render at a time; guards the two below
  std::vector<double> captured_key_;           // what the last capture showed (see CapturePng)
  std::shared_ptr<const std::string> captured_png_;
  std::atomic<bool> stop_{false};
  std::thread ticker_;
};

class ControllerServiceImpl final : public scara::v1::Controller::CallbackService {
 public:
  explicit ControllerServiceImpl(SimShared& shared) : shared_(shared) {}

  grpc::ServerBidiReactor<scara::v1::SetpointBatch, scara::v1::ControllerState>* Stream(
      grpc::CallbackServerContext* ctx) override;
  grpc::ServerUnaryReactor* GetState(grpc::CallbackServerContext* ctx, const scara::v1::GetStateRequest* req,
                                     scara::v1::ControllerState* resp) override;
  grpc::ServerUnaryReactor* Stop(grpc::CallbackServerContext* ctx, const scara::v1::StopRequest* req,
                                 scara::v1::ControllerState* resp) override;
  grpc::ServerUnaryReactor* Reset(grpc::CallbackServerContext* ctx, const scara::v1::ResetRequest* req,
                                  scara::v1::ControllerState* resp) override;
  grpc::ServerUnaryReactor* SetGripper(grpc::CallbackServerContext* ctx, const scara::v1::SetGripperRequest* req,
                                       scara::v1::ControllerState* resp) override;
  grpc::ServerUnaryReactor* Capture(grpc::CallbackServerContext* ctx, const scara::v1::CaptureRequest* req,
                                    scara::v1::CaptureResponse* resp) override;

 private:
  SimShared& shared_;
};

class ScenarioServiceImpl final : public scara::sim::v1::Scenario::CallbackService {
 public:
  explicit ScenarioServiceImpl(SimShared& shared) : shared_(shared) {}

  grpc::ServerUnaryReactor* LoadScenario(grpc::CallbackServerContext* ctx, const scara::sim::v1::LoadScenarioRequest* req,
                                         scara::sim::v1::WorldState* resp) override;
  grpc::ServerUnaryReactor* GetWorld(grpc::CallbackServerContext* ctx, const scara::sim::v1::GetWorldRequest* req,
                                     scara::sim::v1::WorldState* resp) override;
  grpc::ServerUnaryReactor* InjectFault(grpc::CallbackServerContext* ctx, const scara::sim::v1::InjectFaultRequest* req,
                                        scara::sim::v1::InjectFaultResponse* resp) override;

 private:
  SimShared& shared_;
};

/// The controller's state as the wire message.
void ToProto(const ControllerState& state, scara::v1::ControllerState* out);

}  // namespace skill::sim
