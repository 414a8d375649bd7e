#include <mneu/core/pickle.hpp>

#include <algorithm>
#include <bit>
#include <unordered_map>
#include <unordered_set>

#include <mneu/core/error.hpp>

namespace mneu::pickle {

namespace {

// The only globals a pickle may name (see pickle.hpp).
constexpr const char* kAllowedGlobals[] = {
    "collections.OrderedDict", "torch._utils._rebuild_tensor_v2", "torch.FloatStorage",
    "torch.DoubleStorage",     "torch.LongStorage",               "torch.IntStorage",
};

std::string hex_byte(unsigned v) {
  const char* d = "0123456789abcdef";
  return std::string("0x") + d[(v >> 4) & 15] + d[v & 15];
}

ValuePtr make(Kind k) {
  auto v = std::make_shared<Value>();
  v->kind = k;
  return v;
}

class Machine {
 public:
  Machine(std::string_view in, const std::string& file, const std::string& where)
      : in_(in), file_(file), where_(where) {}
  ~Machine();  // breaks any reference cycle among values that did not make it into the result
  std::shared_ptr<const Value> run();

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw Error(file_, (where_.empty() ? "" : where_ + ", ") + "pickle opcode at byte " + std::to_string(op_at_),
                what);
  }
  std::string_view take(std::uint64_t n) {
    if (n > in_.size() - pos_)
      fail("truncated: needs " + std::to_string(n) + " bytes, " + std::to_string(in_.size() - pos_) + " left");
    std::string_view s = in_.substr(pos_, n);
    pos_ += n;
    return s;
  }
  std::uint64_t le(int n) {
    std::string_view s = take(std::uint64_t(n));
    std::uint64_t v = 0;
    for (int k = n - 1; k >= 0; --k) v = (v << 8) | static_cast<unsigned char>(s[std::size_t(k)]);
    return v;
  }
  std::string line() {  // GLOBAL's "module\n" and "name\n"
    const std::size_t nl = in_.find('\n', pos_);
    if (nl == std::string_view::npos) fail("truncated: GLOBAL name has no newline");
    std::string s(in_.substr(pos_, nl - pos_));
    pos_ = nl + 1;
    return s;
  }
  ValuePtr node(Kind k) {  // a container: remembered so that ~Machine can break cycles
    ValuePtr v = make(k);
    containers_.push_back(v);
    return v;
  }
  void push(ValuePtr v) { stack_.push_back(std::move(v)); }
  ValuePtr pop() {
    if (stack_.size() <= floor()) fail("stack underflow");
    ValuePtr v = std::move(stack_.back());
    stack_.pop_back();
    return v;
  }
  ValuePtr& top() {
    if (stack_.size() <= floor()) fail("stack underflow");
    return stack_.back();
  }
  std::size_t floor() const { return marks_.empty() ? 0 : marks_.back(); }
  std::vector<ValuePtr> pop_mark() {  // the values above the last MARK, which is dropped
    if (marks_.empty()) fail("no MARK on the stack");
    const std::size_t m = marks_.back();
    marks_.pop_back();
    std::vector<ValuePtr> v(std::make_move_iterator(stack_.begin() + std::ptrdiff_t(m)),
                            std::make_move_iterator(stack_.end()));
    stack_.resize(m);
    return v;
  }
  ValuePtr tuple(std::vector<ValuePtr> items) {
    ValuePtr t = node(Kind::Tuple);
    t->items = std::move(items);
    return t;
  }
  ValuePtr scalar(Kind k) { return make(k); }
  void set_item(Value& dict, ValuePtr key, ValuePtr value);
  void reduce();
  void check_result(const Value* root);
  bool stack_op(unsigned char op);
  bool scalar_op(unsigned char op);
  bool container_op(unsigned char op);
  bool object_op(unsigned char op);
  void push_int(unsigned char op);
  void push_global(unsigned char op);

