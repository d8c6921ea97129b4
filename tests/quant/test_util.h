// Helpers shared by the quant tests: independent exact references (no code under test).
#pragma once

#include <cstdint>
#include <cstdio>
#include <random>

namespace vedet::quant::qtest {

// floor(a / b) for b > 0, exact.
inline __int128 floor_div(__int128 a, __int128 b) {
  __int128 q = a / b;
  if (a % b != 0 && a < 0) q -= 1;
  return q;
}

// Exact floor(acc * m / 2^n + 1/2) by rational arithmetic (no shifts of negative numbers),
// saturated to the int64 range (so that a later clamp to int32 stays exact).
inline int64_t ref_round_mul(int64_t acc, int64_t m, int n) {
  const __int128 num = __int128(acc) * m;
  const __int128 den = __int128(1) << n;
  const __int128 r = floor_div(2 * num + den, 2 * den);
  if (r > __int128(INT64_MAX)) return INT64_MAX;
  if (r < __int128(INT64_MIN)) return INT64_MIN;
  return int64_t(r);
}

inline int64_t ref_clamp(int64_t v, int64_t lo, int64_t hi) {
  return v < lo ? lo : (v > hi ? hi : v);
}

// Measured bounds are printed so that quant/README.md can quote them.
inline void report(const char* what, double value) {
  std::printf("[measured] %s = %.6g\n", what, value);
}

}  // namespace vedet::quant::qtest
