#include "pickle_vm.h"

#include <cstdio>
#include <cstring>
#include <unordered_map>
#include <utility>

#include "checkpoint_error.h"

namespace vedet::checkpoint {
namespace {

// Far beyond any real data.pkl (a large model's is a few hundred thousand objects), and it
// bounds the memory a hostile pickle can make us spend at roughly 100 bytes per object.
constexpr size_t kMaxObjects = size_t{1} << 24;

// Every opcode of pickle protocols 0 to 5, so that refusals can name what they refuse.
const char* opcode_name(uint8_t op) {
  switch (op) {
    case '(': return "MARK";
    case '.': return "STOP";
    case '0': return "POP";
    case '1': return "POP_MARK";
    case '2': return "DUP";
    case 'F': return "FLOAT";
    case 'I': return "INT";
    case 'J': return "BININT";
    case 'K': return "BININT1";
    case 'L': return "LONG";
    case 'M': return "BININT2";
    case 'N': return "NONE";
    case 'P': return "PERSID";
    case 'Q': return "BINPERSID";
    case 'R': return "REDUCE";
    case 'S': return "STRING";
    case 'T': return "BINSTRING";
    case 'U': return "SHORT_BINSTRING";
    case 'V': return "UNICODE";
    case 'X': return "BINUNICODE";
    case 'a': return "APPEND";
    case 'b': return "BUILD";
    case 'c': return "GLOBAL";
    case 'd': return "DICT";
    case '}': return "EMPTY_DICT";
    case 'e': return "APPENDS";
    case 'g': return "GET";
    case 'h': return "BINGET";
    case 'i': return "INST";
    case 'j': return "LONG_BINGET";
    case 'l': return "LIST";
    case ']': return "EMPTY_LIST";
    case 'o': return "OBJ";
    case 'p': return "PUT";
    case 'q': return "BINPUT";
    case 'r': return "LONG_BINPUT";
    case 's': return "SETITEM";
    case 't': return "TUPLE";
    case ')': return "EMPTY_TUPLE";
    case 'u': return "SETITEMS";
    case 'G': return "BINFLOAT";
    case 0x80: return "PROTO";
    case 0x81: return "NEWOBJ";
    case 0x82: return "EXT1";
    case 0x83: return "EXT2";
    case 0x84: return "EXT4";
    case 0x85: return "TUPLE1";
    case 0x86: return "TUPLE2";
    case 0x87: return "TUPLE3";
    case 0x88: return "NEWTRUE";
    case 0x89: return "NEWFALSE";
    case 0x8a: return "LONG1";
    case 0x8b: return "LONG4";
    case 'B': return "BINBYTES";
    case 'C': return "SHORT_BINBYTES";
    case 0x8c: return "SHORT_BINUNICODE";
    case 0x8d: return "BINUNICODE8";
    case 0x8e: return "BINBYTES8";
    case 0x8f: return "EMPTY_SET";
    case 0x90: return "ADDITEMS";
    case 0x91: return "FROZENSET";
    case 0x92: return "NEWOBJ_EX";
    case 0x93: return "STACK_GLOBAL";
    case 0x94: return "MEMOIZE";
    case 0x95: return "FRAME";
    case 0x96: return "BYTEARRAY8";
    case 0x97: return "NEXT_BUFFER";
    case 0x98: return "READONLY_BUFFER";
    default: return nullptr;
  }
}

std::string hex_byte(uint8_t b) {
  char text[8];
  std::snprintf(text, sizeof text, "0x%02x", b);
  return text;
}

// A little-endian two's-complement integer of n bytes (LONG1/LONG4), when it fits int64.
std::optional<int64_t> decode_long(const uint8_t* p, size_t n) {
  if (n == 0) return 0;
  const bool negative = (p[n - 1] & 0x80) != 0;
  // Bytes beyond the eighth may only repeat the sign, and the eighth must carry it.
  for (size_t i = 8; i < n; ++i) {
    if (p[i] != (negative ? 0xff : 0x00)) return std::nullopt;
  }
  if (n > 8 && ((p[7] & 0x80) != 0) != negative) return std::nullopt;
  const size_t used = n < 8 ? n : 8;
  uint64_t bits = 0;
  for (size_t i = 0; i < used; ++i) bits |= uint64_t{p[i]} << (8 * i);
  if (negative && used < 8) bits |= ~uint64_t{0} << (8 * used);
  int64_t value;
  std::memcpy(&value, &bits, sizeof value);
  return value;
}

class Machine {
 public:
  Machine(const uint8_t* data, size_t size, const std::string& name, PickleHooks& hooks,
          PyObjects& objects)
      : data_(data), size_(size), name_(name), hooks_(hooks), objects_(objects) {}

