// .npy and .npz: numpy-written fixtures (tools/fixtures/make_torch_fixtures.py) read with the values
// np.load recorded in tests/data/npy/expected.json; round trips; refusal of malformed files.
#include <doctest/doctest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/npy.hpp>

namespace test_npy {  // each test file in its own namespace: the suites are unity builds

namespace {

const std::string kDir = std::string(MNEU_TEST_DATA) + "/npy/";

nlohmann::json expected_npy() { return nlohmann::json::parse(mneu::read_file(kDir + "expected.json")); }

double json_value(const nlohmann::json& v) {
  if (v.is_boolean()) return v.get<bool>() ? 1.0 : 0.0;
  if (v.is_string()) {
    const std::string s = v.get<std::string>();
    if (s == "nan") return std::numeric_limits<double>::quiet_NaN();
    return s == "inf" ? HUGE_VAL : -HUGE_VAL;
  }
  if (v.is_number_unsigned()) return static_cast<double>(v.get<std::uint64_t>());
  if (v.is_number_integer()) return static_cast<double>(v.get<std::int64_t>());
  return v.get<double>();
}

// dtype, shape and every value (bit-exact after conversion to double; NaN matches NaN).
void check_matches(const mneu::NpyArray& a, const nlohmann::json& e, const std::string& what) {
  INFO(what);
  CHECK(a.dtype == e["dtype"].get<std::string>());
  CHECK(a.shape == e["shape"].get<std::vector<std::int64_t>>());
  const std::vector<double> v = a.values_f64();
  REQUIRE(v.size() == e["values"].size());
  for (std::size_t k = 0; k < v.size(); ++k) {
    const double want = json_value(e["values"][k]);
    INFO("element " << k);
    if (std::isnan(want)) CHECK(std::isnan(v[k]));
    else CHECK(std::memcmp(&v[k], &want, sizeof(double)) == 0);
  }
}

std::string temp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("mneu_npy_" + std::to_string(::getpid()) + "_" + name)).string();
}

// The .npy bytes of a float32 array whose header text is `header` (padded as numpy pads it).
std::string npy_with_header(std::string header, std::size_t data_bytes) {
  header += std::string(64 - (10 + header.size() + 1) % 64, ' ') + "\n";
  std::string b = std::string("\x93NUMPY\x01\x00", 8);
  b += char(header.size() & 0xFF);
  b += char(header.size() >> 8);
  return b + header + std::string(data_bytes, '\0');
}

}  // namespace

TEST_CASE("numpy-written .npy files read with the values np.load recorded") {
  const nlohmann::json exp = expected_npy();
  int files = 0;
  for (const auto& [name, e] : exp.items()) {
    if (name.size() < 4 || name.substr(name.size() - 4) != ".npy") continue;
    check_matches(mneu::read_npy(kDir + name), e, name);
    ++files;
  }
  CHECK(files == 11);
}

TEST_CASE("fortran-ordered arrays read in C order") {
  const mneu::NpyArray a = mneu::read_npy(kDir + "fortran_f8_2x3.npy");
  CHECK(a.fortran_order_on_disk);
  CHECK(a.shape == std::vector<std::int64_t>{2, 3});
  CHECK(a.values_f64() == std::vector<double>{0, 1.5, 3, 4.5, 6, 7.5});  // np.arange(6).reshape(2,3) * 1.5
  const mneu::NpyArray b = mneu::read_npy(kDir + "fortran_i2_2x3x4.npy");
  const std::vector<std::int64_t> v = b.values_i64();
  REQUIRE(v.size() == 24);
  for (std::int64_t k = 0; k < 24; ++k) CHECK(v[std::size_t(k)] == k - 7);  // arange(24).reshape(2,3,4) - 7
}

TEST_CASE("big-endian arrays read the same as little-endian ones") {
  const mneu::NpyArray a = mneu::read_npy(kDir + "big_endian_f4_2x3.npy");
  CHECK(a.dtype == "f4");
  CHECK(a.values_f32() == std::vector<float>{1, 1.125f, 1.25f, 1.375f, 1.5f, 1.625f});
  CHECK(mneu::read_npy(kDir + "big_endian_i8_3.npy").values_i64() ==
        std::vector<std::int64_t>{-2, 3, std::int64_t(1) << 40});
}

