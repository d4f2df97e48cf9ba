// Finds and opens libskill-media.so on the first call (see vision/media/media.h).
#include <dlfcn.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <mutex>

#include "vision/media/module_api.h"

namespace skill::media {
namespace {

struct Loaded {
  const ModuleApi* api = nullptr;
  std::string path;
};

std::string ExecutableDir() {
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::string() : exe.parent_path().string();
}

// $SKILL_MEDIA_MODULE; beside the installed programs (BINDIR/../LIBDIR/skill-server); the build tree's.
std::vector<std::string> Candidates() {
  std::vector<std::string> c;
  if (const char* env = std::getenv("SKILL_MEDIA_MODULE"); env != nullptr && *env != '\0') c.emplace_back(env);
  const std::string dir = ExecutableDir();
  if (!dir.empty()) c.push_back(dir + "/" SKILL_MEDIA_RELATIVE_PATH);
  c.emplace_back(SKILL_MEDIA_BUILD_PATH);
  return c;
}

Loaded Load() {
  std::string tried;
  for (const std::string& path : Candidates()) {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) {
      tried += "\n  " + path + ": no such file";
      continue;
    }
    void* handle = ::dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (handle == nullptr) {
      tried += "\n  " + path + ": " + ::dlerror();
      continue;
    }
    using Entry = const ModuleApi* (*)();
    auto entry = reinterpret_cast<Entry>(::dlsym(handle, "skill_media_module_api"));
    const ModuleApi* api = entry != nullptr ? entry() : nullptr;
    if (api == nullptr || api->version != kModuleApiVersion) {
      tried += "\n  " + path + ": not a skill-media module of version " + std::to_string(kModuleApiVersion);
      ::dlclose(handle);
      continue;
    }
    return {api, path};  // kept open for the life of the process
  }
  throw MediaError("cannot load the image and video module libskill-media.so (reinstall the package, or set "
                   "SKILL_MEDIA_MODULE to its path); tried:" + tried);
}

const Loaded& Module() {
  static std::once_flag once;
  static Loaded loaded;
  static std::string failure;
  std::call_once(once, [] {
    try {
      loaded = Load();
    } catch (const MediaError& e) {
      failure = e.what();
    }
  });
  if (loaded.api == nullptr) throw MediaError(failure);
  return loaded;
}

}  // namespace

cv::Mat DecodeImage(const std::vector<std::uint8_t>& bytes, int flags) { return Module().api->decode_image(bytes, flags); }

bool EncodeImage(const std::string& extension, const cv::Mat& image, std::vector<std::uint8_t>* out,
                 const std::vector<int>& params) {
  return Module().api->encode_image(extension, image, out, params);
}

bool WriteImage(const std::string& path, const cv::Mat& image) { return Module().api->write_image(path, image); }

std::unique_ptr<VideoReader> OpenVideo(const std::string& path) { return Module().api->open_video(path); }

std::unique_ptr<VideoWriter> OpenMjpegWriter(const std::string& path, double fps, cv::Size size, double quality,
                                             std::string* error) {
  return Module().api->open_mjpeg_writer(path, fps, size, quality, error);
}

std::string ModulePath() { return Module().path; }

}  // namespace skill::media
