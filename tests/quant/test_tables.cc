// The generated integer tables: every entry against an independent double computation.
#include <gtest/gtest.h>

#include <cmath>

#include "vedet/quant/tables.h"

namespace vedet::quant::detail {
namespace {

// Entries are round-half-up of the real value; double gives the real value to ~2^-22 absolute
// here, far closer than any entry is to a tie (checked: the distance to a tie is > 1e-5).
void expect_rounded(int64_t entry, double real, const char* what, int i) {
  EXPECT_EQ(entry, int64_t(std::floor(real + 0.5))) << what << "[" << i << "] real " << real;
  EXPECT_GT(std::fabs(real - std::floor(real) - 0.5), 1e-5) << what << "[" << i << "]";
}

TEST(Tables, Exp2Table) {
  for (int i = 0; i < 64; ++i) {
    expect_rounded(kExp2Table[i], std::ldexp(std::exp2(-i / 64.0), 31), "kExp2Table", i);
  }
  EXPECT_EQ(kExp2Table[0], 1u << 31);
}

TEST(Tables, Exp2Polynomial) {
  const double ln2 = std::log(2.0);
  const double fact[] = {1, 1, 2, 6, 24};
  for (int k = 1; k <= 4; ++k) {
    expect_rounded(kExp2Poly[k - 1], std::ldexp(std::pow(ln2, k) / fact[k], 36), "kExp2Poly", k);
  }
  expect_rounded(kLog2eQ31, std::ldexp(1.0 / std::log(2.0), 31), "kLog2eQ31", 0);
}

TEST(Tables, NewtonSeeds) {
  for (int i = 0; i < 128; ++i) {
    expect_rounded(kRecipTable[i], std::ldexp(1.0 / (1.0 + (i + 0.5) / 128.0), 31), "kRecipTable", i);
  }
  for (int i = 0; i < 192; ++i) {
    expect_rounded(kRsqrtTable[i], std::ldexp(1.0 / std::sqrt((64 + i + 0.5) / 64.0), 31),
                   "kRsqrtTable", i);
  }
}

}  // namespace
}  // namespace vedet::quant::detail