TEST_CASE("NaN and infinities pass through unchanged") {
  const std::vector<double> v = mneu::read_npy(kDir + "f8_special.npy").values_f64();
  REQUIRE(v.size() == 4);
  CHECK(std::isnan(v[0]));
  CHECK(v[1] == HUGE_VAL);
  CHECK(v[2] == -HUGE_VAL);
  CHECK((v[3] == 0 && std::signbit(v[3])));
}

TEST_CASE("npz archives from np.savez, np.savez_compressed and a zip64 writer read with numpy's values") {
  const nlohmann::json exp = expected_npy();
  for (const char* file : {"all_dtypes.npz", "cameras.npz", "cameras_compressed.npz", "zip64.npz"}) {
    const auto arrays = mneu::read_npz(kDir + file);
    const nlohmann::json& e = exp[file];
    CHECK(arrays.size() == e.size());
    for (const auto& [key, ek] : e.items()) {
      REQUIRE(arrays.count(key) == 1);
      check_matches(arrays.at(key), ek, std::string(file) + ": " + key);
    }
  }
}

TEST_CASE("64-bit integers convert exactly with values_i64; uint64 beyond int64 and floats are refused") {
  const auto arrays = mneu::read_npz(kDir + "all_dtypes.npz");
  CHECK(arrays.at("i8").values_i64() == std::vector<std::int64_t>{std::numeric_limits<std::int64_t>::min(), 3,
                                                                   std::numeric_limits<std::int64_t>::max()});
  CHECK_THROWS_AS(arrays.at("u8").values_i64(), mneu::Error);
  CHECK_THROWS_AS(mneu::read_npy(kDir + "f4_2x3.npy").values_i64(), mneu::Error);
}

TEST_CASE("serialize_npy writes the same bytes as np.save") {
  for (const char* f : {"f4_2x3.npy", "f8_4.npy", "f4_scalar.npy", "f4_empty_0x3.npy"}) {
    INFO(f);
    const std::string bytes = mneu::read_file(kDir + f);
    CHECK(mneu::serialize_npy(mneu::parse_npy(bytes, f)) == bytes);
  }
  const float grid[6] = {-0.5f, -0.25f, 0.f, 0.25f, 0.5f, 0.75f};
  const std::string path = temp_path("grid.npy");
  mneu::write_npy(path, grid, {2, 3});
  CHECK(mneu::read_file(path) == mneu::read_file(kDir + "f4_2x3.npy"));
  std::filesystem::remove(path);
}

TEST_CASE("write_npy and read_npy round-trip dtype, shape and bits") {
  const std::string path = temp_path("rt.npy");
  const float f[3] = {1.f / 3.f, -0.f, std::numeric_limits<float>::denorm_min()};
  const double d[2] = {1.0 / 3.0, std::nan("")};
  const std::int32_t i[4] = {-1, 0, 7, std::numeric_limits<std::int32_t>::max()};
  const std::uint8_t u[2] = {0, 255};
  mneu::write_npy(path, f, {3});
  mneu::NpyArray a = mneu::read_npy(path);
  CHECK((a.dtype == "f4" && a.shape == std::vector<std::int64_t>{3}));
  CHECK(std::memcmp(a.values_f32().data(), f, sizeof f) == 0);
  mneu::write_npy(path, d, {1, 2});
  a = mneu::read_npy(path);
  CHECK((a.dtype == "f8" && a.data == std::string(reinterpret_cast<const char*>(d), sizeof d)));
  mneu::write_npy(path, i, {2, 2});
  CHECK(mneu::read_npy(path).values_i64() == std::vector<std::int64_t>{-1, 0, 7, 2147483647});
  mneu::write_npy(path, u, {2});
  CHECK(mneu::read_npy(path).dtype == "u1");
  mneu::Tensorf t(2, 3);
  t << 1, 2, 3, 4, 5, 6;
  mneu::write_npy(path, t);
  a = mneu::read_npy(path);
  CHECK(a.shape == std::vector<std::int64_t>{2, 3});
  CHECK(a.tensor_f32() == t);
  CHECK(a.tensor_f64() == t.cast<double>());
  std::filesystem::remove(path);
}

