// scara-sim: the simulated SCARA cell behind scara.v1.Controller and scara.sim.v1.Scenario (issue 5).
//   scara-sim --listen HOST:PORT --mode kinematic|physics [--rate 500] [--speed 1] [--experiment N] [--seed S]
//             [--random-seed S] [--clearance M] [--log-level info]
// Prints "listening on HOST:PORT" on stdout once it serves (port 0 picks a free one). SIGINT / SIGTERM stop it.
//
// The control loop runs on its own thread, one Controller::Tick per period, paced with clock_nanosleep
// (TIMER_ABSTIME, CLOCK_MONOTONIC) so that lateness does not accumulate. --speed K runs the controller's clock
// K times faster than the wall clock; 0 runs it as fast as the world steps (lateness is measured at K = 1 only),
// waiting for the setpoint stream while a motion has too little buffered to go on at full pace.
// The arm starts at HomeJoints() (sim/controller.h): stretched along +x at Z = 0.15 m, on both elbow branches.
#include <pthread.h>
#include <sched.h>
#include <time.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>

#include "cli/conventions.h"
#include "cli/logging.h"
#include "core/error.h"
#include "sim/cell.h"
#include "sim/controller.h"
#include "sim/photo_scenes.h"
#include "sim/scara_sim/service.h"
#if __has_include("sim/physics/physics_world.h")
#include "sim/physics/physics_world.h"
#define SCARA_SIM_HAS_PHYSICS 1
#endif

namespace {

void AddNanoseconds(timespec* t, long long ns) {
  const long long total = static_cast<long long>(t->tv_nsec) + ns;
  t->tv_sec += static_cast<time_t>(total / 1000000000LL);
  t->tv_nsec = static_cast<long>(total % 1000000000LL);
}

double Seconds(const timespec& t) { return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec); }

// Ticks `controller` every period (scaled by `speed`) until `stop`. A paced loop asks for real-time scheduling
// (SCHED_FIFO, as an arm's controller runs), so that other work on the machine does not make its ticks late; it
// sets `realtime` to whether it got it (root or CAP_SYS_NICE; otherwise it runs at normal priority).
void ControlLoop(skill::sim::Controller& controller, double speed, const std::atomic<bool>& stop,
                 std::atomic<int>* realtime) {
  const long long wall_period_ns =
      speed > 0.0 ? static_cast<long long>(std::llround(1e9 * controller.period() / speed)) : 0;
  if (wall_period_ns > 0) {  // never for the unpaced loop: it would take a core from everything else
    sched_param param{};
    param.sched_priority = std::min(50, sched_get_priority_max(SCHED_FIFO));
    realtime->store(pthread_setschedparam(pthread_self(), SCHED_FIFO, &param) == 0 ? 1 : 0);
  } else {
    realtime->store(0);
  }
  timespec next{};
  clock_gettime(CLOCK_MONOTONIC, &next);
  constexpr double kUnpacedPatience = 0.25;  // s of wall time
  double waiting_since = -1.0;  // unpaced: since when the controller has been waiting for setpoints
  while (!stop.load(std::memory_order_relaxed)) {
    double lateness = -1.0;
    if (wall_period_ns > 0) {
      AddNanoseconds(&next, wall_period_ns);
      while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr) == EINTR) {
      }
      timespec now{};
      clock_gettime(CLOCK_MONOTONIC, &now);
      if (speed == 1.0) lateness = Seconds(now) - Seconds(next);
      // After a long stall (a debugger, a suspended process) start a fresh schedule instead of racing.
      if (Seconds(now) - Seconds(next) > 0.5) next = now;
    } else {
      // As fast as possible; but an idle controller without a stream needs no spinning core.
      const skill::sim::ControllerState s = controller.State();
      if (s.mode == skill::sim::ControllerMode::kIdle && !s.stream_open) {
        std::this_thread::sleep_for(std::chrono::microseconds(200));
      }
      // Unpaced, the controller's clock waits for the stream instead of running past it (which would starve
      // and brake the arm at every batch): while a motion has too little buffered to go on at full pace, no
      // tick. If setpoints stop coming for kUnpacedPatience of wall time, it ticks on and the watchdog holds
      // the arm as a real controller's would.
      if (controller.AwaitingSetpoints()) {
        timespec now{};
        clock_gettime(CLOCK_MONOTONIC, &now);
        if (waiting_since < 0.0) waiting_since = Seconds(now);
        if (Seconds(now) - waiting_since < kUnpacedPatience) {
          std::this_thread::sleep_for(std::chrono::microseconds(50));
          continue;
        }
      } else {
        waiting_since = -1.0;
      }
    }
    controller.Tick(lateness);
  }
}

}  // namespace

