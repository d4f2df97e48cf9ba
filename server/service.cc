#include "server/service.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <optional>
#include <limits>
#include <random>
#include <string_view>

#include <opencv2/videoio.hpp>
#include <google/protobuf/descriptor.h>
#include <spdlog/spdlog.h>

#include "robot/arm_check.h"
#include "core/error.h"
#include "vision/image_codec.h"
#include "vision/keyframes.h"
#include "learning/operations.h"
#include "learning/segment.h"
#include "vision/vsl.h"
#include "codec/skill_codec.h"
#include "codec/plan_codec.h"
#include "codec/status_names.h"
#include "codec/task_codec.h"
#include "server/read_after_authorizing.h"
#include "server/request_checks.h"
#include "server/roles.h"
#include "server/status.h"
#include "storage/sha256.h"

namespace skill::server {
namespace {

using Clock = std::chrono::steady_clock;
using grpc::StatusCode;

// Deletes a temporary file when the scope ends, whatever happened.
struct RemoveOnExit {
  std::filesystem::path path;
  ~RemoveOnExit() {
    std::error_code ec;
    std::filesystem::remove(path, ec);
  }
};

// Points per streamed chunk of a trajectory: 4 columns of doubles, 32 000 bytes, within the 64 KiB initial HTTP/2
// window of a new stream.
constexpr int kPointsPerChunk = 1000;
// Points per message of a plan: 16384 points are 640 KiB (5 columns), under a sixth of gRPC's default receive
// limit (4 MiB), so a plan (a four-operation plan at 50 Hz has 900 points without the approach clearance, 1400
// with it) is one message, header included: one write, one read. A message over the stream's flow-control
// window waits for the client's window update (gRPC grows the window with the connection's bandwidth-delay
// product).
constexpr int kPlanPointsPerMessage = 16384;
// Bytes per streamed chunk of a backup.
constexpr std::size_t kBackupChunkBytes = 1 << 20;

// One structured log line per call, written when the call ends. Every string a client chose (names, units, its
// messages echoed in a status) is escaped: a line cannot be forged. The token's public id says who called (also
// on PERMISSION_DENIED, with the role the token has).
class CallLog {
 public:
  CallLog(spdlog::logger& log, const char* method, const grpc::CallbackServerContext* ctx)
      : log_(log), method_(method), ctx_(ctx), peer_(ctx->peer()), start_(Clock::now()) {}
  void set_role(v1::Role role) { caller_.role = role; }
  /// Where Authorize writes who called, as soon as the token is known.
  Caller* caller() { return &caller_; }
  void Done(const grpc::Status& given) const {
    calls_done_.fetch_add(1, std::memory_order_relaxed);
    // A stream the client abandoned (cancelled, or its deadline passed) before it ended is not OK.
    const grpc::Status status = given.ok() && ctx_->IsCancelled()
                                    ? grpc::Status(StatusCode::CANCELLED, "the client cancelled or its deadline passed")
                                    : given;
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start_).count();
    const auto level = status.ok() ? spdlog::level::info
                       : status.error_code() == StatusCode::INTERNAL || status.error_code() == StatusCode::DATA_LOSS
                           ? spdlog::level::err
                           : spdlog::level::warn;
    log_.log(level, "call method={} peer={} role={} token={} status={} latency_ms={:.3f}{}{}", method_,
             EscapeForLog(peer_), RoleName(caller_.role), caller_.token_id.empty() ? "-" : EscapeForLog(caller_.token_id),
             codec::StatusCodeName(status.error_code()), ms, status.ok() ? "" : " message=",
             status.ok() ? std::string() : "\"" + EscapeForLog(status.error_message()) + "\"");
  }

 private:
  spdlog::logger& log_;
  const char* method_;
  const grpc::CallbackServerContext* ctx_;
  std::string peer_;
  Clock::time_point start_;
  Caller caller_;
  static std::atomic<std::uint64_t> calls_done_;
  friend std::uint64_t skill::server::CallsDone();
};
std::atomic<std::uint64_t> CallLog::calls_done_{0};

// The answer to a call whose work would wait behind max_queued_jobs others.
grpc::Status QueueFull(const WorkerPool& pool) {
  return {StatusCode::RESOURCE_EXHAUSTED, std::string("the ") + pool.name() + " queue is full: max_queued_jobs = " +
                                              std::to_string(pool.max_queued()) + " jobs already wait for its " +
                                              std::to_string(pool.threads()) + " worker(s); try again later"};
}

// How a unary handler ends its call when the call is not gRPC's unary one: the unary methods are served as
// streams whose request is read only after the token was checked (ReadAfterAuthorizing), and their reactor sets
// this (for the thread that runs the handler) so that Unary and UnaryOnPool finish through it.
class UnaryEnd {
 public:
  virtual void End(const grpc::Status& status) = 0;

 protected:
  ~UnaryEnd() = default;
};
thread_local UnaryEnd* t_unary_end = nullptr;

// Runs `body` (which may throw) for a unary call and finishes it; inline on the RPC thread.
template <typename Body>
grpc::ServerUnaryReactor* Unary(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method,
                                Body&& body) {
  // A method read after its token (AuthorizedFirst) ends through its UnaryEnd; any other through gRPC's reactor.
  UnaryEnd* const end = t_unary_end;
  grpc::ServerUnaryReactor* const reactor = end == nullptr ? ctx->DefaultReactor() : nullptr;
  CallLog log(service->log(), method, ctx);
  grpc::Status status;
  try {
    const Caller caller = service->Authorize(ctx, method, log.caller());
    body(caller);
  } catch (const std::exception& e) {
    status = ToStatus(e);
  }
  log.Done(status);
  if (end != nullptr) {
    end->End(status);
  } else {
    reactor->Finish(status);
  }
  return reactor;
}

// The same, with the body on a worker pool (work that takes milliseconds or more).
template <typename Body>
grpc::ServerUnaryReactor* UnaryOnPool(SkillServiceImpl* service, WorkerPool& pool, grpc::CallbackServerContext* ctx,
                                      const char* method, Body body) {
  UnaryEnd* const end = t_unary_end;
  grpc::ServerUnaryReactor* reactor = end != nullptr ? nullptr : ctx->DefaultReactor();
  const auto finish = [end, reactor](const grpc::Status& status) {
    if (end != nullptr) {
      end->End(status);
    } else {
      reactor->Finish(status);
    }
  };
  auto log = std::make_shared<CallLog>(service->log(), method, ctx);
  Caller caller;
  try {
    caller = service->Authorize(ctx, method, log->caller());
  } catch (const std::exception& e) {
    const grpc::Status status = ToStatus(e);
    log->Done(status);
    finish(status);
    return reactor;
  }
  const bool queued = pool.TryPost([finish, log, caller, ctx, body = std::move(body)]() mutable {
    grpc::Status status;
    try {
      if (ctx->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled before the work started");
      body(caller);
    } catch (const std::exception& e) {
      status = ToStatus(e);
    }
    log->Done(status);
    finish(status);
  });
  if (!queued) {
    const grpc::Status status = QueueFull(pool);
    log->Done(status);
    finish(status);
  }
  return reactor;
}

// A server stream fed from any thread: Push messages, then Close with the status. Writes one at a time.
// Owned jointly by gRPC (self_, dropped in OnDone) and the producer (a shared_ptr in its job): Close() calls
// Finish() from the producer's thread, and gRPC may run OnDone on another thread before Close() has released
// mutex_, so OnDone alone must not free the object. The call finishes only once the producer has closed it (even
// when the client went away), so the producer may use the call's context until then.
template <typename T>
class QueueWriter final : public grpc::ServerWriteReactor<T> {
 public:
  QueueWriter(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method)
      : log_(service->log(), method, ctx) {}

  /// Makes a writer that gRPC holds until OnDone.
  static std::shared_ptr<QueueWriter> Create(SkillServiceImpl* service, grpc::CallbackServerContext* ctx,
                                             const char* method) {
    auto writer = std::make_shared<QueueWriter>(service, ctx, method);
    writer->self_ = writer;
    return writer;
  }

  void set_role(v1::Role role) { log_.set_role(role); }
  Caller* caller() { return log_.caller(); }

  void Push(T message) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_ || client_gone_) return;
    queue_.push_back(std::move(message));
    Pump();
  }

  /// Push every message, then Close with OK, in one step: the last message goes out with the status
  /// (StartWriteAndFinish), one write fewer than Push and Close.
  void PushAllAndClose(std::vector<T> messages) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return;
    if (!client_gone_) {
      for (T& m : messages) queue_.push_back(std::move(m));
    }
    closed_ = true;
    Pump();
  }

  void Close(const grpc::Status& status) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return;
    closed_ = true;
    if (!client_gone_) final_ = status;
    Pump();
  }

  bool cancelled() const { return cancelled_.load(); }

  void OnWriteDone(bool ok) override {
    std::lock_guard<std::mutex> lock(mutex_);
    writing_ = false;
    if (!ok) {
      // The client went away: drop the rest (the call finishes when the producer closes it).
      queue_.clear();
      if (!client_gone_ && !closed_) final_ = grpc::Status(StatusCode::CANCELLED, "the client stopped reading");
      client_gone_ = true;
      cancelled_ = true;
    }
    Pump();
  }
  void OnCancel() override { cancelled_ = true; }
  void OnDone() override {
    log_.Done(final_);
    const std::shared_ptr<QueueWriter> last = std::move(self_);  // frees this unless the producer still holds it
  }

 private:
  // Called with mutex_ held.
  void Pump() {
    if (writing_ || finished_) return;
    if (!queue_.empty()) {
      current_ = std::move(queue_.front());
      queue_.pop_front();
      writing_ = true;
      if (closed_ && queue_.empty()) {  // the last message carries the status (no OnWriteDone follows)
        finished_ = true;
        this->StartWriteAndFinish(&current_, grpc::WriteOptions(), final_);
        return;
      }
      this->StartWrite(&current_);
      return;
    }
    if (closed_) {
      finished_ = true;
      this->Finish(final_);
    }
  }

  CallLog log_;
  std::mutex mutex_;
  std::deque<T> queue_;
  T current_;
  bool writing_ = false;
  bool closed_ = false;
  bool client_gone_ = false;
  bool finished_ = false;
  std::atomic<bool> cancelled_{false};
  grpc::Status final_;
  std::shared_ptr<QueueWriter> self_;
};

