// torch.save checkpoints: files written by PyTorch 1.13 (tools/fixtures/make_torch_fixtures.py) load
// with the values torch.load recorded in tests/data/torch/*.expected.json; malformed ones are Errors.
#include <doctest/doctest.h>

#include <cstring>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/pickle.hpp>
#include <mneu/core/torch_checkpoint.hpp>
#include <mneu/core/zip.hpp>

namespace test_torch_checkpoint {  // each test file in its own namespace: the suites are unity builds

namespace {

const std::string kDir = std::string(MNEU_TEST_DATA) + "/torch/";

void check_against_torch(const mneu::TorchCheckpoint& ck, const std::string& expected_json) {
  const nlohmann::json e = nlohmann::json::parse(mneu::read_file(kDir + expected_json));
  CHECK(ck.iter_step == e["iter_step"].get<std::int64_t>());
  CHECK(ck.top_keys == e["top_keys"].get<std::vector<std::string>>());
  CHECK(ck.tensors.size() == e["tensors"].size());
  for (const auto& item : e["tensors"].items()) {
    const std::string key = item.key();  // a named copy: doctest's INFO cannot capture a binding in C++17
    const auto& t = item.value();
    INFO(key);
    REQUIRE(ck.tensors.count(key) == 1);
    const mneu::TorchTensor& got = ck.tensors.at(key);
    CHECK(got.shape == t["shape"].get<std::vector<std::int64_t>>());
    const std::vector<float> want = t["data"].get<std::vector<float>>();  // float32 values, exact in JSON
    REQUIRE(got.data.size() == want.size());
    if (!want.empty()) CHECK(std::memcmp(got.data.data(), want.data(), want.size() * sizeof(float)) == 0);
  }
}

// A copy of an archive with entries renamed by `rename` and contents replaced where `replace` says.
std::string rezip(const mneu::ZipReader& src, const std::function<std::string(const std::string&)>& rename,
                  const std::function<std::string(const std::string&, std::string_view)>& replace = nullptr) {
  mneu::ZipWriter w;
  for (const mneu::ZipEntry& e : src.entries()) {
    const std::string_view data = src.entry_data(e.name);
    const std::string name = rename(e.name);
    if (!name.empty()) w.add(name, replace ? replace(e.name, data) : std::string(data));
  }
  return w.finish();
}
std::string same(const std::string& n) { return n; }

void check_error_mentions(const std::function<void()>& f, const std::string& needle) {
  try {
    f();
    FAIL("no error; expected one mentioning '" << needle << "'");
  } catch (const mneu::Error& e) {
    INFO(e.what());
    CHECK(std::string(e.what()).find(needle) != std::string::npos);
  }
}

// Pickle pieces for hand-built data.pkl files.
std::string str(const std::string& s) {
  std::string b = "X";
  for (int k = 0; k < 4; ++k) b += char((s.size() >> (8 * k)) & 0xFF);
  return b + s;
}
std::string num(std::int64_t v) {
  std::string b = "J";
  for (int k = 0; k < 4; ++k) b += char((std::uint64_t(v) >> (8 * k)) & 0xFF);
  return b;
}
std::string ints(const std::vector<std::int64_t>& v) {
  std::string b = "(";
  for (std::int64_t x : v) b += num(x);
  return b + "t";
}
const std::string kOrderedDict = "ccollections\nOrderedDict\n)R";

// {'m': OrderedDict(w=<tensor view of storage '0'>)} as torch.save would write it.
std::string tensor_pickle(const std::string& storage, std::int64_t numel, std::int64_t offset,
                          const std::vector<std::int64_t>& size, const std::vector<std::int64_t>& stride) {
  return "\x80\x02}" + str("m") + kOrderedDict + str("w") + "ctorch._utils\n_rebuild_tensor_v2\n(" + "(" +
         str("storage") + "ctorch\n" + storage + "\n" + str("0") + str("cuda:1") + num(numel) + "tQ" + num(offset) +
         ints(size) + ints(stride) + "\x89" + kOrderedDict + "tRss.";
}

std::string pth(const std::string& pickle, std::string_view storage) {
  mneu::ZipWriter w;
  w.add("hand/data.pkl", pickle);
  w.add("hand/data/0", storage);
  w.add("hand/version", "3\n");
  return w.finish();
}

const float kStorage[4] = {1, 2, 3, 4};
const std::string_view kStorageBytes(reinterpret_cast<const char*>(kStorage), sizeof kStorage);

}  // namespace

TEST_CASE("a tiny NeuS checkpoint loads every tensor with the values torch recorded") {
  const mneu::TorchCheckpoint ck = mneu::read_torch_checkpoint(kDir + "tiny_ckpt.pth");
  check_against_torch(ck, "tiny_ckpt.expected.json");
  CHECK(ck.iter_step == 1234);
  CHECK(ck.tensors.at("variance_network_fine.variance").shape.empty());
  CHECK(ck.tensors.at("variance_network_fine.variance").data.size() == 1);
  CHECK(ck.tensors.at("sdf_network_fine.lin0.weight_v").shape == std::vector<std::int64_t>{4, 3});
  CHECK(ck.tensors.at("sdf_network_fine.lin0.weight_g").shape == std::vector<std::int64_t>{4, 1});
  CHECK(ck.tensors.count("nerf.pts_linears.1.bias") == 1);
  CHECK(ck.tensors.count("optimizer.state") == 0);
}

TEST_CASE("views are honoured: transposes, slices, strides, 0-dim, float64 and empty tensors") {
  const mneu::TorchCheckpoint ck = mneu::read_torch_checkpoint(kDir + "ckpt_000042.pth");
  check_against_torch(ck, "ckpt_000042.expected.json");
  CHECK(ck.tensors.at("sdf_network_fine.transposed").shape == std::vector<std::int64_t>{6, 4});
  CHECK(ck.tensors.at("sdf_network_fine.transposed").data[1] == 0.5f);  // base[1][0] = 6 * 0.25 - 1
  CHECK(ck.tensors.at("sdf_network_fine.sliced").data[0] == 1.0f);      // base[1][2] = 8 * 0.25 - 1
}

TEST_CASE("a checkpoint whose storages are on 'cuda:0' loads on the CPU") {
  check_against_torch(mneu::read_torch_checkpoint(kDir + "cuda_ckpt.pth"), "cuda_ckpt.expected.json");
}

TEST_CASE("the top folder may have any name, or none") {
  const mneu::ZipReader src = mneu::ZipReader::open(kDir + "tiny_ckpt.pth");
  const mneu::TorchCheckpoint want = mneu::read_torch_checkpoint(kDir + "tiny_ckpt.pth");
  for (const std::string folder : {"archive/", "ckpt_300000/", "a folder with spaces/", ""}) {
    INFO(folder);
    const mneu::TorchCheckpoint ck = mneu::parse_torch_checkpoint(
        rezip(src, [&](const std::string& n) { return folder + n.substr(n.find('/') + 1); }), "renamed.pth");
    REQUIRE(ck.tensors.size() == want.tensors.size());
    for (const auto& [k, t] : want.tensors) CHECK(ck.tensors.at(k).data == t.data);
  }
}

TEST_CASE("a hand-built strided view reads the storage elements it addresses") {
  const auto ck = mneu::parse_torch_checkpoint(pth(tensor_pickle("FloatStorage", 4, 0, {2, 2}, {1, 2}), kStorageBytes), "t");
  CHECK(ck.tensors.at("m.w").data == std::vector<float>{1, 3, 2, 4});
  const auto off = mneu::parse_torch_checkpoint(pth(tensor_pickle("FloatStorage", 4, 1, {3}, {1}), kStorageBytes), "t");
  CHECK(off.tensors.at("m.w").data == std::vector<float>{2, 3, 4});
}

TEST_CASE("views reaching outside their storage, or repeating it without bound, are refused") {
  check_error_mentions([] { mneu::parse_torch_checkpoint(pth(tensor_pickle("FloatStorage", 4, 2, {3}, {1}), kStorageBytes), "t"); },
                       "runs past its storage");
  check_error_mentions([] { mneu::parse_torch_checkpoint(pth(tensor_pickle("FloatStorage", 4, 0, {2, 2}, {3, 1}), kStorageBytes), "t"); },
                       "runs past its storage");
  check_error_mentions([] { mneu::parse_torch_checkpoint(pth(tensor_pickle("FloatStorage", 4, 0, {2}, {-1}), kStorageBytes), "t"); },
                       "negative");
  check_error_mentions([] { mneu::parse_torch_checkpoint(pth(tensor_pickle("FloatStorage", 4, 0, {100000, 100000}, {0, 0}), kStorageBytes), "t"); },
                       "more elements");
}

TEST_CASE("storage problems are refused: too short, missing, non-float dtype, compressed") {
  check_error_mentions([] { mneu::parse_torch_checkpoint(pth(tensor_pickle("FloatStorage", 4, 0, {4}, {1}), kStorageBytes.substr(0, 12)), "t"); },
                       "storage too short");
  check_error_mentions([] { mneu::parse_torch_checkpoint(pth(tensor_pickle("DoubleStorage", 4, 0, {4}, {1}), kStorageBytes), "t"); },
                       "storage too short");
  const mneu::ZipReader src = mneu::ZipReader::open(kDir + "tiny_ckpt.pth");
  check_error_mentions([&] { mneu::parse_torch_checkpoint(rezip(src, [](const std::string& n) {
                                                              return n == "tiny_ckpt/data/3" ? std::string() : n;
                                                            }), "t"); },
                       "tiny_ckpt/data/3");
  check_error_mentions([] { mneu::read_torch_checkpoint(kDir + "long_tensor.pth"); }, "torch.LongStorage");
  check_error_mentions([] { mneu::read_torch_checkpoint(kDir + "deflated_ckpt.pth"); }, "compressed");
}

TEST_CASE("not a torch zip: other files, legacy format, no data.pkl, top level not a dict") {
  CHECK_THROWS_AS(mneu::read_torch_checkpoint(std::string(MNEU_TEST_DATA) + "/npy/f4_2x3.npy"), mneu::Error);
  CHECK_THROWS_AS(mneu::read_torch_checkpoint(kDir + "does_not_exist.pth"), mneu::Error);
  check_error_mentions([] { mneu::parse_torch_checkpoint("\x80\x02\x8a\x0alfc\x9c", "old.pth"); }, "legacy");
  mneu::ZipWriter w;
  w.add("ckpt/version", "3\n");
  check_error_mentions([&] { mneu::parse_torch_checkpoint(w.finish(), "t"); }, "data.pkl");
  w.add("ckpt/data.pkl", std::string("\x80\x02]q\x00.", 6));
  check_error_mentions([&] { mneu::parse_torch_checkpoint(w.finish(), "t"); }, "expected a dict");
  w.add("ckpt/data.pkl", "\x80\x02}" + str("iter_step") + str("many") + "s.");
  check_error_mentions([&] { mneu::parse_torch_checkpoint(w.finish(), "t"); }, "iter_step");
}

TEST_CASE("every truncation of a .pth file is an Error") {
  const std::string small = mneu::read_file(kDir + "ckpt_000042.pth");
  for (std::size_t cut = 0; cut < small.size(); ++cut) {
    INFO("cut at " << cut);
    CHECK_THROWS_AS(mneu::parse_torch_checkpoint(small.substr(0, cut), "cut.pth"), mneu::Error);
  }
  const std::string tiny = mneu::read_file(kDir + "tiny_ckpt.pth");
  for (std::size_t cut = 0; cut < tiny.size(); cut += 7) {
    INFO("cut at " << cut);
    CHECK_THROWS_AS(mneu::parse_torch_checkpoint(tiny.substr(0, cut), "cut.pth"), mneu::Error);
  }
}

TEST_CASE("corrupt bytes anywhere never crash: each load returns or throws mneu::Error") {
  const std::string file = mneu::read_file(kDir + "ckpt_000042.pth");
  for (std::size_t p = 0; p < file.size(); ++p) {
    std::string b = file;
    b[p] = static_cast<char>(b[p] ^ 0x5A);
    try {
      mneu::parse_torch_checkpoint(b, "flip.pth");
    } catch (const mneu::Error&) {
    }
  }
  // The same inside data.pkl, re-zipped with valid CRCs so the pickle machine sees the damage.
  const mneu::ZipReader src(file, "ckpt_000042.pth");
  const std::string pkl(src.entry_data("ckpt_000042/data.pkl"));
  int loaded = 0;
  for (std::size_t p = 0; p < pkl.size(); ++p) {
    const std::string z = rezip(src, same, [&](const std::string& n, std::string_view d) {
      std::string s(d);
      if (n == "ckpt_000042/data.pkl") s[p] = static_cast<char>(s[p] ^ 0x5A);
      return s;
    });
    try {
      mneu::parse_torch_checkpoint(z, "flip.pth");
      ++loaded;
    } catch (const mneu::Error&) {
    }
  }
  CHECK(loaded < int(pkl.size()));
}

}  // namespace test_torch_checkpoint
