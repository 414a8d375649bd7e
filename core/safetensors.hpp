#pragma once
// core/safetensors.hpp: the mneu model file format, Hugging Face's safetensors.
//
// Layout: u64 little-endian N | N bytes of JSON header | data buffer.
//   header = {"__metadata__": {string: string}, "<name>": {"dtype": "F32", "shape": [..],
//             "data_offsets": [begin, end]}, ...}
// Offsets are relative to the start of the data buffer; each tensor is contiguous, row-major
// ('C' order), little-endian. The header is padded with spaces so the buffer starts 8-byte aligned.
//
// Files are treated as hostile: every number in the header is checked before use and a bad file
// throws mneu::Error naming the file, the tensor and what was expected (never a read out of bounds).
#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace mneu {

// One tensor: dtype string as in the header, shape (outermost first), raw little-endian bytes.
// Supported dtypes: F64 F32 F16 BF16 I64 I32 I16 I8 U64 U32 U16 U8 BOOL F8_E4M3 F8_E5M2.
struct StTensor {
  std::string dtype;
  std::vector<std::int64_t> shape;  // [] is a scalar (one element)
  std::string bytes;                // numel() * dtype size bytes

  std::int64_t numel() const;
  // Values converted to float / double. Accepts F32, F64, F16 and BF16; throws Error otherwise.
  std::vector<float> as_f32() const;
  std::vector<double> as_f64() const;
};

struct SafeTensors {
  std::map<std::string, std::string> metadata;  // "__metadata__"; empty map: no __metadata__ key
  std::map<std::string, StTensor> tensors;      // ordered by name
};

// Bytes per element of a dtype, or 0 for a dtype not in the list above.
std::size_t st_dtype_size(std::string_view dtype);

// Reads and checks a whole file. Throws Error on any malformed or inconsistent content.
SafeTensors read_safetensors(const std::string& path);
// Same checks on bytes in memory; name_for_errors is the file name put in each Error.
SafeTensors parse_safetensors(std::string_view bytes, const std::string& name_for_errors);

// Header: __metadata__ first, then tensors in name order with increasing data_offsets.
// Throws Error if a tensor's bytes do not match its dtype and shape.
std::string serialize_safetensors(const SafeTensors& st);
// Writes atomically (temporary name, then rename).
void write_safetensors(const std::string& path, const SafeTensors& st);

// Tensors from host arrays of prod(shape) values.
StTensor st_from_f32(const float* data, std::vector<std::int64_t> shape);
StTensor st_from_f64(const double* data, std::vector<std::int64_t> shape);

}  // namespace mneu