// A server stream whose messages are all made before it starts (a plan with explicit goals, made on the RPC
// thread): it writes them in order, the last with the status, and frees itself in OnDone. Its reactions run one
// at a time (each write starts from the end of the one before), so it needs no lock.
template <typename T>
class PresetStream final : public grpc::ServerWriteReactor<T> {
 public:
  PresetStream(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method)
      : log_(service->log(), method, ctx) {}

  void set_role(v1::Role role) { log_.set_role(role); }
  Caller* caller() { return log_.caller(); }

  /// Writes `messages` and ends the call with OK. Call once.
  void Start(std::vector<T> messages) {
    messages_ = std::move(messages);
    WriteNext();
  }
  /// Ends the call with `status` (not OK), writing nothing. Call once, instead of Start.
  void Fail(const grpc::Status& status) {
    final_ = status;
    this->Finish(final_);
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {  // the client went away
      final_ = grpc::Status(StatusCode::CANCELLED, "the client stopped reading");
      this->Finish(final_);
      return;
    }
    WriteNext();
  }
  void OnCancel() override {}
  void OnDone() override {
    log_.Done(final_);
    delete this;
  }

 private:
  void WriteNext() {
    if (next_ == messages_.size()) {
      this->Finish(final_);
      return;
    }
    const T* message = &messages_[next_++];
    if (next_ == messages_.size()) {
      this->StartWriteAndFinish(message, grpc::WriteOptions(), final_);  // the last message carries the status
    } else {
      this->StartWrite(message);
    }
  }

  CallLog log_;
  std::vector<T> messages_;
  std::size_t next_ = 0;
  grpc::Status final_;
};

// Starts a server stream whose messages `produce` computes on `pool` (pushing as it goes).
template <typename T, typename Produce>
grpc::ServerWriteReactor<T>* Stream(SkillServiceImpl* service, WorkerPool& pool, grpc::CallbackServerContext* ctx,
                                    const char* method, Produce produce) {
  const std::shared_ptr<QueueWriter<T>> writer = QueueWriter<T>::Create(service, ctx, method);
  Caller caller;
  try {
    caller = service->Authorize(ctx, method, writer->caller());
  } catch (const std::exception& e) {
    writer->Close(ToStatus(e));
    return writer.get();
  }
  const bool queued = pool.TryPost([writer, caller, ctx, produce = std::move(produce)]() mutable {
    grpc::Status status;
    try {
      if (ctx->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled before the work started");
      produce(caller, writer.get());
    } catch (const std::exception& e) {
      status = ToStatus(e);
    }
    writer->Close(status);
  });
  if (!queued) writer->Close(QueueFull(pool));
  return writer.get();
}

void CheckName(const std::string& name, const char* field, int max_length) {
  if (name.empty()) InvalidArgument(std::string(field) + ": empty");
  if (static_cast<int>(name.size()) > max_length) {
    InvalidArgument(std::string(field) + ": '" + name.substr(0, 32) + "...' is " + std::to_string(name.size()) +
                    " characters, the limit is " + std::to_string(max_length));
  }
  for (unsigned char c : name) {
    if (c < 0x20 || c > 0x7e) InvalidArgument(std::string(field) + ": '" + name + "' has a non-printable character");
  }
}

// A decompression bomb is refused from its header, before any pixel is decoded: RESOURCE_EXHAUSTED, like the
// byte limit (DecodeImage would refuse it too, but as a malformed image).
void RefuseOversizedImage(const std::vector<std::uint8_t>& data, const Limits& limits, const std::string& what) {
  int w = 0, h = 0;
  if (learning::PeekImageSize(data, &w, &h) && (w > limits.max_image_width || h > limits.max_image_height)) {
    Fail(StatusCode::RESOURCE_EXHAUSTED, what + ": declared size " + std::to_string(w) + "x" + std::to_string(h) +
                                             " over the limit of " + std::to_string(limits.max_image_width) + "x" +
                                             std::to_string(limits.max_image_height) + " (refused before decoding)");
  }
}

Eigen::Vector3d FromVector3(const v1::Vector3& v, const std::string& field) {
  const Eigen::Vector3d p(v.x(), v.y(), v.z());
  if (!p.allFinite()) {
    InvalidArgument(field + ": (" + std::to_string(v.x()) + ", " + std::to_string(v.y()) + ", " + std::to_string(v.z()) +
                    ") is not finite");
  }
  return p;
}

// A point a client gives: finite, and within max_coordinate_m of the base on every axis.
Eigen::Vector3d BoundedPoint(const v1::Vector3& v, const std::string& field, const Limits& limits) {
  const Eigen::Vector3d p = FromVector3(v, field);
  if (p.cwiseAbs().maxCoeff() > limits.max_coordinate_m) {
    InvalidArgument(field + ": (" + std::to_string(v.x()) + ", " + std::to_string(v.y()) + ", " + std::to_string(v.z()) +
                    ") m is beyond max_coordinate_m = " + std::to_string(limits.max_coordinate_m) + " m");
  }
  return p;
}

// Refuses a request whose answer would have more than max_points_per_request points, before any is made.
void CheckPoints(double points, const std::string& what, const Limits& limits) {
  if (!(points <= static_cast<double>(limits.max_points_per_request))) {
    Fail(StatusCode::RESOURCE_EXHAUSTED, what + ": about " + std::to_string(static_cast<long long>(points)) +
                                             " points, over max_points_per_request = " +
                                             std::to_string(limits.max_points_per_request));
  }
}

learning::Phase PhaseFromProto(v1::Phase p) {
  switch (p) {
    case v1::PHASE_APPROACH_PICK: return learning::Phase::kApproachPick;
    case v1::PHASE_ARRIVE_PLACE: return learning::Phase::kArrivePlace;
    case v1::PHASE_WITHDRAW: return learning::Phase::kWithdraw;
    default: InvalidArgument("phase: " + std::to_string(static_cast<int>(p)) +
                             " is not PHASE_APPROACH_PICK, PHASE_ARRIVE_PLACE or PHASE_WITHDRAW");
  }
}

v1::Phase PhaseToProto(learning::Phase p) {
  switch (p) {
    case learning::Phase::kApproachPick: return v1::PHASE_APPROACH_PICK;
    case learning::Phase::kArrivePlace: return v1::PHASE_ARRIVE_PLACE;
    case learning::Phase::kWithdraw: return v1::PHASE_WITHDRAW;
  }
  return v1::PHASE_UNSPECIFIED;
}

// The gripper's yaws at one operation found in an image: aligned with the object's faces at the pick and with
// the hole at the place. Without the demonstration's yaws (a task learned before they were kept), the
// demonstration's grasp direction turned as the object turned, and the transport's turn.
learning::OperationYaw GripperYaws(const learning::OperationGoals& g) {
  const double pick = std::isfinite(g.pick_yaw_rad) ? g.pick_yaw_rad : g.pick.rotation_rad;
  const double place = std::isfinite(g.place_yaw_rad) ? g.place_yaw_rad : pick + g.gripper_rotation_rad;
  return {pick, place};
}

// Points begin..end-1 of a trajectory into the columns of a TrajectoryChunk, in field order (t, x, y, z, r), each
// at columns[c] (by memcpy: a wire buffer's columns need not be aligned); `yaw` (one per row) fills r, or
// columns[4] is null and r is left out. No velocities: the readers derive them (TrajectoryChunk).
constexpr int kColumns = 5;
void WriteColumns(const learning::Trajectory& tr, const Eigen::VectorXd& yaw, Eigen::Index begin, Eigen::Index end,
                  char* const columns[kColumns]) {
  const std::size_t bytes = static_cast<std::size_t>(end - begin) * sizeof(double);
  std::memcpy(columns[0], tr.t.data() + begin, bytes);
  for (int axis = 0; axis < 3; ++axis) std::memcpy(columns[1 + axis], tr.x.col(axis).data() + begin, bytes);
  if (columns[4] != nullptr) std::memcpy(columns[4], yaw.data() + begin, bytes);
}

// Points begin..end-1 of a trajectory into the columns of `chunk` (empty); `yaw` (empty, or one per row) fills r.
void FillPoints(const learning::Trajectory& tr, const Eigen::VectorXd& yaw, Eigen::Index begin, Eigen::Index end,
                v1::TrajectoryChunk* chunk) {
  const bool with_yaw = yaw.size() == tr.size();
  const int count = static_cast<int>(end - begin);
  google::protobuf::RepeatedField<double>* fields[kColumns] = {chunk->mutable_t(), chunk->mutable_x(),
                                                               chunk->mutable_y(), chunk->mutable_z(),
                                                               chunk->mutable_r()};
  char* columns[kColumns] = {};
  for (int c = 0; c < (with_yaw ? kColumns : kColumns - 1); ++c) {
    fields[c]->Reserve(count);
    // Left uninitialised: WriteColumns writes every value.
    columns[c] = reinterpret_cast<char*>(fields[c]->AddNAlreadyReserved(count));
  }
  WriteColumns(tr, yaw, begin, end, columns);
}

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "the wire's doubles are little-endian, as this host's");

std::size_t VarintSize(std::uint64_t v) {
  std::size_t n = 1;
  for (; v >= 0x80; v >>= 7) ++n;
  return n;
}
char* PutVarint(char* p, std::uint64_t v) {
  for (; v >= 0x80; v >>= 7) *p++ = static_cast<char>(v | 0x80);
  *p++ = static_cast<char>(v);
  return p;
}

