// Fuzzes skill-server's configuration: LoadConfig then Check on any bytes end in a usable configuration or a
// ConfigError; a configuration that passes Check has every limit within its table's range.
#include <cstdlib>

#include "fuzz/fuzz_util.h"
#include "server/config.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size > (64 << 10)) return 0;
  const skill::fuzz::TempFile file(data, size, ".yaml");
  try {
    const skill::server::ServerConfig config = skill::server::LoadConfig(file.path());
    config.Check();
    for (const skill::server::LimitSpec& spec : skill::server::LimitTable()) {
      const std::int64_t v = spec.Get(config.limits);
      if (v < spec.min || v > spec.max) std::abort();
    }
  } catch (const skill::server::ConfigError&) {
  }
  return 0;
}
