#include "server/roles.h"

#include <array>

namespace skill::server {
namespace {

constexpr std::string_view kService = "/skill.v1.SkillService/";

// Calls a demonstrator makes besides reading.
constexpr std::array<std::string_view, 3> kDemonstratorWrites = {"UploadDemonstration", "LearnSkill", "LearnTask"};
// Calls a cell makes besides reading.
constexpr std::array<std::string_view, 4> kCellWrites = {"GeneralizeGoals", "PlanTask", "GenerateTrajectory",
                                                          "ReportExecution"};
// Reading what demonstrators upload and learn (demonstrations, skills, tasks): every role.
constexpr std::array<std::string_view, 8> kReads = {"ListDemonstrations", "GetDemonstration", "GetSkill",
                                                     "ListSkills",         "ExportSkill",      "GetTask",
                                                     "ListTasks",          "ExportTask"};
// Reading the cell's side of the library (its camera calibration, the executions reported): cells and operators.
constexpr std::array<std::string_view, 3> kCellReads = {"GetCalibration", "ListCalibrations", "ListExecutions"};

template <std::size_t N>
bool Contains(const std::array<std::string_view, N>& names, std::string_view name) {
  for (std::string_view n : names) {
    if (n == name) return true;
  }
  return false;
}

}  // namespace

bool IsPublicMethod(std::string_view method) {
  return method.rfind("/grpc.health.v1.Health/", 0) == 0 || method.rfind("/grpc.reflection.", 0) == 0;
}

bool RoleAllows(v1::Role role, std::string_view method) {
  if (IsPublicMethod(method)) return true;
  if (role == v1::ROLE_OPERATOR) return true;
  if (method.substr(0, kService.size()) != kService) return false;
  const std::string_view name = method.substr(kService.size());
  switch (role) {
    case v1::ROLE_DEMONSTRATOR: return Contains(kReads, name) || Contains(kDemonstratorWrites, name);
    case v1::ROLE_CELL: return Contains(kReads, name) || Contains(kCellReads, name) || Contains(kCellWrites, name);
    case v1::ROLE_OPERATOR: return true;
    case v1::ROLE_UNSPECIFIED:
    default: return false;
  }
}

const char* RoleName(v1::Role role) {
  switch (role) {
    case v1::ROLE_DEMONSTRATOR: return "demonstrator";
    case v1::ROLE_CELL: return "cell";
    case v1::ROLE_OPERATOR: return "operator";
    default: return "unspecified";
  }
}

v1::Role ParseRole(std::string_view name) {
  if (name == "demonstrator") return v1::ROLE_DEMONSTRATOR;
  if (name == "cell") return v1::ROLE_CELL;
  if (name == "operator") return v1::ROLE_OPERATOR;
  return v1::ROLE_UNSPECIFIED;
}

}  // namespace skill::server
