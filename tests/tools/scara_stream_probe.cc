// scara-stream-probe ADDRESS SECONDS: a minimal setpoint streamer for tests that kill a streaming client. It
// reads the arm's measured joints, streams a minimum-jerk J1 move of 0.4 rad over SECONDS at the controller's
// rate in batches of 10 with ~0.5 s of lookahead, prints "streaming" once the controller has executed 50
// setpoints, and goes on until the motion ends (or it is killed, which is the point).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "scara/v1/controller.grpc.pb.h"

namespace v1 = ::scara::v1;

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: scara-stream-probe ADDRESS SECONDS\n");
    return 1;
  }
  const double duration = std::atof(argv[2]);
  auto stub = v1::Controller::NewStub(grpc::CreateChannel(argv[1], grpc::InsecureChannelCredentials()));
  v1::ControllerState state;
  {
    grpc::ClientContext ctx;
    if (!stub->GetState(&ctx, v1::GetStateRequest(), &state).ok()) return 2;
  }
  const double rate = state.rate_hz();
  const v1::Joints q0 = state.measured_position();
  const auto n = static_cast<std::uint64_t>(std::llround(duration * rate));
  grpc::ClientContext ctx;
  auto rw = stub->Stream(&ctx);
  std::uint64_t next = 1, executed = 0;
  bool announced = false;
  std::thread reader([&] {
    v1::ControllerState s;
    while (rw->Read(&s)) {
      executed = s.last_executed_seq();
      if (!announced && executed >= 50) {
        announced = true;
        std::printf("streaming\n");
        std::fflush(stdout);
      }
    }
  });
  while (next <= n + 1) {
    if (next > executed + static_cast<std::uint64_t>(0.5 * rate)) {
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
      continue;
    }
    v1::SetpointBatch batch;
    if (next == 1) {
      batch.set_motion("probe");
      batch.set_elbow(q0.j2() < 0.0 ? v1::ELBOW_LEFT : v1::ELBOW_RIGHT);
    }
    for (int i = 0; i < 10 && next <= n + 1; ++i, ++next) {
      const double tau = static_cast<double>(next - 1) / static_cast<double>(n);
      const double s = tau * tau * tau * (10 - 15 * tau + 6 * tau * tau);
      const double ds = 30 * tau * tau * (1 - 2 * tau + tau * tau) / duration;
      v1::Setpoint* sp = batch.add_setpoints();
      sp->set_seq(next);
      sp->set_t(static_cast<double>(next - 1) / rate);
      *sp->mutable_position() = q0;
      sp->mutable_position()->set_j1(q0.j1() + 0.4 * s);
      sp->mutable_velocity()->set_j1(0.4 * ds);
    }
    batch.set_end(next > n + 1);
    if (!rw->Write(batch)) break;
  }
  rw->WritesDone();
  reader.join();
  return rw->Finish().ok() ? 0 : 3;
}