int main(int argc, char** argv) {
  // Block the stop signals before any thread starts, so that only the waiter below receives them.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  CLI::App app{"scara-sim: the simulated SCARA cell (scara.v1.Controller and scara.sim.v1.Scenario)"};
  skill::cli::Prepare(app, "scara-sim");
  skill::cli::LogOptions log_options;
  std::string listen = "127.0.0.1:50061", mode = "kinematic", scenes = "rendered";
  std::vector<int> plain_pegs{3};
  double rate = 500.0, speed = 1.0, clearance = 0.002;
  int experiment = 0;
  std::uint64_t seed = 1, random_seed = 0;
  bool allow_remote = false;
  app.add_option("--listen", listen, "HOST:PORT to listen on (port 0 picks a free one; loopback unless --allow-remote)");
  app.add_flag("--allow-remote", allow_remote,
               "accept a non-loopback --listen: the controller API is plaintext and unauthenticated (an isolated cell "
               "network only)");
  app.add_option("--mode", mode, "kinematic or physics")->check(CLI::IsMember({"kinematic", "physics"}));
  app.add_option("--rate", rate, "control rate, Hz")->check(CLI::Range(10.0, 10000.0));
  app.add_option("--speed", speed, "controller clock / wall clock; 0 = as fast as possible")->check(CLI::Range(0.0, 1000.0));
  auto* experiment_option =
      app.add_option("--experiment", experiment, "initial scene: the paper's experiment 1..6")->check(CLI::Range(1, 6));
  app.add_option("--seed", seed, "the experiment's draw (as skillctl simulate scenes --seed)");
  auto* random_option = app.add_option("--random-seed", random_seed, "initial scene: a seeded random layout");
  app.add_option("--clearance", clearance, "hole clearance, m")->check(CLI::Range(0.0, 0.01));
  app.add_option("--scenes", scenes,
                 "how the top camera sees the cell: rendered (the drawn cell) or photo (textures from real photographs "
                 "and a real camera's faults, as `skillctl simulate scenes --style photo`: flicker, gradient, noise, "
                 "blur, JPEG and a distractor drawn per scene; random layouts with the base within 30 deg; the camera "
                 "at its calibrated height)")
      ->check(CLI::IsMember({"rendered", "photo"}))
      ->capture_default_str();
  app.add_option("--plain-pegs", plain_pegs, "--scenes photo: pegs (0..3) with a plain, low-texture top")
      ->check(CLI::Range(0, 3))
      ->capture_default_str();
  skill::cli::AddLogOptions(app, log_options);
  experiment_option->excludes(random_option);
  if (const std::optional<int> code = skill::cli::Parse(app, argc, argv)) return *code;

  auto log = spdlog::stderr_logger_mt("scara-sim");
  skill::cli::ApplyLogOptions(*log, log_options, "info");
  log->flush_on(spdlog::level::info);

  skill::sim::CameraLook look;
  if (scenes == "photo") {
    look.style = skill::sim::SceneStyle::kPhoto;
    for (int p : plain_pegs) look.plain_pegs |= 1u << p;
  }
  std::unique_ptr<skill::sim::Controller> controller;
  skill::sim::CellScene scene;
  try {
    scene = *random_option ? (scenes == "photo" ? skill::sim::PhotoRandomLayout(random_seed)
                                                : skill::sim::RandomScene(random_seed))
                           : skill::sim::ExperimentScene(experiment > 0 ? experiment : 1, seed);
    scene.geometry.clearance_m = clearance;
    const skill::learning::ScaraLimits limits;
    const skill::sim::GripperParams gripper;
    skill::sim::ControllerOptions options;
    options.rate_hz = rate;
    std::unique_ptr<skill::sim::CellWorld> world;
    if (mode == "physics") {
#ifdef SCARA_SIM_HAS_PHYSICS
      world = skill::sim::MakePhysicsWorld(limits, gripper);
#else
      log->error("physics mode not available: this build has no sim/physics/physics_world.h (MakePhysicsWorld)");
      return 2;
#endif
    } else {
      world = skill::sim::MakeKinematicWorld(limits, gripper);
    }
    controller = std::make_unique<skill::sim::Controller>(std::move(world), scene, limits, options);
  } catch (const skill::learning::LearningError& e) {
    log->error("{}", e.what());
    return 2;
  }

  skill::sim::SimShared shared(*controller, log);
  shared.set_look(look);
  try {
    shared.SetExposure(scene, *random_option ? random_seed
                                             : skill::sim::ExperimentShotSeed(experiment > 0 ? experiment : 1, seed));
  } catch (const skill::learning::LearningError& e) {
    log->error("{}", e.what());
    return 2;
  }
  skill::sim::ControllerServiceImpl controller_service(shared);
  skill::sim::ScenarioServiceImpl scenario_service(shared);
  grpc::EnableDefaultHealthCheckService(true);
  grpc::ServerBuilder builder;
  int port = 0;
  {
    // The controller API moves an arm and has no authentication: loopback only, unless asked for.
    std::string host = listen.substr(0, listen.rfind(':'));
    if (host.size() > 1 && host.front() == '[') host = host.substr(1, host.size() - 2);
    const bool loopback = host == "localhost" || host == "::1" || host.rfind("127.", 0) == 0;
    if (!loopback && !allow_remote) {
      std::fprintf(stderr, "scara-sim: error: --listen %s is not a loopback address; the controller API is plaintext "
                           "and unauthenticated: pass --allow-remote to serve it on a network\n", listen.c_str());
      return 2;
    }
  }
  builder.AddListeningPort(listen, grpc::InsecureServerCredentials(), &port);
  builder.SetMaxSendMessageSize(64 << 20);  // camera PNGs are a few MB
  builder.RegisterService(&controller_service);
  builder.RegisterService(&scenario_service);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server || port == 0) {
    log->error("cannot listen on {}", listen);
    return 1;
  }

  std::atomic<bool> stop{false};
  std::atomic<int> realtime{-1};
  std::thread loop([&] { ControlLoop(*controller, speed, stop, &realtime); });
  while (realtime.load() < 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));

  const std::string host = listen.substr(0, listen.rfind(':'));
  log->info("listening on {}:{} mode={} scenes={} rate_hz={} speed={} clearance_m={} home=(J1 0, J2 0, Z 0.15, R 0) "
            "control_thread={}",
            host, port, mode, scenes, rate, speed, clearance,
            realtime.load() == 1 ? "SCHED_FIFO" : speed > 0.0 ? "normal (no permission for SCHED_FIFO)" : "normal");
  std::printf("listening on %s:%d\n", host.c_str(), port);
  std::fflush(stdout);

  std::thread waiter([&] {
    int sig = 0;
    sigwait(&signals, &sig);
    log->info("signal {}: shutting down", sig);
    server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
  });
  server->Wait();
  waiter.join();
  shared.StopTicker();
  stop.store(true);
  loop.join();
  log->info("stopped at cycle {}", controller->State().cycle);
  return 0;
}
