#include <cstring>
#include <fstream>
#include <limits>

#include "vedet/host/inputs.h"
#include "vedet/host/output_file.h"

namespace vedet {

namespace {

// Value of a key in the npy header dict, e.g. 'descr': '<f4'.
std::string header_field(const std::string& h, const std::string& key) {
  const std::string k = "'" + key + "'";
  const size_t p = h.find(k);
  if (p == std::string::npos) return {};
  size_t s = h.find(':', p + k.size());
  if (s == std::string::npos) return {};
  ++s;
  while (s < h.size() && h[s] == ' ') ++s;
  if (s >= h.size()) return {};
  const char open = h[s];
  const char close = open == '(' ? ')' : (open == '\'' ? '\'' : ',');
  const size_t e = h.find(close, s + 1);
  if (e == std::string::npos) return {};
  return h.substr(s, e - s + 1);
}

}  // namespace

NpyArray load_npy(const std::string& path) {
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) throw Error(path, "cannot open file");
  const std::streamoff size = f.tellg();
  f.seekg(0);
  char magic[8];
  if (size < 10 || !f.read(magic, 8) || std::memcmp(magic, "\x93NUMPY", 6) != 0)
    throw Error(path, "not a .npy file");
  const int major = static_cast<unsigned char>(magic[6]);
  uint32_t hlen = 0;
  if (major == 1) {
    unsigned char b[2];
    f.read(reinterpret_cast<char*>(b), 2);
    hlen = b[0] | (b[1] << 8);
  } else if (major == 2 || major == 3) {
    unsigned char b[4];
    f.read(reinterpret_cast<char*>(b), 4);
    hlen = b[0] | (b[1] << 8) | (b[2] << 16) | (static_cast<uint32_t>(b[3]) << 24);
  } else {
    throw Error(path, "unsupported .npy version " + std::to_string(major));
  }
  if (!f || static_cast<std::streamoff>(hlen) > size) throw Error(path, "truncated .npy header");
  std::string h(hlen, '\0');
  if (!f.read(&h[0], hlen)) throw Error(path, "truncated .npy header");
  const std::string descr = header_field(h, "descr");
  if (descr != "'<f4'")
    throw Error(path, "dtype " + (descr.empty() ? std::string("?") : printable(descr)) +
                          " is not supported: features must be float32 ('<f4')");
  if (header_field(h, "fortran_order").rfind("True", 0) == 0)
    throw Error(path, "Fortran-order arrays are not supported: save in C order");
  const std::string shp = header_field(h, "shape");
  if (shp.size() < 2 || shp.front() != '(') throw Error(path, "malformed .npy shape");
  NpyArray a;
  uint64_t numel = 1;
  std::string num;
  for (size_t i = 1; i < shp.size(); ++i) {
    const char c = shp[i];
    if (c >= '0' && c <= '9') {
      num += c;
    } else if (c == ',' || c == ')') {
      if (!num.empty()) {
        if (num.size() > 12) throw Error(path, "malformed .npy shape");
        const int64_t d = std::stoll(num);
        a.shape.push_back(d);
        numel *= static_cast<uint64_t>(d);
        if (numel > (1ULL << 34)) throw Error(path, "array too large");
        num.clear();
      }
    } else if (c != ' ' && c != 'L') {
      throw Error(path, "malformed .npy shape");
    }
  }
  const std::streamoff data_off = f.tellg();
  const uint64_t want = numel * 4;
  if (static_cast<uint64_t>(size - data_off) != want)
    throw Error(path, "data size " + std::to_string(size - data_off) + " bytes does not match shape " +
                          shape_str(a.shape) + " (" + std::to_string(want) + " bytes)");
  a.data.resize(numel);
  if (numel && !f.read(reinterpret_cast<char*>(a.data.data()), static_cast<std::streamsize>(want)))
    throw Error(path, "truncated .npy data");
  return a;
}

void save_npy(const std::string& path, const float* data, const std::vector<int64_t>& shape) {
  std::string h = "{'descr': '<f4', 'fortran_order': False, 'shape': (";
  uint64_t numel = 1;
  for (size_t i = 0; i < shape.size(); ++i) {
    h += std::to_string(shape[i]);
    if (shape.size() == 1 || i + 1 < shape.size()) h += ",";
    if (i + 1 < shape.size()) h += " ";
    numel *= static_cast<uint64_t>(shape[i]);
  }
  h += "), }";
  // Pad so the data starts on a 64-byte boundary, header ends with '\n'.
  const size_t total = 10 + h.size() + 1;
  h.append((64 - total % 64) % 64, ' ');
  h += '\n';
  const unsigned char pre[10] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0,
                                 static_cast<unsigned char>(h.size() & 0xff),
                                 static_cast<unsigned char>(h.size() >> 8)};
  std::string bytes(reinterpret_cast<const char*>(pre), 10);
  bytes += h;
  bytes.append(reinterpret_cast<const char*>(data), numel * 4);
  write_file_atomic(path, bytes);
}

void check_features(const std::string& path, const NpyArray& a, int cameras, int channels, int h,
                    int w) {
  const std::vector<int64_t> want = {cameras, channels, h, w};
  if (a.shape != want)
    throw Error(path, "features have shape " + shape_str(a.shape) + ", expected " +
                          shape_str(want) + " [cameras, C, H, W] for this model and rig");
}

}  // namespace vedet
