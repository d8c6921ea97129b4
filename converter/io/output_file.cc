#include "vedet/host/output_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <climits>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <chrono>
#include <mutex>

namespace vedet {
namespace {

struct FileKey {
  dev_t dev;
  ino_t ino;
  std::string path;
};

// SIGXFSZ too: a file-size limit hit in the middle of a write ends the process by default.
constexpr int kCleanupSignals[] = {SIGINT, SIGTERM, SIGHUP, SIGXFSZ};

std::mutex g_inputs_mutex;
std::vector<FileKey> g_inputs;

// Temporaries of writes in progress, for the signal handler: fixed storage, no allocation.
constexpr int kSlots = 16;
struct TempSlot {
  std::atomic<int> used{0};
  char path[PATH_MAX + 1];
};
TempSlot g_temps[kSlots];

int claim_slot(const std::string& path) {
  if (path.size() > PATH_MAX) return -1;
  for (int i = 0; i < kSlots; ++i) {
    int expected = 0;
    if (g_temps[i].used.compare_exchange_strong(expected, 2)) {  // 2: being filled
      std::memcpy(g_temps[i].path, path.c_str(), path.size() + 1);
      g_temps[i].used.store(1);
      return i;
    }
  }
  return -1;
}

void release_slot(int i) {
  if (i >= 0) g_temps[i].used.store(0);
}

void on_signal(int sig) {
  cleanup_temporaries_now();
  std::signal(sig, SIG_DFL);
  std::raise(sig);
}

std::string dirname_of(const std::string& p) {
  const size_t s = p.find_last_of('/');
  if (s == std::string::npos) return ".";
  if (s == 0) return "/";
  return p.substr(0, s);
}

std::string basename_of(const std::string& p) {
  const size_t s = p.find_last_of('/');
  return s == std::string::npos ? p : p.substr(s + 1);
}

// The file a write to `path` replaces: symbolic links followed; for a file not yet there, its
// directory resolved. Unresolvable paths are returned as given.
std::string resolved_target(const std::string& path) {
  char buf[PATH_MAX + 1];
  if (::realpath(path.c_str(), buf)) return buf;
  std::string p = path;
  // A dangling symbolic link: the file it names is created, the link kept.
  for (int hops = 0; hops < 40; ++hops) {
    struct stat lst;
    if (::lstat(p.c_str(), &lst) != 0 || !S_ISLNK(lst.st_mode)) break;
    const ssize_t n = ::readlink(p.c_str(), buf, PATH_MAX);
    if (n <= 0) break;
    const std::string to(buf, static_cast<size_t>(n));
    p = to[0] == '/' ? to : dirname_of(p) + "/" + to;
  }
  const std::string dir = dirname_of(p);
  if (::realpath(dir.c_str(), buf)) return std::string(buf) + "/" + basename_of(p);
  return p;
}

std::string errno_text(int e) { return std::strerror(e); }

// /dev/stdout, /dev/fd/N, /proc/self/fd/N: the caller's descriptor, written in place.
bool names_a_descriptor(const std::string& p) {
  return p == "/dev/stdout" || p == "/dev/stderr" || p.rfind("/dev/fd/", 0) == 0 ||
         p.rfind("/proc/self/fd/", 0) == 0;
}

// 12 random letters for a temporary's name (the caller retries on a collision).
std::string random_suffix() {
  static std::atomic<uint64_t> counter{0};
  uint64_t x = (static_cast<uint64_t>(::getpid()) << 32) ^
               static_cast<uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count()) ^
               (counter.fetch_add(1) * 0x9E3779B97F4A7C15ull);
  std::string s;
  for (int i = 0; i < 12; ++i) {
    x ^= x >> 33;
    x *= 0xff51afd7ed558ccdull;
    x ^= x >> 29;
    s += static_cast<char>('a' + x % 26);
  }
  return s;
}

bool write_all(int fd, const char* p, size_t n, int* err) {
  while (n > 0) {
    const ssize_t w = ::write(fd, p, n);
    if (w < 0) {
      if (errno == EINTR) continue;
      *err = errno;
      return false;
    }
    p += w;
    n -= static_cast<size_t>(w);
  }
  return true;
}

mode_t creation_mode() {
  static const mode_t mode = [] {
    const mode_t mask = ::umask(0);
    ::umask(mask);
    return static_cast<mode_t>(0666 & ~mask);
  }();
  return mode;
}

}  // namespace

void protect_inputs(const std::vector<std::string>& paths) {
  std::lock_guard<std::mutex> lock(g_inputs_mutex);
  for (const std::string& p : paths) {
    struct stat st;
    if (::stat(p.c_str(), &st) == 0) g_inputs.push_back({st.st_dev, st.st_ino, p});
  }
}

std::string protected_input_at(const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) return "";
  std::lock_guard<std::mutex> lock(g_inputs_mutex);
  for (const FileKey& k : g_inputs)
    if (k.dev == st.st_dev && k.ino == st.st_ino) return k.path;
  return "";
}

