#pragma once
// core/zip.hpp: a zip reader over an in-memory buffer and a small writer of stored entries.
//
// Enough of APPNOTE.TXT for the two zips mneu meets: torch.save checkpoints (stored entries, data
// descriptors, zip64 records) and NumPy .npz archives (stored, or deflated by np.savez_compressed).
// The reader trusts nothing: every offset and size is checked against the buffer, entries may not
// overlap (a zip bomb trick), local headers must agree with the central directory, and the CRC-32 of
// every entry is verified before its bytes are handed out.
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace mneu {

struct ZipEntry {
  std::string name;
  std::uint16_t method = 0;          // 0 stored, 8 deflated; others are listed but cannot be read
  std::uint16_t flags = 0;           // general purpose bit flag
  std::uint32_t crc32 = 0;
  std::uint64_t compressed_size = 0;
  std::uint64_t size = 0;            // uncompressed
  std::uint64_t header_offset = 0;   // local file header
  std::uint64_t data_offset = 0;     // first byte of the (compressed) data
};

class ZipReader {
 public:
  // Parses the archive held in `bytes`; `name` (usually the path) prefixes every error message.
  // Throws Error on anything malformed: no end record, truncation, overlaps, encryption, bad CRC.
  ZipReader(std::string bytes, std::string name);
  static ZipReader open(const std::string& path);

  const std::string& name() const { return name_; }
  const std::vector<ZipEntry>& entries() const { return entries_; }  // central directory order
  const ZipEntry* find(std::string_view entry_name) const;           // nullptr if absent

  // The bytes of a STORED entry, viewing the reader's buffer. Throws Error if the entry is absent
  // or compressed: torch checkpoints are always stored, and a compressed one is refused by name.
  std::string_view entry_data(std::string_view entry_name) const;
  // The bytes of a stored entry, or of a deflated one when allow_deflate is true (.npz archives).
  std::string read_entry(std::string_view entry_name, bool allow_deflate) const;

 private:
  const ZipEntry& require(std::string_view entry_name) const;
  std::string bytes_, name_;
  std::vector<ZipEntry> entries_;
  std::map<std::string, std::size_t, std::less<>> index_;  // name -> position in entries_
};

// Builds an archive of stored entries in memory (no zip64: each entry and the whole archive must stay
// under 4 GiB). Used to write .npz files and by tests.
class ZipWriter {
 public:
  void add(const std::string& entry_name, std::string_view data);
  std::string finish();  // the archive bytes; the writer is empty afterwards

 private:
  std::string out_, central_;
  std::uint32_t count_ = 0;
};

}  // namespace mneu
