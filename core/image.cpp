#include <mneu/core/image.hpp>

#include <algorithm>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <exception>

#include <png.h>

#include <Iex.h>
#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfIO.h>
#include <ImfInputFile.h>
#include <ImfOutputFile.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>

namespace mneu {

namespace {

// Images above this are refused before any allocation: 2^28 pixels is 16k x 16k, far above any
// NeuS view, and keeps width * height * 4 channels * 4 bytes well inside 64 bits.
constexpr std::uint64_t kMaxPixels = std::uint64_t(1) << 28;

void check_dims(const std::string& path, std::uint64_t w, std::uint64_t h) {
  if (w == 0 || h == 0 || w > kMaxPixels || h > kMaxPixels || w * h > kMaxPixels)
    throw Error(path, "header", "image is " + std::to_string(w) + " x " + std::to_string(h) +
                                    "; expected 1 to 2^28 pixels");
}

// ---------------------------------------------------------------------------------------------
// PNG reading with the classic libpng API (the simplified API applies gAMA/sRGB conversions and
// linearises 16-bit data; NeuS reads pixel values as stored, as cv2.imread does).
// libpng reports errors by longjmp: decode() below holds only trivially destructible locals, so
// jumping back into it skips no destructor. All C++ state lives in PngRead, owned by the caller.

struct PngRead {
  const std::string* src = nullptr;
  std::size_t pos = 0;
  char msg[256] = "";
  const std::string* path = nullptr;
  Image8* img = nullptr;
  std::vector<png_bytep> rows;
  bool too_big = false;
  std::uint64_t w = 0, h = 0;  // as the header states them
};

void png_read_mem(png_structp png, png_bytep out, png_size_t n) {
  auto* r = static_cast<PngRead*>(png_get_io_ptr(png));
  if (n > r->src->size() - r->pos) png_error(png, "file truncated (read past end of data)");
  std::memcpy(out, r->src->data() + r->pos, n);
  r->pos += n;
}

void png_on_error(png_structp png, png_const_charp msg) {
  auto* r = static_cast<PngRead*>(png_get_error_ptr(png));
  std::snprintf(r->msg, sizeof r->msg, "%s", msg);
  png_longjmp(png, 1);
}

void png_on_warning(png_structp, png_const_charp) {}  // warnings (bad ancillary chunks) are not fatal

// Returns false on a libpng error (message in r.msg) or absurd dimensions (r.too_big).
bool decode(png_structp png, png_infop info, PngRead& r) {
  if (setjmp(png_jmpbuf(png))) return false;
  png_set_read_fn(png, &r, png_read_mem);
  png_read_info(png, info);
  png_uint_32 w = png_get_image_width(png, info), h = png_get_image_height(png, info);
  if (std::uint64_t(w) * h > kMaxPixels) {
    r.too_big = true;
    r.w = w;
    r.h = h;
    return false;
  }
  int colour = png_get_color_type(png, info);
  png_set_expand(png);     // palette -> RGB, grey < 8 bits -> 8 bits, tRNS -> alpha
  png_set_strip_16(png);   // 16 -> 8 bits by the high byte, as cv2.imread does
  if (colour == PNG_COLOR_TYPE_GRAY_ALPHA ||
      (colour == PNG_COLOR_TYPE_GRAY && png_get_valid(png, info, PNG_INFO_tRNS)))
    png_set_gray_to_rgb(png);  // Image8 has no grey+alpha: such images become RGBA
  png_set_interlace_handling(png);
  png_read_update_info(png, info);
  int ch = png_get_channels(png, info);
  if (png_get_bit_depth(png, info) != 8 || (ch != 1 && ch != 3 && ch != 4)) {
    std::snprintf(r.msg, sizeof r.msg, "unsupported layout after expansion: %d channels, %d bits", ch,
                  int(png_get_bit_depth(png, info)));
    return false;
  }
  r.img->width = int(w);
  r.img->height = int(h);
  r.img->channels = ch;
  r.img->data.resize(std::size_t(w) * h * ch);
  r.rows.resize(h);
  for (png_uint_32 y = 0; y < h; ++y) r.rows[y] = r.img->data.data() + std::size_t(y) * w * ch;
  png_read_image(png, r.rows.data());
  png_read_end(png, nullptr);  // reaches IEND: a file cut after the pixel data is still an error
  return true;
}

}  // namespace

Image8 read_png(const std::string& path) { return decode_png(read_file(path), path); }

Image8 decode_png(std::string bytes, const std::string& path) {
  if (bytes.size() < 8 || png_sig_cmp(reinterpret_cast<png_const_bytep>(bytes.data()), 0, 8) != 0)
    throw Error(path, "byte 0", "not a PNG file (missing PNG signature)");
  Image8 img;
  PngRead r;
  r.src = &bytes;
  r.path = &path;
  r.img = &img;
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &r, png_on_error, png_on_warning);
  if (!png) throw Error(path, "", "libpng: cannot create read struct");
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_read_struct(&png, nullptr, nullptr);
    throw Error(path, "", "libpng: cannot create info struct");
  }
  bool ok;
  try {
    ok = decode(png, info, r);
  } catch (...) {  // std::bad_alloc from resize
    png_destroy_read_struct(&png, &info, nullptr);
    throw;
  }
  png_destroy_read_struct(&png, &info, nullptr);
  if (r.too_big) check_dims(path, r.w, r.h);
  if (!ok) throw Error(path, "", std::string("corrupt PNG: libpng: ") + r.msg);
  return img;
}

