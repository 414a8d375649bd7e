// The zip reader and writer, and the restricted pickle machine: real files from torch.save and numpy,
// hand-built hostile inputs.
#include <doctest/doctest.h>

#include <functional>
#include <zlib.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/pickle.hpp>
#include <mneu/core/zip.hpp>

namespace test_zip_pickle {  // each test file in its own namespace: the suites are unity builds

namespace {

using namespace std::string_literals;
using mneu::pickle::Kind;
const std::string kData = MNEU_TEST_DATA;

std::uint32_t u32(const std::string& s, std::size_t p) {
  std::uint32_t v = 0;
  for (int k = 3; k >= 0; --k) v = (v << 8) | static_cast<unsigned char>(s[p + std::size_t(k)]);
  return v;
}
void set_u32(std::string& s, std::size_t p, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) s[p + std::size_t(k)] = static_cast<char>((v >> (8 * k)) & 0xFF);
}

// An archive of two stored entries "a" and "b", and where its records are.
struct TwoEntries {
  std::string zip;
  std::size_t local_b = 0, central_a = 0, central_b = 0;
  TwoEntries() {
    mneu::ZipWriter w;
    w.add("a", "first entry");
    w.add("b", "second!");
    zip = w.finish();
    local_b = 30 + 1 + 11;
    central_a = u32(zip, zip.size() - 22 + 16);
    central_b = central_a + 46 + 1;
  }
};

void check_error_mentions(const std::function<void()>& f, const std::string& needle) {
  try {
    f();
    FAIL("no error; expected one mentioning '" << needle << "'");
  } catch (const mneu::Error& e) {
    INFO(e.what());
    CHECK(std::string(e.what()).find(needle) != std::string::npos);
  }
}

std::shared_ptr<const mneu::pickle::Value> unpickle(const std::string& b) { return mneu::pickle::unpickle(b, "test"); }

std::string tiny_ckpt_pickle() {
  const mneu::ZipReader z = mneu::ZipReader::open(kData + "/torch/tiny_ckpt.pth");
  return std::string(z.entry_data("tiny_ckpt/data.pkl"));
}

}  // namespace

TEST_CASE("zip writer output reads back with names, sizes and zlib CRCs") {
  TwoEntries t;
  const mneu::ZipReader r(t.zip, "two.zip");
  REQUIRE(r.entries().size() == 2);
  CHECK(r.entries()[0].name == "a");
  CHECK(r.entries()[1].size == 7);
  CHECK(r.entries()[1].header_offset == t.local_b);
  CHECK(r.entry_data("a") == "first entry");
  CHECK(r.read_entry("b", false) == "second!");
  CHECK(r.entries()[0].crc32 == crc32(0, reinterpret_cast<const Bytef*>("first entry"), 11));
  CHECK(r.find("c") == nullptr);
  CHECK_THROWS_AS(r.entry_data("c"), mneu::Error);
  const mneu::ZipReader empty(mneu::ZipWriter().finish(), "empty.zip");
  CHECK(empty.entries().empty());
}

TEST_CASE("torch.save archives read: data descriptors, zip64 end records, padded local headers") {
  const mneu::ZipReader r = mneu::ZipReader::open(kData + "/torch/tiny_ckpt.pth");
  CHECK(r.entries().size() > 60);
  CHECK(r.entry_data("tiny_ckpt/version") == "3\n");
  for (const mneu::ZipEntry& e : r.entries()) CHECK(e.data_offset % 64 == 0);  // torch aligns data
}

TEST_CASE("zip64 extra fields in the central directory give sizes and offsets") {
  const mneu::ZipReader r = mneu::ZipReader::open(kData + "/npy/zip64.npz");
  REQUIRE(r.entries().size() == 2);
  CHECK(r.entries()[1].name == "b.npy");
  CHECK(r.entries()[1].header_offset > 0);
  CHECK(r.entry_data("b.npy").substr(0, 6) == "\x93NUMPY");
}

TEST_CASE("deflated entries read only when allowed") {
  const mneu::ZipReader r = mneu::ZipReader::open(kData + "/npy/cameras_compressed.npz");
  const std::string name = r.entries().at(0).name;
  CHECK(r.entries()[0].method == 8);
  check_error_mentions([&] { (void)r.entry_data(name); }, "compressed");
  check_error_mentions([&] { (void)r.read_entry(name, false); }, "compressed");
  CHECK(r.read_entry(name, true).substr(0, 6) == "\x93NUMPY");
}