TEST_CASE("write_npz and read_npz round-trip a map of arrays") {
  const std::string path = temp_path("rt.npz");
  const double m[4] = {1, 2, 3, 4};
  const std::int32_t n[1] = {-9};
  mneu::write_npz(path, {{"world_mat_0", mneu::npy_array(m, {2, 2})}, {"count", mneu::npy_array(n, {})}});
  const auto back = mneu::read_npz(path);
  REQUIRE(back.size() == 2);
  CHECK(back.at("world_mat_0").values_f64() == std::vector<double>{1, 2, 3, 4});
  CHECK(back.at("count").shape.empty());
  CHECK(back.at("count").values_i64() == std::vector<std::int64_t>{-9});
  std::filesystem::remove(path);
}

TEST_CASE("a bad magic is refused") {
  std::string b = mneu::read_file(kDir + "f4_2x3.npy");
  b[1] = 'M';
  CHECK_THROWS_AS(mneu::parse_npy(b, "x.npy"), mneu::Error);
  CHECK_THROWS_AS(mneu::read_npy(kDir + "expected.json"), mneu::Error);
}

TEST_CASE("every truncation of a .npy file is refused") {
  const std::string b = mneu::read_file(kDir + "fortran_f8_2x3.npy");
  for (std::size_t cut = 0; cut < b.size(); ++cut) {
    INFO("cut at " << cut);
    CHECK_THROWS_AS(mneu::parse_npy(std::string_view(b).substr(0, cut), "x.npy"), mneu::Error);
  }
}

TEST_CASE("a header whose shape disagrees with the data size is refused") {
  std::string b = mneu::read_file(kDir + "f4_2x3.npy");
  const std::size_t p = b.find("(2, 3)");
  REQUIRE(p != std::string::npos);
  b.replace(p, 6, "(3, 3)");  // claims more than the file holds
  CHECK_THROWS_AS(mneu::parse_npy(b, "x.npy"), mneu::Error);
  b.replace(p, 6, "(1, 3)");  // claims less: trailing bytes
  CHECK_THROWS_AS(mneu::parse_npy(b, "x.npy"), mneu::Error);
}

TEST_CASE("object and structured dtypes are refused with a message naming the dtype") {
  try {
    mneu::read_npy(kDir + "object.npy");
    FAIL("object array accepted");
  } catch (const mneu::Error& e) {
    CHECK(std::string(e.what()).find("object") != std::string::npos);
  }
  CHECK_THROWS_AS(mneu::read_npy(kDir + "structured.npy"), mneu::Error);
  CHECK_THROWS_AS(mneu::parse_npy(npy_with_header("{'descr': '<c8', 'fortran_order': False, 'shape': (1,), }", 8), "x"),
                  mneu::Error);
}

TEST_CASE("huge shapes are refused before any allocation") {
  // The product overflows int64.
  CHECK_THROWS_AS(mneu::parse_npy(npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': "
                                                  "(4294967296, 4294967296, 4294967296), }", 16), "x"),
                  mneu::Error);
  // No overflow, but 400 GB of data claimed by a 128-byte file: an Error, not std::bad_alloc.
  CHECK_THROWS_AS(mneu::parse_npy(npy_with_header("{'descr': '<f4', 'fortran_order': True, 'shape': "
                                                  "(100000, 1000000), }", 16), "x"),
                  mneu::Error);
}

TEST_CASE("malformed header dicts are refused") {
  for (const char* h : {"{'descr': '<f4', 'shape': (2,), }",                                    // missing key
                        "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'x': 1, }",    // extra key
                        "{'descr': '<f4', 'fortran_order': Maybe, 'shape': (2,), }",            // not a bool
                        "{'descr': '<f4', 'fortran_order': False, 'shape': (-2,), }",           // negative
                        "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), } junk",       // trailing
                        "{'descr': 'f4', 'fortran_order': False, 'shape': (2,), }",             // no order char
                        "['descr', '<f4']"}) {
    INFO(h);
    CHECK_THROWS_AS(mneu::parse_npy(npy_with_header(h, 8), "x"), mneu::Error);
  }
  std::string v9 = npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }", 8);
  v9[6] = 9;  // format version 9.0
  CHECK_THROWS_AS(mneu::parse_npy(v9, "x"), mneu::Error);
}

}  // namespace test_npy
