// Counts every call of the server into Metrics::Global() (method, status, latency from the call's start to its
// status): a gRPC server interceptor, installed by main only when the metrics endpoint is on, so that a server
// without it pays nothing per call. It sees every service's calls (also grpc.health.v1 and reflection), as the
// transport does.
#pragma once

#include <memory>
#include <vector>

#include <grpcpp/support/server_interceptor.h>

namespace skill::server {

/// The interceptor creators to hand to grpc::ServerBuilder::experimental().SetInterceptorCreators().
std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> CallMetricsInterceptors();

/// The method label of a full gRPC method name: "PlanTask" for "/skill.v1.SkillService/PlanTask", "Health/Check"
/// for another service's "/grpc.health.v1.Health/Check".
std::string MethodLabel(const char* full_method);

}  // namespace skill::server
