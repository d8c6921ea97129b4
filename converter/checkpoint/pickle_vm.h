// A small pickle virtual machine: the opcodes of protocols 2 to 4 that torch.save writes.
// It builds a plain object graph; what a GLOBAL means when called is left to PickleHooks,
// and anything nobody knows becomes an opaque object, so foreign classes in a checkpoint's
// metadata do not stop the state dict from being read.
#pragma once
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace vedet::checkpoint {

// Objects live in one arena (PyObjects) and refer to each other by index. That keeps
// destruction flat however deeply a hostile pickle nests, and makes cycles harmless.
using Ref = uint32_t;

enum class Kind : uint8_t {
  None, Bool, Int, Float, String, Bytes,
  Tuple, List, Dict,  // List also stands for set and frozenset
  Global,   // a class or function named by GLOBAL, not called yet
  Opaque,   // anything else: instances of unknown classes, too-big ints, ...
  Storage,  // made by the hooks: index into their storage table
  Tensor,   // made by the hooks: index into their tensor table
};
const char* kind_name(Kind kind);           // "int", "list", ...
std::string a_kind_name(Kind kind);         // "an int", "a list", ... for messages

struct PyObject {
  Kind kind = Kind::None;
  int64_t int_value = 0;   // Bool, Int; Storage and Tensor: the hooks' table index
  double float_value = 0;  // Float
  std::string text;        // String, Bytes; Global: "module.name"; Opaque: what it came from
  std::vector<Ref> items;  // Tuple, List; Dict: key, value, key, value, ...
};

class PyObjects {
 public:
  // Throws FormatError when a pickle builds an absurd number of objects.
  Ref add(PyObject object);
  // References are invalidated by add(): copy out what you need before adding.
  const PyObject& operator[](Ref ref) const { return objects_[ref]; }
  PyObject& operator[](Ref ref) { return objects_[ref]; }

 private:
  std::vector<PyObject> objects_;
};

class PickleHooks {
 public:
  virtual ~PickleHooks() = default;
  // BINPERSID: the object a persistent id stands for.
  virtual Ref persistent_load(PyObjects& objects, Ref pid) = 0;
  // REDUCE / NEWOBJ of the GLOBAL `callable` ("module.name") with the tuple `args`;
  // nullopt when the hooks do not know it (the result is then opaque).
  virtual std::optional<Ref> call(PyObjects& objects, const std::string& callable, Ref args) = 0;
};

struct Unpickled {
  PyObjects objects;
  Ref root = 0;
};

// Runs the pickle in data[0, size). `name` (e.g. "archive/data.pkl") is used in messages.
// Throws FormatError naming the opcode and its byte offset on anything malformed.
Unpickled unpickle(const uint8_t* data, size_t size, const std::string& name, PickleHooks& hooks);

}  // namespace vedet::checkpoint