  Ref run();

 private:
  [[noreturn]] void fail(const std::string& problem) const {
    const char* op = opcode_name(op_);
    throw FormatError(problem + " (" + (op ? op : hex_byte(op_)) + " at byte " +
                      std::to_string(op_pos_) + " of " + name_ + ")");
  }

  // ---- reading the opcode arguments ----
  const uint8_t* take(uint64_t n) {
    if (n > size_ - pos_) {
      fail("pickle data is truncated: " + std::to_string(n) + " bytes needed, " +
           std::to_string(size_ - pos_) + " left");
    }
    const uint8_t* p = data_ + pos_;
    pos_ += static_cast<size_t>(n);
    return p;
  }
  uint64_t read_le(size_t n) {
    const uint8_t* p = take(n);
    uint64_t value = 0;
    for (size_t i = 0; i < n; ++i) value |= uint64_t{p[i]} << (8 * i);
    return value;
  }
  std::string read_text(uint64_t n) {
    const uint8_t* p = take(n);
    return std::string(reinterpret_cast<const char*>(p), static_cast<size_t>(n));
  }
  std::string read_line() {
    const void* end = std::memchr(data_ + pos_, '\n', size_ - pos_);
    if (end == nullptr) fail("GLOBAL name is not terminated by a newline");
    const size_t n = static_cast<size_t>(static_cast<const uint8_t*>(end) - (data_ + pos_));
    std::string line = read_text(n);
    ++pos_;  // the newline
    return line;
  }

  // ---- the stack; items below the newest MARK are out of reach, as in CPython ----
  size_t fence() const { return marks_.empty() ? 0 : marks_.back(); }
  Ref pop() {
    if (stack_.size() <= fence()) fail("pickle stack underflow");
    const Ref ref = stack_.back();
    stack_.pop_back();
    return ref;
  }
  Ref top() const {
    if (stack_.size() <= fence()) fail("pickle stack underflow");
    return stack_.back();
  }
  std::vector<Ref> pop_to_mark() {
    if (marks_.empty()) fail("no MARK on the pickle stack");
    const size_t mark = marks_.back();
    marks_.pop_back();
    std::vector<Ref> items(stack_.begin() + static_cast<std::ptrdiff_t>(mark), stack_.end());
    stack_.resize(mark);
    return items;
  }

  // ---- making objects ----
  Ref add(PyObject object) {
    try {
      return objects_.add(std::move(object));
    } catch (const FormatError& e) {
      fail(e.what());
    }
  }
  Ref make(Kind kind) {
    PyObject object;
    object.kind = kind;
    return add(std::move(object));
  }
  Ref make_int(int64_t value) {
    PyObject object;
    object.kind = Kind::Int;
    object.int_value = value;
    return add(std::move(object));
  }
  Ref make_text(Kind kind, std::string text) {
    PyObject object;
    object.kind = kind;
    object.text = std::move(text);
    return add(std::move(object));
  }
  Ref make_sequence(Kind kind, std::vector<Ref> items) {
    PyObject object;
    object.kind = kind;
    object.items = std::move(items);
    return add(std::move(object));
  }
  Ref make_long(uint64_t n) {
    const uint8_t* p = take(n);
    const std::optional<int64_t> value = decode_long(p, static_cast<size_t>(n));
    // Ints beyond int64 only ever occur in metadata (e.g. a seed); nothing reads them.
    if (!value) return make_text(Kind::Opaque, "int");
    return make_int(*value);
  }

