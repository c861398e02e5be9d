// RgbImage: an 8-bit RGB picture in memory, rows top-down (what the renderer reads back and
// the PNG writer stores).
#pragma once
#include <cstdint>
#include <vector>

namespace quilt {

struct RgbImage {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> pixels;  ///< width·height·3 bytes, row 0 is the top row

  const std::uint8_t* pixel(int x, int y) const {
    return pixels.data() + (static_cast<std::size_t>(y) * width + x) * 3;
  }
};

}  // namespace quilt
