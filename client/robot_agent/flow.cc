#include "client/robot_agent/flow.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace skill::robot_agent {

void FlowParams::CheckInvariants() const {
  SKILL_THROW_UNLESS(std::isfinite(rate_hz) && rate_hz > 0.0, "rate_hz: " << rate_hz << ", expected > 0");
  SKILL_THROW_UNLESS(std::isfinite(lookahead_s) && lookahead_s > 0.0, "lookahead_s: " << lookahead_s << ", expected > 0");
  SKILL_THROW_UNLESS(std::isfinite(resend_after_s) && resend_after_s > 0.0,
                     "resend_after_s: " << resend_after_s << ", expected > 0");
  SKILL_THROW_UNLESS(batch_size >= 1, "batch_size: " << batch_size << ", expected >= 1");
  SKILL_THROW_UNLESS(capacity >= 1, "capacity: " << capacity << ", expected >= 1");
}

BatchScheduler::BatchScheduler(std::uint64_t total, const FlowParams& params) : total_(total), params_(params) {
  params_.CheckInvariants();
  lookahead_ = std::max<std::uint64_t>(params_.batch_size,
                                       static_cast<std::uint64_t>(std::llround(params_.lookahead_s * params_.rate_hz)));
}

void BatchScheduler::OnState(std::uint64_t last_received_seq, std::uint64_t last_executed_seq, std::uint32_t capacity,
                             double /*now*/) {
  last_received_ = last_received_seq;
  last_executed_ = std::max(last_executed_, last_executed_seq);
  if (capacity > 0) params_.capacity = capacity;
  while (!unacknowledged_.empty() && unacknowledged_.front().batch.last <= last_received_) unacknowledged_.pop_front();
}

std::optional<BatchRange> BatchScheduler::Next(double now) {
  // A batch not acknowledged in time was refused (a gap) or lost: everything after the controller's last
  // received setpoint goes again. A refused batch refuses every later one too, so there is one place to go on.
  if (!unacknowledged_.empty() && now - unacknowledged_.front().at > params_.resend_after_s &&
      last_received_ + 1 < next_seq_) {
    next_seq_ = last_received_ + 1;
    unacknowledged_.clear();
    ++rewinds_;
  }
  if (next_seq_ > total_) return std::nullopt;
  // What the controller may hold: sent but not known executed (the reports lag, so this errs high).
  const std::uint64_t pending = next_seq_ - 1 > last_executed_ ? next_seq_ - 1 - last_executed_ : 0;
  const std::uint64_t n = std::min<std::uint64_t>(params_.batch_size, total_ - next_seq_ + 1);
  if (pending >= lookahead_ || pending + n > params_.capacity) return std::nullopt;
  return BatchRange{next_seq_, next_seq_ + n - 1};
}

void BatchScheduler::MarkSent(const BatchRange& batch, double now) {
  next_seq_ = batch.last + 1;
  unacknowledged_.push_back(Sent{batch, now});
}

void BatchScheduler::RestartAfter(std::uint64_t last_received_seq, std::uint64_t last_executed_seq) {
  last_received_ = last_received_seq;
  last_executed_ = std::max(last_executed_, last_executed_seq);
  next_seq_ = last_received_seq + 1;
  unacknowledged_.clear();
}

const char* OutcomeName(Outcome outcome) {
  switch (outcome) {
    case Outcome::kSucceeded: return "SUCCEEDED";
    case Outcome::kFailed: return "FAILED";
    case Outcome::kAborted: return "ABORTED";
    case Outcome::kSkipped: return "SKIPPED";
  }
  return "?";
}

OperationTracker::OperationTracker(std::vector<OperationSpan> spans, double rate_hz) : rate_hz_(rate_hz) {
  for (OperationSpan& s : spans) {
    Track t;
    t.span = s;
    tracks_.push_back(t);
  }
}

void OperationTracker::Observe(std::uint64_t last_executed_seq, bool holding, bool closed, double controller_time) {
  last_executed_ = std::max(last_executed_, last_executed_seq);
  const std::uint64_t e = last_executed_;
  for (Track& t : tracks_) {
    const OperationSpan& s = t.span;
    if (s.first_seq == 0) continue;
    // The reports come every ~20 ms: place the crossings at the seq's own time on the controller's clock.
    if (!t.started && e >= s.first_seq) {
      t.started = true;
      t.start_time = controller_time - static_cast<double>(e - s.first_seq) / rate_hz_;
    }
    if (t.started && !t.done) t.last_time = controller_time;
    if (!t.done && e >= s.last_seq) {
      t.done = true;
      t.end_time = controller_time - static_cast<double>(e - s.last_seq) / rate_hz_;
    }
    if (s.close_settled_seq > 0 && e >= s.close_settled_seq && (s.open_seq == 0 || e < s.open_seq)) {
      if (holding) t.held_seen = true; else t.drop_seen = true;
    }
    if (s.open_settled_seq > 0 && e >= s.open_settled_seq && !t.release_checked) {
      t.release_checked = true;
      t.not_released = holding || closed;
    }
  }
}

int OperationTracker::current() const {
  for (const Track& t : tracks_) {
    if (!t.done) return t.span.operation;
  }
  return 0;
}

std::vector<OperationResult> OperationTracker::Finish(MotionEnd end, const std::string& message) const {
  std::vector<OperationResult> out;
  bool stopped = false;  // an operation before this one was cut short
  for (const Track& t : tracks_) {
    OperationResult r;
    r.operation = t.span.operation;
    if (t.done) {
      r.seconds = std::max(0.0, t.end_time - t.start_time);
      if (t.span.close_settled_seq > 0 && (!t.held_seen || t.drop_seen)) {
        r.outcome = Outcome::kFailed;
        r.reason = t.held_seen ? "dropped (the gripper stopped holding while carrying)"
                               : "dropped (the gripper was not holding after the close)";
      } else if (t.span.open_settled_seq > 0 && t.not_released) {
        r.outcome = Outcome::kFailed;
        r.reason = "not released (the gripper was still closed after the open)";
      } else if (t.span.open_settled_seq > 0 && !t.release_checked) {
        r.outcome = Outcome::kFailed;
        r.reason = "the gripper's state after the open was never reported";
      } else {
        r.outcome = Outcome::kSucceeded;
      }
      out.push_back(r);
      continue;
    }
    if (t.started) r.seconds = std::max(0.0, t.last_time - t.start_time);
    switch (end) {
      case MotionEnd::kCompleted:
        // Every setpoint executed but this operation's never reported: cannot be judged.
        r.outcome = Outcome::kFailed;
        r.reason = "its execution was never reported";
        break;
      case MotionEnd::kFault:
        r.outcome = stopped ? Outcome::kSkipped : Outcome::kFailed;
        r.reason = stopped ? "not attempted: the controller faulted before it" : message;
        break;
      case MotionEnd::kLost:
        r.outcome = stopped ? Outcome::kSkipped : Outcome::kFailed;
        r.reason = stopped ? "not attempted: the controller was lost before it" : message;
        break;
      case MotionEnd::kAborted:
        r.outcome = Outcome::kAborted;
        r.reason = message;
        break;
    }
    stopped = true;
    out.push_back(r);
  }
  return out;
}

}  // namespace skill::robot_agent
