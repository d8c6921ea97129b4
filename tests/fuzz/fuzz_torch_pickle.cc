// libFuzzer target: the pickle machine and the torch hooks of the torch.save reader, fed
// directly. The input is the archive's data.pkl; the target wraps it in a valid zip (stored
// records, correct CRCs) with storage records "0" to "7" of 1 KiB each and reads that through
// read_torch_zip, exactly as vedet-convert reads a checkpoint. Mutating a whole archive
// (fuzz.torch_zip) mostly breaks the zip's CRCs, so few inputs reach the pickle machine there.
#include <cstdint>
#include <string>
#include <vector>

#include "fuzz_file.h"
#include "vedet/host/checkpoint.h"

namespace {

uint32_t crc32(const uint8_t* p, size_t n) {
  static const std::vector<uint32_t> table = [] {
    std::vector<uint32_t> t(256);
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = c & 1 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  uint32_t c = 0xFFFFFFFFu;
  for (size_t i = 0; i < n; ++i) c = table[(c ^ p[i]) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

void put16(std::vector<uint8_t>& o, uint32_t v) {
  o.push_back(uint8_t(v));
  o.push_back(uint8_t(v >> 8));
}
void put32(std::vector<uint8_t>& o, uint32_t v) {
  put16(o, v & 0xFFFF);
  put16(o, v >> 16);
}

// A zip of stored (uncompressed) records, as torch.save writes them.
std::vector<uint8_t> stored_zip(const std::vector<std::pair<std::string, std::vector<uint8_t>>>& records) {
  std::vector<uint8_t> out, central;
  for (const auto& [name, data] : records) {
    const uint32_t offset = static_cast<uint32_t>(out.size());
    const uint32_t crc = crc32(data.data(), data.size());
    const uint32_t size = static_cast<uint32_t>(data.size());
    put32(out, 0x04034b50);  // local file header
    put16(out, 20);          // version needed
    put16(out, 0);           // flags
    put16(out, 0);           // stored
    put16(out, 0);           // time
    put16(out, 0x21);        // date
    put32(out, crc);
    put32(out, size);
    put32(out, size);
    put16(out, static_cast<uint32_t>(name.size()));
    put16(out, 0);  // extra
    out.insert(out.end(), name.begin(), name.end());
    out.insert(out.end(), data.begin(), data.end());

    put32(central, 0x02014b50);  // central directory header
    put16(central, 20);          // made by
    put16(central, 20);          // needed
    put16(central, 0);
    put16(central, 0);
    put16(central, 0);
    put16(central, 0x21);
    put32(central, crc);
    put32(central, size);
    put32(central, size);
    put16(central, static_cast<uint32_t>(name.size()));
    put16(central, 0);  // extra
    put16(central, 0);  // comment
    put16(central, 0);  // disk
    put16(central, 0);  // internal attributes
    put32(central, 0);  // external attributes
    put32(central, offset);
    central.insert(central.end(), name.begin(), name.end());
  }
  const uint32_t cd_offset = static_cast<uint32_t>(out.size());
  out.insert(out.end(), central.begin(), central.end());
  put32(out, 0x06054b50);  // end of central directory
  put16(out, 0);
  put16(out, 0);
  put16(out, static_cast<uint32_t>(records.size()));
  put16(out, static_cast<uint32_t>(records.size()));
  put32(out, static_cast<uint32_t>(central.size()));
  put32(out, cd_offset);
  put16(out, 0);
  return out;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::vector<std::pair<std::string, std::vector<uint8_t>>> records;
  records.emplace_back("archive/data.pkl", std::vector<uint8_t>(data, data + size));
  records.emplace_back("archive/version", std::vector<uint8_t>{'3', '\n'});
  for (int i = 0; i < 8; ++i) {
    std::vector<uint8_t> storage(1024);
    for (size_t b = 0; b < storage.size(); ++b) storage[b] = static_cast<uint8_t>(b * 7 + i);
    records.emplace_back("archive/data/" + std::to_string(i), std::move(storage));
  }
  const std::vector<uint8_t> zip = stored_zip(records);
  return vedet::fuzz::read_or_refuse(zip.data(), zip.size(),
                                     [](const std::string& path) { vedet::read_torch_zip(path); });
}
