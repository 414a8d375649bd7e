#pragma once
// core/image.hpp: 8-bit PNG images (libpng) and float EXR maps (OpenEXR).
// Pixels are stored row-major, top row first, channels interleaved.
#include <cstdint>
#include <string>
#include <vector>

namespace mneu {

struct Image8 {
  int width = 0, height = 0, channels = 0;  // channels: 1 (grey), 3 (RGB) or 4 (RGBA)
  std::vector<std::uint8_t> data;           // width * height * channels bytes
  std::uint8_t& at(int x, int y, int c) { return data[(std::size_t(y) * width + x) * channels + c]; }
  std::uint8_t at(int x, int y, int c) const { return data[(std::size_t(y) * width + x) * channels + c]; }
};

struct ImageF {
  int width = 0, height = 0, channels = 0;  // 1 (depth) or 3 (normal, colour)
  std::vector<float> data;
};

// Reads an 8-bit or 16-bit PNG of any colour type; 16-bit is reduced to 8, palette and grey expanded.
// Throws Error (file, what is wrong) on a missing, truncated or corrupt file.
Image8 read_png(const std::string& path);
// Writes atomically (temporary name, then rename).
void write_png(const std::string& path, const Image8& img);
// The same in memory: the bytes write_png writes, and read_png of bytes held in memory (`name` is what
// errors call them).
std::string encode_png(const Image8& img, const std::string& name = "image");
Image8 decode_png(std::string bytes, const std::string& name);

// Float maps as OpenEXR (channels named Y, or R G B), 32-bit float, written atomically.
void write_exr(const std::string& path, const ImageF& img);
ImageF read_exr(const std::string& path);

}  // namespace mneu
