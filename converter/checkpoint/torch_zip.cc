// torch.save's zip format: <prefix>/data.pkl is a pickle whose tensors point, through
// persistent ids, at raw little-endian storage records <prefix>/data/<key>.
#include <map>
#include <optional>
#include <utility>

#include "checkpoint_error.h"
#include "dtype.h"
#include "pickle_vm.h"
#include "vedet/host/checkpoint.h"
#include "zip_archive.h"

namespace vedet {
namespace checkpoint {
namespace {

struct StorageInfo {
  std::string key;        // record name under <prefix>/data/
  std::string type_name;  // e.g. "torch.FloatStorage", for messages
  DType dtype = DType::Unsupported;
  int64_t numel = 0;      // elements, as the persistent id says
};

// A tensor as _rebuild_tensor_v2 describes it: a strided view into a storage.
struct TensorInfo {
  size_t storage = 0;
  int64_t offset = 0;
  std::vector<int64_t> sizes;
  std::vector<int64_t> strides;
  int64_t numel = 0;
};

DType storage_dtype(const std::string& type_name) {
  static const std::map<std::string, DType> kTypes = {
      {"torch.FloatStorage", DType::F32}, {"torch.HalfStorage", DType::F16},
      {"torch.BFloat16Storage", DType::BF16}, {"torch.DoubleStorage", DType::F64},
      {"torch.LongStorage", DType::I64}, {"torch.IntStorage", DType::I32},
      {"torch.ShortStorage", DType::I16}, {"torch.CharStorage", DType::I8},
      {"torch.ByteStorage", DType::U8}, {"torch.BoolStorage", DType::Bool},
  };
  const auto found = kTypes.find(type_name);
  return found == kTypes.end() ? DType::Unsupported : found->second;
}

// Gives meaning to the GLOBALs and persistent ids that make up tensors. Tensors are only
// described here; their data is read later, and only for the state dict's tensors.
class TorchHooks : public PickleHooks {
 public:
  std::vector<StorageInfo> storages;
  std::vector<TensorInfo> tensors;

  Ref persistent_load(PyObjects& objects, Ref pid) override {
    const PyObject& id = objects[pid];
    const auto is = [&](size_t i, Kind kind) { return objects[id.items[i]].kind == kind; };
    if (id.kind != Kind::Tuple || id.items.size() != 5 || !is(0, Kind::String) ||
        objects[id.items[0]].text != "storage" || !is(1, Kind::Global) || !is(2, Kind::String) ||
        !is(4, Kind::Int)) {
      throw FormatError("persistent id is not ('storage', type, key, location, numel)");
    }
    StorageInfo info;
    info.type_name = objects[id.items[1]].text;
    info.dtype = storage_dtype(info.type_name);
    info.key = objects[id.items[2]].text;
    info.numel = objects[id.items[4]].int_value;
    if (info.numel < 0) throw FormatError("storage " + quoted(info.key) + " has a negative size");

    // Every tensor on a storage repeats its persistent id; they must agree.
    size_t index;
    const auto found = by_key_.find(info.key);
    if (found == by_key_.end()) {
      index = storages.size();
      by_key_.emplace(info.key, index);
      storages.push_back(std::move(info));
    } else {
      index = found->second;
      const StorageInfo& known = storages[index];
      if (known.type_name != info.type_name || known.numel != info.numel) {
        throw FormatError("storage " + quoted(info.key) + " is described twice, as " + known.type_name +
                          " of " + std::to_string(known.numel) + " and as " + info.type_name + " of " +
                          std::to_string(info.numel) + " elements");
      }
    }
    PyObject storage;
    storage.kind = Kind::Storage;
    storage.int_value = static_cast<int64_t>(index);
    return objects.add(std::move(storage));
  }

  std::optional<Ref> call(PyObjects& objects, const std::string& callable, Ref args) override {
    const std::vector<Ref> a = objects[args].items;  // a copy: adding objects moves the arena
    if (callable == "torch._utils._rebuild_tensor_v2") return rebuild_tensor(objects, a);
    if (callable == "torch._utils._rebuild_parameter" ||
        callable == "torch._utils._rebuild_parameter_with_state") {
      // Parameter(data, requires_grad, hooks[, state]): the tensor is the data.
      if (a.empty() || objects[a[0]].kind != Kind::Tensor) {
        throw FormatError(callable + " needs a tensor as its first argument");
      }
      return a[0];
    }
    if (callable == "torch._tensor._rebuild_from_type_v2") {
      // (func, new_type, args, state): a tensor subclass or a tensor with attributes;
      // what matters is the tensor func(*args) builds. Nesting is bounded so a hostile
      // chain of these cannot exhaust the C++ stack.
      if (a.size() < 3 || objects[a[0]].kind != Kind::Global || objects[a[2]].kind != Kind::Tuple) {
        throw FormatError(callable + " has unexpected arguments");
      }
      if (nesting_ >= 8) throw FormatError(callable + " is nested too deeply");
      ++nesting_;
      const std::optional<Ref> result = call(objects, std::string(objects[a[0]].text), a[2]);
      --nesting_;
      return result;
    }
    return std::nullopt;
  }

