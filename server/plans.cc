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
#include "planning/task_planner.h"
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
// Points per message of a plan: codec::kPlanPointsPerMessage (the header with the first of them, one message for any
// plan of the usual size).
using codec::kPlanPointsPerMessage;

// Explicit-goal plans at a dt of at least this many seconds are made on the RPC thread (a four-operation plan
// at 2 ms has ~14 000 points, well under a millisecond of work); finer ones, plans from an image and plans to
// store go to the compute pool.
constexpr double kInlinePlanMinDt = 0.002;

// Plans `request`: the stream's messages, the header with the first points in one message, the rest (a plan of
// more than kPlanPointsPerMessage points) after it. The handler's part: the request's fields checked and
// converted, the models and the image fetched, planning::PlanTask called, its result encoded.
std::vector<v1::PlanChunk> MakePlan(SkillServiceImpl& service, const v1::PlanTaskRequest& request) {
  if (!std::isfinite(request.dt()) || request.dt() < 1e-4 || request.dt() > 1.0) {
    InvalidArgument("dt: " + std::to_string(request.dt()) + " s, expected in [0.0001, 1]");
  }
  ServedVersion task_served;
  const auto task = service.Task(request.task(), request.task_version(), &task_served);
  ServedVersion skill_served;
  const auto skill = service.Skill(request.skill(), request.skill_version(), &skill_served);
  const Limits& limits = service.config().limits;
  planning::PlanGoals goals;
  if (request.has_explicit_goals()) {
    const auto& ops = request.explicit_goals().operations();
    if (ops.empty()) InvalidArgument("explicit_goals.operations: empty");
    if (ops.size() > limits.max_plan_operations) {
      Fail(StatusCode::RESOURCE_EXHAUSTED, "explicit_goals.operations: " + std::to_string(ops.size()) +
                                               ", over max_plan_operations = " +
                                               std::to_string(limits.max_plan_operations));
    }
    goals.given.reserve(static_cast<std::size_t>(ops.size()));
    for (int i = 0; i < ops.size(); ++i) {
      const std::string f = "explicit_goals.operations[" + std::to_string(i) + "]";
      if (!ops[i].has_pick()) InvalidArgument(f + ".pick: missing");
      if (!ops[i].has_place()) InvalidArgument(f + ".place: missing");
      planning::GivenOperation& op = goals.given.emplace_back();
      op.pick = BoundedPoint(ops[i].pick(), f + ".pick", limits);
      op.place = BoundedPoint(ops[i].place(), f + ".place", limits);
      op.pick_yaw_rad = ops[i].pick_yaw_rad();
      op.gripper_rotation_rad = ops[i].gripper_rotation_rad();
      if (!std::isfinite(op.pick_yaw_rad)) {
        InvalidArgument(f + ".pick_yaw_rad: " + std::to_string(op.pick_yaw_rad) + " is not finite");
      }
      if (!std::isfinite(op.gripper_rotation_rad)) {
        InvalidArgument(f + ".gripper_rotation_rad: " + std::to_string(op.gripper_rotation_rad) + " is not finite");
      }
    }
  } else if (request.goals_case() != v1::PlanTaskRequest::kImage) {
    InvalidArgument("goals: give an image or explicit_goals");
  }
  goals.skip_unfound = request.skip_unfound();
  // The operations filter: the task's numbers (given goals: 1..n in order), each once.
  const std::size_t known = request.has_explicit_goals() ? goals.given.size() : task->task().operations.size();
  for (int i = 0; i < request.operations_size(); ++i) {
    const std::uint32_t number = request.operations(i);
    const std::string f = "operations[" + std::to_string(i) + "]";
    if (number == 0) InvalidArgument(f + ": 0, operations are numbered from 1");
    if (number > known) {
      InvalidArgument(f + ": " + std::to_string(number) + ", beyond the " + std::to_string(known) + " operations of " +
                      (request.has_explicit_goals() ? std::string("explicit_goals")
                                                    : "task '" + task_served.name + "'"));
    }
    for (int j = 0; j < i; ++j) {
      if (request.operations(j) == number) {
        InvalidArgument(f + ": " + std::to_string(number) + " given twice (also operations[" + std::to_string(j) +
                        "])");
      }
    }
    goals.operations.push_back(number);
  }
  learning::CameraCalibration calibration;
  cv::Mat image;
  if (request.goals_case() == v1::PlanTaskRequest::kImage) {
    const std::string calibration_name = request.calibration().empty() ? "default" : request.calibration();
    calibration = codec::DecodeStored("calibration '" + calibration_name + "'", [&] {
      return codec::DecodeCalibration(service.library().calibrations().Get(calibration_name));
    });
    image = DecodeRequestImage(request.image(), limits, calibration);
    goals.generaliser = task.get();
    goals.image = &image;
    goals.calibration = &calibration;
  }
  const auto rollouts = service.Rollouts(skill, request.dt());
  const learning::RobotProfile& robot = service.config().robot;
  planning::PlanInputs inputs;
  inputs.skill = skill.get();
  inputs.rollouts = rollouts.get();
  inputs.task = &task->task().params;
  inputs.robot = &robot;
  inputs.dt = request.dt();
  inputs.max_points = limits.max_points_per_request;
  planning::TaskPlan plan;
  try {
    plan = planning::PlanTask(inputs, goals);
  } catch (const planning::PlanRefused& e) {
    Fail(e.kind() == planning::PlanRefused::Kind::kLimit ? StatusCode::RESOURCE_EXHAUSTED
                                                         : StatusCode::FAILED_PRECONDITION,
         e.what());
  }
  const std::vector<std::uint32_t>& operation_numbers = plan.operation_numbers;
  const Eigen::Index n = plan.trajectory.trajectory.size();

  // One message per kPlanPointsPerMessage points (at least one: the header's).
  std::vector<v1::PlanChunk> messages(static_cast<std::size_t>(std::max<Eigen::Index>(
      1, (n + kPlanPointsPerMessage - 1) / kPlanPointsPerMessage)));
  v1::PlanHeader* h = messages.front().mutable_header();
  h->set_task(task_served.name);
  h->set_task_version(task_served.version);
  h->set_skill(skill_served.name);
  h->set_skill_version(skill_served.version);
  if (request.has_explicit_goals()) {
    // The goals as given, with the yaws the plan used (the image's goals carry theirs from EncodeGoals).
    const auto& ops = request.explicit_goals().operations();
    for (int i = 0; i < ops.size(); ++i) {
      const learning::OperationGoals& used = plan.goals[static_cast<std::size_t>(i)];
      v1::OperationGoals* g = h->mutable_goals()->add_operations();
      g->set_operation(static_cast<std::uint32_t>(i + 1));
      g->mutable_pick()->set_found(true);
      *g->mutable_pick()->mutable_point() = ops[i].pick();
      g->mutable_place()->set_found(true);
      *g->mutable_place()->mutable_point() = ops[i].place();
      g->set_gripper_rotation_rad(used.gripper_rotation_rad);
      g->set_pick_yaw_rad(used.pick_yaw_rad);
      g->set_place_yaw_rad(used.place_yaw_rad);
    }
  } else {
    *h->mutable_goals() = codec::EncodeGoals(plan.goals);
  }
  h->set_points(static_cast<std::uint32_t>(n));
  h->set_dt(request.dt());
  for (const learning::GripperEvent& e : plan.trajectory.gripper) {
    v1::GripperEvent* g = h->add_gripper_events();
    g->set_t(e.t);
    g->set_action(e.action == learning::GripperAction::kClose ? v1::GRIPPER_CLOSE : v1::GRIPPER_OPEN);
    g->set_operation(operation_numbers[static_cast<std::size_t>(e.operation - 1)]);
    if (e.row < 0 || e.row >= n) {
      Fail(StatusCode::INTERNAL, "plan: gripper event at t = " + std::to_string(e.t) + " s has no row (" +
                                     std::to_string(e.row) + " of " + std::to_string(n) + ")");
    }
    g->set_point(static_cast<std::uint32_t>(e.row));
  }
  AddSegments(plan.trajectory.segments, operation_numbers, h->mutable_segments());
  h->set_robot_model(robot.model);
  for (const learning::OperationArmCheck& check : plan.arm_checks) {
    v1::OperationArmCheck* c = h->add_arm_checks();
    c->set_operation(static_cast<std::uint32_t>(check.operation));
    // Planned: every checked operation (an operation out of reach has its reason and no branch tried).
    const bool planned = std::find(operation_numbers.begin(), operation_numbers.end(),
                                   static_cast<std::uint32_t>(check.operation)) != operation_numbers.end();
    c->set_planned(planned);
    if (planned) {
      c->set_feasible(check.feasible);
      if (check.feasible) {
        c->set_elbow(learning::ElbowName(check.elbow));
        c->set_quarter_turns(check.quarter_turns);
        c->set_slowdown(check.slowdown);
      }
      c->set_shaped(check.shaped);
      if (check.shaped) {
        for (double s : check.similarity) c->add_similarity(s);
        c->set_max_shift_m(check.max_shift_m);
      }
    }
    for (const std::string& v : check.violations) c->add_violations(v);
  }
  const learning::Trajectory& tr = plan.trajectory.trajectory;
  const Eigen::VectorXd& yaw = plan.trajectory.yaw;
  for (Eigen::Index begin = 0; begin < n; begin += kPlanPointsPerMessage) {
    FillPoints(tr, yaw, begin, std::min<Eigen::Index>(n, begin + kPlanPointsPerMessage),
               messages[static_cast<std::size_t>(begin / kPlanPointsPerMessage)].mutable_points());
  }
  if (request.store()) {
    // Stored as streamed (issue 16: one form): the header, plan_id set, and the messages' columns joined, the
    // same doubles.
    h->set_plan_id(std::to_string(std::chrono::system_clock::now().time_since_epoch().count()) + "-" +
                   std::to_string(std::random_device{}() % 100000));
    v1::Plan stored;
    *stored.mutable_header() = *h;
    for (const v1::PlanChunk& m : messages) codec::AppendColumns(m.points(), stored.mutable_columns());
    service.library().plans().Add(std::move(stored));
  }
  return messages;
}

}  // namespace

