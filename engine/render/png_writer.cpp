#include "quilt/engine/render/png_writer.hpp"

#include <png.h>

#include <csetjmp>
#include <vector>

#include "quilt/engine/io/atomic_file.hpp"

namespace quilt {

namespace {

struct PngSink {
  std::string bytes;
  std::string error;
};

void on_write(png_structp png, png_bytep data, png_size_t n) {
  auto* sink = static_cast<PngSink*>(png_get_io_ptr(png));
  sink->bytes.append(reinterpret_cast<const char*>(data), n);
}
void on_flush(png_structp) {}
void on_error(png_structp png, png_const_charp msg) {
  auto* sink = static_cast<PngSink*>(png_get_error_ptr(png));
  sink->error = msg ? msg : "libpng error";
  png_longjmp(png, 1);
}
void on_warning(png_structp, png_const_charp) {}  // the library never prints

}  // namespace

Result<std::string> encode_png(const RgbImage& image, int compression) {
  if (image.width <= 0 || image.height <= 0 ||
      image.pixels.size() != static_cast<std::size_t>(image.width) * image.height * 3)
    return Error{"", 0, "", "encode_png: image is empty or its pixel buffer has the wrong size"};
  // Everything with a destructor lives outside the setjmp scope, so a longjmp out of libpng
  // skips no C++ destructor.
  PngSink sink;
  std::vector<png_bytep> rows(static_cast<std::size_t>(image.height));
  for (int y = 0; y < image.height; ++y)
    rows[y] = const_cast<png_bytep>(image.pixel(0, y));
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &sink, on_error, on_warning);
  if (!png) return Error{"", 0, "", "encode_png: out of memory"};
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_write_struct(&png, nullptr);
    return Error{"", 0, "", "encode_png: out of memory"};
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return Error{"", 0, "", "encode_png: " + sink.error};
  }
  png_set_write_fn(png, &sink, on_write, on_flush);
  png_set_compression_level(png, compression < 0 ? 0 : (compression > 9 ? 9 : compression));
  png_set_IHDR(png, info, static_cast<png_uint_32>(image.width),
               static_cast<png_uint_32>(image.height), 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_rows(png, info, rows.data());
  png_write_png(png, info, PNG_TRANSFORM_IDENTITY, nullptr);
  png_destroy_write_struct(&png, &info);
  return std::move(sink.bytes);
}

Status save_png(const std::string& path, const RgbImage& image, int compression) {
  auto bytes = encode_png(image, compression);
  if (!bytes.ok()) {
    Error e = bytes.error();
    e.file = path;
    return e;
  }
  return write_file_atomic(path, bytes.value());
}

}  // namespace quilt
