#pragma once
// core/atomic_file.hpp: every file mneu writes goes to a temporary name beside the target and is renamed
// over it only when complete, so a killed run leaves either the old file or the whole new one.
#include <cstdint>
#include <string>
#include <string_view>
#include <utility>

namespace mneu {

class AtomicFile {
 public:
  // Opens "<path>.tmp-<pid>-<n>" for writing. Throws Error if it cannot.
  explicit AtomicFile(std::string path);
  ~AtomicFile();  // removes the temporary file unless commit() succeeded
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  void write(const void* data, std::size_t n);
  void write(std::string_view s) { write(s.data(), s.size()); }
  // Flushes, fsyncs and renames over the target. Throws Error on failure.
  void commit();
  const std::string& path() const { return path_; }

 private:
  std::string path_, tmp_;
  int fd_ = -1;
  bool committed_ = false;
};

// An AtomicFile written through a bounded buffer, so that a large output is never held whole in memory:
// append a record to buffer(), then call end_record(), which writes the buffer out once it holds `chunk`
// bytes; commit() writes the rest and commits.
class BufferedAtomicFile {
 public:
  explicit BufferedAtomicFile(std::string path, std::size_t chunk = std::size_t(1) << 20)
      : file_(std::move(path)), chunk_(chunk) {
    buf_.reserve(chunk + 256);
  }
  std::string& buffer() { return buf_; }
  void end_record() {
    if (buf_.size() >= chunk_) {
      file_.write(buf_);
      buf_.clear();
    }
  }
  void commit() {
    file_.write(buf_);
    buf_.clear();
    file_.commit();
  }

 private:
  AtomicFile file_;
  std::size_t chunk_;
  std::string buf_;
};

// Writes a whole buffer atomically.
void write_file_atomic(const std::string& path, std::string_view bytes);

// Reads a whole file; throws Error naming the file if it cannot be read.
std::string read_file(const std::string& path);

}  // namespace mneu