void SkillServiceImpl::GenerateTrajectory(grpc::CallbackServerContext* ctx, const v1::GenerateTrajectoryRequest* req,
                                          std::shared_ptr<QueueWriter<v1::TrajectoryChunk>> writer) {
  const v1::GenerateTrajectoryRequest request = *req;
  Stream(compute_pool_, ctx, std::move(writer),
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

void SkillServiceImpl::PlanTask(grpc::CallbackServerContext* ctx, const v1::PlanTaskRequest* req,
                                std::shared_ptr<QueueWriter<v1::PlanChunk>> writer) {
  // A plan with explicit goals is tens of microseconds of work: made here, on the thread that read the request, it
  // saves the two thread switches of the pool's hand-off (bench_server_load: a higher plan rate on 2 cores). A
  // refusal (an exception) ends the call with its status (ReadThenStream).
  if (req->has_explicit_goals() && !req->store() && req->dt() >= kInlinePlanMinDt) {
    writer->PushAllAndClose(MakePlan(*this, *req));
    return;
  }
  const v1::PlanTaskRequest request = *req;
  Stream(compute_pool_, ctx, std::move(writer), [this, request](const Caller&, QueueWriter<v1::PlanChunk>* out) {
    out->PushAllAndClose(MakePlan(*this, request));
  });
}

}  // namespace skill::server