 private:
  std::vector<int64_t> int_tuple(const PyObjects& objects, Ref ref, const char* what) const {
    const PyObject& tuple = objects[ref];
    if (tuple.kind != Kind::Tuple && tuple.kind != Kind::List) {
      throw FormatError(std::string("tensor ") + what + " is " + a_kind_name(tuple.kind) + ", not a tuple");
    }
    std::vector<int64_t> values;
    for (Ref item : tuple.items) {
      if (objects[item].kind != Kind::Int) throw FormatError(std::string("tensor ") + what + " holds a non-int");
      values.push_back(objects[item].int_value);
    }
    return values;
  }

  Ref rebuild_tensor(PyObjects& objects, const std::vector<Ref>& a) {
    // (storage, storage_offset, size, stride, requires_grad, backward_hooks[, metadata])
    if (a.size() < 6) throw FormatError("_rebuild_tensor_v2 needs 6 arguments, got " + std::to_string(a.size()));
    if (objects[a[0]].kind != Kind::Storage) throw FormatError("_rebuild_tensor_v2 without a storage");
    if (objects[a[1]].kind != Kind::Int) throw FormatError("tensor storage offset is not an int");
    TensorInfo t;
    t.storage = static_cast<size_t>(objects[a[0]].int_value);
    t.offset = objects[a[1]].int_value;
    t.sizes = int_tuple(objects, a[2], "size");
    t.strides = int_tuple(objects, a[3], "stride");
    const StorageInfo& storage = storages[t.storage];
    const std::string shape = shape_str(t.sizes);

    if (t.offset < 0) throw FormatError("negative storage offset " + std::to_string(t.offset));
    if (t.sizes.size() != t.strides.size()) {
      throw FormatError("tensor size " + shape + " and stride " + shape_str(t.strides) + " differ in length");
    }
    bool empty = false;
    for (size_t d = 0; d < t.sizes.size(); ++d) {
      if (t.sizes[d] < 0) throw FormatError("negative size in tensor shape " + shape);
      if (t.strides[d] < 0) throw FormatError("negative stride in tensor stride " + shape_str(t.strides));
      if (t.sizes[d] == 0) empty = true;
    }
    t.numel = empty ? 0 : 1;
    if (!empty) {
      // The last element the view touches must lie inside the storage.
      int64_t last = t.offset;
      for (size_t d = 0; d < t.sizes.size(); ++d) {
        int64_t step;
        if (!mul_fits(t.numel, t.sizes[d], &t.numel) || !mul_fits(t.sizes[d] - 1, t.strides[d], &step) ||
            !add_fits(last, step, &last)) {
          throw FormatError("tensor of shape " + shape + " and stride " + shape_str(t.strides) +
                            " overflows its element count");
        }
      }
      if (last >= storage.numel) {
        throw FormatError("tensor of shape " + shape + ", stride " + shape_str(t.strides) + " and offset " +
                          std::to_string(t.offset) + " reaches element " + std::to_string(last) +
                          ", beyond its storage " + quoted(storage.key) + " of " +
                          std::to_string(storage.numel) + " elements");
      }
      // Only views whose elements overlap (e.g. expand() with stride 0) can have more elements
      // than their storage; refusing them bounds what materialising can allocate.
      if (t.numel > storage.numel) {
        throw FormatError("tensor of shape " + shape + " has more elements than its storage " +
                          quoted(storage.key) + " (" + std::to_string(storage.numel) +
                          "); overlapping views are not supported");
      }
    }
    PyObject tensor;
    tensor.kind = Kind::Tensor;
    tensor.int_value = static_cast<int64_t>(tensors.size());
    tensors.push_back(std::move(t));
    return objects.add(std::move(tensor));
  }

