// Output files: written whole or not at all, never over a protected input, no temporary left.
#include <dirent.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <cstdlib>
#include <cstdio>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "vedet/host/output_file.h"

namespace vedet {
namespace {

// A fresh directory per test.
std::string fresh_dir(const std::string& name) {
  const std::string d = ::testing::TempDir() + "vedet_output_file_" + name + "_" +
                        std::to_string(::getpid());
  std::system(("rm -rf '" + d + "'").c_str());
  EXPECT_EQ(::mkdir(d.c_str(), 0755), 0) << d;
  return d;
}

std::string read(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

void put(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

std::vector<std::string> entries(const std::string& dir) {
  std::vector<std::string> out;
  DIR* d = ::opendir(dir.c_str());
  if (!d) return out;
  while (dirent* e = ::readdir(d)) {
    const std::string n = e->d_name;
    if (n != "." && n != "..") out.push_back(n);
  }
  ::closedir(d);
  std::sort(out.begin(), out.end());
  return out;
}

TEST(OutputFile, CreatesAndReplacesWholeFiles) {
  const std::string d = fresh_dir("replace");
  const std::string p = d + "/out.json";
  write_file_atomic(p, std::string("first"));
  EXPECT_EQ(read(p), "first");
  ::chmod(p.c_str(), 0640);
  write_file_atomic(p, std::string("second, longer"));
  EXPECT_EQ(read(p), "second, longer");
  struct stat st;
  ASSERT_EQ(::stat(p.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0640u) << "the replaced file keeps its permissions";
  write_file_atomic(p, std::string());
  EXPECT_EQ(read(p), "");
  EXPECT_EQ(entries(d), std::vector<std::string>{"out.json"}) << "no temporary left";
}

TEST(OutputFile, FollowsASymbolicLinkAndKeepsIt) {
  const std::string d = fresh_dir("symlink");
  put(d + "/real.json", "old");
  ASSERT_EQ(::symlink("real.json", (d + "/link.json").c_str()), 0);
  write_file_atomic(d + "/link.json", std::string("new"));
  EXPECT_EQ(read(d + "/real.json"), "new");
  struct stat st;
  ASSERT_EQ(::lstat((d + "/link.json").c_str(), &st), 0);
  EXPECT_TRUE(S_ISLNK(st.st_mode)) << "the link is kept, its target replaced";
  EXPECT_EQ(entries(d), (std::vector<std::string>{"link.json", "real.json"}));
}

TEST(OutputFile, DanglingSymbolicLinkCreatesItsTarget) {
  const std::string d = fresh_dir("dangling");
  ASSERT_EQ(::symlink("sub/new.json", (d + "/link.json").c_str()), 0);
  ASSERT_EQ(::mkdir((d + "/sub").c_str(), 0755), 0);
  write_file_atomic(d + "/link.json", std::string("through the link"));
  EXPECT_EQ(read(d + "/sub/new.json"), "through the link");
  struct stat st;
  ASSERT_EQ(::lstat((d + "/link.json").c_str(), &st), 0);
  EXPECT_TRUE(S_ISLNK(st.st_mode)) << "the link is kept";
  EXPECT_EQ(entries(d + "/sub"), std::vector<std::string>{"new.json"});
}

TEST(OutputFile, ReadOnlyFileIsNotReplaced) {
  if (::geteuid() == 0) GTEST_SKIP() << "root may write any file (access(W_OK) is true)";
  const std::string d = fresh_dir("readonly");
  const std::string p = d + "/locked.json";
  put(p, "keep me");
  ASSERT_EQ(::chmod(p.c_str(), 0444), 0);
  try {
    write_file_atomic(p, std::string("replaced"));
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(p + ": cannot write", 0), 0u) << e.what();
  }
  EXPECT_EQ(read(p), "keep me");
}

TEST(OutputFile, RefusesProtectedInputsThroughLinks) {
  const std::string d = fresh_dir("protect");
  const std::string in = d + "/features.npy";
  put(in, "input bytes");
  ASSERT_EQ(::link(in.c_str(), (d + "/hard.npy").c_str()), 0);
  ASSERT_EQ(::symlink("features.npy", (d + "/soft.npy").c_str()), 0);
  protect_inputs({in, d + "/missing.npy"});
  for (const std::string& p : {in, d + "/hard.npy", d + "/soft.npy", d + "/./features.npy"}) {
    bool refused = false;
    try {
      write_file_atomic(p, std::string("clobber"));
    } catch (const SameFileError& e) {
      refused = true;
      const std::string m = e.what();
      EXPECT_EQ(m.rfind(p + ": ", 0), 0u) << m;
      EXPECT_NE(m.find("same file as the input"), std::string::npos) << m;
      EXPECT_EQ(m.find('\n'), std::string::npos) << m;
    }
    EXPECT_TRUE(refused) << p;
  }
  EXPECT_EQ(read(in), "input bytes");
  EXPECT_EQ(protected_input_at(d + "/hard.npy"), in);
  EXPECT_EQ(protected_input_at(d + "/other.npy"), "");
  write_file_atomic(d + "/other.npy", std::string("fine"));  // not an input
  EXPECT_EQ(read(d + "/other.npy"), "fine");
}

TEST(OutputFile, SameFileProblemNamesBothFlags) {
  const std::string d = fresh_dir("problem");
  put(d + "/ck.pth", "checkpoint");
  ASSERT_EQ(::link((d + "/ck.pth").c_str(), (d + "/ck_hard.pth").c_str()), 0);
  ASSERT_EQ(::symlink("ck.pth", (d + "/ck_soft.pth").c_str()), 0);
  const std::vector<NamedPath> in = {{"checkpoint", d + "/ck.pth"}, {"config", d + "/none.json"}};
  EXPECT_EQ(same_file_problem(in, {{"out", d + "/new.vdet"}}), "");
  for (const std::string& o : {d + "/ck.pth", d + "/ck_hard.pth", d + "/ck_soft.pth"}) {
    const std::string m = same_file_problem(in, {{"out", o}});
    EXPECT_EQ(m, "--out '" + o + "' is the same file as --checkpoint '" + d +
                     "/ck.pth'; refusing to overwrite an input");
  }
  // Two outputs naming one file, existing or not yet.
  EXPECT_EQ(same_file_problem(in, {{"out", d + "/a.png"}, {"bev", d + "/./a.png"}}),
            "--out and --bev name the same file '" + d + "/./a.png'");
  EXPECT_EQ(same_file_problem(in, {{"out", d + "/a.png"}, {"bev", d + "/b.png"}}), "");
  // Devices are nothing an output replaces: the same one twice is fine.
  EXPECT_EQ(same_file_problem(in, {{"out", "/dev/null"}, {"bev", "/dev/null"}}), "");
}

TEST(OutputFile, FailedWriteLeavesThePreviousFileAndNoTemporary) {
  const std::string d = fresh_dir("failure");
  const std::string p = d + "/model.vdet";
  put(p, "the previous model");
  // In a child: a 4 KiB file-size limit, SIGXFSZ ignored, so the write fails with EFBIG.
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    std::signal(SIGXFSZ, SIG_IGN);
    struct rlimit lim = {4096, 4096};
    ::setrlimit(RLIMIT_FSIZE, &lim);
    try {
      write_file_atomic(p, std::string(100000, 'x'));
    } catch (const Error& e) {
      const std::string m = e.what();
      _exit(m.rfind(p + ": write failed", 0) == 0 && m.find("unchanged") != std::string::npos ? 3 : 4);
    }
    _exit(5);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 3) << "the error names the file and says it is unchanged";
  EXPECT_EQ(read(p), "the previous model");
  EXPECT_EQ(entries(d), std::vector<std::string>{"model.vdet"});
}

TEST(OutputFile, SignalInTheMiddleOfAWriteRemovesTheTemporary) {
  const std::string d = fresh_dir("signal");
  const std::string p = d + "/model.vdet";
  put(p, "the previous model");
  // In a child with the cleanup handlers: the file-size limit raises SIGXFSZ in mid-write.
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    std::signal(SIGXFSZ, SIG_DFL);
    install_output_cleanup_on_signals();
    struct rlimit lim = {4096, 4096};
    ::setrlimit(RLIMIT_FSIZE, &lim);
    try {
      write_file_atomic(p, std::string(100000, 'x'));
    } catch (...) {
    }
    _exit(0);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status)) << "ends by the signal, as without a handler";
  EXPECT_EQ(WTERMSIG(status), SIGXFSZ);
  EXPECT_EQ(read(p), "the previous model");
  EXPECT_EQ(entries(d), std::vector<std::string>{"model.vdet"});
}

TEST(OutputFile, MissingDirectoryAndDirectoryTargetAreErrors) {
  const std::string d = fresh_dir("errors");
  try {
    write_file_atomic(d + "/no/such/dir/x.json", std::string("x"));
    ADD_FAILURE() << "no error";
  } catch (const SameFileError&) {
    ADD_FAILURE() << "wrong error type";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(d + "/no/such/dir/x.json: cannot create file", 0), 0u)
        << e.what();
  }
  try {
    write_file_atomic(d, std::string("x"));
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), d + ": is a directory");
  }
}

TEST(OutputFile, DevicesAreWrittenDirectly) {
  write_file_atomic("/dev/null", std::string("discarded"));
  try {
    write_file_atomic("/dev/full", std::string("x"));
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("/dev/full: write failed", 0), 0u) << e.what();
  }
  struct stat st;
  ASSERT_EQ(::stat("/dev/full", &st), 0);
  EXPECT_TRUE(S_ISCHR(st.st_mode)) << "the device is never replaced";
}

}  // namespace
}  // namespace vedet