// One skill.v1.PlanChunk on the wire, written straight from the plan into one buffer: `header` (null: none) as
// field 1, then points begin..end-1 (end > begin) as field 2, a TrajectoryChunk whose packed columns are fields
// t = 2, x, y, z = 5 and r = 9, exactly as protobuf would serialize the message FillPoints fills.
grpc::ByteBuffer EncodePlanChunk(const v1::PlanHeader* header, const learning::Trajectory& tr,
                                 const Eigen::VectorXd& yaw, Eigen::Index begin, Eigen::Index end) {
  const std::size_t column = static_cast<std::size_t>(end - begin) * sizeof(double);
  const std::size_t points_size = kColumns * (1 + VarintSize(column) + column);
  const std::size_t header_size = header != nullptr ? header->ByteSizeLong() : 0;
  const std::size_t total =
      (header != nullptr ? 1 + VarintSize(header_size) + header_size : 0) + 1 + VarintSize(points_size) + points_size;
  grpc_slice slice = grpc_slice_malloc(total);
  char* const start = reinterpret_cast<char*>(GRPC_SLICE_START_PTR(slice));
  char* p = start;
  if (header != nullptr) {
    *p++ = 0x0a;  // field 1, length-delimited
    p = PutVarint(p, header_size);
    header->SerializeWithCachedSizesToArray(reinterpret_cast<std::uint8_t*>(p));
    p += header_size;
  }
  *p++ = 0x12;  // field 2, length-delimited
  p = PutVarint(p, points_size);
  constexpr int kFields[kColumns] = {v1::TrajectoryChunk::kTFieldNumber, v1::TrajectoryChunk::kXFieldNumber,
                                     v1::TrajectoryChunk::kYFieldNumber, v1::TrajectoryChunk::kZFieldNumber,
                                     v1::TrajectoryChunk::kRFieldNumber};
  char* columns[kColumns];
  for (int c = 0; c < kColumns; ++c) {
    *p++ = static_cast<char>((kFields[c] << 3) | 2);  // packed
    p = PutVarint(p, column);
    columns[c] = p;
    p += column;
  }
  WriteColumns(tr, yaw, begin, end, columns);
  if (p != start + total) {
    grpc_slice_unref(slice);
    Fail(StatusCode::INTERNAL, "plan encoding: wrote " + std::to_string(p - start) + " of " + std::to_string(total) +
                                   " bytes");
  }
  grpc::Slice owned(slice, grpc::Slice::STEAL_REF);
  return grpc::ByteBuffer(&owned, 1);
}

// The points of a trajectory as column chunks of at most `points_per_chunk` (FillPoints), each handed to `push`.
template <typename Push>
void StreamPoints(const learning::Trajectory& tr, const Eigen::VectorXd& yaw, int points_per_chunk, Push push) {
  for (Eigen::Index begin = 0; begin < tr.size(); begin += points_per_chunk) {
    v1::TrajectoryChunk chunk;
    FillPoints(tr, yaw, begin, std::min<Eigen::Index>(tr.size(), begin + points_per_chunk), &chunk);
    push(std::move(chunk));
  }
}

// The plan's segments as its stream's header carries them, each point in one: a phase's first row, which repeats
// the previous phase's last (learning::TaskSegment), stays with the previous phase. `operation_numbers` (empty, or
// one per planned operation) renumbers the 1-based operations as the task's (when operations whose goals were not
// found were left out).
void AddSegments(const std::vector<learning::TaskSegment>& segments, const std::vector<std::uint32_t>& operation_numbers,
                 google::protobuf::RepeatedPtrField<v1::TrajectorySegment>* out) {
  Eigen::Index next = 0;
  for (const learning::TaskSegment& s : segments) {
    v1::TrajectorySegment* w = out->Add();
    w->set_operation(operation_numbers.empty() ? static_cast<std::uint32_t>(s.operation)
                                               : operation_numbers[static_cast<std::size_t>(s.operation - 1)]);
    w->set_phase(PhaseToProto(s.phase));
    w->set_first(static_cast<std::uint32_t>(next));
    w->set_last(static_cast<std::uint32_t>(s.last_row));
    next = s.last_row + 1;
  }
}

// LearnSkill's parameters against the work limits, before any demonstration is read (the learner's own checks
// follow when they are decoded).
void CheckLearningParameters(const v1::LearningParameters& p, const Limits& limits) {
  const auto over = [](const std::string& field, std::uint64_t value, const char* limit, std::int64_t max) {
    Fail(StatusCode::RESOURCE_EXHAUSTED, "parameters." + field + ": " + std::to_string(value) + ", over " + limit +
                                             " = " + std::to_string(max));
  };
  if (p.steps() > static_cast<std::uint32_t>(limits.max_learning_steps)) over("steps", p.steps(), "max_learning_steps", limits.max_learning_steps);
  for (const auto& [field, value] : {std::pair<const char*, std::uint32_t>{"preprocess_window", p.preprocess_window()},
                                     {"first_window", p.first_window()},
                                     {"second_window", p.second_window()},
                                     {"min_motion_steps", p.min_motion_steps()}}) {
    if (value > static_cast<std::uint32_t>(limits.max_learning_steps)) over(field, value, "max_learning_steps", limits.max_learning_steps);
  }
  if (p.k_min() > static_cast<std::uint32_t>(limits.max_learning_k)) over("k_min", p.k_min(), "max_learning_k", limits.max_learning_k);
  if (p.k_max() > static_cast<std::uint32_t>(limits.max_learning_k)) over("k_max", p.k_max(), "max_learning_k", limits.max_learning_k);
  if (p.em_max_iterations() > static_cast<std::uint32_t>(limits.max_em_iterations)) {
    over("em_max_iterations", p.em_max_iterations(), "max_em_iterations", limits.max_em_iterations);
  }
  if (p.fixed_basis_count() > static_cast<std::uint32_t>(learning::kMaxDmpBasisCount)) {
    over("fixed_basis_count", p.fixed_basis_count(), "the DMP basis limit", learning::kMaxDmpBasisCount);
  }
  if (p.dmp().max_basis_count() > static_cast<std::uint32_t>(learning::kMaxDmpBasisCount)) {
    over("dmp.max_basis_count", p.dmp().max_basis_count(), "the DMP basis limit", learning::kMaxDmpBasisCount);
  }
  if (p.dmp().basis_count() > static_cast<std::uint32_t>(learning::kMaxDmpBasisCount)) {
    over("dmp.basis_count", p.dmp().basis_count(), "the DMP basis limit", learning::kMaxDmpBasisCount);
  }
}

// An imported skill's DMPs against the work their rollouts cost, before the skill is decoded: the phase's
// duration (points = tau / dt) and the integration knots, knots_per_width / min(width / (alpha_x centre))
// (learning/dmp.cc: a tiny width costs CPU as 1 / width).
void CheckImportedDmps(const v1::Skill& skill, const Limits& limits) {
  for (int i = 0; i < skill.primitives_size(); ++i) {
    const v1::Dmp& d = skill.primitives(i).dmp();
    const std::string f = "json.primitives[" + std::to_string(i) + "].dmp";
    if (d.tau() > limits.max_dmp_tau_s) {
      Fail(StatusCode::RESOURCE_EXHAUSTED, f + ".tau: " + std::to_string(d.tau()) + " s, over max_dmp_tau_s = " +
                                               std::to_string(limits.max_dmp_tau_s) + " s");
    }
    const double alpha_x = d.parameters().alpha_x();
    double finest = std::numeric_limits<double>::infinity();
    for (int k = 0; k < d.widths_size() && k < d.centers_size(); ++k) {
      if (d.widths(k) > 0.0 && d.centers(k) > 0.0 && alpha_x > 0.0) finest = std::min(finest, d.widths(k) / (alpha_x * d.centers(k)));
    }
    const double knots = d.parameters().knots_per_width() / finest;
    if (knots > static_cast<double>(limits.max_dmp_knots)) {
      Fail(StatusCode::RESOURCE_EXHAUSTED, f + ".widths: the narrowest basis (" + std::to_string(finest) +
                                               " of the phase) needs about " + std::to_string(static_cast<long long>(knots)) +
                                               " integration knots, over max_dmp_knots = " +
                                               std::to_string(limits.max_dmp_knots));
    }
  }
}

// ---- UploadDemonstration: header, then sample chunks ---------------------------------------------------------

learning::Trajectory ToTrajectory(const v1::Samples& s);

// The up direction a demonstration's positions were uploaded with, +z when unset, zero when uploaded as zero (not
// known: estimated from the data when it is split, see learning::ResolveUp).
Eigen::Vector3d UpOf(const v1::DemonstrationInfo& info) {
  if (!info.has_up()) return Eigen::Vector3d::UnitZ();
  return Eigen::Vector3d(info.up().x(), info.up().y(), info.up().z());
}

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

// ---- LearnTask: header, then keyframe images or a video in chunks ---------------------------------------------

class LearnTaskReactor final : public grpc::ServerReadReactor<v1::LearnTaskRequest> {
 public:
  LearnTaskReactor(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, v1::Task* response)
      : service_(service), ctx_(ctx), response_(response), log_(service->log(), "LearnTask", ctx) {
    try {
      service->Authorize(ctx, "LearnTask", log_.caller());
    } catch (const std::exception& e) {
      Finish(ToStatus(e));
      return;
    }
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      // Decoding and learning take a second: off the RPC thread.
      if (!service_->learning_pool().TryPost([this] { Complete(); })) Finish(QueueFull(service_->learning_pool()));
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
    grpc::ServerReadReactor<v1::LearnTaskRequest>::Finish(status);
  }

