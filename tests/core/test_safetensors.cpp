#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <unistd.h>
#include <vector>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/safetensors.hpp>

namespace test_safetensors {  // each test file in its own namespace: the suites are unity builds

namespace {

namespace fs = std::filesystem;

fs::path fresh_dir(const char* tag) {
  fs::path d = fs::temp_directory_path() / ("mneu_test_" + std::string(tag) + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::string le64(std::uint64_t n) {
  std::string s;
  for (int i = 0; i < 8; ++i) s.push_back(char((n >> (8 * i)) & 0xff));
  return s;
}

// A file from a header written literally, padded with spaces to 8 bytes, and a data buffer.
std::string st_file(std::string header, const std::string& data) {
  header.append((8 - header.size() % 8) % 8, ' ');
  return le64(header.size()) + header + data;
}

template <class T>
std::string raw(std::initializer_list<T> v) {
  std::string s(v.size() * sizeof(T), '\0');
  std::memcpy(s.data(), std::data(v), s.size());
  return s;
}

const std::string kHostile = "hostile.safetensors";

// Parsing must throw mneu::Error naming the file and containing `expect` (e.g. the tensor name).
void check_rejected(const std::string& bytes, const std::string& expect) {
  CAPTURE(expect);
  bool threw = false;
  try {
    mneu::parse_safetensors(bytes, kHostile);
  } catch (const mneu::Error& e) {
    threw = true;
    CAPTURE(e.what());
    CHECK(e.file == kHostile);
    CHECK(std::string(e.what()).find(kHostile) != std::string::npos);
    CHECK(std::string(e.what()).find(expect) != std::string::npos);
  }
  CHECK(threw);
}

mneu::SafeTensors sample() {
  mneu::SafeTensors st;
  st.metadata = {{"format", "pt"}, {"mneu", "neus-v1"}, {"quote\"and\\slash", "ünïcode \n line"}};
  float w[6] = {1.5f, -2.0f, 3.25f, 1e-30f, -0.0f, 7.0f};
  double b[3] = {0.1, -1e300, 4.0};
  st.tensors["sdf.lin0.weight"] = mneu::st_from_f32(w, {2, 3});
  st.tensors["sdf.lin0.bias"] = mneu::st_from_f64(b, {3});
  st.tensors["count"] = {"I64", {}, raw<std::int64_t>({-42})};
  st.tensors["ids"] = {"I32", {2, 2}, raw<std::int32_t>({1, -2, 3, 2147483647})};
  st.tensors["mask"] = {"U8", {3}, std::string("\x00\x01\xff", 3)};
  st.tensors["empty"] = {"F32", {0, 4}, ""};
  return st;
}

}  // namespace

TEST_CASE("safetensors round trip preserves metadata, names, dtypes, shapes and exact bytes") {
  mneu::SafeTensors st = sample();
  fs::path d = fresh_dir("st_roundtrip");
  std::string path = (d / "model.safetensors").string();
  mneu::write_safetensors(path, st);
  mneu::SafeTensors back = mneu::read_safetensors(path);
  CHECK(back.metadata == st.metadata);
  REQUIRE(back.tensors.size() == st.tensors.size());
  for (auto& kv : st.tensors) {
    const std::string& name = kv.first;  // a named copy: doctest's CAPTURE cannot capture a binding in C++17
    const auto& t = kv.second;
    CAPTURE(name);
    REQUIRE(back.tensors.count(name) == 1);
    const mneu::StTensor& u = back.tensors.at(name);
    CHECK(u.dtype == t.dtype);
    CHECK(u.shape == t.shape);
    CHECK(u.bytes == t.bytes);
  }
  // Only the target remains: the temporary file was renamed, not left beside it.
  CHECK(std::distance(fs::directory_iterator(d), fs::directory_iterator{}) == 1);
  fs::remove_all(d);
}

TEST_CASE("safetensors header is JSON padded to an 8-byte aligned data start, tensors in name order") {
  std::string bytes = mneu::serialize_safetensors(sample());
  std::uint64_t n = 0;
  std::memcpy(&n, bytes.data(), 8);
  CHECK(n % 8 == 0);
  REQUIRE(8 + n <= bytes.size());
  nlohmann::json h = nlohmann::json::parse(bytes.substr(8, n));  // trailing spaces are JSON whitespace
  REQUIRE(h.is_object());
  CHECK(h["__metadata__"]["format"] == "pt");
  CHECK(bytes.substr(8, 16) == "{\"__metadata__\":");  // metadata first, as the reference writes it
  std::uint64_t prev_end = 0;
  for (const char* name : {"count", "empty", "ids", "mask", "sdf.lin0.bias", "sdf.lin0.weight"}) {
    CAPTURE(name);
    auto off = h[name]["data_offsets"];
    CHECK(off[0].get<std::uint64_t>() == prev_end);
    prev_end = off[1].get<std::uint64_t>();
  }
  CHECK(8 + n + prev_end == bytes.size());
  CHECK(h["sdf.lin0.weight"]["shape"] == nlohmann::json::array({2, 3}));
  CHECK(h["count"]["shape"] == nlohmann::json::array());
}

TEST_CASE("a file laid out as the Python safetensors library writes it parses") {
  // The reference writer orders the buffer by dtype alignment (I64 before F32), not by name,
  // writes compact JSON with __metadata__ first and pads the header with spaces.
  std::string header =
      R"({"__metadata__":{"format":"pt"},"a.weight":{"dtype":"F32","shape":[2,2],"data_offsets":[8,24]},)"
      R"("b":{"dtype":"I64","shape":[1],"data_offsets":[0,8]}})";
  std::string data = raw<std::int64_t>({123456789012}) + raw<float>({1.f, 2.f, -3.f, 0.5f});
  std::string file = st_file(header, data);
  REQUIRE(file.size() % 8 == 0);
  mneu::SafeTensors st = mneu::parse_safetensors(file, "python.safetensors");
  CHECK(st.metadata.at("format") == "pt");
  REQUIRE(st.tensors.size() == 2);
  CHECK(st.tensors.at("a.weight").shape == std::vector<std::int64_t>{2, 2});
  CHECK(st.tensors.at("a.weight").as_f32() == std::vector<float>{1.f, 2.f, -3.f, 0.5f});
  CHECK(st.tensors.at("b").dtype == "I64");
  CHECK(st.tensors.at("b").bytes == raw<std::int64_t>({123456789012}));

  // Python's json.dumps style (spaces after separators) and no metadata parse as well.
  std::string spaced = R"({"x": {"dtype": "F64", "shape": [2], "data_offsets": [0, 16]}})";
  mneu::SafeTensors s2 = mneu::parse_safetensors(st_file(spaced, raw<double>({0.25, -8.0})), "spaced");
  CHECK(s2.metadata.empty());
  CHECK(s2.tensors.at("x").as_f32() == std::vector<float>{0.25f, -8.0f});
}

TEST_CASE("as_f32 and as_f64 convert F64, F16 and BF16 values and refuse integer dtypes") {
  mneu::StTensor f64{"F64", {2}, raw<double>({0.1, -3.0})};
  CHECK(f64.as_f64() == std::vector<double>{0.1, -3.0});
  CHECK(f64.as_f32() == std::vector<float>{0.1f, -3.0f});
  // F16: 1.0 (0x3c00), -2.0 (0xc000), 65504 (0x7bff), smallest subnormal 2^-24 (0x0001), +inf (0x7c00).
  mneu::StTensor f16{"F16", {5}, raw<std::uint16_t>({0x3c00, 0xc000, 0x7bff, 0x0001, 0x7c00})};
  std::vector<float> h = f16.as_f32();
  CHECK(h[0] == 1.0f);
  CHECK(h[1] == -2.0f);
  CHECK(h[2] == 65504.0f);
  CHECK(h[3] == std::ldexp(1.0f, -24));
  CHECK(std::isinf(h[4]));
  mneu::StTensor bf16{"BF16", {2}, raw<std::uint16_t>({0x3f80, 0xc040})};  // 1.0, -3.0
  CHECK(bf16.as_f32() == std::vector<float>{1.0f, -3.0f});
  mneu::StTensor i32{"I32", {1}, raw<std::int32_t>({7})};
  CHECK_THROWS_AS(i32.as_f32(), mneu::Error);
  CHECK_THROWS_AS(i32.as_f64(), mneu::Error);
}

TEST_CASE("hostile safetensors files throw Error naming the file, the tensor and what was expected") {
  const std::string f16 = raw<float>({1.f, 2.f, 3.f, 4.f});
  auto one = [](const std::string& entry) { return "{\"t\":" + entry + "}"; };

  SUBCASE("file shorter than the 8-byte header length") { check_rejected("\x10\0\0", "8-byte"); }
  SUBCASE("header length beyond the file") {
    check_rejected(le64(1000) + "{}", "exceeds the 2 bytes");
  }
  SUBCASE("header length above 100 MB") { check_rejected(le64(std::uint64_t(1) << 40) + "{}", "100 MB"); }
  SUBCASE("header length near 2^64 does not wrap") { check_rejected(le64(~std::uint64_t(0) - 3) + "{}", "100 MB"); }
  SUBCASE("header not JSON") { check_rejected(st_file("{\"t\": [1, 2", ""), "not valid JSON"); }
  SUBCASE("header not an object") { check_rejected(st_file("[1,2,3]", ""), "JSON object"); }
  SUBCASE("header is a string") { check_rejected(st_file("\"{}\"", ""), "JSON object"); }
  SUBCASE("tensor entry not an object") { check_rejected(st_file(one("[0,16]"), f16), "tensor 't'"); }
  SUBCASE("missing dtype") {
    check_rejected(st_file(one(R"({"shape":[4],"data_offsets":[0,16]})"), f16), "missing field 'dtype'");
  }
  SUBCASE("missing shape") {
    check_rejected(st_file(one(R"({"dtype":"F32","data_offsets":[0,16]})"), f16), "missing field 'shape'");
  }
  SUBCASE("missing data_offsets") {
    check_rejected(st_file(one(R"({"dtype":"F32","shape":[4]})"), f16), "missing field 'data_offsets'");
  }
  SUBCASE("unknown dtype") {
    check_rejected(st_file(one(R"({"dtype":"F128","shape":[1],"data_offsets":[0,16]})"), f16), "unknown dtype 'F128'");
  }
  SUBCASE("negative dimension") {
    check_rejected(st_file(one(R"({"dtype":"F32","shape":[-4],"data_offsets":[0,16]})"), f16), "negative dimension -4");
  }
  SUBCASE("fractional dimension") {
    check_rejected(st_file(one(R"({"dtype":"F32","shape":[2.5],"data_offsets":[0,16]})"), f16), "non-negative integers");
  }
  SUBCASE("shape product overflows") {
    std::string h = one(R"({"dtype":"F32","shape":[4294967296,4294967296,4],"data_offsets":[0,16]})");
    check_rejected(st_file(h, f16), "overflows");
  }
  SUBCASE("shape whose product wraps to the right size is still refused") {
    // 2^62 * 4 bytes wraps to 0 in 64 bits; with offsets [0,0] a wrapping check would accept it.
    check_rejected(st_file(one(R"({"dtype":"F32","shape":[4611686018427387904],"data_offsets":[0,0]})"), ""),
                   "overflows");
  }
  SUBCASE("data_offsets span does not match shape and dtype") {
    check_rejected(st_file(one(R"({"dtype":"F32","shape":[3],"data_offsets":[0,16]})"), f16), "need 12");
  }
  SUBCASE("data_offsets reversed") {
    check_rejected(st_file(one(R"({"dtype":"F32","shape":[4],"data_offsets":[16,0]})"), f16), "< begin");
  }
  SUBCASE("data_offsets not a pair of integers") {
    check_rejected(st_file(one(R"({"dtype":"F32","shape":[4],"data_offsets":[0]})"), f16), "[begin, end]");
    check_rejected(st_file(one(R"({"dtype":"F32","shape":[4],"data_offsets":[-16,0]})"), f16), "[begin, end]");
  }
  SUBCASE("data_offsets beyond the buffer") {
    check_rejected(st_file(one(R"({"dtype":"F32","shape":[4],"data_offsets":[8,24]})"), f16), "beyond the 16-byte");
  }
  SUBCASE("overlapping tensors") {
    std::string h = R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,12]},)"
                    R"("b":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})";
    check_rejected(st_file(h, f16), "overlap tensor 'a'");
  }
  SUBCASE("hole between tensors") {
    std::string h = R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},)"
                    R"("b":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})";
    check_rejected(st_file(h, f16), "hole");
  }
  SUBCASE("bytes after the last tensor") {
    check_rejected(st_file(one(R"({"dtype":"F32","shape":[3],"data_offsets":[0,12]})"), f16), "after the last");
  }
  SUBCASE("metadata value not a string") {
    std::string h = R"({"__metadata__":{"epoch":3},"t":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})";
    check_rejected(st_file(h, f16), "__metadata__.epoch");
  }
  SUBCASE("metadata not an object") {
    check_rejected(st_file(R"({"__metadata__":"pt"})", ""), "__metadata__");
  }
  SUBCASE("duplicate tensor names") {
    std::string h = R"({"t":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                    R"("t":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})";
    check_rejected(st_file(h, f16), "duplicate key \"t\"");
  }
  SUBCASE("duplicate field inside an entry") {
    check_rejected(st_file(one(R"({"dtype":"F32","dtype":"I32","shape":[4],"data_offsets":[0,16]})"), f16),
                   "duplicate key \"dtype\"");
  }
  SUBCASE("deep nesting is refused without recursion") {
    std::string h = "{\"t\":" + std::string(100000, '[') + std::string(100000, ']') + "}";
    check_rejected(st_file(h, ""), "nested deeper");
  }
}

TEST_CASE("read_safetensors names the file when it is missing") {
  CHECK_THROWS_WITH_AS(mneu::read_safetensors("/nonexistent/dir/m.safetensors"),
                       doctest::Contains("/nonexistent/dir/m.safetensors"), mneu::Error);
}

TEST_CASE("serialize_safetensors refuses a tensor whose bytes do not match its shape") {
  mneu::SafeTensors st;
  st.tensors["w"] = {"F32", {2, 2}, std::string(12, '\0')};
  CHECK_THROWS_WITH_AS(mneu::serialize_safetensors(st), doctest::Contains("tensor 'w'"), mneu::Error);
  st.tensors["w"] = {"X9", {1}, std::string(4, '\0')};
  CHECK_THROWS_AS(mneu::serialize_safetensors(st), mneu::Error);
}

}  // namespace test_safetensors
