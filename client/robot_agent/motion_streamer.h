// Streaming one motion to scara.v1.Controller: the setpoint stream with flow control (flow.h), a reader of the
// controller's state reports, and after a broken stream reconnecting and resuming the held motion. A signal
// (or whatever `Interruption` says) stops the arm in a controlled way. Against Controller::StubInterface, so
// that a test can stream to a fake or to the real controller in-process.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "client/robot_agent/controller_client.h"
#include "client/robot_agent/execution.h"
#include "client/robot_agent/flow.h"

namespace skill::robot_agent {

/// The streamer's timing; every value has its unit in its name.
struct StreamerParams {
  double lookahead_s = 0.5;           ///< motion kept buffered ahead in the controller
  double batch_period_s = 0.02;       ///< each batch carries this much motion (10 setpoints at 500 Hz)
  double reconnect_timeout_s = 10.0;  ///< give up resuming after a lost stream after this long
  double reconnect_backoff_first_s = 0.05;  ///< the first wait after a failed GetState while reconnecting ...
  double reconnect_backoff_max_s = 1.0;     ///< ... doubled after each failure up to this
  /// Reconnecting, while the controller still runs our motion (it holds within 3 cycles of a lost stream).
  double reconnect_running_wait_s = 0.01;
  double report_wait_s = 0.002;       ///< how long the sender waits for a state report before it sends again
  double stop_rest_timeout_s = 5.0;   ///< after a controlled Stop, wait this long for the arm to come to rest
  double stop_poll_s = 0.005;         ///< how often to look meanwhile
  StillnessThresholds still;          ///< when the arm counts as at rest
};

/// What stops a motion early (a signal, in robot-agent): polled while streaming.
struct Interruption {
  std::function<bool()> requested;    ///< empty: never
  std::function<std::string()> why;   ///< "interrupted by SIGINT"
};

/// How a motion ended, with the controller's last state and the stream's counters.
struct MotionOutcome {
  MotionEnd end = MotionEnd::kCompleted;
  std::string message;
  sv1::ControllerState last;
  std::uint64_t rewinds = 0;  ///< times the scheduler went back (a refusal, a batch not acknowledged in time)
  std::uint64_t resumes = 0;  ///< streams reopened after a lost one
};

class MotionStreamer {
 public:
  MotionStreamer(sv1::Controller::StubInterface& controller, StreamerParams params, Interruption interruption);

  /// Streams `stream` as motion `motion` on `elbow` from the controller's state `initial` (its buffer capacity
  /// bounds what is outstanding); `tracker` (may be null) follows the operations. Returns how it ended.
  MotionOutcome Stream(const std::string& motion, learning::Elbow elbow, const JointStream& stream,
                       const sv1::ControllerState& initial, OperationTracker* tracker);

  /// The controlled stop on a signal: Stop (not emergency), then wait until the arm is held and at rest.
  void StopAndWaitHeld(const std::string& motion, OperationTracker* tracker, sv1::ControllerState* last);

  const StreamerParams& params() const { return params_; }

 private:
  struct Run;
  enum class StreamEnd { kDone, kBroken, kInterrupted };

  bool interrupted() const;
  std::string why() const;
  // One stream: sends batches and reads state reports until the motion is done, the stream breaks or a signal.
  StreamEnd StreamOnce(Run& run, std::optional<MotionOutcome>* done);
  // After a broken stream: true to reopen it (resuming), or false with `*done` set (lost, faulted, finished).
  bool Reconnect(Run& run, std::optional<MotionOutcome>* done);

  sv1::Controller::StubInterface& ctl_;
  StreamerParams params_;
  Interruption interruption_;
};

}  // namespace skill::robot_agent