  void Accept() {
    const Limits& limits = service_->config().limits;
    if (request_.has_header()) {
      if (have_header_) InvalidArgument("header: given twice");
      have_header_ = true;
      header_ = request_.header();
      CheckName(header_.task(), "header.task", limits.max_name_length);
      if (header_.source() == v1::LearnTaskHeader::SOURCE_KEYFRAMES) {
        const std::uint32_t k = header_.keyframes();
        if (k < 3 || k % 2 == 0 || static_cast<int>(k) > limits.max_keyframes) {
          InvalidArgument("header.keyframes: " + std::to_string(k) + ", expected 2 * eta + 1 in [3, " +
                          std::to_string(limits.max_keyframes) + "]");
        }
        files_.resize(k);
        complete_.assign(k, false);
      } else if (header_.source() == v1::LearnTaskHeader::SOURCE_VIDEO) {
        files_.resize(1);
        complete_.assign(1, false);
      } else {
        InvalidArgument("header.source: " + std::to_string(static_cast<int>(header_.source())) +
                        " is not SOURCE_KEYFRAMES or SOURCE_VIDEO");
      }
      return;
    }
    if (!have_header_) InvalidArgument("chunk: came before the header");
    const v1::FileChunk& c = request_.chunk();
    if (c.index() >= files_.size()) {
      InvalidArgument("chunk.index: " + std::to_string(c.index()) + ", the header announced " +
                      std::to_string(files_.size()) + " file(s)");
    }
    if (complete_[c.index()]) InvalidArgument("chunk.index: file " + std::to_string(c.index()) + " was already complete");
    std::string& f = files_[c.index()];
    const std::int64_t limit = header_.source() == v1::LearnTaskHeader::SOURCE_VIDEO ? limits.max_video_bytes
                                                                                     : limits.max_image_bytes;
    if (static_cast<std::int64_t>(f.size() + c.data().size()) > limit) {
      Fail(StatusCode::RESOURCE_EXHAUSTED, "file " + std::to_string(c.index()) + ": over the limit of " +
                                               std::to_string(limit) + " bytes");
    }
    f += c.data();
    if (c.last()) complete_[c.index()] = true;
  }