void cleanup_temporaries_now() {
  for (TempSlot& s : g_temps)
    if (s.used.load() == 1) ::unlink(s.path);
}

void install_output_cleanup_on_signals() {
  (void)creation_mode();  // reads the umask (umask() sets it too) while no other thread runs
  for (int sig : kCleanupSignals) {
    // A signal ignored at start stays ignored (nohup; a parent that ignores SIGXFSZ wants EFBIG).
    struct sigaction old;
    if (::sigaction(sig, nullptr, &old) == 0 && old.sa_handler == SIG_IGN) continue;
    struct sigaction sa;
    std::memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    ::sigaction(sig, &sa, nullptr);
  }
}

void write_file_atomic(const std::string& path, const void* data, size_t size) {
  const std::string input = protected_input_at(path);
  if (!input.empty())
    throw SameFileError(path, "is the same file as the input '" + input +
                                  "'; refusing to replace an input");
  struct stat st;
  const bool exists = ::stat(path.c_str(), &st) == 0;
  if (exists && S_ISDIR(st.st_mode)) throw Error(path, "is a directory");
  if ((exists && !S_ISREG(st.st_mode)) || names_a_descriptor(path)) {
    // A device, a pipe, or a descriptor the caller redirected (/dev/stdout > file): nothing to
    // replace, written where it points.
    const int fd = ::open(path.c_str(), O_WRONLY | O_CLOEXEC | (exists ? 0 : O_CREAT), 0666);
    if (fd < 0) throw Error(path, "cannot open for writing: " + errno_text(errno));
    int err = 0;
    const bool ok = write_all(fd, static_cast<const char*>(data), size, &err);
    if (::close(fd) != 0 && ok) err = errno;
    if (!ok || err) throw Error(path, "write failed: " + errno_text(err));
    return;
  }
  // A file the caller may not write stays as it is (rename would only need the directory).
  if (exists && ::access(path.c_str(), W_OK) != 0)
    throw Error(path, "cannot write: " + errno_text(errno));
  const std::string target = resolved_target(path);
  const std::string dir = dirname_of(target);
  const std::string stem = dir + "/." + basename_of(target) + ".tmp-";
  // The temporary's name is in a cleanup slot before the file can exist (O_EXCL), so a signal
  // on any thread at any moment finds it; without a free slot the write is refused.
  int slot = -1, fd = -1;
  for (int attempt = 0; attempt < 100 && fd < 0; ++attempt) {
    const std::string name = stem + random_suffix();
    slot = claim_slot(name);
    if (slot < 0) throw Error(path, "cannot create file: too many outputs written at once");
    fd = ::open(name.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
    if (fd < 0) {
      const int e = errno;
      release_slot(slot);
      if (e != EEXIST) throw Error(path, "cannot create file: " + errno_text(e));
    }
  }
  if (fd < 0) throw Error(path, "cannot create file: no free temporary name");
  const std::string tmp = g_temps[slot].path;
  int err = 0;
  bool ok = write_all(fd, static_cast<const char*>(data), size, &err);
  if (ok && ::fchmod(fd, exists ? (st.st_mode & 07777) : creation_mode()) != 0) {
    ok = false;
    err = errno;
  }
  if (ok && ::fsync(fd) != 0) {
    ok = false;
    err = errno;
  }
  if (::close(fd) != 0 && ok) {
    ok = false;
    err = errno;
  }
  if (ok && ::rename(tmp.c_str(), target.c_str()) != 0) {
    ok = false;
    err = errno;
  }
  if (!ok) {
    ::unlink(tmp.c_str());
    release_slot(slot);
    throw Error(path, "write failed: " + errno_text(err) + " (the previous file is unchanged)");
  }
  release_slot(slot);
  // The rename itself survives a crash once the directory is on disk.
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
}

std::string same_file_problem(const std::vector<NamedPath>& inputs,
                              const std::vector<NamedPath>& outputs) {
  // Devices and pipes (/dev/null twice, /dev/stdout) are nothing an output replaces.
  const auto is_special = [](const std::string& p) {
    struct stat st;
    return names_a_descriptor(p) || (::stat(p.c_str(), &st) == 0 && !S_ISREG(st.st_mode));
  };
  for (size_t o = 0; o < outputs.size(); ++o) {
    const NamedPath& out = outputs[o];
    if (is_special(out.path)) continue;
    struct stat so;
    const bool out_exists = ::stat(out.path.c_str(), &so) == 0;
    if (out_exists)
      for (const NamedPath& in : inputs) {
        struct stat si;
        if (::stat(in.path.c_str(), &si) == 0 && si.st_dev == so.st_dev && si.st_ino == so.st_ino)
          return "--" + out.flag + " '" + out.path + "' is the same file as --" + in.flag + " '" +
                 in.path + "'; refusing to overwrite an input";
      }
    for (size_t p = 0; p < o; ++p)
      if (resolved_target(outputs[p].path) == resolved_target(out.path))
        return "--" + outputs[p].flag + " and --" + out.flag + " name the same file '" +
               out.path + "'";
  }
  return "";
}

}  // namespace vedet
