// safetensors: an 8-byte little-endian header length, a JSON header
// {name: {"dtype", "shape", "data_offsets": [begin, end]}, "__metadata__": {...}}, then the
// data; offsets are relative to the end of the header.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>

#include "../io/json_util.h"
#include "checkpoint_error.h"
#include "dtype.h"
#include "vedet/host/checkpoint.h"

namespace vedet {
namespace checkpoint {
namespace {

using nlohmann::json;

// The limit the reference implementation puts on the header, and a guard against a
// length field that asks us to allocate gigabytes for it.
constexpr uint64_t kMaxHeaderBytes = uint64_t{100} << 20;

DType safetensors_dtype(const std::string& name) {
  static const std::map<std::string, DType> kTypes = {
      {"F32", DType::F32}, {"F16", DType::F16}, {"BF16", DType::BF16}, {"F64", DType::F64},
      {"I64", DType::I64}, {"I32", DType::I32}, {"I16", DType::I16}, {"I8", DType::I8},
      {"U8", DType::U8},   {"BOOL", DType::Bool},
  };
  const auto found = kTypes.find(name);
  return found == kTypes.end() ? DType::Unsupported : found->second;
}

struct Entry {
  std::string name;
  DType dtype = DType::Unsupported;
  std::vector<int64_t> shape;
  int64_t numel = 0;
  uint64_t begin = 0;  // byte range in the data section
  uint64_t end = 0;
};

// A non-negative JSON integer that fits int64, or a FormatError naming `what`.
int64_t non_negative(const json& value, const std::string& what) {
  if (value.is_number_unsigned()) {
    const auto n = value.get<uint64_t>();
    if (n <= static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) return static_cast<int64_t>(n);
    throw FormatError(what + " is too large");
  }
  if (value.is_number_integer()) throw FormatError(what + " is negative");
  throw FormatError(what + " is not an integer");
}

Entry parse_entry(const std::string& name, const json& info, uint64_t data_size) {
  const std::string tensor = "tensor " + quoted(name);
  if (!info.is_object()) throw FormatError(tensor + " is not described by a JSON object");
  Entry entry;
  entry.name = name;

  const auto dtype = info.find("dtype");
  if (dtype == info.end() || !dtype->is_string()) throw FormatError(tensor + " has no dtype string");
  entry.dtype = safetensors_dtype(dtype->get<std::string>());
  if (entry.dtype == DType::Unsupported) {
    throw FormatError(tensor + " has unsupported dtype " + quoted(dtype->get<std::string>()));
  }

  const auto shape = info.find("shape");
  if (shape == info.end() || !shape->is_array()) throw FormatError(tensor + " has no shape array");
  bool empty = false;
  for (const json& dim : *shape) {
    entry.shape.push_back(non_negative(dim, tensor + " shape dimension"));
    if (entry.shape.back() == 0) empty = true;
  }
  entry.numel = empty ? 0 : 1;
  for (int64_t dim : entry.shape) {
    if (!empty && !mul_fits(entry.numel, dim, &entry.numel)) {
      throw FormatError(tensor + " shape " + shape_str(entry.shape) + " overflows its element count");
    }
  }

  const auto offsets = info.find("data_offsets");
  if (offsets == info.end() || !offsets->is_array() || offsets->size() != 2) {
    throw FormatError(tensor + " has no [begin, end] data_offsets");
  }
  entry.begin = static_cast<uint64_t>(non_negative((*offsets)[0], tensor + " data_offsets begin"));
  entry.end = static_cast<uint64_t>(non_negative((*offsets)[1], tensor + " data_offsets end"));
  if (entry.begin > entry.end || entry.end > data_size) {
    throw FormatError(tensor + " data_offsets [" + std::to_string(entry.begin) + ", " + std::to_string(entry.end) +
                      "] are outside the " + std::to_string(data_size) + "-byte data section");
  }
  int64_t bytes;
  if (!mul_fits(entry.numel, static_cast<int64_t>(dtype_size(entry.dtype)), &bytes) ||
      static_cast<uint64_t>(bytes) != entry.end - entry.begin) {
    throw FormatError(tensor + " data_offsets [" + std::to_string(entry.begin) + ", " + std::to_string(entry.end) +
                      "] do not hold its shape " + shape_str(entry.shape) + " of " + dtype_name(entry.dtype));
  }
  return entry;
}

TensorMap read_safetensors_file(const std::string& path) {
  std::error_code ec;
  const uint64_t file_size = std::filesystem::file_size(path, ec);
  if (ec) throw FormatError("cannot open: " + ec.message());
  std::ifstream file(path, std::ios::binary);
  if (!file) throw FormatError("cannot open for reading");
  if (file_size < 8) throw FormatError("file of " + std::to_string(file_size) + " bytes is too short for safetensors");

  uint8_t length_bytes[8];
  file.read(reinterpret_cast<char*>(length_bytes), sizeof length_bytes);
  uint64_t header_size = 0;
  for (int i = 0; i < 8; ++i) header_size |= uint64_t{length_bytes[i]} << (8 * i);
  if (header_size > file_size - 8) {
    throw FormatError("safetensors header length " + std::to_string(header_size) + " exceeds the " +
                      std::to_string(file_size - 8) + " bytes after the length field");
  }
  if (header_size > kMaxHeaderBytes) {
    throw FormatError("safetensors header length " + std::to_string(header_size) + " is over the 100 MiB limit");
  }
  std::string header(static_cast<size_t>(header_size), '\0');
  file.read(header.data(), static_cast<std::streamsize>(header.size()));
  if (static_cast<uint64_t>(file.gcount()) != header_size) throw FormatError("cannot read the safetensors header");

  json root;
  std::string detail;
  if (!json_util::parse_text(header, &root, &detail))
    throw FormatError("safetensors header is not valid JSON: " + detail);
  if (!root.is_object()) throw FormatError("safetensors header is not a JSON object");

  const uint64_t data_start = 8 + header_size;
  const uint64_t data_size = file_size - data_start;
  std::vector<Entry> entries;
  for (const auto& [name, info] : root.items()) {
    if (name == "__metadata__") {
      if (!info.is_object()) throw FormatError("safetensors __metadata__ is not a JSON object");
      for (const auto& item : info.items()) {
        if (!item.value().is_string()) throw FormatError("safetensors __metadata__ value " + quoted(item.key()) + " is not a string");
      }
      continue;
    }
    entries.push_back(parse_entry(name, info, data_size));
  }

  // Tensors may not share bytes: the format has no aliasing.
  std::vector<const Entry*> by_offset;
  for (const Entry& entry : entries) {
    if (entry.end > entry.begin) by_offset.push_back(&entry);
  }
  std::sort(by_offset.begin(), by_offset.end(), [](const Entry* a, const Entry* b) { return a->begin < b->begin; });
  for (size_t i = 1; i < by_offset.size(); ++i) {
    if (by_offset[i]->begin < by_offset[i - 1]->end) {
      throw FormatError("tensors " + quoted(by_offset[i - 1]->name) + " and " + quoted(by_offset[i]->name) +
                        " overlap in the data section");
    }
  }

  TensorMap result;
  std::vector<uint8_t> bytes;
  for (const Entry& entry : entries) {
    bytes.resize(static_cast<size_t>(entry.end - entry.begin));  // bounded by the file's size
    if (!bytes.empty()) {
      file.seekg(static_cast<std::streamoff>(data_start + entry.begin));
      file.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
      if (!file || static_cast<size_t>(file.gcount()) != bytes.size()) {
        throw FormatError("cannot read the data of tensor " + quoted(entry.name));
      }
    }
    HostTensor& tensor = result[entry.name];
    tensor.shape = entry.shape;
    tensor.data.resize(static_cast<size_t>(entry.numel));
    to_float(entry.dtype, bytes.data(), tensor.data.size(), tensor.data.data());
  }
  return result;
}

}  // namespace
}  // namespace checkpoint

TensorMap read_safetensors(const std::string& path) {
  return checkpoint::with_path(path, [&] { return checkpoint::read_safetensors_file(path); });
}

}  // namespace vedet
