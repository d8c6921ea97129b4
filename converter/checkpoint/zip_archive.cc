#include "zip_archive.h"

#include <zip.h>

#include <filesystem>

#include "checkpoint_error.h"

namespace vedet::checkpoint {
namespace {

// Deflate cannot expand data by more than about 1032:1; a larger declared size is a lie
// that must not turn into an allocation.
constexpr uint64_t kMaxDeflateRatio = 1032;

std::string libzip_message(int code) {
  zip_error_t error;
  zip_error_init_with_code(&error, code);
  std::string message = zip_error_strerror(&error);
  zip_error_fini(&error);
  return message;
}

}  // namespace

ZipArchive::ZipArchive(const std::string& path) {
  std::error_code ec;
  file_size_ = std::filesystem::file_size(path, ec);
  if (ec) throw FormatError("cannot open: " + ec.message());

  int code = 0;
  zip_ = zip_open(path.c_str(), ZIP_RDONLY | ZIP_CHECKCONS, &code);
  if (zip_ == nullptr) {
    std::string hint;
    if (code == ZIP_ER_NOZIP || code == ZIP_ER_INCONS) hint = " (truncated or corrupt file?)";
    throw FormatError("cannot read the zip archive: " + libzip_message(code) + hint);
  }
}

ZipArchive::~ZipArchive() {
  if (zip_ != nullptr) zip_discard(zip_);
}

std::vector<std::string> ZipArchive::names() const {
  std::vector<std::string> result;
  const zip_int64_t count = zip_get_num_entries(zip_, 0);
  for (zip_int64_t i = 0; i < count; ++i) {
    const char* name = zip_get_name(zip_, static_cast<zip_uint64_t>(i), ZIP_FL_ENC_RAW);
    if (name != nullptr) result.emplace_back(name);
  }
  return result;
}

bool ZipArchive::contains(const std::string& name) const {
  return zip_name_locate(zip_, name.c_str(), ZIP_FL_ENC_RAW) >= 0;
}

ZipArchive::Entry ZipArchive::find(const std::string& name) const {
  const zip_int64_t index = zip_name_locate(zip_, name.c_str(), ZIP_FL_ENC_RAW);
  if (index < 0) throw FormatError("zip entry " + quoted(name) + " is missing");
  const auto entry = static_cast<zip_uint64_t>(index);

  zip_stat_t stat;
  zip_stat_init(&stat);
  if (zip_stat_index(zip_, entry, 0, &stat) != 0 || !(stat.valid & ZIP_STAT_SIZE) ||
      !(stat.valid & ZIP_STAT_COMP_SIZE) || !(stat.valid & ZIP_STAT_COMP_METHOD)) {
    throw FormatError("cannot read zip entry " + quoted(name) + ": " + zip_strerror(zip_));
  }
  const bool stored = stat.comp_method == ZIP_CM_STORE;
  if (stat.comp_size > file_size_ || (stored && stat.size != stat.comp_size) ||
      stat.size / kMaxDeflateRatio > stat.comp_size) {
    throw FormatError("zip entry " + quoted(name) + " declares " + std::to_string(stat.size) +
                      " bytes, more than the " + std::to_string(file_size_) + "-byte file can hold");
  }
  return Entry{entry, stat.size};
}

uint64_t ZipArchive::size(const std::string& name) const { return find(name).size; }

std::vector<uint8_t> ZipArchive::read(const std::string& name) const {
  const Entry entry = find(name);
  const uint64_t size = entry.size;

  zip_file_t* file = zip_fopen_index(zip_, entry.index, 0);
  if (file == nullptr) {
    throw FormatError("cannot open zip entry " + quoted(name) + ": " + zip_strerror(zip_));
  }
  std::vector<uint8_t> data(static_cast<size_t>(size));
  uint64_t done = 0;
  std::string problem;
  while (done < size) {
    const zip_int64_t n = zip_fread(file, data.data() + done, size - done);
    if (n < 0) {
      problem = zip_file_strerror(file);
      break;
    }
    if (n == 0) {
      problem = "it ends after " + std::to_string(done) + " of " + std::to_string(size) + " bytes";
      break;
    }
    done += static_cast<uint64_t>(n);
  }
  if (problem.empty()) {
    // One more read reaches the end of the entry, which is where libzip checks the CRC.
    uint8_t extra;
    const zip_int64_t n = zip_fread(file, &extra, 1);
    if (n < 0) problem = zip_file_strerror(file);
    if (n > 0) problem = "it is longer than its declared " + std::to_string(size) + " bytes";
  }
  zip_fclose(file);
  if (!problem.empty()) throw FormatError("cannot read zip entry " + quoted(name) + ": " + problem);
  return data;
}

}  // namespace vedet::checkpoint
