#pragma once
// core/pickle.hpp: a restricted pickle reader, enough for torch.save's data.pkl and nothing more.
//
// It runs the opcodes of protocols 2 to 4 that build plain data (None, bools, ints, floats, strings,
// bytes, lists, tuples, dicts) plus GLOBAL/REDUCE/BUILD/BINPERSID for a fixed list of globals:
//   collections.OrderedDict (REDUCE with no arguments makes an empty dict),
//   torch._utils._rebuild_tensor_v2 (REDUCE makes an Object holding its arguments),
//   torch.FloatStorage, torch.DoubleStorage, torch.LongStorage, torch.IntStorage (storage types named
//   inside persistent ids).
// Nothing is ever imported or executed: a global outside the list (os.system, builtins.eval...) is an
// Error naming it and its byte. Every size is checked against the input before allocating, dict keys
// are bounded, and the result is checked to be acyclic and at most kMaxDepth deep, so callers may
// walk it recursively.
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace mneu::pickle {

enum class Kind { None, Bool, Int, Float, String, Bytes, List, Tuple, Dict, Global, Object, PersistentId };

struct Value;
using ValuePtr = std::shared_ptr<Value>;  // shared: the memo lets one value appear in many places

struct Value {
  Kind kind = Kind::None;
  bool b = false;                             // Bool
  std::int64_t i = 0;                         // Int
  double f = 0;                               // Float
  std::string s;                              // String, Bytes; Global and Object: "module.name"
  std::vector<ValuePtr> items;                // List, Tuple; Object: call arguments; PersistentId: {pid}
  std::vector<std::pair<ValuePtr, ValuePtr>> entries;  // Dict, in insertion order
  ValuePtr state;                             // what BUILD set (an OrderedDict's _metadata), or null

  bool is(Kind k) const { return kind == k; }
  // Dict lookup by string key; nullptr if absent or not a dict.
  const Value* get(std::string_view key) const;
  // "int 3", "str 'lin0.bias'", "dict of 4", "global torch.FloatStorage": for error messages.
  std::string describe() const;
};

constexpr int kMaxDepth = 100;              // nesting of containers in a result
constexpr std::size_t kMaxKeyBytes = 1024;  // longest string or bytes dict key

// Runs the pickle in `bytes`. `file` and `where` (e.g. "entry 'ckpt/data.pkl'") locate errors, which
// name the byte offset of the opcode at fault. Returns the value STOP leaves.
std::shared_ptr<const Value> unpickle(std::string_view bytes, const std::string& file,
                                      const std::string& where = "");

}  // namespace mneu::pickle