TEST_CASE("zip: not a zip, and every truncation, are refused") {
  CHECK_THROWS_AS(mneu::ZipReader("hello, world: certainly not a zip archive", "x"), mneu::Error);
  CHECK_THROWS_AS(mneu::ZipReader("", "x"), mneu::Error);
  TwoEntries t;
  for (std::size_t cut = 0; cut < t.zip.size(); ++cut) {
    INFO("cut at " << cut);
    CHECK_THROWS_AS(mneu::ZipReader(t.zip.substr(0, cut), "x"), mneu::Error);
  }
}

TEST_CASE("zip: overlapping entries are refused") {
  TwoEntries t;
  std::string z = t.zip;
  set_u32(z, t.central_b + 42, 0);  // b's local header offset -> a's
  check_error_mentions([&] { mneu::ZipReader(z, "x"); }, "overlaps");
  z = t.zip;
  set_u32(z, t.central_a + 20, 20), set_u32(z, t.central_a + 24, 20);  // a's data runs into b
  CHECK_THROWS_AS(mneu::ZipReader(z, "x"), mneu::Error);
}

TEST_CASE("zip: sizes past the buffer, local/central disagreement, encryption, bad CRC are refused") {
  TwoEntries t;
  std::string z = t.zip;
  set_u32(z, t.central_b + 20, 0x7FFFFFFF), set_u32(z, t.central_b + 24, 0x7FFFFFFF);
  CHECK_THROWS_AS(mneu::ZipReader(z, "x"), mneu::Error);
  z = t.zip;
  set_u32(z, t.central_b + 42, 0x7FFFFFF0);  // local header offset beyond the file
  CHECK_THROWS_AS(mneu::ZipReader(z, "x"), mneu::Error);
  z = t.zip;
  set_u32(z, t.local_b + 22, 6);  // local uncompressed size 6, central 7
  check_error_mentions([&] { mneu::ZipReader(z, "x"); }, "differ");
  z = t.zip;
  z[t.central_a + 8] |= 1, z[8 - 2] |= 1;  // encrypted flag, central and local
  check_error_mentions([&] { mneu::ZipReader(z, "x"); }, "encrypted");
  z = t.zip;
  z[30 + 1] ^= 0x20;  // a data byte of "a"
  check_error_mentions([&] { mneu::ZipReader(z, "x"); }, "CRC");
  mneu::ZipWriter w;
  w.add("same", "1");
  w.add("same", "2");
  check_error_mentions([&] { mneu::ZipReader(w.finish(), "x"); }, "duplicate");
}

TEST_CASE("torch's data.pkl unpickles to the checkpoint dict with its Adam state") {
  const auto root = unpickle(tiny_ckpt_pickle());
  REQUIRE(root->is(Kind::Dict));
  std::vector<std::string> keys;
  for (const auto& [k, v] : root->entries) keys.push_back(k->s);
  CHECK(keys == std::vector<std::string>{"nerf", "sdf_network_fine", "variance_network_fine", "color_network_fine",
                                         "optimizer", "iter_step"});
  CHECK(root->get("iter_step")->i == 1234);
  const auto* sdf = root->get("sdf_network_fine");
  REQUIRE(sdf->get("lin0.weight_v"));
  CHECK(sdf->get("lin0.weight_v")->s == "torch._utils._rebuild_tensor_v2");
  REQUIRE(sdf->state);  // OrderedDict's _metadata, set by BUILD
  CHECK(sdf->state->get("_metadata") != nullptr);
  const auto* opt = root->get("optimizer");
  const auto* state = opt->get("state");
  REQUIRE(state->entries.size() > 0);
  CHECK(state->entries[0].first->is(Kind::Int));  // Adam state keyed by parameter index
  CHECK(state->entries[0].second->get("exp_avg")->is(Kind::Object));
  const auto& group = *opt->get("param_groups")->items.at(0);
  CHECK(group.get("lr")->f == 5e-4);
  CHECK(group.get("betas")->is(Kind::Tuple));
  CHECK(group.get("betas")->items.at(1)->f == 0.999);
  CHECK(group.get("amsgrad")->is(Kind::Bool));
  CHECK(group.get("foreach")->is(Kind::None));
  CHECK(group.get("params")->items.size() == state->entries.size());
}

