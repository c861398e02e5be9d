// PNG output of RGB8 images through libpng (written atomically: PATH.tmp, then rename).
#pragma once
#include <string>

#include "quilt/engine/error.hpp"
#include "quilt/engine/render/image.hpp"

namespace quilt {

/// The PNG file bytes of `image` (8-bit RGB, non-interlaced). `compression` is zlib's level,
/// 0 (stored) to 9; the default trades a little size for speed when writing many frames.
Result<std::string> encode_png(const RgbImage& image, int compression = 3);

/// encode_png, then write_file_atomic. The error names `path`.
Status save_png(const std::string& path, const RgbImage& image, int compression = 3);

}  // namespace quilt
