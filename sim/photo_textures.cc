#include "sim/photo_textures.h"

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <utility>
#include <vector>


#include "core/error.h"
#include "vision/media/media.h"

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
    const std::vector<std::uint8_t> bytes(e->bytes.first, e->bytes.first + e->bytes.second);
    cv::Mat image = media::DecodeImage(bytes, media::kDecodeColor);
    SKILL_THROW_UNLESS(!image.empty(), "photo texture '" << name << "' does not decode");
    return image;
  }
  SKILL_THROW_UNLESS(false, "unknown photo texture '" << name << "'");
  return {};
}

}  // namespace skill::sim
