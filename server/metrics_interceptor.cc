#include "server/metrics_interceptor.h"

#include <chrono>
#include <cstring>
#include <string>

#include <grpcpp/support/interceptor.h>

#include "server/metrics.h"

namespace skill::server {
namespace {

using Clock = std::chrono::steady_clock;
using grpc::experimental::InterceptionHookPoints;

class CallMetricsInterceptor final : public grpc::experimental::Interceptor {
 public:
  explicit CallMetricsInterceptor(grpc::experimental::ServerRpcInfo* info)
      : method_(MethodLabel(info->method())), start_(Clock::now()) {}
  ~CallMetricsInterceptor() override {
    // A call that ended without sending a status (the client went away first) counts as CANCELLED.
    if (!recorded_) Record(static_cast<int>(grpc::StatusCode::CANCELLED));
  }

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (!recorded_ && methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS)) {
      Record(static_cast<int>(methods->GetSendStatus().error_code()));
    }
    methods->Proceed();
  }

 private:
  void Record(int code) {
    recorded_ = true;
    Metrics::Global().RecordCall(method_, code, std::chrono::duration<double>(Clock::now() - start_).count());
  }

  const std::string method_;
  const Clock::time_point start_;
  bool recorded_ = false;
};

class Factory final : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  grpc::experimental::Interceptor* CreateServerInterceptor(grpc::experimental::ServerRpcInfo* info) override {
    return new CallMetricsInterceptor(info);
  }
};

}  // namespace

std::string MethodLabel(const char* full_method) {
  const std::string m = full_method != nullptr ? full_method : "";
  const std::string::size_type slash = m.rfind('/');
  if (slash == std::string::npos) return m;
  const std::string service = m.substr(m.front() == '/' ? 1 : 0, slash - (m.front() == '/' ? 1 : 0));
  const std::string method = m.substr(slash + 1);
  if (service == "skill.v1.SkillService") return method;
  const std::string::size_type dot = service.rfind('.');
  return (dot == std::string::npos ? service : service.substr(dot + 1)) + "/" + method;
}

std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> CallMetricsInterceptors() {
  std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> creators;
  creators.push_back(std::make_unique<Factory>());
  return creators;
}

}  // namespace skill::server
