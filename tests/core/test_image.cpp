#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>
#include <unistd.h>
#include <vector>

#include <ImfRgbaFile.h>
#include <zlib.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/image.hpp>

namespace test_image {  // each test file in its own namespace: the suites are unity builds

namespace {

namespace fs = std::filesystem;

fs::path fresh_dir(const char* tag) {
  fs::path d = fs::temp_directory_path() / ("mneu_test_" + std::string(tag) + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::size_t entries(const fs::path& d) { return std::distance(fs::directory_iterator(d), fs::directory_iterator{}); }

mneu::Image8 pattern(int w, int h, int c) {
  mneu::Image8 img{w, h, c, std::vector<std::uint8_t>(std::size_t(w) * h * c)};
  for (std::size_t i = 0; i < img.data.size(); ++i) img.data[i] = std::uint8_t((i * 37 + i / 7) ^ (i >> 3));
  return img;
}

// ---- hand-made PNG files (PNG spec: signature, chunks of length | type | data | CRC-32) ----
std::string be32(std::uint32_t v) {
  return {char(v >> 24), char((v >> 16) & 0xff), char((v >> 8) & 0xff), char(v & 0xff)};
}
std::string chunk(const std::string& type, const std::string& data) {
  std::string td = type + data;
  uLong crc = crc32(0, reinterpret_cast<const Bytef*>(td.data()), uInt(td.size()));
  return be32(std::uint32_t(data.size())) + td + be32(std::uint32_t(crc));
}
// `rows` holds every scanline already prefixed by its filter byte (0: none).
std::string raw_png(std::uint32_t w, std::uint32_t h, int depth, int colour, const std::string& rows,
                    const std::string& extra = "") {
  uLongf n = compressBound(uLong(rows.size()));
  std::string z(n, '\0');
  REQUIRE(compress(reinterpret_cast<Bytef*>(z.data()), &n, reinterpret_cast<const Bytef*>(rows.data()),
                   uLong(rows.size())) == Z_OK);
  z.resize(n);
  std::string ihdr = be32(w) + be32(h) + char(depth) + char(colour) + std::string(3, '\0');
  return std::string("\x89PNG\r\n\x1a\n", 8) + chunk("IHDR", ihdr) + extra + chunk("IDAT", z) + chunk("IEND", "");
}
std::string u16(std::initializer_list<unsigned> v) {
  std::string s;
  for (unsigned x : v) s += {char(x >> 8), char(x & 0xff)};
  return s;
}

void write_bytes(const fs::path& p, const std::string& b) { mneu::write_file_atomic(p.string(), b); }

// Reading `p` must throw mneu::Error that names the file.
void check_png_rejected(const fs::path& p) {
  bool threw = false;
  try {
    mneu::read_png(p.string());
  } catch (const mneu::Error& e) {
    threw = true;
    CAPTURE(e.what());
    CHECK(e.file == p.string());
  }
  CHECK(threw);
}
void check_exr_rejected(const fs::path& p) {
  bool threw = false;
  try {
    mneu::read_exr(p.string());
  } catch (const mneu::Error& e) {
    threw = true;
    CAPTURE(e.what());
    CHECK(e.file == p.string());
  }
  CHECK(threw);
}

}  // namespace

TEST_CASE("PNG round trip is exact for RGBA, RGB and grey and leaves no temporary file") {
  fs::path d = fresh_dir("png_rt");
  for (int c : {4, 3, 1}) {
    CAPTURE(c);
    mneu::Image8 img = pattern(13, 7, c);
    fs::path p = d / ("img" + std::to_string(c) + ".png");
    mneu::write_png(p.string(), img);
    mneu::Image8 back = mneu::read_png(p.string());
    CHECK(back.width == 13);
    CHECK(back.height == 7);
    CHECK(back.channels == c);
    CHECK(back.data == img.data);
  }
  CHECK(entries(d) == 3);
  fs::remove_all(d);
}

TEST_CASE("encode_png is the bytes write_png writes; decode_png reads them back and rejects garbage") {
  fs::path d = fresh_dir("png_mem");
  const mneu::Image8 img = pattern(9, 5, 3);
  const std::string bytes = mneu::encode_png(img);
  mneu::write_png((d / "a.png").string(), img);
  CHECK(mneu::read_file((d / "a.png").string()) == bytes);
  const mneu::Image8 back = mneu::decode_png(bytes, "memory");
  CHECK(back.width == 9);
  CHECK(back.height == 5);
  CHECK(back.data == img.data);
  CHECK_THROWS_WITH_AS(mneu::decode_png(bytes.substr(0, bytes.size() / 2), "half"), doctest::Contains("half"), mneu::Error);
  CHECK_THROWS_AS(mneu::decode_png("not a png", "text"), mneu::Error);
  fs::remove_all(d);
}

TEST_CASE("16-bit PNG reduces to 8 bits by the high byte; grey+alpha becomes RGBA") {
  fs::path d = fresh_dir("png16");
  // 2x1 RGB, 16 bits: 0x12FF would round to 0x13 if scaled; cv2.imread (and we) keep the high byte.
  write_bytes(d / "rgb16.png", raw_png(2, 1, 16, 2, '\0' + u16({0x12FF, 0x0001, 0xFFFF, 0xAB00, 0x8080, 0x7F80})));
  mneu::Image8 a = mneu::read_png((d / "rgb16.png").string());
  CHECK(a.channels == 3);
  CHECK(a.data == std::vector<std::uint8_t>{0x12, 0x00, 0xFF, 0xAB, 0x80, 0x7F});
  write_bytes(d / "ga16.png", raw_png(1, 1, 16, 4, '\0' + u16({0x4000, 0xC0FF})));
  mneu::Image8 b = mneu::read_png((d / "ga16.png").string());
  CHECK(b.channels == 4);
  CHECK(b.data == std::vector<std::uint8_t>{0x40, 0x40, 0x40, 0xC0});
  fs::remove_all(d);
}

TEST_CASE("palette PNG expands to RGB and gAMA does not alter stored 8-bit values") {
  fs::path d = fresh_dir("pngpal");
  std::string plte = chunk("PLTE", std::string("\x0a\x14\x1e\xc8\xb4\xa0", 6));
  write_bytes(d / "pal.png", raw_png(2, 1, 8, 3, std::string("\0\x01\x00", 3), plte));
  mneu::Image8 p = mneu::read_png((d / "pal.png").string());
  CHECK(p.channels == 3);
  CHECK(p.data == std::vector<std::uint8_t>{200, 180, 160, 10, 20, 30});
  // gAMA 1.0 (linear): the simplified libpng API would re-encode to sRGB; values must stay as stored.
  write_bytes(d / "gamma.png", raw_png(3, 1, 8, 0, std::string("\0\x20\x80\xf0", 4), chunk("gAMA", be32(100000))));
  mneu::Image8 g = mneu::read_png((d / "gamma.png").string());
  CHECK(g.channels == 1);
  CHECK(g.data == std::vector<std::uint8_t>{0x20, 0x80, 0xf0});
  fs::remove_all(d);
}

TEST_CASE("truncated, corrupt, oversized and non-PNG files throw Error naming the file") {
  fs::path d = fresh_dir("png_bad");
  fs::path good = d / "good.png";
  mneu::write_png(good.string(), pattern(40, 30, 3));
  std::string bytes = mneu::read_file(good.string());
  REQUIRE(bytes.size() > 60);
  for (std::size_t cut : {std::size_t(0), std::size_t(4), std::size_t(8), std::size_t(20), std::size_t(33),
                          std::size_t(45), bytes.size() / 2, bytes.size() - 12, bytes.size() - 1}) {
    CAPTURE(cut);
    fs::path p = d / ("cut" + std::to_string(cut) + ".png");
    write_bytes(p, bytes.substr(0, cut));
    check_png_rejected(p);
  }
  SUBCASE("a flipped byte in the pixel data fails its CRC") {
    std::string bad = bytes;
    std::size_t idat = bad.find("IDAT");
    REQUIRE(idat != std::string::npos);
    bad[idat + 10] = char(bad[idat + 10] ^ 0x5a);
    write_bytes(d / "crc.png", bad);
    check_png_rejected(d / "crc.png");
  }
  SUBCASE("signature followed by garbage") {
    write_bytes(d / "garbage.png", bytes.substr(0, 8) + std::string(200, 'x'));
    check_png_rejected(d / "garbage.png");
  }
  SUBCASE("a text file") {
    write_bytes(d / "text.png", "this is not an image\n");
    check_png_rejected(d / "text.png");
  }
  SUBCASE("absurd dimensions are refused before allocating") {
    write_bytes(d / "huge.png", raw_png(100000, 100000, 8, 0, std::string(2, '\0')));
    CHECK_THROWS_WITH_AS(mneu::read_png((d / "huge.png").string()), doctest::Contains("2^28"), mneu::Error);
  }
  SUBCASE("a missing file") { check_png_rejected(d / "missing.png"); }
  fs::remove_all(d);
}

TEST_CASE("write_png refuses inconsistent images and leaves nothing behind") {
  fs::path d = fresh_dir("png_w");
  mneu::Image8 img = pattern(4, 4, 3);
  img.data.pop_back();
  CHECK_THROWS_AS(mneu::write_png((d / "a.png").string(), img), mneu::Error);
  mneu::Image8 two = pattern(4, 4, 2);
  CHECK_THROWS_AS(mneu::write_png((d / "b.png").string(), two), mneu::Error);
  CHECK(entries(d) == 0);
  CHECK_THROWS_AS(mneu::write_png((d / "no/such/dir.png").string(), pattern(2, 2, 1)), mneu::Error);
  fs::remove_all(d);
}

TEST_CASE("EXR round trip is bitwise for 1-channel depth and 3-channel normals") {
  fs::path d = fresh_dir("exr_rt");
  const float special[] = {0.0f, -0.0f, std::numeric_limits<float>::infinity(), std::numeric_limits<float>::denorm_min(),
                           std::numeric_limits<float>::quiet_NaN(), 1e30f, -3.25f};
  for (int c : {1, 3}) {
    CAPTURE(c);
    mneu::ImageF img{11, 6, c, std::vector<float>(std::size_t(11) * 6 * c)};
    for (std::size_t i = 0; i < img.data.size(); ++i)
      img.data[i] = i < 7 ? special[i] : std::sin(float(i) * 0.37f) * float(i);
    fs::path p = d / ("map" + std::to_string(c) + ".exr");
    mneu::write_exr(p.string(), img);
    mneu::ImageF back = mneu::read_exr(p.string());
    CHECK(back.width == 11);
    CHECK(back.height == 6);
    CHECK(back.channels == c);
    REQUIRE(back.data.size() == img.data.size());
    CHECK(std::memcmp(back.data.data(), img.data.data(), img.data.size() * sizeof(float)) == 0);
  }
  CHECK(entries(d) == 2);
  fs::remove_all(d);
}

TEST_CASE("a half-float RGBA EXR reads as 3 float channels") {
  fs::path d = fresh_dir("exr_half");
  std::string p = (d / "half.exr").string();
  {
    Imf::Rgba px[2] = {Imf::Rgba(0.5f, -1.0f, 2.0f, 1.0f), Imf::Rgba(0.25f, 0.0f, 8.0f, 0.5f)};
    Imf::RgbaOutputFile out(p.c_str(), 2, 1, Imf::WRITE_RGBA);
    out.setFrameBuffer(px, 1, 2);
    out.writePixels(1);
  }
  mneu::ImageF img = mneu::read_exr(p);
  CHECK(img.channels == 3);
  CHECK(img.data == std::vector<float>{0.5f, -1.0f, 2.0f, 0.25f, 0.0f, 8.0f});
  fs::remove_all(d);
}

TEST_CASE("truncated or corrupt EXR files throw Error naming the file") {
  fs::path d = fresh_dir("exr_bad");
  fs::path good = d / "good.exr";
  mneu::ImageF img{64, 48, 3, std::vector<float>(64 * 48 * 3)};
  for (std::size_t i = 0; i < img.data.size(); ++i) img.data[i] = float(i % 97) * 0.1f;
  mneu::write_exr(good.string(), img);
  std::string bytes = mneu::read_file(good.string());
  for (std::size_t cut : {std::size_t(0), std::size_t(3), std::size_t(40), std::size_t(300), bytes.size() / 2,
                          bytes.size() - 1}) {
    CAPTURE(cut);
    fs::path p = d / ("cut" + std::to_string(cut) + ".exr");
    write_bytes(p, bytes.substr(0, cut));
    check_exr_rejected(p);
  }
  write_bytes(d / "garbage.exr", bytes.substr(0, 4) + std::string(500, '\x7f'));
  check_exr_rejected(d / "garbage.exr");
  write_bytes(d / "text.exr", "not an exr at all");
  check_exr_rejected(d / "text.exr");
  check_exr_rejected(d / "missing.exr");
  mneu::ImageF two{2, 2, 2, std::vector<float>(8)};
  CHECK_THROWS_AS(mneu::write_exr((d / "two.exr").string(), two), mneu::Error);
  fs::remove_all(d);
}

}  // namespace test_image
