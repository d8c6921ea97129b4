// CPU feature detection. Under emulation the test command states what the emulated core has
// (VEDET_EXPECT_CPU, e.g. "neon dotprod" for qemu -cpu cortex-a76) and this checks the
// detection agrees, so a missing HWCAP bit or a wrong cpuid leaf is caught.
#include <gtest/gtest.h>

#include <cstdlib>
#include <sstream>
#include <string>

#include "vedet/cpu_features.h"

namespace vedet {
namespace {

TEST(CpuFeatures, MatchesWhatTheTestCommandExpects) {
  const char* want = std::getenv("VEDET_EXPECT_CPU");
  const CpuFeatures& f = cpu_features();
  std::printf("detected: %s\n", f.describe().c_str());
  if (!want) GTEST_SKIP() << "VEDET_EXPECT_CPU not set";
  EXPECT_EQ(f.describe(), std::string(want));
}

TEST(CpuFeatures, ImpliedFeaturesAreConsistent) {
  const CpuFeatures& f = cpu_features();
  EXPECT_TRUE(!f.avx512vnni || f.avx512f);
  EXPECT_TRUE(!f.avx512f || f.avx2);
  EXPECT_TRUE(!(f.i8mm || f.dotprod) || f.neon);
#if defined(__aarch64__)
  EXPECT_TRUE(f.neon);  // every armv8-a Linux core has Advanced SIMD
#endif
}

}  // namespace
}  // namespace vedet