void write_png(const std::string& path, const Image8& img) { write_file_atomic(path, encode_png(img, path)); }

std::string encode_png(const Image8& img, const std::string& path) {
  if (img.channels != 1 && img.channels != 3 && img.channels != 4)
    throw Error(path, "", "cannot write a PNG with " + std::to_string(img.channels) +
                              " channels; expected 1, 3 or 4");
  check_dims(path, std::uint64_t(std::max(img.width, 0)), std::uint64_t(std::max(img.height, 0)));
  if (img.data.size() != std::size_t(img.width) * img.height * img.channels)
    throw Error(path, "", "image data has " + std::to_string(img.data.size()) + " bytes; expected " +
                              std::to_string(std::size_t(img.width) * img.height * img.channels));
  // The simplified write API: 8-bit values are written as they are (no gamma conversion on write).
  png_image pi;
  std::memset(&pi, 0, sizeof pi);
  pi.version = PNG_IMAGE_VERSION;
  pi.width = png_uint_32(img.width);
  pi.height = png_uint_32(img.height);
  pi.format = img.channels == 1 ? PNG_FORMAT_GRAY : img.channels == 3 ? PNG_FORMAT_RGB : PNG_FORMAT_RGBA;
  png_alloc_size_t size = 0;
  if (!png_image_write_to_memory(&pi, nullptr, &size, 0, img.data.data(), 0, nullptr))
    throw Error(path, "", std::string("libpng: ") + pi.message);
  std::string out(size, '\0');
  if (!png_image_write_to_memory(&pi, out.data(), &size, 0, img.data.data(), 0, nullptr))
    throw Error(path, "", std::string("libpng: ") + pi.message);
  out.resize(size);
  return out;
}

// ---------------------------------------------------------------------------------------------
// EXR through in-memory streams: encoding to memory then write_file_atomic leaves no partial file
// at the final path; decoding from memory lets the reader bound every access.

namespace {

class MemOStream : public Imf::OStream {
 public:
  explicit MemOStream(const std::string& name) : Imf::OStream(name.c_str()) {}
  void write(const char c[], int n) override {
    std::size_t end = pos_ + std::size_t(n);
    if (end > buf_.size()) buf_.resize(end);
    std::memcpy(buf_.data() + pos_, c, std::size_t(n));
    pos_ = end;
  }
  uint64_t tellp() override { return pos_; }
  void seekp(uint64_t pos) override { pos_ = pos; }
  const std::string& bytes() const { return buf_; }