  std::map<std::string, size_t> by_key_;
  int nesting_ = 0;
};

// Copies a strided view of `record` into C order as float32.
void materialise(const StorageInfo& storage, const std::vector<uint8_t>& record, const TensorInfo& t,
                 float* out) {
  if (t.numel == 0) return;
  const size_t elem = dtype_size(storage.dtype);
  const uint8_t* base = record.data();
  const auto at = [&](int64_t element) { return base + static_cast<size_t>(element) * elem; };

  // Contiguous (dims of size 1 may have any stride): one conversion.
  bool contiguous = true;
  int64_t expected = 1;
  for (size_t d = t.sizes.size(); d-- > 0;) {
    if (t.sizes[d] != 1 && t.strides[d] != expected) contiguous = false;
    expected *= t.sizes[d];
  }
  if (contiguous) {
    to_float(storage.dtype, at(t.offset), static_cast<size_t>(t.numel), out);
    return;
  }

  // Otherwise row by row over the last dimension, with an odometer over the others.
  const size_t dims = t.sizes.size();
  const int64_t row_length = t.sizes[dims - 1];
  const int64_t row_stride = t.strides[dims - 1];
  std::vector<int64_t> index(dims - 1, 0);
  for (int64_t row = 0, rows = t.numel / row_length; row < rows; ++row) {
    int64_t start = t.offset;
    for (size_t d = 0; d + 1 < dims; ++d) start += index[d] * t.strides[d];
    if (row_stride == 1) {
      to_float(storage.dtype, at(start), static_cast<size_t>(row_length), out);
    } else {
      for (int64_t i = 0; i < row_length; ++i) to_float(storage.dtype, at(start + i * row_stride), 1, out + i);
    }
    out += row_length;
    for (size_t d = dims - 1; d-- > 0;) {
      if (++index[d] < t.sizes[d]) break;
      index[d] = 0;
    }
  }
}

// The archive's top folder: torch names it after the file (1.x) or "archive" (2.x).
std::string find_prefix(const ZipArchive& zip) {
  for (const std::string& name : zip.names()) {
    const size_t slash = name.find('/');
    if (slash != std::string::npos && slash > 0 && name.compare(slash, std::string::npos, "/data.pkl") == 0) {
      return name.substr(0, slash);
    }
  }
  throw FormatError("zip archive has no <folder>/data.pkl: not a torch.save checkpoint");
}

std::string key_list(const PyObjects& objects, const PyObject& dict) {
  std::string keys;
  for (size_t i = 0; i < dict.items.size() && i < 10; i += 2) {
    const PyObject& key = objects[dict.items[i]];
    if (!keys.empty()) keys += ", ";
    keys += key.kind == Kind::String ? quoted(key.text) : kind_name(key.kind);
  }
  if (dict.items.size() > 10) keys += ", ...";
  return keys;
}

// The state dict: the "state_dict" entry of an mmcv checkpoint, or the top-level dict itself.
const PyObject& find_state_dict(const Unpickled& pickle) {
  const PyObjects& objects = pickle.objects;
  const PyObject& root = objects[pickle.root];
  if (root.kind != Kind::Dict) {
    std::string what = a_kind_name(root.kind);
    if (root.kind == Kind::Opaque) what += " (" + root.text + ")";
    throw FormatError("the checkpoint holds " + what +
                      ", not a dict (an mmcv checkpoint or a state dict)");
  }
  std::optional<Ref> state_dict;
  for (size_t i = 0; i + 1 < root.items.size(); i += 2) {
    const PyObject& key = objects[root.items[i]];
    if (key.kind == Kind::String && key.text == "state_dict") state_dict = root.items[i + 1];
  }
  if (!state_dict) return root;
  const PyObject& dict = objects[*state_dict];
  if (dict.kind != Kind::Dict) {
    throw FormatError("the checkpoint's 'state_dict' is " + a_kind_name(dict.kind) + ", not a dict");
  }
  return dict;
}

TensorMap read_torch_zip_file(const std::string& path) {
  const ZipArchive zip(path);
  const std::string prefix = find_prefix(zip);

  const std::string byteorder_name = prefix + "/byteorder";  // written by torch >= 2.1
  if (zip.contains(byteorder_name)) {
    const std::vector<uint8_t> order = zip.read(byteorder_name);
    const std::string text(order.begin(), order.end());
    if (text != "little") throw FormatError("storages are " + quoted(text) + "-endian; only little-endian is supported");
  }

  const std::string pickle_name = prefix + "/data.pkl";
  const std::vector<uint8_t> pickle_bytes = zip.read(pickle_name);
  TorchHooks hooks;
  const Unpickled pickle = unpickle(pickle_bytes.data(), pickle_bytes.size(), pickle_name, hooks);
  const PyObjects& objects = pickle.objects;
  const PyObject& state_dict = find_state_dict(pickle);

  // Tensor entries by name; a later duplicate key wins, as it does in Python.
  std::map<std::string, size_t> entries;
  for (size_t i = 0; i + 1 < state_dict.items.size(); i += 2) {
    const PyObject& key = objects[state_dict.items[i]];
    const PyObject& value = objects[state_dict.items[i + 1]];
    if (key.kind != Kind::String) continue;
    if (value.kind == Kind::Tensor) {
      entries[key.text] = static_cast<size_t>(value.int_value);
    } else {
      entries.erase(key.text);
      // A torch object we could not rebuild (e.g. a quantized tensor) must not vanish silently.
      if (value.kind == Kind::Opaque && value.text.compare(0, 6, "torch.") == 0) {
        throw FormatError("state dict entry " + quoted(key.text) + " is a " + value.text +
                          " object, which cannot be read");
      }
    }
  }
  if (entries.empty() && !state_dict.items.empty()) {
    throw FormatError("no tensors found: the checkpoint has no 'state_dict' and its top-level dict holds "
                      "no tensors (keys: " + key_list(objects, state_dict) + ")");
  }

  std::map<size_t, std::vector<std::pair<std::string, size_t>>> by_storage;
  for (const auto& [name, tensor] : entries) by_storage[hooks.tensors[tensor].storage].emplace_back(name, tensor);

  // Check every storage against its record's size before reading or allocating anything:
  // the sizes in the pickle are only claims.
  int64_t stored = 0;
  for (const auto& [storage_index, users] : by_storage) {
    const StorageInfo& storage = hooks.storages[storage_index];
    if (storage.dtype == DType::Unsupported) {
      throw FormatError("state dict entry " + quoted(users.front().first) + " has unsupported storage type " +
                        storage.type_name);
    }
    const std::string record_name = prefix + "/data/" + storage.key;
    if (!zip.contains(record_name)) throw FormatError("storage record " + quoted(record_name) + " is missing");
    int64_t needed;
    if (!mul_fits(storage.numel, static_cast<int64_t>(dtype_size(storage.dtype)), &needed)) {
      throw FormatError("storage " + quoted(storage.key) + " of " + std::to_string(storage.numel) + " " +
                        dtype_name(storage.dtype) + " elements overflows its byte size");
    }
    const uint64_t record_size = zip.size(record_name);
    if (record_size < static_cast<uint64_t>(needed)) {
      throw FormatError("storage record " + quoted(record_name) + " holds " + std::to_string(record_size) +
                        " bytes, but its storage needs " + std::to_string(needed) + " (" +
                        std::to_string(storage.numel) + " x " + dtype_name(storage.dtype) + ")");
    }
    if (!add_fits(stored, storage.numel, &stored)) throw FormatError("the storages' sizes add up to more than int64");
  }

  // Several keys may share one tensor or storage (tied weights); bound what that multiplies.
  int64_t wanted = 0;
  for (const auto& entry : entries) {
    if (!add_fits(wanted, hooks.tensors[entry.second].numel, &wanted)) {
      throw FormatError("the state dict's tensor sizes add up to more than int64");
    }
  }
  constexpr int64_t kSlack = int64_t{1} << 26;
  if (wanted > kSlack && (wanted - kSlack) / 4 > stored) {
    throw FormatError("the state dict's " + std::to_string(entries.size()) + " tensors hold " +
                      std::to_string(wanted) + " elements, far more than the " + std::to_string(stored) +
                      " stored (one storage repeated under too many keys)");
  }

  // One storage record at a time, so at most one is held in memory besides the result.
  TensorMap result;
  for (const auto& [storage_index, users] : by_storage) {
    const StorageInfo& storage = hooks.storages[storage_index];
    const std::string record_name = prefix + "/data/" + storage.key;
    const std::vector<uint8_t> record = zip.read(record_name);
    if (record.size() < static_cast<uint64_t>(storage.numel) * dtype_size(storage.dtype)) {
      throw FormatError("storage record " + quoted(record_name) + " is shorter than it declares");
    }
    for (const auto& [name, tensor] : users) {
      const TensorInfo& t = hooks.tensors[tensor];
      HostTensor& out = result[name];
      out.shape = t.sizes;
      out.data.resize(static_cast<size_t>(t.numel));
      materialise(storage, record, t, out.data.data());
    }
  }
  return result;
}

}  // namespace
}  // namespace checkpoint

TensorMap read_torch_zip(const std::string& path) {
  return checkpoint::with_path(path, [&] { return checkpoint::read_torch_zip_file(path); });
}

}  // namespace vedet
