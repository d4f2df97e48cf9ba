// The robot agent's streaming logic without the RPCs: which batch of setpoints to send when (flow control
// against the controller's buffer), and what became of each operation (from the controller's state reports).
#pragma once

#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <vector>

#include "client/robot_agent/execution.h"

namespace skill::robot_agent {

/// Flow control parameters.
struct FlowParams {
  double rate_hz = 500.0;        ///< control rate: setpoints per second
  double lookahead_s = 0.5;      ///< keep about this much motion buffered ahead of execution
  std::size_t batch_size = 10;   ///< setpoints per batch (20 ms at 500 Hz)
  std::uint32_t capacity = 0;    ///< the controller's buffer_capacity; never more is outstanding
  /// A batch the controller has not acknowledged (last_received_seq) this long after it was sent counts as
  /// refused or lost: the stream goes on from last_received_seq + 1.
  double resend_after_s = 1.0;

  /// Throws learning::LearningError unless rate, lookahead and resend_after_s are positive and finite and
  /// batch_size and capacity are >= 1.
  void CheckInvariants() const;
};

/// A batch to send: setpoints [first, last] (seq numbers, inclusive).
struct BatchRange {
  std::uint64_t first = 0;
  std::uint64_t last = 0;
};

/// Decides which setpoints of a motion of `total` setpoints go out next. It counts as outstanding everything
/// sent but not known executed, so the controller's buffer never exceeds its capacity, and keeps about
/// lookahead_s of motion outstanding. Times are the caller's clock in seconds.
class BatchScheduler {
 public:
  /// Throws learning::LearningError if `params` are invalid.
  BatchScheduler(std::uint64_t total, const FlowParams& params);

  /// A state report: the controller's last received and executed seq (and its capacity, if non-zero).
  void OnState(std::uint64_t last_received_seq, std::uint64_t last_executed_seq, std::uint32_t capacity, double now);

  /// A state report's refusal count (ControllerState.refused_batches: one per gap or batch that did not fit)
  /// and where the controller is. A new refusal makes it go on at once from last_received_seq + 1, unless it
  /// has already gone past that point or already went back there (a stale report): true if it went back.
  bool OnRefusals(std::uint64_t refused_batches, std::uint64_t last_received_seq, std::uint64_t last_executed_seq);

  /// The batch to send now, if any. If the oldest unacknowledged batch is older than resend_after_s, it
  /// first rewinds to the controller's last_received_seq + 1 (a refused or lost batch).
  std::optional<BatchRange> Next(double now);

  /// Records that `batch` was sent at `now`.
  void MarkSent(const BatchRange& batch, double now);

  /// A new stream (a resume): the controller has received up to `last_received_seq`; go on after it.
  void RestartAfter(std::uint64_t last_received_seq, std::uint64_t last_executed_seq);

  std::uint64_t next_seq() const { return next_seq_; }
  std::uint64_t last_received() const { return last_received_; }
  std::uint64_t last_executed() const { return last_executed_; }
  std::uint64_t total() const { return total_; }
  /// Setpoints sent and not known executed.
  std::uint64_t outstanding() const { return next_seq_ - 1 - last_executed_; }
  /// How many times it went back (after a refusal, or a batch not acknowledged in time).
  std::uint64_t rewinds() const { return rewinds_; }
  bool all_sent() const { return next_seq_ > total_; }

 private:
  struct Sent {
    BatchRange batch;
    double at = 0.0;
  };
  std::uint64_t total_;
  FlowParams params_;
  std::uint64_t lookahead_;
  std::uint64_t next_seq_ = 1;
  std::uint64_t last_received_ = 0;
  std::uint64_t last_executed_ = 0;
  std::uint64_t rewinds_ = 0;
  std::uint64_t refusals_seen_ = 0;
  std::uint64_t rewound_to_ = 0;  // where the last going back after a refusal went on from
  std::deque<Sent> unacknowledged_;
};

/// The outcome of one operation, as reported to the skill server.
enum class Outcome { kSucceeded, kFailed, kAborted, kSkipped };

/// "SUCCEEDED", "FAILED", "ABORTED", "SKIPPED".
const char* OutcomeName(Outcome outcome);

struct OperationResult {
  int operation = 0;
  Outcome outcome = Outcome::kSkipped;
  std::string reason;     ///< empty when it succeeded
  double seconds = 0.0;   ///< from its first setpoint's execution to its last (or to where it stopped)
};

/// How a motion ended.
enum class MotionEnd {
  kCompleted,    ///< the last setpoint was executed
  kFault,        ///< the controller faulted (or was e-stopped)
  kAborted,      ///< stopped on purpose (a signal)
  kLost,         ///< the controller could not be reached again within the reconnect timeout
};

/// Follows the task stream's execution through the controller's state reports and judges each operation:
/// SUCCEEDED if all its setpoints were executed, the gripper held after the pick's close dwell until the
/// place, and was open after the place's open dwell; FAILED "dropped" if it did not hold, "not released" if
/// it stayed closed; on a fault FAILED with the fault's message for the operation in progress and SKIPPED for
/// those after; on an abort ABORTED from the operation in progress on.
class OperationTracker {
 public:
  OperationTracker(std::vector<OperationSpan> spans, double rate_hz);

  /// A state report: the last executed seq, the gripper's state and the controller's clock (s).
  void Observe(std::uint64_t last_executed_seq, bool holding, bool closed, double controller_time);

  /// The operation in progress (the first not completed), or 0 when all completed.
  int current() const;

  /// The outcomes, in stream order, for a motion that ended as `end` (with `message` as the fault's or the
  /// abort's reason).
  std::vector<OperationResult> Finish(MotionEnd end, const std::string& message) const;

 private:
  struct Track {
    OperationSpan span;
    bool started = false, done = false;
    double start_time = 0.0, end_time = 0.0, last_time = 0.0;
    bool held_seen = false;     // holding observed after the close dwell
    bool drop_seen = false;     // not holding observed between the close dwell's end and the open
    bool release_checked = false;
    bool not_released = false;
  };
  std::vector<Track> tracks_;
  double rate_hz_;
  std::uint64_t last_executed_ = 0;
};

}  // namespace skill::robot_agent