 private:
  std::string buf_;
  std::size_t pos_ = 0;
};

class MemIStream : public Imf::IStream {
 public:
  MemIStream(const std::string& name, const std::string& bytes) : Imf::IStream(name.c_str()), b_(bytes) {}
  bool read(char c[], int n) override {
    if (n < 0 || pos_ > b_.size() || std::size_t(n) > b_.size() - pos_)
      throw Iex::InputExc("unexpected end of file (truncated EXR)");
    std::memcpy(c, b_.data() + pos_, std::size_t(n));
    pos_ += std::size_t(n);
    return pos_ < b_.size();
  }
  uint64_t tellg() override { return pos_; }
  void seekg(uint64_t pos) override { pos_ = pos; }

 private:
  const std::string& b_;
  std::size_t pos_ = 0;
};

const char* const kY[] = {"Y"};
const char* const kRGB[] = {"R", "G", "B"};

}  // namespace

void write_exr(const std::string& path, const ImageF& img) {
  if (img.channels != 1 && img.channels != 3)
    throw Error(path, "", "cannot write an EXR with " + std::to_string(img.channels) +
                              " channels; expected 1 (Y) or 3 (R G B)");
  check_dims(path, std::uint64_t(std::max(img.width, 0)), std::uint64_t(std::max(img.height, 0)));
  std::size_t n = std::size_t(img.width) * img.height * img.channels;
  if (img.data.size() != n)
    throw Error(path, "", "image data has " + std::to_string(img.data.size()) + " floats; expected " +
                              std::to_string(n));
  const char* const* names = img.channels == 1 ? kY : kRGB;
  MemOStream os(path);
  try {
    Imf::Header header(img.width, img.height);  // ZIP compression by default: lossless for FLOAT
    for (int c = 0; c < img.channels; ++c) header.channels().insert(names[c], Imf::Channel(Imf::FLOAT));
    Imf::FrameBuffer fb;
    std::size_t xs = sizeof(float) * img.channels, ys = xs * img.width;
    for (int c = 0; c < img.channels; ++c)  // OpenEXR only reads through the pointer when writing
      fb.insert(names[c], Imf::Slice(Imf::FLOAT, const_cast<char*>(reinterpret_cast<const char*>(&img.data[c])),
                                     xs, ys));
    Imf::OutputFile out(os, header);
    out.setFrameBuffer(fb);
    out.writePixels(img.height);
  } catch (const std::exception& e) {
    throw Error(path, "", std::string("OpenEXR: ") + e.what());
  }
  write_file_atomic(path, os.bytes());
}

ImageF read_exr(const std::string& path) {
  std::string bytes = read_file(path);
  ImageF img;
  try {
    MemIStream is(path, bytes);
    Imf::InputFile in(is);
    const Imath::Box2i dw = in.header().dataWindow();
    std::int64_t w = std::int64_t(dw.max.x) - dw.min.x + 1, h = std::int64_t(dw.max.y) - dw.min.y + 1;
    check_dims(path, std::uint64_t(std::max<std::int64_t>(w, 0)), std::uint64_t(std::max<std::int64_t>(h, 0)));
    const Imf::ChannelList& cl = in.header().channels();
    const char* const* names;
    if (cl.findChannel("R") && cl.findChannel("G") && cl.findChannel("B")) {
      names = kRGB;
      img.channels = 3;
    } else if (cl.findChannel("Y")) {
      names = kY;
      img.channels = 1;
    } else {
      throw Error(path, "channels", "expected a Y channel or R, G and B channels");
    }
    img.width = int(w);
    img.height = int(h);
    img.data.assign(std::size_t(w) * h * img.channels, 0.0f);
    Imf::FrameBuffer fb;
    std::size_t xs = sizeof(float) * img.channels, ys = xs * std::size_t(w);
    for (int c = 0; c < img.channels; ++c)  // HALF and UINT channels are converted to float
      fb.insert(names[c], Imf::Slice::Make(Imf::FLOAT, img.data.data() + c, dw, xs, ys));
    in.setFrameBuffer(fb);
    in.readPixels(dw.min.y, dw.max.y);
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(path, "", std::string("corrupt EXR: OpenEXR: ") + e.what());
  }
  return img;
}

}  // namespace mneu