  // ---- container updates ----
  void append(Ref target, const std::vector<Ref>& items) {
    PyObject& list = objects_[target];
    if (list.kind == Kind::Opaque) return;  // a foreign list-like class: its content is not needed
    if (list.kind != Kind::List) fail("cannot append to " + a_kind_name(list.kind));
    list.items.insert(list.items.end(), items.begin(), items.end());
  }
  void set_items(Ref target, const std::vector<Ref>& items) {
    if (items.size() % 2 != 0) fail("odd number of items for a dict");
    PyObject& dict = objects_[target];
    if (dict.kind == Kind::Opaque) return;  // a foreign dict-like class (e.g. mmcv ConfigDict)
    if (dict.kind != Kind::Dict) fail("cannot set items of " + a_kind_name(dict.kind));
    dict.items.insert(dict.items.end(), items.begin(), items.end());
  }

  Ref call(Ref callable, Ref args);

  const uint8_t* data_;
  size_t size_;
  size_t pos_ = 0;
  const std::string& name_;
  PickleHooks& hooks_;
  PyObjects& objects_;

  size_t op_pos_ = 0;
  uint8_t op_ = 0;
  std::vector<Ref> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, Ref> memo_;  // a map: indices are file data, not dense
};

Ref Machine::call(Ref callable, Ref args) {
  if (objects_[args].kind != Kind::Tuple) {
    fail("call arguments are " + a_kind_name(objects_[args].kind) + ", not a tuple");
  }
  if (objects_[callable].kind != Kind::Global) {
    // Calling the result of another call (e.g. a factory returned by an unknown class).
    return make_text(Kind::Opaque, "call of " + a_kind_name(objects_[callable].kind));
  }
  const std::string global = objects_[callable].text;
  if (global == "collections.OrderedDict" && objects_[args].items.empty()) return make(Kind::Dict);
  std::optional<Ref> result;
  try {
    result = hooks_.call(objects_, global, args);
  } catch (const FormatError& e) {
    fail(e.what());
  }
  if (result) return *result;
  return make_text(Kind::Opaque, global + "()");
}

Ref Machine::run() {
  while (true) {
    op_pos_ = pos_;
    if (pos_ >= size_) {
      throw FormatError("pickle data ends at byte " + std::to_string(size_) + " of " + name_ +
                        " without a STOP opcode");
    }
    op_ = data_[pos_++];
    switch (op_) {
      case 0x80: {  // PROTO
        const uint64_t protocol = read_le(1);
        if (protocol > 5) fail("pickle protocol " + std::to_string(protocol) + " is not supported");
        break;
      }
      case 0x95:  // FRAME: a read-ahead hint for the reader; the content follows as usual
        read_le(8);
        break;
      case '.':  // STOP
        return pop();

      case '(':  // MARK
        marks_.push_back(stack_.size());
        break;

      // ---- constants ----
      case 'N':
        stack_.push_back(make(Kind::None));
        break;
      case 0x88:
      case 0x89: {  // NEWTRUE, NEWFALSE
        PyObject object;
        object.kind = Kind::Bool;
        object.int_value = op_ == 0x88 ? 1 : 0;
        stack_.push_back(add(std::move(object)));
        break;
      }
      case 'J': {  // BININT: signed 32-bit
        const auto bits = static_cast<uint32_t>(read_le(4));
        int32_t value;
        std::memcpy(&value, &bits, sizeof value);
        stack_.push_back(make_int(value));
        break;
      }
      case 'K':  // BININT1
        stack_.push_back(make_int(static_cast<int64_t>(read_le(1))));
        break;
      case 'M':  // BININT2
        stack_.push_back(make_int(static_cast<int64_t>(read_le(2))));
        break;
      case 0x8a:  // LONG1
        stack_.push_back(make_long(read_le(1)));
        break;
      case 0x8b: {  // LONG4: the length is signed
        const auto length = static_cast<uint32_t>(read_le(4));
        if (length > 0x7fffffffu) fail("negative LONG4 length");
        stack_.push_back(make_long(length));
        break;
      }
      case 'G': {  // BINFLOAT: big-endian double
        const uint8_t* p = take(8);
        uint64_t bits = 0;
        for (int i = 0; i < 8; ++i) bits = (bits << 8) | p[i];
        PyObject object;
        object.kind = Kind::Float;
        std::memcpy(&object.float_value, &bits, sizeof bits);
        stack_.push_back(add(std::move(object)));
        break;
      }
      case 0x8c:  // SHORT_BINUNICODE
        stack_.push_back(make_text(Kind::String, read_text(read_le(1))));
        break;
      case 'X':  // BINUNICODE
        stack_.push_back(make_text(Kind::String, read_text(read_le(4))));
        break;
      case 0x8d:  // BINUNICODE8
        stack_.push_back(make_text(Kind::String, read_text(read_le(8))));
        break;
      case 'C':  // SHORT_BINBYTES
        stack_.push_back(make_text(Kind::Bytes, read_text(read_le(1))));
        break;
      case 'B':  // BINBYTES
        stack_.push_back(make_text(Kind::Bytes, read_text(read_le(4))));
        break;
      case 0x8e:  // BINBYTES8
        stack_.push_back(make_text(Kind::Bytes, read_text(read_le(8))));
        break;

      // ---- containers ----
      case '}':
        stack_.push_back(make(Kind::Dict));
        break;
      case ']':
      case 0x8f:  // EMPTY_SET: kept as a list, nothing needs set semantics
        stack_.push_back(make(Kind::List));
        break;
      case ')':
        stack_.push_back(make(Kind::Tuple));
        break;
      case 't':  // TUPLE
        stack_.push_back(make_sequence(Kind::Tuple, pop_to_mark()));
        break;
      case 0x85:
      case 0x86:
      case 0x87: {  // TUPLE1, TUPLE2, TUPLE3
        std::vector<Ref> items(static_cast<size_t>(op_ - 0x84));
        for (size_t i = items.size(); i-- > 0;) items[i] = pop();
        stack_.push_back(make_sequence(Kind::Tuple, std::move(items)));
        break;
      }
      case 'l':  // LIST
        stack_.push_back(make_sequence(Kind::List, pop_to_mark()));
        break;
      case 0x91:  // FROZENSET
        stack_.push_back(make_sequence(Kind::List, pop_to_mark()));
        break;
      case 'd': {  // DICT
        std::vector<Ref> items = pop_to_mark();
        if (items.size() % 2 != 0) fail("odd number of items for a dict");
        stack_.push_back(make_sequence(Kind::Dict, std::move(items)));
        break;
      }
      case 'a': {  // APPEND
        const Ref value = pop();
        append(top(), {value});
        break;
      }
      case 'e':     // APPENDS
      case 0x90: {  // ADDITEMS (to a set)
        const std::vector<Ref> items = pop_to_mark();
        append(top(), items);
        break;
      }
      case 's': {  // SETITEM
        const Ref value = pop();
        const Ref key = pop();
        set_items(top(), {key, value});
        break;
      }
      case 'u': {  // SETITEMS
        const std::vector<Ref> items = pop_to_mark();
        set_items(top(), items);
        break;
      }

      // ---- classes and calls ----
      case 'c': {  // GLOBAL "module\nname\n"
        std::string module = read_line();
        const std::string name = read_line();
        stack_.push_back(make_text(Kind::Global, module + "." + name));
        break;
      }
      case 0x93: {  // STACK_GLOBAL
        const Ref name = pop();
        const Ref module = pop();
        if (objects_[module].kind != Kind::String || objects_[name].kind != Kind::String) {
          fail("STACK_GLOBAL needs two strings");
        }
        stack_.push_back(make_text(Kind::Global, objects_[module].text + "." + objects_[name].text));
        break;
      }
      case 'R':     // REDUCE: callable(*args)
      case 0x81: {  // NEWOBJ: cls.__new__(cls, *args), the same to us
        const Ref args = pop();
        const Ref callable = pop();
        stack_.push_back(call(callable, args));
        break;
      }
      case 0x92: {  // NEWOBJ_EX: keyword arguments are never needed for what we read
        pop();
        const Ref args = pop();
        const Ref callable = pop();
        stack_.push_back(call(callable, args));
        break;
      }
      case 'b':  // BUILD: sets an object's state (e.g. a state dict's _metadata); not needed
        pop();
        top();  // the object built must still be there
        break;
      case 'Q': {  // BINPERSID
        const Ref pid = pop();
        Ref object;
        try {
          object = hooks_.persistent_load(objects_, pid);
        } catch (const FormatError& e) {
          fail(e.what());
        }
        stack_.push_back(object);
        break;
      }

      // ---- memo ----
      case 'q':  // BINPUT
        memo_[read_le(1)] = top();
        break;
      case 'r':  // LONG_BINPUT
        memo_[read_le(4)] = top();
        break;
      case 0x94: {  // MEMOIZE
        const Ref value = top();
        memo_[memo_.size()] = value;
        break;
      }
      case 'h':
      case 'j': {  // BINGET, LONG_BINGET
        const uint64_t index = read_le(op_ == 'h' ? 1 : 4);
        const auto found = memo_.find(index);
        if (found == memo_.end()) fail("memo index " + std::to_string(index) + " is not set");
        stack_.push_back(found->second);
        break;
      }

      default: {
        const char* name = opcode_name(op_);
        if (name == nullptr) {
          throw FormatError("unknown pickle opcode " + hex_byte(op_) + " at byte " +
                            std::to_string(op_pos_) + " of " + name_);
        }
        throw FormatError("unsupported pickle opcode " + hex_byte(op_) + " (" + name + ") at byte " +
                          std::to_string(op_pos_) + " of " + name_);
      }
    }
  }
}

}  // namespace

const char* kind_name(Kind kind) {
  switch (kind) {
    case Kind::None: return "None";
    case Kind::Bool: return "bool";
    case Kind::Int: return "int";
    case Kind::Float: return "float";
    case Kind::String: return "str";
    case Kind::Bytes: return "bytes";
    case Kind::Tuple: return "tuple";
    case Kind::List: return "list";
    case Kind::Dict: return "dict";
    case Kind::Global: return "class or function";
    case Kind::Opaque: return "opaque object";
    case Kind::Storage: return "storage";
    case Kind::Tensor: return "tensor";
  }
  return "object";
}

std::string a_kind_name(Kind kind) {
  const std::string name = kind_name(kind);
  if (kind == Kind::None) return name;
  const bool vowel = name[0] == 'a' || name[0] == 'i' || name[0] == 'o';
  return (vowel ? "an " : "a ") + name;
}

Ref PyObjects::add(PyObject object) {
  if (objects_.size() >= kMaxObjects) {
    throw FormatError("pickle builds more than " + std::to_string(kMaxObjects) + " objects");
  }
  objects_.push_back(std::move(object));
  return static_cast<Ref>(objects_.size() - 1);
}

Unpickled unpickle(const uint8_t* data, size_t size, const std::string& name, PickleHooks& hooks) {
  Unpickled result;
  Machine machine(data, size, name, hooks, result.objects);
  result.root = machine.run();
  return result;
}

}  // namespace vedet::checkpoint