  void Complete() {
    try {
      if (!have_header_) InvalidArgument("header: missing");
      for (std::size_t i = 0; i < files_.size(); ++i) {
        if (!complete_[i]) InvalidArgument("file " + std::to_string(i) + ": truncated (no chunk with last = true)");
      }
      if (ctx_->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled");
      const std::string calibration_name = header_.calibration().empty() ? "default" : header_.calibration();
      const learning::CameraCalibration calibration =
          codec::DecodeCalibration(service_->library().calibrations().Get(calibration_name));
      learning::GoalLearningParams params;
      if (header_.has_parameters()) params = codec::DecodeGoalParameters(header_.parameters());
      const Limits& limits = service_->config().limits;
      learning::ImageLimits image_limits{limits.max_image_width, limits.max_image_height, limits.max_image_bytes};
      std::vector<cv::Mat> frames;
      std::vector<std::string> names;
      v1::Task task;
      if (header_.source() == v1::LearnTaskHeader::SOURCE_KEYFRAMES) {
        for (std::size_t i = 0; i < files_.size(); ++i) {
          const std::string name = "keyframe " + std::to_string(i);
          const std::vector<std::uint8_t> bytes(files_[i].begin(), files_[i].end());
          RefuseOversizedImage(bytes, limits, name);
          int w = 0, h = 0;
          if (learning::PeekImageSize(bytes, &w, &h) && (w != calibration.width || h != calibration.height)) {
            InvalidArgument(name + ": " + std::to_string(w) + "x" + std::to_string(h) +
                            " (from its header), the calibration's size is " + std::to_string(calibration.width) + "x" +
                            std::to_string(calibration.height));
          }
          cv::Mat image = learning::DecodeImage(bytes, name, image_limits);
          if (image.cols != calibration.width || image.rows != calibration.height) {
            InvalidArgument(name + ": " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                            ", the calibration's size is " + std::to_string(calibration.width) + "x" +
                            std::to_string(calibration.height));
          }
          frames.push_back(std::move(image));
          names.push_back(name);
        }
        task.set_source("keyframes");
      } else {
        CheckVideoContainer(files_[0]);
        // OpenCV reads videos from files only: a private temporary file in the data directory.
        const std::filesystem::path path = std::filesystem::path(service_->config().data_dir) /
                                           ("upload-" + std::to_string(std::random_device{}()) + ".video");
        {
          std::ofstream out(path, std::ios::binary);
          out.write(files_[0].data(), static_cast<std::streamsize>(files_[0].size()));
          if (!out) Fail(StatusCode::UNAVAILABLE, "cannot write the video to the data directory");
        }
        files_[0].clear();
        const RemoveOnExit remove{path};
        cv::VideoCapture capture(path.string(), cv::CAP_FFMPEG);
        if (!capture.isOpened()) InvalidArgument("video: cannot be opened as a video (unknown format, truncated or corrupt)");
        learning::KeyframeParams kp;
        kp.change = params;
        learning::KeyframeExtractor extractor(kp);
        cv::Mat frame;
        while (capture.read(frame)) {
          if (frame.cols != calibration.width || frame.rows != calibration.height) {
            InvalidArgument("video: frame " + std::to_string(extractor.frames()) + " is " + std::to_string(frame.cols) +
                            "x" + std::to_string(frame.rows) + ", the calibration's size is " +
                            std::to_string(calibration.width) + "x" + std::to_string(calibration.height));
          }
          if (extractor.frames() >= limits.max_video_frames) {
            Fail(StatusCode::RESOURCE_EXHAUSTED, "video: more than max_video_frames = " +
                                                     std::to_string(limits.max_video_frames) + " frames");
          }
          extractor.Add(frame);
          if (extractor.frames() % 32 == 0 && ctx_->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled");
        }
        if (extractor.frames() == 0) InvalidArgument("video: no frame could be read (truncated or corrupt)");
        learning::ExtractedKeyframes extracted = extractor.Finish();
        frames = std::move(extracted.keyframes);
        for (std::size_t i = 0; i < frames.size(); ++i) names.push_back("video keyframe " + std::to_string(i));
        for (int index : extracted.frame_indices) task.add_video_keyframes(static_cast<std::uint32_t>(index));
        task.set_source("video");
      }
      const learning::TaskModel model = learning::LearnGoals(frames, names, calibration, params);
      v1::Task encoded = codec::EncodeTask(model, header_.task());
      encoded.set_source(task.source());
      *encoded.mutable_video_keyframes() = task.video_keyframes();
      // A client that gave up must not find the task stored after all.
      if (ctx_->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled before the task was stored");
      *response_ = service_->library().tasks().Add(std::move(encoded));
      service_->models().StoredTask(response_->name(), response_->version());
      Finish(grpc::Status::OK);
    } catch (const std::exception& e) {
      Finish(ToStatus(e));
    }
  }

  SkillServiceImpl* service_;
  grpc::CallbackServerContext* ctx_;
  v1::Task* response_;
  CallLog log_;
  v1::LearnTaskRequest request_;
  v1::LearnTaskHeader header_;
  bool have_header_ = false;
  std::vector<std::string> files_;
  std::vector<bool> complete_;
  grpc::Status final_;
};

learning::Trajectory ToTrajectory(const v1::Samples& s) {
  learning::Trajectory tr;
  tr.t.resize(s.t_size());
  tr.x.resize(s.t_size(), 3);
  for (int i = 0; i < s.t_size(); ++i) {
    tr.t(i) = s.t(i);
    tr.x(i, 0) = s.x(i);
    tr.x(i, 1) = s.y(i);
    tr.x(i, 2) = s.z(i);
  }
  return tr;
}

// A unary method served as a bidirectional stream: gRPC reads the request message of a unary (or server-streaming)
// method before the application sees the call, so a 60 MiB call without a token was received and parsed before it
// was refused. Here the token is checked from the metadata first; only then is the message read (StartRead),
// parsed and handed to the unary handler, which ends the call through End (t_unary_end). The client sees a unary
// call: one request, one response or a status.
template <typename Request, typename Response>
class AuthorizedFirst final : public grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>, public UnaryEnd {
 public:
  using Handler = grpc::ServerUnaryReactor* (SkillServiceImpl::*)(grpc::CallbackServerContext*, const Request*,
                                                                  Response*);
  AuthorizedFirst(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method, Handler handler)
      : service_(service), ctx_(ctx), method_(method), handler_(handler) {
    try {
      service->Authorize(ctx, method, &caller_);
    } catch (const std::exception& e) {
      Refuse(ToStatus(e));  // nothing of the message was read
      return;
    }
    StartRead(&wire_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      Refuse(grpc::Status(StatusCode::INVALID_ARGUMENT, "request: no message before the end of the stream"));
      return;
    }
    if (!grpc::SerializationTraits<Request>::Deserialize(&wire_, &request_).ok()) {
      Refuse(grpc::Status(StatusCode::INVALID_ARGUMENT, std::string("request: not a ") + Request::descriptor()->full_name()));
      return;
    }
    t_unary_end = this;
    try {
      (service_->*handler_)(ctx_, &request_, &response_);
    } catch (...) {
      t_unary_end = nullptr;
      throw;
    }
    t_unary_end = nullptr;
  }

  void End(const grpc::Status& status) override {
    if (!status.ok()) {
      Finish(status);
      return;
    }
    bool own = false;
    if (!grpc::SerializationTraits<Response>::Serialize(response_, &out_, &own).ok()) {
      Finish(grpc::Status(StatusCode::INTERNAL, "cannot serialize the response"));
      return;
    }
    StartWriteAndFinish(&out_, grpc::WriteOptions(), grpc::Status::OK);
  }

  void OnDone() override { delete this; }
  void OnCancel() override {}

 private:
  void Refuse(const grpc::Status& status) {
    CallLog log(service_->log(), method_, ctx_);
    *log.caller() = caller_;
    log.Done(status);
    Finish(status);
  }

  SkillServiceImpl* service_;
  Caller caller_;
  grpc::CallbackServerContext* ctx_;
  const char* method_;
  Handler handler_;
  grpc::ByteBuffer wire_;
  Request request_;
  Response response_;
  grpc::ByteBuffer out_;
};

}  // namespace

template <typename Request, typename Response>
void SkillServiceImpl::ReadAfterAuthorizing(
    const char* method,
    grpc::ServerUnaryReactor* (SkillServiceImpl::*handler)(grpc::CallbackServerContext*, const Request*, Response*)) {
  // The method's index in the generated service is its order in proto/skill/v1/service.proto: looked up by name,
  // so that a method added or moved there cannot leave another method's handler in its place.
  const google::protobuf::ServiceDescriptor* service =
      google::protobuf::DescriptorPool::generated_pool()->FindServiceByName("skill.v1.SkillService");
  const google::protobuf::MethodDescriptor* found = service == nullptr ? nullptr : service->FindMethodByName(method);
  if (found == nullptr || found->client_streaming() || found->server_streaming()) {
    std::fprintf(stderr, "skill-server: internal error: skill.v1.SkillService has no unary method %s\n", method);
    std::abort();  // a build whose handlers and service.proto disagree: no call could be served right
  }
  const int index = found->index();
  const auto make = [this, method, handler](grpc::CallbackServerContext* ctx) {
    return new AuthorizedFirst<Request, Response>(this, ctx, method, handler);
  };
  using Bidi = grpc::internal::CallbackBidiHandler<grpc::ByteBuffer, grpc::ByteBuffer>;
  // Raw callback (ByteBuffer messages), then streamed: the method's type becomes BIDI_STREAMING, for which gRPC
  // reads no message before the handler asks for it.
  MarkMethodRawCallback(index, new Bidi(make));
  MarkMethodStreamed(index, new Bidi(make));
}

template <typename Request, typename Response>
void SkillServiceImpl::ReadAfterAuthorizing(
    const char* method,
    grpc::ServerWriteReactor<Response>* (SkillServiceImpl::*handler)(grpc::CallbackServerContext*, const Request*)) {
  const google::protobuf::ServiceDescriptor* service =
      google::protobuf::DescriptorPool::generated_pool()->FindServiceByName("skill.v1.SkillService");
  const google::protobuf::MethodDescriptor* found = service == nullptr ? nullptr : service->FindMethodByName(method);
  if (found == nullptr || found->client_streaming() || !found->server_streaming()) {
    std::fprintf(stderr, "skill-server: internal error: skill.v1.SkillService has no server-streaming method %s\n",
                 method);
    std::abort();  // as for the unary methods above
  }
  const int index = found->index();
  const std::string request_name = found->input_type()->full_name();
  const auto make = [this, method, handler, request_name](grpc::CallbackServerContext* ctx) {
    grpc::Status authorized;
    auto caller = std::make_shared<Caller>();
    try {
      Authorize(ctx, method, caller.get());
    } catch (const std::exception& e) {
      authorized = ToStatus(e);
    }
    return new ReadThenStream<Request, Response>(
        authorized, request_name, [this, ctx, handler](const Request* request) { return (this->*handler)(ctx, request); },
        [this, ctx, method, caller](const grpc::Status& status) {
          CallLog line(log(), method, ctx);
          *line.caller() = *caller;
          line.Done(status);
        });
  };
  using Bidi = grpc::internal::CallbackBidiHandler<grpc::ByteBuffer, grpc::ByteBuffer>;
  MarkMethodRawCallback(index, new Bidi(make));
  MarkMethodStreamed(index, new Bidi(make));
}

std::uint64_t CallsDone() { return CallLog::calls_done_.load(std::memory_order_relaxed); }

std::string NewTokenSecret() {
  static const char kAlphabet[] = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789";
  std::random_device rd;
  std::string s;
  for (int i = 0; i < 40; ++i) s.push_back(kAlphabet[rd() % 62]);
  return s;
}

SkillServiceImpl::SkillServiceImpl(storage::SkillLibrary& library, const ServerConfig& config,
                                   std::shared_ptr<spdlog::logger> log)
    : library_(library),
      config_(config),
      log_(std::move(log)),
      models_(library, static_cast<std::size_t>(config.limits.model_cache_bytes)),
      learning_pool_("learning", config.learning_threads, static_cast<std::size_t>(config.limits.max_queued_jobs)),
      compute_pool_("compute", config.compute_threads, static_cast<std::size_t>(config.limits.max_queued_jobs)) {
  // Every unary method: the token before the message (AuthorizedFirst).
  ReadAfterAuthorizing("ListDemonstrations", &SkillServiceImpl::ListDemonstrations);
  ReadAfterAuthorizing("GetDemonstration", &SkillServiceImpl::GetDemonstration);
  ReadAfterAuthorizing("DeleteDemonstration", &SkillServiceImpl::DeleteDemonstration);
  ReadAfterAuthorizing("GetSkill", &SkillServiceImpl::GetSkill);
  ReadAfterAuthorizing("ListSkills", &SkillServiceImpl::ListSkills);
  ReadAfterAuthorizing("ExportSkill", &SkillServiceImpl::ExportSkill);
  ReadAfterAuthorizing("ImportSkill", &SkillServiceImpl::ImportSkill);
  ReadAfterAuthorizing("DeleteSkill", &SkillServiceImpl::DeleteSkill);
  ReadAfterAuthorizing("PinSkill", &SkillServiceImpl::PinSkill);
  ReadAfterAuthorizing("GetTask", &SkillServiceImpl::GetTask);
  ReadAfterAuthorizing("ListTasks", &SkillServiceImpl::ListTasks);
  ReadAfterAuthorizing("ExportTask", &SkillServiceImpl::ExportTask);
  ReadAfterAuthorizing("ImportTask", &SkillServiceImpl::ImportTask);
  ReadAfterAuthorizing("DeleteTask", &SkillServiceImpl::DeleteTask);
  ReadAfterAuthorizing("PinTask", &SkillServiceImpl::PinTask);
  ReadAfterAuthorizing("PutCalibration", &SkillServiceImpl::PutCalibration);
  ReadAfterAuthorizing("GetCalibration", &SkillServiceImpl::GetCalibration);
  ReadAfterAuthorizing("GeneralizeGoals", &SkillServiceImpl::GeneralizeGoals);
  ReadAfterAuthorizing("ReportExecution", &SkillServiceImpl::ReportExecution);
  ReadAfterAuthorizing("ListExecutions", &SkillServiceImpl::ListExecutions);
  ReadAfterAuthorizing("CreateToken", &SkillServiceImpl::CreateToken);
  ReadAfterAuthorizing("ListTokens", &SkillServiceImpl::ListTokens);
  ReadAfterAuthorizing("RevokeToken", &SkillServiceImpl::RevokeToken);
  // Every server-streaming method too (ReadThenStream).
  ReadAfterAuthorizing("LearnSkill", &SkillServiceImpl::LearnSkill);
  ReadAfterAuthorizing("GenerateTrajectory", &SkillServiceImpl::GenerateTrajectory);
  // Not yet PlanTask: served through ReadThenStream its refusals (PresetStream::Fail) crashed the server (under
  // investigation); its message is received, but parsed only after the token (PlanTask itself).
  ReadAfterAuthorizing("Backup", &SkillServiceImpl::Backup);
}

SkillServiceImpl::~SkillServiceImpl() = default;

Caller SkillServiceImpl::Authorize(const grpc::CallbackServerContext* ctx, const char* method,
                                   Caller* identified) const {
  const auto& metadata = ctx->client_metadata();
  const auto it = metadata.find("authorization");
  if (it == metadata.end()) {
    Fail(StatusCode::UNAUTHENTICATED, "missing token: send the metadata 'authorization: Bearer <token>'");
  }
  const std::string value(it->second.data(), it->second.size());
  constexpr std::string_view kBearer = "Bearer ";
  if (value.compare(0, kBearer.size(), kBearer) != 0) {
    Fail(StatusCode::UNAUTHENTICATED, "authorization metadata must be 'Bearer <token>'");
  }
  const std::string_view secret = std::string_view(value).substr(kBearer.size());
  const storage::Sha256Digest digest = storage::Sha256(secret);
  const std::string key(reinterpret_cast<const char*>(digest.data()), digest.size());
  const std::uint64_t generation = library_.tokens().generation();  // before the query: see GenerationCache
  std::optional<KnownToken> token = known_tokens_.Find(key, generation);
  if (!token) {
    const std::optional<v1::TokenInfo> stored = library_.tokens().Find(secret);
    if (!stored) Fail(StatusCode::UNAUTHENTICATED, "unknown or revoked token");
    token = KnownToken{{stored->role(), stored->id()}, stored->revoked()};
    known_tokens_.Put(key, generation, *token);
  }
  if (token->revoked) Fail(StatusCode::UNAUTHENTICATED, "unknown or revoked token");
  if (identified != nullptr) *identified = token->caller;
  const std::string full = std::string("/skill.v1.SkillService/") + method;
  if (!RoleAllows(token->caller.role, full)) {
    Fail(StatusCode::PERMISSION_DENIED, std::string("role ") + RoleName(token->caller.role) + " may not call " + method);
  }
  return token->caller;
}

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

// ---- skills ----------------------------------------------------------------------------------------------------

grpc::ServerWriteReactor<v1::LearnSkillEvent>* SkillServiceImpl::LearnSkill(grpc::CallbackServerContext* ctx,
                                                                            const v1::LearnSkillRequest* req) {
  const v1::LearnSkillRequest request = *req;
  return Stream<v1::LearnSkillEvent>(
      this, learning_pool_, ctx, "LearnSkill", [this, request, ctx](const Caller&, QueueWriter<v1::LearnSkillEvent>* out) {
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
                base_T_camera = codec::DecodeCalibration(library_.calibrations().Get("default")).base_T_camera;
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
        learning::SkillModel model = learning::LearnSkill(trajectories, params, names);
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
  return Unary(this, ctx, "ImportSkill", [&](const Caller&) {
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

namespace {

// The listing row of one name after a pin (or unpin).
template <typename Store>
storage::VersionSummary PinAndSummarise(Store& store, const v1::PinRequest& req) {
  if (req.version() == 0) {
    store.Unpin(req.name());
  } else {
    store.Pin(req.name(), req.version());
  }
  for (const storage::VersionSummary& s : store.List()) {
    if (s.name == req.name()) return s;
  }
  Fail(StatusCode::NOT_FOUND, "'" + req.name() + "' not found");
}

}  // namespace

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

grpc::ServerUnaryReactor* SkillServiceImpl::PinTask(grpc::CallbackServerContext* ctx, const v1::PinRequest* req,
                                                    v1::TaskSummary* resp) {
  return Unary(this, ctx, "PinTask", [&](const Caller&) {
    const storage::VersionSummary s = PinAndSummarise(library_.tasks(), *req);
    resp->set_name(s.name);
    resp->set_latest_version(s.latest_version);
    resp->set_pinned_version(s.pinned_version);
    resp->set_versions(s.version_count);
    resp->set_updated_at(s.latest_created_at);
  });
}

// ---- tasks -----------------------------------------------------------------------------------------------------

grpc::ServerReadReactor<v1::LearnTaskRequest>* SkillServiceImpl::LearnTask(grpc::CallbackServerContext* ctx,
                                                                            v1::Task* resp) {
  return new LearnTaskReactor(this, ctx, resp);
}

grpc::ServerUnaryReactor* SkillServiceImpl::GetTask(grpc::CallbackServerContext* ctx, const v1::GetTaskRequest* req,
                                                    v1::Task* resp) {
  return Unary(this, ctx, "GetTask", [&](const Caller&) { *resp = library_.tasks().Get(req->task(), req->version()); });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ListTasks(grpc::CallbackServerContext* ctx, const v1::ListTasksRequest*,
                                                      v1::ListTasksResponse* resp) {
  return Unary(this, ctx, "ListTasks", [&](const Caller&) {
    for (const storage::VersionSummary& s : library_.tasks().List()) {
      v1::TaskSummary* out = resp->add_tasks();
      out->set_name(s.name);
      out->set_latest_version(s.latest_version);
      out->set_pinned_version(s.pinned_version);
      out->set_versions(s.version_count);
      out->set_updated_at(s.latest_created_at);
      out->set_operations(static_cast<std::uint32_t>(library_.tasks().Get(s.name).operations_size()));
    }
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ExportTask(grpc::CallbackServerContext* ctx, const v1::GetTaskRequest* req,
                                                       v1::ExportResponse* resp) {
  return Unary(this, ctx, "ExportTask", [&](const Caller&) {
    resp->set_json(codec::ToJson(library_.tasks().Get(req->task(), req->version())));
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ImportTask(grpc::CallbackServerContext* ctx, const v1::ImportTaskRequest* req,
                                                       v1::Task* resp) {
  return Unary(this, ctx, "ImportTask", [&](const Caller&) {
    v1::Task task;
    codec::ParseJson(req->json(), &task, "json");
    if (!req->rename().empty()) task.set_name(req->rename());
    CheckName(task.name(), "name", config_.limits.max_name_length);
    const Limits& limits = config_.limits;
    if (task.operations_size() > limits.max_plan_operations) {
      Fail(StatusCode::RESOURCE_EXHAUSTED, "json.operations: " + std::to_string(task.operations_size()) +
                                               ", over max_plan_operations = " + std::to_string(limits.max_plan_operations));
    }
    // Every observation PNG's declared size, before any is decoded (a small PNG can declare a huge image).
    for (int i = 0; i < task.operations_size(); ++i) {
      for (const auto& [name, o] : {std::pair<const char*, const v1::Observation*>{"pre_pick", &task.operations(i).pre_pick()},
                                    {"peg_in_hole", &task.operations(i).peg_in_hole()}}) {
        const std::vector<std::uint8_t> png(o->png().begin(), o->png().end());
        int w = 0, h = 0;
        const std::string f = "json.operations[" + std::to_string(i) + "]." + name + ".png";
        if (!learning::PeekImageSize(png, &w, &h)) InvalidArgument(f + ": not a PNG or JPEG image");
        if (w > limits.max_observation_px || h > limits.max_observation_px) {
          Fail(StatusCode::RESOURCE_EXHAUSTED, f + ": declared size " + std::to_string(w) + "x" + std::to_string(h) +
                                                   " over max_observation_px = " + std::to_string(limits.max_observation_px) +
                                                   " (refused before decoding)");
        }
      }
    }
    codec::DecodeTask(task);
    task.clear_created_at();
    *resp = library_.tasks().Add(std::move(task));
    models_.StoredTask(resp->name(), resp->version());
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::DeleteTask(grpc::CallbackServerContext* ctx, const v1::DeleteTaskRequest* req,
                                                       v1::DeleteResponse* resp) {
  return Unary(this, ctx, "DeleteTask", [&](const Caller&) {
    library_.tasks().Delete(req->task());
    models_.ForgetTask(req->task());
    resp->set_deleted(1);
  });
}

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

// ---- generalisation and planning -------------------------------------------------------------------------------

namespace {

cv::Mat DecodeRequestImage(const std::string& bytes, const Limits& limits, const learning::CameraCalibration& c) {
  if (bytes.empty()) InvalidArgument("image: empty");
  if (static_cast<std::int64_t>(bytes.size()) > limits.max_image_bytes) {
    Fail(StatusCode::RESOURCE_EXHAUSTED, "image: " + std::to_string(bytes.size()) + " bytes, over the limit of " +
                                             std::to_string(limits.max_image_bytes));
  }
  const std::vector<std::uint8_t> data(bytes.begin(), bytes.end());
  RefuseOversizedImage(data, limits, "image");
  int w = 0, h = 0;  // the calibration's size from the header, before decoding
  if (learning::PeekImageSize(data, &w, &h) && (w != c.width || h != c.height)) {
    InvalidArgument("image: " + std::to_string(w) + "x" + std::to_string(h) + " (from its header), the calibration's size is " +
                    std::to_string(c.width) + "x" + std::to_string(c.height));
  }
  cv::Mat image = learning::DecodeImage(data, "image", {limits.max_image_width, limits.max_image_height, limits.max_image_bytes});
  if (image.cols != c.width || image.rows != c.height) {
    InvalidArgument("image: " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                    ", the calibration's size is " + std::to_string(c.width) + "x" + std::to_string(c.height));
  }
  return image;
}

}  // namespace

grpc::ServerUnaryReactor* SkillServiceImpl::GeneralizeGoals(grpc::CallbackServerContext* ctx,
                                                            const v1::GeneralizeGoalsRequest* req,
                                                            v1::GeneralizedGoals* resp) {
  return UnaryOnPool(this, compute_pool_, ctx, "GeneralizeGoals", [this, req, resp](const Caller&) {
    const learning::CameraCalibration calibration =
        codec::DecodeCalibration(library_.calibrations().Get(req->calibration().empty() ? "default" : req->calibration()));
    const auto task = Task(req->task(), req->task_version(), nullptr);
    const cv::Mat image = DecodeRequestImage(req->image(), config_.limits, calibration);
    const auto start = Clock::now();
    *resp = codec::EncodeGoals(task->Generalise(image, calibration));
    v1::Timing* t = resp->add_timings();
    t->set_stage("generalise");
    t->set_seconds(std::chrono::duration<double>(Clock::now() - start).count());
  });
}

grpc::ServerWriteReactor<v1::TrajectoryChunk>* SkillServiceImpl::GenerateTrajectory(
    grpc::CallbackServerContext* ctx, const v1::GenerateTrajectoryRequest* req) {
  const v1::GenerateTrajectoryRequest request = *req;
  return Stream<v1::TrajectoryChunk>(
      this, compute_pool_, ctx, "GenerateTrajectory",
      [this, request](const Caller&, QueueWriter<v1::TrajectoryChunk>* out) {
        const learning::Phase phase = PhaseFromProto(request.phase());
        if (!request.has_start()) InvalidArgument("start: missing");
        if (!request.has_goal()) InvalidArgument("goal: missing");
        const Eigen::Vector3d start = BoundedPoint(request.start(), "start", config_.limits);
        const Eigen::Vector3d goal = BoundedPoint(request.goal(), "goal", config_.limits);
        if ((goal - start).norm() < 1e-6) {
          InvalidArgument("goal: equals start (" + std::to_string(goal.x()) + ", " + std::to_string(goal.y()) + ", " +
                          std::to_string(goal.z()) + "): a movement needs distinct start and goal");
        }
        if (!std::isfinite(request.dt()) || request.dt() < 0.0 || (request.dt() > 0.0 && request.dt() < 1e-4)) {
          InvalidArgument("dt: " + std::to_string(request.dt()) + " s, expected 0 (the skill's steps) or >= 0.0001");
        }
        const auto skill = Skill(request.skill(), request.skill_version(), nullptr);
        const double dt = request.dt() > 0.0 ? request.dt()
                                             : skill->primitive(phase).duration_s / 99.0;
        CheckPoints(skill->primitive(phase).dmp.tau / dt + 1.0, "trajectory", config_.limits);
        const learning::Trajectory tr = learning::GeneratePhase(*skill, phase, start, goal, dt);
        std::vector<v1::TrajectoryChunk> chunks;
        StreamPoints(tr, Eigen::VectorXd(), kPointsPerChunk,
                     [&chunks](v1::TrajectoryChunk c) { chunks.push_back(std::move(c)); });
        out->PushAllAndClose(std::move(chunks));
      });
}

namespace {

// Explicit-goal plans at a dt of at least this many seconds are made on the RPC thread (a four-operation plan
// at 2 ms has ~14 000 points, well under a millisecond of work); finer ones, plans from an image and plans to
// store go to the compute pool.
constexpr double kInlinePlanMinDt = 0.002;

// Plans `request`: the stream's messages, the header with the first points in one message, the rest (a plan of
// more than kPlanPointsPerMessage points) after it.
// The header is made on `arena`.
std::vector<grpc::ByteBuffer> MakePlan(SkillServiceImpl& service, const v1::PlanTaskRequest& request,
                                       google::protobuf::Arena* arena) {
  if (!std::isfinite(request.dt()) || request.dt() < 1e-4 || request.dt() > 1.0) {
    InvalidArgument("dt: " + std::to_string(request.dt()) + " s, expected in [0.0001, 1]");
  }
  ServedVersion task_served;
  const auto task = service.Task(request.task(), request.task_version(), &task_served);
  ServedVersion skill_served;
  const auto skill = service.Skill(request.skill(), request.skill_version(), &skill_served);
  const learning::GoalLearningParams& p = task->task().params;
  learning::TaskPoints points;
  points.initial = p.initial_point;
  points.final_point = p.final_point;
  points.approach_clearance_m = p.approach_clearance_m;
  points.chain_operations = p.chain_operations;  // paper Algorithm 2 line 12 unless the task chains
  std::vector<learning::OperationYaw> yaws;
  std::vector<std::uint32_t> operation_numbers;  // the task's number of each planned operation
  v1::GeneralizedGoals found_goals;              // from the image
  const Limits& limits = service.config().limits;
  if (request.has_explicit_goals()) {
    const auto& ops = request.explicit_goals().operations();
    if (ops.empty()) InvalidArgument("explicit_goals.operations: empty");
    if (ops.size() > limits.max_plan_operations) {
      Fail(StatusCode::RESOURCE_EXHAUSTED, "explicit_goals.operations: " + std::to_string(ops.size()) +
                                               ", over max_plan_operations = " +
                                               std::to_string(limits.max_plan_operations));
    }
    for (int i = 0; i < ops.size(); ++i) {
      const std::string f = "explicit_goals.operations[" + std::to_string(i) + "]";
      if (!ops[i].has_pick()) InvalidArgument(f + ".pick: missing");
      if (!ops[i].has_place()) InvalidArgument(f + ".place: missing");
      const Eigen::Vector3d pick = BoundedPoint(ops[i].pick(), f + ".pick", limits);
      const Eigen::Vector3d place = BoundedPoint(ops[i].place(), f + ".place", limits);
      points.operations.emplace_back(pick, place);
      const double pick_yaw = ops[i].pick_yaw_rad(), turn = ops[i].gripper_rotation_rad();
      if (!std::isfinite(pick_yaw)) InvalidArgument(f + ".pick_yaw_rad: " + std::to_string(pick_yaw) + " is not finite");
      if (!std::isfinite(turn)) InvalidArgument(f + ".gripper_rotation_rad: " + std::to_string(turn) + " is not finite");
      yaws.push_back({pick_yaw, pick_yaw + turn});
      operation_numbers.push_back(static_cast<std::uint32_t>(i + 1));
    }
  } else if (request.goals_case() == v1::PlanTaskRequest::kImage) {
    const learning::CameraCalibration calibration = codec::DecodeCalibration(
        service.library().calibrations().Get(request.calibration().empty() ? "default" : request.calibration()));
    const cv::Mat image = DecodeRequestImage(request.image(), service.config().limits, calibration);
    const std::vector<learning::OperationGoals> found = task->Generalise(image, calibration);
    found_goals = codec::EncodeGoals(found);
    for (const learning::OperationGoals& g : found) {
      if (!g.pick.found || !g.place.found) {
        if (request.skip_unfound()) continue;
        Fail(StatusCode::FAILED_PRECONDITION,
             "operation " + std::to_string(g.operation) + ": " + (g.pick.found ? "place" : "pick") +
                 " not found in the image: " + (g.pick.found ? g.place.rejection : g.pick.rejection));
      }
      points.operations.emplace_back(g.pick.point, g.place.point);
      yaws.push_back(GripperYaws(g));
      operation_numbers.push_back(static_cast<std::uint32_t>(g.operation));
    }
    if (points.operations.empty()) {
      Fail(StatusCode::FAILED_PRECONDITION, "no operation's goals were found in the image (skip_unfound): " +
                                                 (found.empty() ? std::string("the task has none")
                                                                : "operation 1: " + (found[0].pick.found
                                                                                         ? found[0].place.rejection
                                                                                         : found[0].pick.rejection)));
    }
  } else {
    InvalidArgument("goals: give an image or explicit_goals");
  }
  for (std::size_t i = 0; i < points.operations.size(); ++i) {
    if ((points.operations[i].first - points.operations[i].second).norm() < 1e-6) {
      InvalidArgument("operation " + std::to_string(i + 1) + ": pick == place");
    }
  }
  // The plan's size before it is made: per operation each phase lasts its DMP's tau, plus four vertical moves with
  // an approach clearance.
  double seconds_per_operation = 0.0;
  for (learning::Phase phase : {learning::Phase::kApproachPick, learning::Phase::kArrivePlace, learning::Phase::kWithdraw}) {
    seconds_per_operation += skill->primitive(phase).dmp.tau + request.dt();
  }
  if (points.approach_clearance_m > 0.0) seconds_per_operation += 4.0 * (points.vertical_move_s + request.dt());
  CheckPoints(static_cast<double>(points.operations.size()) * seconds_per_operation / request.dt(), "plan", limits);
  // Issue 14: the arm is part of the plan. An operation whose pick or place the cell's robot cannot reach is
  // refused before planning, with its reason; every other one is checked in joint space, shaped if need be.
  const learning::RobotProfile& robot = service.config().robot;
  std::vector<v1::OperationArmCheck> arm_checks;
  {
    learning::TaskPoints reachable = points;
    reachable.operations.clear();
    std::vector<learning::OperationYaw> reachable_yaws;
    std::vector<std::uint32_t> reachable_numbers;
    const Eigen::Vector3d up(0.0, 0.0, points.approach_clearance_m);
    std::string first_reason;
    for (std::size_t i = 0; i < points.operations.size(); ++i) {
      const auto& [pick, place] = points.operations[i];
      std::string why;
      for (const auto& [what, point] : {std::pair<const char*, Eigen::Vector3d>{"pick", pick}, {"place", place},
                                        {"above the pick", pick + up}, {"above the place", place + up}}) {
        const std::string r = learning::PointOutOfReach(point, robot);
        if (!r.empty() && why.empty()) why = std::string(what) + " " + r;
      }
      if (why.empty()) {
        reachable.operations.push_back(points.operations[i]);
        reachable_yaws.push_back(yaws[i]);
        reachable_numbers.push_back(operation_numbers[i]);
        continue;
      }
      v1::OperationArmCheck c;
      c.set_operation(operation_numbers[i]);
      c.add_violations(why);
      arm_checks.push_back(c);
      if (first_reason.empty()) first_reason = "operation " + std::to_string(operation_numbers[i]) + ": " + why;
    }
    if (reachable.operations.empty()) {
      Fail(StatusCode::FAILED_PRECONDITION, "no operation is within the reach of the robot (" + robot.model + "): " +
                                                first_reason);
    }
    points = std::move(reachable);
    yaws = std::move(reachable_yaws);
    operation_numbers = std::move(reachable_numbers);
  }
  learning::TaskTrajectory plan = learning::GenerateTask(*skill, points, *service.Rollouts(skill, request.dt()));
  const Eigen::VectorXd yaw = learning::ToolYawProfile(plan, yaws);
  const Eigen::Index n = plan.trajectory.size();
  for (const learning::OperationArmCheck& check : learning::PlanTaskOnArm(&plan, yaw, robot)) {
    v1::OperationArmCheck c;
    c.set_operation(operation_numbers[static_cast<std::size_t>(check.operation - 1)]);
    c.set_planned(true);
    c.set_feasible(check.feasible);
    if (check.feasible) {
      c.set_elbow(learning::ElbowName(check.elbow));
      c.set_quarter_turns(check.quarter_turns);
      c.set_slowdown(check.slowdown);
    }
    c.set_shaped(check.shaped);
    if (check.shaped) {
      for (double s : check.similarity) c.add_similarity(s);
      c.set_max_shift_m(check.max_shift_m);
    }
    for (const std::string& v : check.violations) c.add_violations(v);
    arm_checks.push_back(std::move(c));
  }
  std::sort(arm_checks.begin(), arm_checks.end(), [](const v1::OperationArmCheck& a, const v1::OperationArmCheck& b) {
    return a.operation() < b.operation();
  });

  v1::PlanHeader* h = google::protobuf::Arena::CreateMessage<v1::PlanHeader>(arena);
  h->set_task(task_served.name);
  h->set_task_version(task_served.version);
  h->set_skill(skill_served.name);
  h->set_skill_version(skill_served.version);
  if (request.has_explicit_goals()) {
    const auto& ops = request.explicit_goals().operations();
    for (int i = 0; i < ops.size(); ++i) {
      v1::OperationGoals* g = h->mutable_goals()->add_operations();
      g->set_operation(static_cast<std::uint32_t>(i + 1));
      g->mutable_pick()->set_found(true);
      *g->mutable_pick()->mutable_point() = ops[i].pick();
      g->mutable_place()->set_found(true);
      *g->mutable_place()->mutable_point() = ops[i].place();
      g->set_gripper_rotation_rad(ops[i].gripper_rotation_rad());
    }
  } else {
    *h->mutable_goals() = found_goals;
  }
  h->set_points(static_cast<std::uint32_t>(n));
  h->set_dt(request.dt());
  for (const learning::GripperEvent& e : plan.gripper) {
    v1::GripperEvent* g = h->add_gripper_events();
    g->set_t(e.t);
    g->set_action(e.action == learning::GripperAction::kClose ? v1::GRIPPER_CLOSE : v1::GRIPPER_OPEN);
    g->set_operation(operation_numbers[static_cast<std::size_t>(e.operation - 1)]);
  }
  AddSegments(plan.segments, operation_numbers, h->mutable_segments());
  h->set_robot_model(robot.model);
  for (v1::OperationArmCheck& c : arm_checks) *h->add_arm_checks() = std::move(c);
  if (request.store()) {
    v1::Plan stored;
    stored.set_id(std::to_string(std::chrono::system_clock::now().time_since_epoch().count()) + "-" +
                  std::to_string(std::random_device{}() % 100000));
    stored.set_task(h->task());
    stored.set_task_version(h->task_version());
    stored.set_skill(h->skill());
    stored.set_skill_version(h->skill_version());
    *stored.mutable_goals() = h->goals();
    stored.set_dt(request.dt());
    StreamPoints(plan.trajectory, yaw, kPlanPointsPerMessage, [&](const v1::TrajectoryChunk& c) {
      codec::AppendPoints(c, h->segments(), stored.mutable_points());
    });
    *stored.mutable_gripper_events() = h->gripper_events();
    stored.set_robot_model(h->robot_model());
    *stored.mutable_arm_checks() = h->arm_checks();
    h->set_plan_id(service.library().plans().Add(std::move(stored)).id());
  }
  std::vector<grpc::ByteBuffer> messages;
  for (Eigen::Index begin = 0; begin < n; begin += kPlanPointsPerMessage) {
    messages.push_back(EncodePlanChunk(begin == 0 ? h : nullptr, plan.trajectory, yaw, begin,
                                       std::min<Eigen::Index>(n, begin + kPlanPointsPerMessage)));
  }
  return messages;
}

}  // namespace

grpc::ServerWriteReactor<grpc::ByteBuffer>* SkillServiceImpl::PlanTask(grpc::CallbackServerContext* ctx,
                                                                      const grpc::ByteBuffer* req) {
  // The request and the plan's header live on this thread's arena, reset per call: a plan's ~50 small messages
  // cost no allocation (the arena's first block is the thread's own; a plan made here never outlives the call).
  thread_local std::vector<char> block(64 << 10);
  thread_local google::protobuf::Arena arena([] {
    google::protobuf::ArenaOptions options;
    options.initial_block = block.data();
    options.initial_block_size = block.size();
    return options;
  }());
  struct ResetOnExit {
    google::protobuf::Arena& arena;
    ~ResetOnExit() { arena.Reset(); }  // also after a large request (an image): its blocks are freed at once
  } reset{arena};
  // The token before the message is parsed (it was parsed first: up to max_message_mb of work for anyone).
  Caller caller;
  try {
    Authorize(ctx, "PlanTask", &caller);
  } catch (const std::exception& e) {
    auto* stream = new PresetStream<grpc::ByteBuffer>(this, ctx, "PlanTask");
    *stream->caller() = caller;
    stream->Fail(ToStatus(e));
    return stream;
  }
  v1::PlanTaskRequest& request = *google::protobuf::Arena::CreateMessage<v1::PlanTaskRequest>(&arena);
  grpc::ByteBuffer wire(*req);  // Deserialize consumes its buffer; this copy shares the slices
  const bool parsed = grpc::SerializationTraits<v1::PlanTaskRequest>::Deserialize(&wire, &request).ok();
  // A plan with explicit goals is tens of microseconds of work: made here, on the RPC thread, it saves the two
  // thread switches of the pool's hand-off (bench_server_load: a higher plan rate on 2 cores).
  if (!parsed || (request.has_explicit_goals() && !request.store() && request.dt() >= kInlinePlanMinDt)) {
    auto* stream = new PresetStream<grpc::ByteBuffer>(this, ctx, "PlanTask");
    *stream->caller() = caller;
    try {
      if (!parsed) InvalidArgument("request: not a skill.v1.PlanTaskRequest (" + std::to_string(req->Length()) + " bytes)");
      stream->Start(MakePlan(*this, request, &arena));
    } catch (const std::exception& e) {
      stream->Fail(ToStatus(e));
    }
    return stream;
  }
  return Stream<grpc::ByteBuffer>(this, compute_pool_, ctx, "PlanTask",
                                  [this, request](const Caller&, QueueWriter<grpc::ByteBuffer>* out) {
                                    google::protobuf::Arena arena;
                                    out->PushAllAndClose(MakePlan(*this, request, &arena));
                                  });
}

// ---- executions --------------------------------------------------------------------------------------------------

grpc::ServerUnaryReactor* SkillServiceImpl::ReportExecution(grpc::CallbackServerContext* ctx,
                                                            const v1::ExecutionReport* req, v1::ExecutionReport* resp) {
  return Unary(this, ctx, "ReportExecution", [&](const Caller&) {
    if (req->plan_id().empty()) InvalidArgument("plan_id: empty");
    for (int i = 0; i < req->operations_size(); ++i) {
      if (req->operations(i).outcome() == v1::OUTCOME_UNSPECIFIED) {
        InvalidArgument("operations[" + std::to_string(i) + "].outcome: unspecified");
      }
    }
    v1::ExecutionReport report = *req;
    report.clear_created_at();
    *resp = library_.executions().Add(std::move(report));
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ListExecutions(grpc::CallbackServerContext* ctx,
                                                           const v1::ListExecutionsRequest* req,
                                                           v1::ListExecutionsResponse* resp) {
  return Unary(this, ctx, "ListExecutions", [&](const Caller&) {
    if (req->plan_id().empty()) InvalidArgument("plan_id: empty (listing every execution is not supported yet)");
    for (auto& r : library_.executions().ListForPlan(req->plan_id())) *resp->add_executions() = std::move(r);
  });
}

// ---- administration ----------------------------------------------------------------------------------------------

grpc::ServerUnaryReactor* SkillServiceImpl::CreateToken(grpc::CallbackServerContext* ctx,
                                                        const v1::CreateTokenRequest* req, v1::CreateTokenResponse* resp) {
  return Unary(this, ctx, "CreateToken", [&](const Caller&) {
    if (req->role() != v1::ROLE_DEMONSTRATOR && req->role() != v1::ROLE_CELL && req->role() != v1::ROLE_OPERATOR) {
      InvalidArgument("role: " + std::to_string(static_cast<int>(req->role())) + " is not demonstrator, cell or operator");
    }
    if (req->label().size() > 256) InvalidArgument("label: " + std::to_string(req->label().size()) + " bytes, the limit is 256");
    for (unsigned char c : req->label()) {
      // Control characters (terminal escapes) would reach every operator's terminal that lists tokens.
      if (c < 0x20 || c == 0x7f) InvalidArgument("label: '" + EscapeForLog(req->label()) + "' has a control character");
    }
    const std::string secret = NewTokenSecret();
    v1::TokenInfo info;
    // The public id is drawn on its own: no part of it is a part of the secret.
    info.set_id(std::string(RoleName(req->role())) + "-" + NewTokenSecret().substr(0, 8));
    info.set_role(req->role());
    info.set_label(req->label());
    *resp->mutable_info() = library_.tokens().Add(secret, info);
    resp->set_token(secret);
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::ListTokens(grpc::CallbackServerContext* ctx, const v1::ListTokensRequest*,
                                                       v1::ListTokensResponse* resp) {
  return Unary(this, ctx, "ListTokens", [&](const Caller&) {
    for (auto& t : library_.tokens().List()) *resp->add_tokens() = std::move(t);
  });
}

grpc::ServerUnaryReactor* SkillServiceImpl::RevokeToken(grpc::CallbackServerContext* ctx,
                                                        const v1::RevokeTokenRequest* req, v1::TokenInfo* resp) {
  return Unary(this, ctx, "RevokeToken", [&](const Caller& caller) {
    const v1::TokenInfo target = library_.tokens().Get(req->id());
    if (target.role() == v1::ROLE_OPERATOR && !target.revoked()) {
      int operators = 0;
      for (const v1::TokenInfo& t : library_.tokens().List()) operators += t.role() == v1::ROLE_OPERATOR && !t.revoked();
      if (operators <= 1) {
        Fail(StatusCode::FAILED_PRECONDITION, "id: '" + req->id() + "' is the last operator token" +
                                                  (caller.token_id == req->id() ? " (the caller's own)" : "") +
                                                  "; create another operator token first");
      }
    }
    library_.tokens().Revoke(req->id());
    *resp = library_.tokens().Get(req->id());
  });
}

grpc::ServerWriteReactor<v1::FileChunk>* SkillServiceImpl::Backup(grpc::CallbackServerContext* ctx,
                                                                  const v1::BackupRequest*) {
  return Stream<v1::FileChunk>(this, learning_pool_, ctx, "Backup", [this](const Caller&, QueueWriter<v1::FileChunk>* out) {
    const std::filesystem::path path = std::filesystem::path(config_.data_dir) /
                                       ("backup-" + std::to_string(std::random_device{}()) + ".sqlite3");
    const RemoveOnExit remove{path};
    library_.Backup(path.string());
    std::ifstream in(path, std::ios::binary);
    if (!in) Fail(StatusCode::INTERNAL, "cannot read the backup back");
    std::string buffer(kBackupChunkBytes, '\0');
    for (;;) {
      in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
      const std::streamsize n = in.gcount();
      v1::FileChunk chunk;
      chunk.set_data(buffer.data(), static_cast<std::size_t>(n));
      chunk.set_last(!in);
      out->Push(std::move(chunk));
      if (!in) break;
      if (out->cancelled()) Fail(StatusCode::CANCELLED, "cancelled");
    }
  });
}

}  // namespace skill::server
