// Read-only access to the entries of a zip archive, through libzip.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

struct zip;  // libzip's zip_t

namespace vedet::checkpoint {

class ZipArchive {
 public:
  // Opens the archive; throws FormatError when it is not a readable zip archive.
  explicit ZipArchive(const std::string& path);
  ~ZipArchive();
  ZipArchive(const ZipArchive&) = delete;
  ZipArchive& operator=(const ZipArchive&) = delete;

  std::vector<std::string> names() const;
  bool contains(const std::string& name) const;

  // The entry's uncompressed size as the archive declares it, after checking that the file
  // can hold that much. Throws FormatError when the entry is missing or the size implausible.
  uint64_t size(const std::string& name) const;

  // The whole uncompressed entry, CRC checked. Throws FormatError when the entry is missing,
  // unreadable, or declares a size the file cannot hold.
  std::vector<uint8_t> read(const std::string& name) const;

 private:
  struct Entry {
    uint64_t index = 0;
    uint64_t size = 0;
  };
  Entry find(const std::string& name) const;

  struct zip* zip_ = nullptr;
  uint64_t file_size_ = 0;
};

}  // namespace vedet::checkpoint
