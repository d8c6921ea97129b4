// Shared by the reader fuzz targets: the input as a file the readers open by path, and the
// contract every reader keeps on a bad file.
#pragma once
#include <sys/mman.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "vedet/error.h"

namespace vedet {
namespace fuzz {

// The fuzz input as an in-memory file (memfd), opened by its /proc/self/fd path.
class MemFile {
 public:
  MemFile(const uint8_t* data, size_t size) {
    fd_ = ::memfd_create("vedet-fuzz", MFD_CLOEXEC);
    if (fd_ < 0) std::abort();
    size_t done = 0;
    while (done < size) {
      const ssize_t w = ::write(fd_, data + done, size - done);
      if (w <= 0) std::abort();
      done += static_cast<size_t>(w);
    }
    path_ = "/proc/self/fd/" + std::to_string(fd_);
  }
  ~MemFile() { ::close(fd_); }
  MemFile(const MemFile&) = delete;
  MemFile& operator=(const MemFile&) = delete;
  const std::string& path() const { return path_; }

 private:
  int fd_ = -1;
  std::string path_;
};

// A refused file: one line that starts with the file's path. Anything else (another exception
// type escaping, a message without the file, a multi-line message) is a finding.
inline void check_refusal(const Error& e, const std::string& path) {
  const std::string m = e.what();
  if (m.rfind(path + ": ", 0) != 0 || m.find('\n') != std::string::npos) {
    std::fprintf(stderr, "refusal does not name the file in one line: \"%s\"\n", m.c_str());
    std::abort();
  }
}

// Runs `read(path)` on the input; vedet::Error is the only way out besides success.
template <class Read>
int read_or_refuse(const uint8_t* data, size_t size, Read&& read) {
  MemFile f(data, size);
  try {
    read(f.path());
  } catch (const Error& e) {
    check_refusal(e, f.path());
  }
  return 0;
}

}  // namespace fuzz
}  // namespace vedet
