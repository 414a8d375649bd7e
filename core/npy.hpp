#pragma once
// core/npy.hpp: NumPy .npy and .npz files (format versions 1.0, 2.0 and 3.0).
//
// Reading normalises: whatever the file's byte order and memory order, an NpyArray holds its elements
// little-endian in C (row-major) order, so a Fortran-ordered or big-endian array reads the same as its
// C-ordered little-endian twin. Supported dtypes: bool, int8..int64, uint8..uint64, float32, float64.
// Object, structured, string, complex and float16 arrays are refused with a message naming the dtype.
// Values are not checked: NaN and infinities pass through (callers decide).
#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include <mneu/core/tensor.hpp>

namespace mneu {

struct NpyArray {
  std::string dtype = "f4";          // kind + item size: "b1" "i1" "i2" "i4" "i8" "u1" .. "u8" "f4" "f8"
  std::vector<std::int64_t> shape;   // C order; {} is a 0-d array holding one element
  std::string data;                  // numel() * itemsize() bytes, little-endian, C order
  bool fortran_order_on_disk = false;  // informational: the file stored the transpose (now undone)

  std::int64_t numel() const;        // product of shape (1 for a 0-d array)
  std::size_t itemsize() const;      // bytes per element
  bool is_float() const { return !dtype.empty() && dtype[0] == 'f'; }

  // Element conversions, in C order. Integers convert exactly to f64 up to 2^53.
  std::vector<double> values_f64() const;
  std::vector<float> values_f32() const;
  std::vector<std::int64_t> values_i64() const;  // bool and integer dtypes only; throws for floats
  // As a batch: 2-D [r, c] -> r x c; 1-D [n] -> n x 1; 0-d -> 1 x 1; higher ranks throw.
  Tensor<float> tensor_f32() const;
  Tensor<double> tensor_f64() const;
};

// Builds an array of the given shape from numel(shape) elements of row-major data.
NpyArray npy_array(const float* data, const std::vector<std::int64_t>& shape);
NpyArray npy_array(const double* data, const std::vector<std::int64_t>& shape);
NpyArray npy_array(const std::int32_t* data, const std::vector<std::int64_t>& shape);
NpyArray npy_array(const std::uint8_t* data, const std::vector<std::int64_t>& shape);
NpyArray npy_array(const Tensor<float>& t);   // shape {rows, cols}
NpyArray npy_array(const Tensor<double>& t);

// Parses .npy bytes; `name` (a path, or "archive.npz: entry") prefixes errors.
NpyArray parse_npy(std::string_view bytes, const std::string& name);
// The .npy bytes of an array (version 1.0, or 2.0 for a header over 64 KiB), as numpy writes them.
std::string serialize_npy(const NpyArray& a);

NpyArray read_npy(const std::string& path);
void write_npy(const std::string& path, const NpyArray& a);  // atomic
void write_npy(const std::string& path, const float* data, const std::vector<std::int64_t>& shape);
void write_npy(const std::string& path, const double* data, const std::vector<std::int64_t>& shape);
void write_npy(const std::string& path, const std::int32_t* data, const std::vector<std::int64_t>& shape);
void write_npy(const std::string& path, const std::uint8_t* data, const std::vector<std::int64_t>& shape);
void write_npy(const std::string& path, const Tensor<float>& t);
void write_npy(const std::string& path, const Tensor<double>& t);

// .npz: a zip of .npy members; keys are the member names without ".npy". Reads stored members and
// deflated ones (np.savez_compressed); writes stored members (np.savez), atomically.
std::map<std::string, NpyArray> read_npz(const std::string& path);
void write_npz(const std::string& path, const std::map<std::string, NpyArray>& arrays);

}  // namespace mneu
