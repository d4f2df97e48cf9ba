#include "sim/photo_textures.h"

#include <cstddef>
#include <cstring>
#include <utility>

#include <opencv2/imgcodecs.hpp>

#include "learning/error.h"

namespace skill::sim {
namespace photo_data {
struct Entry {
  const char* name;
  std::pair<const unsigned char*, std::size_t> bytes;
};
extern const Entry kEntries[];  // generated from sim/photo/*.png (sim/CMakeLists.txt), ends with a null name
}  // namespace photo_data

cv::Mat PhotoTexture(const std::string& name) {
  for (const photo_data::Entry* e = photo_data::kEntries; e->name != nullptr; ++e) {
    if (name != e->name) continue;
    const cv::Mat bytes(1, static_cast<int>(e->bytes.second), CV_8UC1, const_cast<unsigned char*>(e->bytes.first));
    cv::Mat image = cv::imdecode(bytes, cv::IMREAD_COLOR);
    SKILL_THROW_UNLESS(!image.empty(), "photo texture '" << name << "' does not decode");
    return image;
  }
  SKILL_THROW_UNLESS(false, "unknown photo texture '" << name << "'");
  return {};
}

}  // namespace skill::sim