  std::string_view in_;
  const std::string& file_;
  const std::string& where_;
  std::size_t pos_ = 0, op_at_ = 0;
  std::vector<ValuePtr> stack_;
  std::vector<std::size_t> marks_;
  std::unordered_map<std::uint64_t, ValuePtr> memo_;
  std::vector<ValuePtr> containers_;
  std::unordered_set<const Value*> reachable_;
  std::unordered_map<const Value*, std::unordered_map<std::string, std::size_t>> key_index_;
};

Machine::~Machine() {
  for (const ValuePtr& v : containers_)
    if (!reachable_.count(v.get())) v->items.clear(), v->entries.clear(), v->state.reset();
}

// Python dicts replace the value of an existing key in place; keys are hashable scalars here.
void Machine::set_item(Value& dict, ValuePtr key, ValuePtr value) {
  if (!dict.is(Kind::Dict)) fail("SETITEM on " + dict.describe() + ", not a dict");
  std::string k;  // a kind tag, then the payload
  switch (key->kind) {
    case Kind::None: k = 'n'; break;
    case Kind::Bool: k = key->b ? "i1" : "i0"; break;  // True == 1 as a key, as in Python
    case Kind::Int: k = 'i', k += std::to_string(key->i); break;
    case Kind::Float: k = 'f', k += std::to_string(std::bit_cast<std::uint64_t>(key->f)); break;
    case Kind::String: case Kind::Bytes:
      if (key->s.size() > kMaxKeyBytes) fail("dict key longer than " + std::to_string(kMaxKeyBytes) + " bytes");
      k = key->is(Kind::String) ? 's' : 'b', k += key->s;
      break;
    default: fail("unsupported dict key: " + key->describe());
  }
  auto [it, fresh] = key_index_[&dict].try_emplace(std::move(k), dict.entries.size());
  if (fresh) dict.entries.emplace_back(std::move(key), std::move(value));
  else dict.entries[it->second].second = std::move(value);
}

void Machine::reduce() {
  ValuePtr args = pop(), fn = pop();
  if (!fn->is(Kind::Global)) fail("REDUCE calls " + fn->describe() + ", not an allowed global");
  if (!args->is(Kind::Tuple)) fail("REDUCE arguments are " + args->describe() + ", not a tuple");
  if (fn->s == "collections.OrderedDict") {
    if (!args->items.empty()) fail("OrderedDict with arguments is not supported");
    push(node(Kind::Dict));
    return;
  }
  ValuePtr obj = node(Kind::Object);
  obj->s = fn->s;
  obj->items = args->items;
  push(std::move(obj));
}

// Iterative depth-first walk: the result must be acyclic and at most kMaxDepth deep.
void Machine::check_result(const Value* root) {
  std::unordered_map<const Value*, int> height;  // -1 while on the current path
  struct Frame { const Value* v; std::size_t next; };
  std::vector<Frame> path{{root, 0}};
  height[root] = -1;
  auto child = [](const Value* v, std::size_t k) -> const Value* {
    if (k < v->items.size()) return v->items[k].get();
    k -= v->items.size();
    if (k < 2 * v->entries.size()) return (k % 2 ? v->entries[k / 2].second : v->entries[k / 2].first).get();
    return k == 2 * v->entries.size() ? v->state.get() : nullptr;
  };
  auto count = [](const Value* v) { return v->items.size() + 2 * v->entries.size() + 1; };
  while (!path.empty()) {
    Frame& f = path.back();
    if (f.next == count(f.v)) {
      int h = 0;
      for (std::size_t k = 0; k < count(f.v); ++k)
        if (const Value* c = child(f.v, k)) h = std::max(h, height[c] + 1);
      if (h > kMaxDepth) fail("values nest deeper than " + std::to_string(kMaxDepth) + " levels");
      height[f.v] = h;
      reachable_.insert(f.v);
      path.pop_back();
      continue;
    }
    const Value* c = child(f.v, f.next++);
    if (!c) continue;
    auto [it, fresh] = height.try_emplace(c, -1);
    if (fresh) path.push_back({c, 0});
    else if (it->second < 0) fail("the pickle builds a reference cycle");
  }
}

// Opcode families: each returns false for an opcode that is not its own.

// PROTO, FRAME, MARK, POP, POP_MARK, DUP and the memo.
bool Machine::stack_op(unsigned char op) {
  switch (op) {
    case 0x80: {  // PROTO
      const unsigned p = static_cast<unsigned>(le(1));
      if (p < 2 || p > 5) fail("unsupported pickle protocol " + std::to_string(p));
      return true;
    }
    case 0x95: {  // FRAME: a length prefix for protocol 4 streams; the content reads on as usual
      const std::uint64_t n = le(8);
      if (n > in_.size() - pos_) fail("truncated: FRAME of " + std::to_string(n) + " bytes");
      return true;
    }
    case '(': marks_.push_back(stack_.size()); return true;  // MARK
    case '0': pop(); return true;                            // POP
    case '1': pop_mark(); return true;                       // POP_MARK
    case '2': push(top()); return true;                      // DUP
    case 'q': case 'r': case 0x94: {  // BINPUT, LONG_BINPUT, MEMOIZE
      const std::uint64_t idx = op == 'q' ? le(1) : op == 'r' ? le(4) : memo_.size();
      memo_[idx] = top();
      return true;
    }
    case 'h': case 'j': {  // BINGET, LONG_BINGET
      const std::uint64_t idx = le(op == 'h' ? 1 : 4);
      auto it = memo_.find(idx);
      if (it == memo_.end()) fail("memo index " + std::to_string(idx) + " was never stored");
      push(it->second);
      return true;
    }
    default: return false;
  }
}

// None, booleans, integers, floats, strings and bytes.
bool Machine::scalar_op(unsigned char op) {
  switch (op) {
    case 'N': push(scalar(Kind::None)); return true;
    case 0x88: case 0x89: {  // NEWTRUE, NEWFALSE
      ValuePtr v = scalar(Kind::Bool);
      v->b = op == 0x88;
      push(std::move(v));
      return true;
    }
    case 'J': case 'K': case 'M': case 0x8a: push_int(op); return true;  // BININT, BININT1, BININT2, LONG1
    case 'G': {  // BINFLOAT: big-endian IEEE double
      std::string_view s = take(8);
      std::uint64_t u = 0;
      for (char c : s) u = (u << 8) | static_cast<unsigned char>(c);
      ValuePtr v = scalar(Kind::Float);
      v->f = std::bit_cast<double>(u);
      push(std::move(v));
      return true;
    }
    // BINUNICODE, SHORT_BINUNICODE, BINUNICODE8, BINBYTES, SHORT_BINBYTES, BINBYTES8, BINSTRING,
    // SHORT_BINSTRING: a length, then the bytes (checked against the input before copying).
    case 'X': case 0x8c: case 0x8d: case 'B': case 'C': case 0x8e: case 'T': case 'U': {
      const bool text = op == 'X' || op == 0x8c || op == 0x8d || op == 'T' || op == 'U';
      const int w = (op == 0x8c || op == 'C' || op == 'U') ? 1 : (op == 0x8d || op == 0x8e) ? 8 : 4;
      std::uint64_t n = le(w);
      if (op == 'T' && (n >> 31)) fail("BINSTRING with a negative length");
      ValuePtr v = scalar(text ? Kind::String : Kind::Bytes);
      v->s = std::string(take(n));
      push(std::move(v));
      return true;
    }
    default: return false;
  }
}

void Machine::push_int(unsigned char op) {
  ValuePtr v = scalar(Kind::Int);
  if (op == 'J') v->i = static_cast<std::int32_t>(le(4));
  else if (op == 'K') v->i = static_cast<std::int64_t>(le(1));
  else if (op == 'M') v->i = static_cast<std::int64_t>(le(2));
  else {
    const unsigned n = static_cast<unsigned>(le(1));
    if (n > 8) fail("LONG1 integer of " + std::to_string(n) + " bytes does not fit int64");
    std::uint64_t u = n ? le(int(n)) : 0;
    if (n > 0 && n < 8 && (u >> (8 * n - 1)) & 1) u |= ~std::uint64_t(0) << (8 * n);  // sign-extend
    v->i = static_cast<std::int64_t>(u);
  }
  push(std::move(v));
}

// Tuples, lists and dicts: made empty or from the stack, appended to, set.
bool Machine::container_op(unsigned char op) {
  switch (op) {
    case '}': push(node(Kind::Dict)); return true;   // EMPTY_DICT
    case ']': push(node(Kind::List)); return true;   // EMPTY_LIST
    case ')': push(tuple({})); return true;          // EMPTY_TUPLE
    case 't': push(tuple(pop_mark())); return true;  // TUPLE
    case 0x85: case 0x86: case 0x87: {               // TUPLE1, TUPLE2, TUPLE3
      std::vector<ValuePtr> items(op - 0x84);
      for (std::size_t k = items.size(); k-- > 0;) items[k] = pop();
      push(tuple(std::move(items)));
      return true;
    }
    case 'l': {  // LIST
      ValuePtr l = node(Kind::List);
      l->items = pop_mark();
      push(std::move(l));
      return true;
    }
    case 'd': {  // DICT
      std::vector<ValuePtr> kv = pop_mark();
      if (kv.size() % 2) fail("DICT with an odd number of values");
      ValuePtr d = node(Kind::Dict);
      for (std::size_t k = 0; k < kv.size(); k += 2) set_item(*d, kv[k], kv[k + 1]);
      push(std::move(d));
      return true;
    }
    case 'a': case 'e': {  // APPEND, APPENDS
      std::vector<ValuePtr> vs;
      if (op == 'a') vs.push_back(pop());
      else vs = pop_mark();
      Value& l = *top();
      if (!l.is(Kind::List)) fail(std::string(op == 'a' ? "APPEND" : "APPENDS") + " to " + l.describe() + ", not a list");
      for (ValuePtr& v : vs) l.items.push_back(std::move(v));
      return true;
    }
    case 's': {  // SETITEM
      ValuePtr v = pop(), k = pop();
      set_item(*top(), std::move(k), std::move(v));
      return true;
    }
    case 'u': {  // SETITEMS
      std::vector<ValuePtr> kv = pop_mark();
      if (kv.size() % 2) fail("SETITEMS with an odd number of values");
      Value& d = *top();
      for (std::size_t k = 0; k < kv.size(); k += 2) set_item(d, kv[k], kv[k + 1]);
      return true;
    }
    default: return false;
  }
}

// Globals, REDUCE, BUILD and persistent ids: the objects torch's pickles are made of.
bool Machine::object_op(unsigned char op) {
  switch (op) {
    case 'c': case 0x93: push_global(op); return true;  // GLOBAL, STACK_GLOBAL
    case 'R': reduce(); return true;
    case 'b': {  // BUILD
      ValuePtr st = pop();
      Value& obj = *top();
      if (!obj.is(Kind::Dict) && !obj.is(Kind::Object)) fail("BUILD on " + obj.describe());
      if (obj.state) fail("BUILD twice on one object");
      obj.state = std::move(st);
      return true;
    }
    case 'Q': {  // BINPERSID
      ValuePtr p = node(Kind::PersistentId);
      p->items.push_back(pop());
      push(std::move(p));
      return true;
    }
    default: return false;
  }
}

// GLOBAL "module\nname\n", STACK_GLOBAL (module and name on the stack): only the allowed names.
void Machine::push_global(unsigned char op) {
  std::string name;
  if (op == 'c') {
    name = line();
    name += "." + line();
  } else {
    ValuePtr n = pop(), m = pop();
    if (!m->is(Kind::String) || !n->is(Kind::String)) fail("STACK_GLOBAL needs two strings");
    name = m->s + "." + n->s;
  }
  bool allowed = false;
  for (const char* g : kAllowedGlobals) allowed |= name == g;
  if (!allowed) fail("global '" + name + "' is not allowed (only torch tensor and storage types)");
  ValuePtr g = scalar(Kind::Global);
  g->s = std::move(name);
  push(std::move(g));
}

std::shared_ptr<const Value> Machine::run() {
  while (true) {
    op_at_ = pos_;
    if (pos_ >= in_.size()) fail("truncated: no STOP opcode");
    const unsigned char op = static_cast<unsigned char>(in_[pos_++]);
    if (op == '.') {  // STOP
      if (stack_.size() != 1 || !marks_.empty())
        fail("STOP with " + std::to_string(stack_.size()) + " values and " + std::to_string(marks_.size()) +
             " marks on the stack (expected one value)");
      ValuePtr root = stack_.back();
      check_result(root.get());
      return root;
    }
    if (stack_op(op) || scalar_op(op) || container_op(op) || object_op(op)) continue;
    const bool printable = op >= 0x20 && op < 0x7f;
    fail("unsupported pickle opcode " + hex_byte(op) +
         (printable ? std::string(" ('") + char(op) + "')" : std::string()));
  }
}

}  // namespace

const Value* Value::get(std::string_view key) const {
  for (const auto& [k, v] : entries)
    if (k->is(Kind::String) && k->s == key) return v.get();
  return nullptr;
}

std::string Value::describe() const {
  auto clip = [](const std::string& s) { return s.size() > 40 ? s.substr(0, 40) + "..." : s; };
  switch (kind) {
    case Kind::None: return "None";
    case Kind::Bool: return b ? "True" : "False";
    case Kind::Int: return "int " + std::to_string(i);
    case Kind::Float: return "float " + std::to_string(f);
    case Kind::String: return "str '" + clip(s) + "'";
    case Kind::Bytes: return "bytes of " + std::to_string(s.size());
    case Kind::List: return "list of " + std::to_string(items.size());
    case Kind::Tuple: return "tuple of " + std::to_string(items.size());
    case Kind::Dict: return "dict of " + std::to_string(entries.size());
    case Kind::Global: return "global " + s;
    case Kind::Object: return "object " + s + "(...)";
    case Kind::PersistentId: return "persistent id";
  }
  return "?";
}

std::shared_ptr<const Value> unpickle(std::string_view bytes, const std::string& file, const std::string& where) {
  Machine m(bytes, file, where);
  return m.run();
}

}  // namespace mneu::pickle
