// Shared command-line handling of the tools: --flag value and --flag=value parsing, --help,
// --version, one-line errors, exit codes (1: a file or its content is wrong; 2: bad usage,
// including an output that would replace an input).
//
// Not CLI11 (Debian's libcli11-dev 2.1.2), measured on this project's needs: a translation unit
// with CLI11 takes 18.7 s of CPU to compile against 2.0 s with this header (g++ 12 -O2, a
// two-option program; six tools), and its defaults break the tools' contract: a switch given a
// value (--list-backends=yes) is silently true, a stray word after a one-value flag (--gt a b)
// is reported as "--gt: At Most 1 required but received 2", and a repeated flag as the same.
#pragma once
#include <dirent.h>

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "vedet/host/output_file.h"
#include "vedet/version.h"

namespace vedet {
namespace cli {

struct UsageError {
  std::string what;
};

// --version: run_tool prints "<tool> <version> (git <hash>)" and exits 0.
struct VersionRequest {};

class Args {
 public:
  // flags: names taking one value; multi: names taking one or more values; switches: no value.
  Args(int argc, char** argv, const std::set<std::string>& flags,
       const std::set<std::string>& multi = {}, const std::set<std::string>& switches = {}) {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      if (a == "-h" || a == "--help") {
        help_ = true;
        continue;
      }
      if (a == "--version") throw VersionRequest{};
      if (a.rfind("--", 0) != 0) throw UsageError{"unexpected argument '" + a + "'"};
      // --name=value is --name value.
      const size_t eq = a.find('=');
      const std::string name = a.substr(2, eq == std::string::npos ? std::string::npos : eq - 2);
      const bool inline_value = eq != std::string::npos;
      if (switches.count(name)) {
        if (inline_value) throw UsageError{"--" + name + " takes no value"};
        values_[name].push_back("1");
      } else if (flags.count(name)) {
        if (values_.count(name)) throw UsageError{"--" + name + " given twice"};
        if (inline_value) {
          values_[name].push_back(a.substr(eq + 1));
          continue;
        }
        if (i + 1 >= argc) throw UsageError{"--" + name + " needs a value"};
        values_[name].push_back(argv[++i]);
      } else if (multi.count(name)) {
        bool any = false;
        if (inline_value) {
          values_[name].push_back(a.substr(eq + 1));
          any = true;
        }
        while (i + 1 < argc && std::string(argv[i + 1]).rfind("--", 0) != 0) {
          values_[name].push_back(argv[++i]);
          any = true;
        }
        if (!any) throw UsageError{"--" + name + " needs at least one value"};
      } else {
        throw UsageError{"unknown flag '--" + name + "'"};
      }
    }
  }
  bool help() const { return help_; }
  bool has(const std::string& n) const { return values_.count(n) != 0; }
  std::string get(const std::string& n, const std::string& fallback = "") const {
    auto it = values_.find(n);
    return it == values_.end() ? fallback : it->second.front();
  }
  std::string need(const std::string& n) const {
    if (!has(n)) throw UsageError{"--" + n + " is required"};
    return get(n);
  }
  const std::vector<std::string>& all(const std::string& n) const {
    static const std::vector<std::string> none;
    auto it = values_.find(n);
    return it == values_.end() ? none : it->second;
  }
  int get_int(const std::string& n, int fallback) const {
    if (!has(n)) return fallback;
    const std::string v = get(n);
    char* end = nullptr;
    const long x = std::strtol(v.c_str(), &end, 10);
    if (v.empty() || *end != '\0' || x < 0 || x > 4096)
      throw UsageError{"--" + n + " must be a small non-negative integer, got '" + v + "'"};
    return static_cast<int>(x);
  }

 private:
  std::map<std::string, std::vector<std::string>> values_;
  bool help_ = false;
};

// An output directory flag and the files the tool writes into it.
struct OutputDir {
  std::string flag;
  std::vector<std::string> files;
};

// Before anything is read: refuses (SameFileError, exit 2) an output file flag whose path is the
// same file as an input flag's, or two outputs naming one file (the known files of output
// directories included); then protects every input from being replaced by any later write
// (files whose names are only known later, e.g. --dump-stages, are checked when written).
inline void check_outputs(const Args& a, const std::vector<std::string>& input_flags,
                          const std::vector<std::string>& output_flags,
                          const std::vector<OutputDir>& output_dirs = {}) {
  std::vector<NamedPath> in, out;
  std::vector<std::string> paths;
  for (const std::string& f : input_flags)
    for (const std::string& p : a.all(f)) {
      in.push_back({f, p});
      paths.push_back(p);
    }
  for (const std::string& f : output_flags)
    for (const std::string& p : a.all(f)) out.push_back({f, p});
  for (const OutputDir& d : output_dirs)
    for (const std::string& dir : a.all(d.flag))
      for (const std::string& name : d.files) out.push_back({d.flag, dir + "/" + name});
  const std::string problem = same_file_problem(in, out);
  if (!problem.empty()) throw SameFileError(problem);
  protect_inputs(paths);
}

// The regular files of a directory (for the same-file check); a missing directory is reported
// when its files are read.
inline std::vector<std::string> directory_files(const std::string& dir) {
  std::vector<std::string> out;
  if (DIR* d = opendir(dir.c_str())) {
    while (const dirent* e = readdir(d)) {
      const std::string name = e->d_name;
      if (name != "." && name != "..") out.push_back(dir + "/" + name);
    }
    closedir(d);
  }
  return out;
}

// Input directory flags (every file of each directory counts as an input, since which ones are
// read is known only later): refuses an output that is one of them (SameFileError).
inline void check_input_dirs(const Args& a, const std::vector<std::string>& dir_flags,
                             const std::vector<std::string>& output_flags) {
  for (const std::string& flag : dir_flags)
    for (const std::string& dir : a.all(flag)) {
      std::vector<NamedPath> in, out;
      for (const std::string& p : directory_files(dir)) in.push_back({flag, p});
      for (const std::string& o : output_flags)
        for (const std::string& p : a.all(o)) out.push_back({o, p});
      const std::string problem = same_file_problem(in, out);
      if (!problem.empty()) throw SameFileError(problem);
    }
}

// Runs a tool's body and turns what it throws into the exit codes, each with one line on
// stderr: usage errors and outputs that would replace an input exit 2, everything else 1.
// Temporaries of unfinished outputs are removed on SIGINT, SIGTERM and SIGHUP.
template <class Body>
int run_tool(const char* tool, Body&& body) {
  install_output_cleanup_on_signals();
  try {
    return body();
  } catch (const VersionRequest&) {
    std::printf("%s %s\n", tool, vedet::version_line());
    return 0;
  } catch (const UsageError& e) {
    std::fprintf(stderr, "%s: %s (see %s --help)\n", tool, e.what.c_str(), tool);
    return 2;
  } catch (const SameFileError& e) {
    std::fprintf(stderr, "%s: error: %s\n", tool, e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: error: %s\n", tool, e.what());
    return 1;
  }
}

}  // namespace cli
}  // namespace vedet
