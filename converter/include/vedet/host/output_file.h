// Output files of the tools and the host library: never half-written, never over an input.
//
// Every file is written to a temporary in the target's own directory, flushed to disk and
// renamed over the target only when complete, so a failure (full disk, a size limit, a signal)
// leaves the previous file as it was. Files the caller declared as inputs are never replaced.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "vedet/error.h"

namespace vedet {

// An output that would replace an input, or two outputs naming one file: a usage problem
// (the tools exit with status 2), raised before anything is written.
class SameFileError : public Error {
 public:
  using Error::Error;
};

// Declares the files no output of this process may replace (the tool's inputs). Paths that
// do not exist are ignored; the comparison is by device and inode, so symbolic and hard links
// to an input are caught too.
void protect_inputs(const std::vector<std::string>& paths);

// The input that `path` is the same file as, or "" (path missing, or not a protected input).
std::string protected_input_at(const std::string& path);

// Writes `size` bytes to `path` atomically (see above). A symbolic link is followed, dangling or
// not: the file it points to is written and the link kept. A character device or pipe
// (/dev/null) and the caller's descriptors (/dev/stdout, /dev/fd/N) are written directly. A file
// the caller may not write is refused, as a plain open would. Throws SameFileError when `path`
// is a protected input, Error when the file cannot be written; in both cases the previous file
// is unchanged and no temporary remains. The directory is fsynced after the rename.
void write_file_atomic(const std::string& path, const void* data, size_t size);
inline void write_file_atomic(const std::string& path, const std::string& bytes) {
  write_file_atomic(path, bytes.data(), bytes.size());
}

// Installs handlers for SIGINT, SIGTERM, SIGHUP and SIGXFSZ that remove the temporaries of writes in
// progress and then end the process by the same signal (the default action). A signal ignored
// when it is called stays ignored. The tools call it
// first thing; a library user that has its own handlers can call cleanup_temporaries_now().
void install_output_cleanup_on_signals();
void cleanup_temporaries_now();  // async-signal-safe

// The tools' check before reading anything: no output file is the same file as an input, and
// no two outputs name the same file. Each entry is (flag, path). Returns "" or the problem in
// one line.
struct NamedPath {
  std::string flag;
  std::string path;
};
std::string same_file_problem(const std::vector<NamedPath>& inputs,
                              const std::vector<NamedPath>& outputs);

}  // namespace vedet
