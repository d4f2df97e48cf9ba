// SkillServiceImpl: trajectories and plans (GenerateTrajectory, PlanTask).
#include "server/service.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "codec/plan_codec.h"
#include "codec/stored_record.h"
#include "codec/task_codec.h"
#include "robot/arm_check.h"
#include "core/error.h"
#include "server/call_reactors.h"
#include "server/conversions.h"
#include "server/request_fields.h"

namespace skill::server {

namespace {

// Points per streamed chunk of a trajectory: 4 columns of doubles, 32 000 bytes, within the 64 KiB initial HTTP/2
// window of a new stream.
constexpr int kPointsPerChunk = 1000;
// Points per message of a plan: 16384 points are 640 KiB (5 columns), under a sixth of gRPC's default receive
// limit (4 MiB), so a plan (a four-operation plan at 50 Hz has 900 points without the approach clearance, 1400
// with it) is one message, header included: one write, one read. A message over the stream's flow-control
// window waits for the client's window update (gRPC grows the window with the connection's bandwidth-delay
// product).
constexpr int kPlanPointsPerMessage = 16384;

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
    const std::string calibration_name = request.calibration().empty() ? "default" : request.calibration();
    const learning::CameraCalibration calibration = codec::DecodeStored(
        "calibration '" + calibration_name + "'",
        [&] { return codec::DecodeCalibration(service.library().calibrations().Get(calibration_name)); });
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

}  // namespace skill::server