TEST_CASE("hand-built pickle: scalars, strings, containers, memo and dict key replacement") {
  std::string p = "\x80\x04\x95\x00\x00\x00\x00\x00\x00\x00\x00"s;  // PROTO 4, FRAME (length ignored)
  p += "}q\x00("s;                                                // EMPTY_DICT, BINPUT 0, MARK
  p += "\x8c\x01i" "J\xfe\xff\xff\xff"s;                          // 'i': BININT -2
  p += "\x8c\x01l" "\x8a\x05\x00\x00\x00\x00\x80"s;               // 'l': LONG1 -2^39
  p += "X\x01\x00\x00\x00g" "G\x3f\xf8\x00\x00\x00\x00\x00\x00"s;  // 'g': BINFLOAT 1.5
  p += "\x8c\x01t" "K\x01M\x00\x01\x88\x87"s;                      // 't': (1, 256, True)
  p += "\x8c\x01i" "N"s;                                          // 'i' again: None replaces -2
  p += "C\x02xy" "]q\x01K\x07" "a"s;                               // b'xy': [7], memoized as 1
  p += "u"s;                                                       // SETITEMS
  p += "h\x00\x8c\x01m" "h\x01s"s;                                 // d['m'] = the memoized list
  p += "0."s;                                                      // POP the extra reference, STOP
  const auto v = unpickle(p);
  REQUIRE(v->is(Kind::Dict));
  REQUIRE(v->entries.size() == 6);
  CHECK(v->entries[0].first->s == "i");
  CHECK(v->get("i")->is(Kind::None));
  CHECK(v->get("l")->i == -(std::int64_t(1) << 39));
  CHECK(v->get("g")->f == 1.5);
  REQUIRE(v->get("t")->items.size() == 3);
  CHECK(v->get("t")->items[1]->i == 256);
  CHECK(v->get("t")->items[2]->b);
  CHECK(v->entries[4].first->is(Kind::Bytes));
  CHECK(v->get("m")->items.at(0)->i == 7);
  CHECK(v->get("m") == v->entries[4].second.get());  // the memo shares one list
}

TEST_CASE("an unknown opcode is an Error naming its value and byte") {
  check_error_mentions([] { unpickle("\x80\x02\x81."s); }, "0x81");
  check_error_mentions([] { unpickle("\x80\x02\x81."s); }, "byte 2");
}

TEST_CASE("a disallowed global is refused before anything runs, by name and byte") {
  // pickle.dumps of os.system('ls'): GLOBAL 'os system', SHORT_BINUNICODE 'ls', TUPLE1, REDUCE.
  const std::string p = "\x80\x02" "cos\nsystem\nq\x00X\x02\x00\x00\x00lsq\x01\x85q\x02Rq\x03."s;
  check_error_mentions([&] { unpickle(p); }, "os.system");
  check_error_mentions([&] { unpickle(p); }, "byte 2");
  // Protocol 4's STACK_GLOBAL spelling of builtins.eval.
  const std::string q = "\x80\x04\x8c\x08" "builtins" "\x8c\x04" "eval" "\x93."s;
  check_error_mentions([&] { unpickle(q); }, "builtins.eval");
  // Even an allowed global cannot be called with arguments it does not take.
  check_error_mentions([] { unpickle("\x80\x02" "ccollections\nOrderedDict\nK\x01\x85R."s); }, "OrderedDict");
}

TEST_CASE("every truncation of a real data.pkl is an Error") {
  const std::string p = tiny_ckpt_pickle();
  CHECK(unpickle(p)->is(Kind::Dict));
  for (std::size_t cut = 0; cut < p.size(); ++cut) {
    INFO("cut at " << cut);
    CHECK_THROWS_AS(unpickle(p.substr(0, cut)), mneu::Error);
  }
}

TEST_CASE("hostile pickles: cycles, deep nesting, huge lengths, bad memo and stack are Errors") {
  check_error_mentions([] { unpickle("]q\x00h\x00" "a."s); }, "cycle");  // a list appended to itself
  std::string deep = "\x80\x02";
  for (int k = 0; k < 2 * mneu::pickle::kMaxDepth; ++k) deep += "]";
  for (int k = 1; k < 2 * mneu::pickle::kMaxDepth; ++k) deep += "a";
  deep += ".";
  check_error_mentions([&] { unpickle(deep); }, "deeper");
  check_error_mentions([] { unpickle("X\xff\xff\xff\xff" "abc."s); }, "truncated");
  check_error_mentions([] { unpickle("\x8d\xff\xff\xff\xff\xff\xff\xff\x7f" "."s); }, "truncated");
  check_error_mentions([] { unpickle("h\x05."); }, "memo");
  check_error_mentions([] { unpickle("NN."); }, "STOP");
  check_error_mentions([] { unpickle("a."); }, "underflow");
  check_error_mentions([] { unpickle("(N."); }, "STOP");
  check_error_mentions([] { unpickle("NNa."); }, "not a list");
  check_error_mentions([] { unpickle("}))s."); }, "key");  // a tuple as a dict key
  check_error_mentions([] { unpickle("\x80\x09N."); }, "protocol");
  CHECK_THROWS_AS(unpickle(""), mneu::Error);
}

}  // namespace test_zip_pickle
