#include <mneu/core/zip.hpp>

#include <algorithm>
#include <cstring>
#include <limits>
#include <zlib.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>

namespace mneu {

namespace {

// Record signatures and sizes from PKWARE's APPNOTE.TXT (sections 4.3.7 to 4.3.16).
constexpr std::uint32_t kLocalSig = 0x04034b50, kCentralSig = 0x02014b50, kEndSig = 0x06054b50;
constexpr std::uint32_t kEnd64Sig = 0x06064b50, kLocator64Sig = 0x07064b50, kDescriptorSig = 0x08074b50;
constexpr std::size_t kLocalSize = 30, kCentralSize = 46, kEndSize = 22, kEnd64Size = 56, kLocator64Size = 20;
constexpr std::uint16_t kZip64ExtraId = 0x0001;
constexpr std::uint16_t kFlagEncrypted = 1u << 0, kFlagDescriptor = 1u << 3, kFlagStrongCrypto = 1u << 6,
                        kFlagMaskedHeaders = 1u << 13;

std::string at_byte(std::uint64_t p) { return "byte " + std::to_string(p); }
std::string at_entry(const std::string& n) { return "entry '" + n + "'"; }

// Bounds-checked little-endian reads over the archive.
struct Bytes {
  std::string_view s;
  const std::string& name;
  void need(std::uint64_t p, std::uint64_t n, const char* what) const {
    if (p > s.size() || n > s.size() - p)
      throw Error(name, at_byte(p), std::string("truncated: ") + what + " runs past the end of the file (" +
                                        std::to_string(s.size()) + " bytes)");
  }
  std::uint64_t le(std::uint64_t p, int n) const {
    need(p, std::uint64_t(n), "field");
    std::uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(s[p + std::uint64_t(i)]);
    return v;
  }
  std::uint16_t u16(std::uint64_t p) const { return static_cast<std::uint16_t>(le(p, 2)); }
  std::uint32_t u32(std::uint64_t p) const { return static_cast<std::uint32_t>(le(p, 4)); }
  std::uint64_t u64(std::uint64_t p) const { return le(p, 8); }
};

std::uint32_t crc_of(std::string_view d) {
  return static_cast<std::uint32_t>(
      crc32_z(0L, reinterpret_cast<const Bytef*>(d.data()), static_cast<z_size_t>(d.size())));
}

struct EndRecord {
  std::uint64_t count = 0, cd_size = 0, cd_offset = 0, cd_limit = 0;  // cd_limit: where the CD must end
};

EndRecord find_end(const Bytes& b) {
  const std::uint64_t n = b.s.size();
  if (n < kEndSize) throw Error(b.name, "", "too short to be a zip archive (" + std::to_string(n) + " bytes)");
  // The end record is the last thing in the file, after a comment of at most 65535 bytes.
  const std::uint64_t lowest = n - kEndSize > 0xFFFF ? n - kEndSize - 0xFFFF : 0;
  std::uint64_t pos = n - kEndSize;
  for (;; --pos) {
    if (b.u32(pos) == kEndSig && pos + kEndSize + b.u16(pos + 20) == n) break;
    if (pos == lowest)
      throw Error(b.name, "", "no end of central directory record: not a zip archive, or truncated");
  }
  if (b.u16(pos + 4) != 0 || b.u16(pos + 6) != 0 || b.u16(pos + 8) != b.u16(pos + 10))
    throw Error(b.name, at_byte(pos), "multi-disk zip archives are not supported");
  EndRecord e{b.u16(pos + 10), b.u32(pos + 12), b.u32(pos + 16), pos};
  const bool marked = e.count == 0xFFFF || e.cd_size == 0xFFFFFFFF || e.cd_offset == 0xFFFFFFFF;
  if (pos >= kLocator64Size && b.u32(pos - kLocator64Size) == kLocator64Sig) {
    // zip64: the locator sits just before the end record and points at the zip64 end record.
    const std::uint64_t loc = pos - kLocator64Size;
    const std::uint64_t off = b.u64(loc + 8);
    if (b.u32(loc + 4) != 0 || b.u32(loc + 16) > 1)
      throw Error(b.name, at_byte(loc), "multi-disk zip64 archives are not supported");
    if (off > loc || loc - off < kEnd64Size)
      throw Error(b.name, at_byte(loc), "zip64 end record offset " + std::to_string(off) + " is out of place");
    if (b.u32(off) != kEnd64Sig) throw Error(b.name, at_byte(off), "bad zip64 end of central directory signature");
    if (b.u32(off + 16) != 0 || b.u32(off + 20) != 0 || b.u64(off + 24) != b.u64(off + 32))
      throw Error(b.name, at_byte(off), "multi-disk zip64 archives are not supported");
    e = EndRecord{b.u64(off + 32), b.u64(off + 40), b.u64(off + 48), off};
  } else if (marked) {
    throw Error(b.name, at_byte(pos), "end record has zip64 markers but no zip64 locator");
  }
  if (e.cd_offset > e.cd_limit || e.cd_size != e.cd_limit - e.cd_offset)
    throw Error(b.name, at_byte(pos), "central directory (offset " + std::to_string(e.cd_offset) + ", size " +
                                          std::to_string(e.cd_size) + ") does not end where the end record starts");
  return e;
}

// Replaces 0xFFFFFFFF fields by the values of the zip64 extra field (APPNOTE 4.5.3): they appear in
// the order size, compressed size, header offset, each only if its 32-bit field is saturated.
void apply_zip64(const Bytes& b, std::uint64_t extra, std::uint64_t extra_len, ZipEntry& e, bool local) {
  const bool need_size = e.size == 0xFFFFFFFF, need_csize = e.compressed_size == 0xFFFFFFFF;
  const bool need_off = !local && e.header_offset == 0xFFFFFFFF;
  bool found = false;
  for (std::uint64_t p = extra; p + 4 <= extra + extra_len;) {
    const std::uint16_t id = b.u16(p), len = b.u16(p + 2);
    if (p + 4 + len > extra + extra_len) throw Error(b.name, at_byte(p), "extra field runs past its header");
    if (id == kZip64ExtraId) {
      found = true;
      std::uint64_t q = p + 4, end = q + len;
      auto take = [&](std::uint64_t& field) {
        if (q + 8 > end) throw Error(b.name, at_byte(p), "zip64 extra field too short");
        field = b.u64(q);
        q += 8;
      };
      // A local zip64 field carries both sizes whenever either is saturated.
      if (need_size || (local && need_csize)) take(e.size);
      if (need_csize || (local && need_size)) take(e.compressed_size);
      if (need_off) take(e.header_offset);
    }
    p += 4 + len;
  }
  if ((need_size || need_csize || need_off) && !found)
    throw Error(b.name, at_entry(e.name), "32-bit size or offset is saturated but there is no zip64 extra field");
}

// The local header must repeat the central directory: name, method, flags, and sizes and CRC either
// in the header or, when bit 3 is set, in a data descriptor after the data (torch.save streams its
// entries that way, with 4-byte sizes, or 8-byte ones for zip64 entries). `limit`: where the next
// entry starts.
void check_local(const Bytes& b, const ZipEntry& e, std::uint64_t limit) {
  const std::uint64_t h = e.header_offset, nlen = b.u16(h + 26), xlen = b.u16(h + 28);
  const std::uint16_t lflags = b.u16(h + 6);
  if (b.u16(h + 8) != e.method || ((lflags ^ e.flags) & (kFlagEncrypted | kFlagDescriptor)))
    throw Error(b.name, at_entry(e.name), "local header method or flags differ from the central directory");
  if (b.s.substr(h + kLocalSize, nlen) != e.name)
    throw Error(b.name, at_entry(e.name), "local header names a different file");
  if (lflags & kFlagDescriptor) {
    std::uint64_t d = e.data_offset + e.compressed_size;
    if (limit - d >= 4 && b.u32(d) == kDescriptorSig) d += 4;
    auto matches = [&](int w) {
      return limit - d >= 4 + 2 * std::uint64_t(w) && b.u32(d) == e.crc32 && b.le(d + 4, w) == e.compressed_size &&
             b.le(d + 4 + std::uint64_t(w), w) == e.size;
    };
    if (!matches(4) && !matches(8))
      throw Error(b.name, at_entry(e.name), "data descriptor disagrees with the central directory");
    return;
  }
  ZipEntry l;
  l.name = e.name;
  l.compressed_size = b.u32(h + 18);
  l.size = b.u32(h + 22);
  apply_zip64(b, h + kLocalSize + nlen, xlen, l, true);
  if (b.u32(h + 14) != e.crc32 || l.compressed_size != e.compressed_size || l.size != e.size)
    throw Error(b.name, at_entry(e.name), "local header sizes or CRC differ from the central directory");
}

}  // namespace

ZipReader::ZipReader(std::string bytes, std::string name) : bytes_(std::move(bytes)), name_(std::move(name)) {
  const Bytes b{bytes_, name_};
  const EndRecord end = find_end(b);
  std::uint64_t p = end.cd_offset;
  for (std::uint64_t i = 0; i < end.count; ++i) {
    if (end.cd_limit - p < kCentralSize || b.u32(p) != kCentralSig)
      throw Error(name_, at_byte(p), "expected central directory record " + std::to_string(i) + " of " +
                                         std::to_string(end.count));
    ZipEntry e;
    e.flags = b.u16(p + 8);
    e.method = b.u16(p + 10);
    e.crc32 = b.u32(p + 16);
    e.compressed_size = b.u32(p + 20);
    e.size = b.u32(p + 24);
    const std::uint64_t nlen = b.u16(p + 28), xlen = b.u16(p + 30), clen = b.u16(p + 32);
    e.header_offset = b.u32(p + 42);
    if (end.cd_limit - p - kCentralSize < nlen + xlen + clen)
      throw Error(name_, at_byte(p), "central directory record runs past the central directory");
    e.name.assign(bytes_, p + kCentralSize, nlen);
    apply_zip64(b, p + kCentralSize + nlen, xlen, e, false);
    if (e.flags & (kFlagEncrypted | kFlagStrongCrypto | kFlagMaskedHeaders))
      throw Error(name_, at_entry(e.name), "encrypted entries are not supported");
    entries_.push_back(std::move(e));
    p += kCentralSize + nlen + xlen + clen;
  }
  if (p != end.cd_limit) throw Error(name_, at_byte(p), "central directory holds more than its record count");

  // Where each entry's data starts; every entry must end before the next begins (overlapping entries
  // are a zip bomb trick), and the last before the central directory.
  for (ZipEntry& e : entries_) {
    const std::uint64_t h = e.header_offset;
    if (h > end.cd_offset || end.cd_offset - h < kLocalSize || b.u32(h) != kLocalSig)
      throw Error(name_, at_entry(e.name), "no local file header at byte " + std::to_string(h));
    e.data_offset = h + kLocalSize + b.u16(h + 26) + b.u16(h + 28);
    if (e.data_offset > end.cd_offset || e.compressed_size > end.cd_offset - e.data_offset)
      throw Error(name_, at_entry(e.name), "data (" + std::to_string(e.compressed_size) + " bytes at byte " +
                                               std::to_string(e.data_offset) + ") overruns the central directory");
    if (!index_.try_emplace(e.name, index_.size()).second)
      throw Error(name_, at_entry(e.name), "duplicate entry name");
    if (e.method == 0 && e.size != e.compressed_size)
      throw Error(name_, at_entry(e.name), "stored entry has different compressed and uncompressed sizes");
  }
  std::vector<std::size_t> order(entries_.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(),
            [&](std::size_t a, std::size_t c) { return entries_[a].header_offset < entries_[c].header_offset; });
  std::vector<std::uint64_t> limit(entries_.size(), end.cd_offset);  // where the next entry starts
  for (std::size_t k = 0; k + 1 < order.size(); ++k) {
    const ZipEntry &e = entries_[order[k]], &next = entries_[order[k + 1]];
    if (e.data_offset + e.compressed_size > next.header_offset)
      throw Error(name_, at_entry(next.name), "overlaps entry '" + e.name + "'");
    limit[order[k]] = next.header_offset;
  }
  for (std::size_t i = 0; i < entries_.size(); ++i) check_local(b, entries_[i], limit[i]);

  for (const ZipEntry& e : entries_)
    if (e.method == 0 && crc_of(std::string_view(bytes_).substr(e.data_offset, e.size)) != e.crc32)
      throw Error(name_, at_entry(e.name), "CRC-32 mismatch: the entry is corrupt");
}

ZipReader ZipReader::open(const std::string& path) { return ZipReader(read_file(path), path); }

const ZipEntry* ZipReader::find(std::string_view entry_name) const {
  const auto it = index_.find(entry_name);
  return it == index_.end() ? nullptr : &entries_[it->second];
}

const ZipEntry& ZipReader::require(std::string_view entry_name) const {
  const ZipEntry* e = find(entry_name);
  if (!e) throw Error(name_, at_entry(std::string(entry_name)), "no such entry in the archive");
  return *e;
}

std::string_view ZipReader::entry_data(std::string_view entry_name) const {
  const ZipEntry& e = require(entry_name);
  if (e.method != 0)
    throw Error(name_, at_entry(e.name), "entry is compressed (method " + std::to_string(e.method) +
                                             "); only stored (uncompressed) entries are accepted here");
  return std::string_view(bytes_).substr(e.data_offset, e.size);
}

std::string ZipReader::read_entry(std::string_view entry_name, bool allow_deflate) const {
  const ZipEntry& e = require(entry_name);
  if (e.method == 0 || !allow_deflate) return std::string(entry_data(entry_name));
  if (e.method != 8)
    throw Error(name_, at_entry(e.name), "unsupported compression method " + std::to_string(e.method));
  // Deflate cannot expand beyond about 1032:1; a larger claim is a lie, refused before allocating.
  if (e.size / 1032 > e.compressed_size + 1)
    throw Error(name_, at_entry(e.name), "claimed size " + std::to_string(e.size) + " is impossible for " +
                                             std::to_string(e.compressed_size) + " deflated bytes");
  std::string out(e.size, '\0');
  z_stream z{};
  if (inflateInit2(&z, -15) != Z_OK) throw Error(name_, at_entry(e.name), "zlib inflateInit2 failed");
  const auto* in = reinterpret_cast<const Bytef*>(bytes_.data() + e.data_offset);
  std::uint64_t in_left = e.compressed_size, out_done = 0;
  int rc = Z_OK;
  constexpr std::uint64_t kChunk = 1u << 30;  // z_stream counts are 32-bit
  while (rc == Z_OK) {
    z.next_in = const_cast<Bytef*>(in + (e.compressed_size - in_left));
    z.avail_in = static_cast<uInt>(std::min(in_left, kChunk));
    z.next_out = reinterpret_cast<Bytef*>(out.data() + out_done);
    z.avail_out = static_cast<uInt>(std::min(e.size - out_done, kChunk));
    const uInt ai = z.avail_in, ao = z.avail_out;
    rc = inflate(&z, Z_NO_FLUSH);
    in_left -= ai - z.avail_in;
    out_done += ao - z.avail_out;
    if (rc == Z_BUF_ERROR && (ai - z.avail_in) + (ao - z.avail_out) > 0) rc = Z_OK;  // progress: go on
  }
  inflateEnd(&z);
  if (rc != Z_STREAM_END || out_done != e.size)
    throw Error(name_, at_entry(e.name), "deflate stream is corrupt or does not match the entry size");
  if (crc_of(out) != e.crc32) throw Error(name_, at_entry(e.name), "CRC-32 mismatch: the entry is corrupt");
  return out;
}

namespace {
void put(std::string& s, std::uint64_t v, int n) {
  for (int i = 0; i < n; ++i) s.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
}
}  // namespace

void ZipWriter::add(const std::string& entry_name, std::string_view data) {
  constexpr std::uint64_t kMax = 0xFFFFFFFE;
  if (data.size() > kMax || out_.size() > kMax || entry_name.size() > 0xFFFF || count_ >= 0xFFFE)
    throw Error(entry_name, "", "zip writer: archive too large (zip64 writing is not supported)");
  const std::uint32_t crc = crc_of(data), offset = static_cast<std::uint32_t>(out_.size());
  const std::uint16_t kVersion = 20, kDosDate = (0 << 9) | (1 << 5) | 1;  // 1980-01-01 00:00
  auto common = [&](std::string& s) {  // the fields local and central headers share, from "version needed"
    put(s, kVersion, 2), put(s, 0, 2), put(s, 0, 2), put(s, 0, 2), put(s, kDosDate, 2);
    put(s, crc, 4), put(s, data.size(), 4), put(s, data.size(), 4), put(s, entry_name.size(), 2), put(s, 0, 2);
  };
  put(out_, kLocalSig, 4);
  common(out_);
  out_ += entry_name;
  out_ += data;
  put(central_, kCentralSig, 4);
  put(central_, (3u << 8) | kVersion, 2);  // made by: Unix, so extraction keeps rw-r--r--
  common(central_);
  put(central_, 0, 2), put(central_, 0, 2), put(central_, 0, 2);  // comment length, disk, internal attrs
  put(central_, std::uint64_t(0100644) << 16, 4);
  put(central_, offset, 4);
  central_ += entry_name;
  ++count_;
}

std::string ZipWriter::finish() {
  if (out_.size() + central_.size() > 0xFFFFFFFE)
    throw Error("zip writer: archive too large (zip64 writing is not supported)");
  std::string s = std::move(out_);
  const std::uint64_t cd_offset = s.size();
  s += central_;
  put(s, kEndSig, 4), put(s, 0, 2), put(s, 0, 2), put(s, count_, 2), put(s, count_, 2);
  put(s, central_.size(), 4), put(s, cd_offset, 4), put(s, 0, 2);
  out_.clear(), central_.clear(), count_ = 0;
  return s;
}

}  // namespace mneu
