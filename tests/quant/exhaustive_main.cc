// Exhaustive checks, too slow for the regular suite (about 95 s natively; ctest label
// "exhaustive", not "quant"):
//   * fixed_reciprocal: every 31-bit mantissa a in [2^30, 2^31) equals integer division
//     round_half_up(2^61 / a); every input reduces to one of these, so this covers all inputs.
//   * fixed_rsqrt: every Q2.30 mantissa A (x in [2^30, 2^32)): max |mantissa - 2^e / sqrt(x)|.
//   * fixed_exp_q26 / exp2_neg_q26: every int32 input <= 0 against double exp / exp2.
//   * softmax_exp2 (the softmax's exponential): every u in [0, 2^31] for P = 32767 and 127,
//     against P 2^(-u / 2^26) in double, with softmax.h's bound 1/2 + 2^-b + 4e-6 P.
// Prints the measured maxima and fails if a documented bound is exceeded.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <initializer_list>

#include "vedet/quant/fixed_exp.h"
#include "vedet/quant/fixed_recip.h"
#include "vedet/quant/softmax.h"

using namespace vedet::quant;

int main() {
  int failures = 0;

  int64_t recip_bad = 0;
  for (int64_t a = int64_t(1) << 30; a < (int64_t(1) << 31); ++a) {
    const FixedPoint r = fixed_reciprocal(a);
    const uint64_t want = a == (int64_t(1) << 30)
                              ? (uint64_t(1) << 30)
                              : ((uint64_t(1) << 62) + uint64_t(a)) / (2 * uint64_t(a));
    const int want_exp = a == (int64_t(1) << 30) ? 60 : 61;
    if (uint64_t(r.mantissa) != want || r.exponent != want_exp) ++recip_bad;
  }
  std::printf("fixed_reciprocal, all 2^30 mantissas: %lld mismatches vs integer division\n",
              (long long)recip_bad);
  failures += recip_bad != 0;

  double rsqrt_worst = 0.0;
  for (int64_t x = int64_t(1) << 30; x < (int64_t(1) << 32); ++x) {
    const FixedPoint r = fixed_rsqrt(x);
    const double ref = std::ldexp(1.0, r.exponent) / std::sqrt(double(x));
    rsqrt_worst = std::fmax(rsqrt_worst, std::fabs(double(r.mantissa) - ref));
  }
  std::printf("fixed_rsqrt, all Q2.30 mantissas: max error %.6f mantissa units (bound 1)\n",
              rsqrt_worst);
  failures += !(rsqrt_worst <= 1.0);

  double exp_worst = 0.0, exp2_worst = 0.0;
  for (int64_t x = 0; x >= INT32_MIN; --x) {
    const double real = std::ldexp(double(x), -26);
    exp_worst = std::fmax(exp_worst,
                          std::fabs(fixed_exp_q26(int32_t(x)) - std::ldexp(std::exp(real), 30)));
    exp2_worst = std::fmax(exp2_worst,
                           std::fabs(exp2_neg_q26(int32_t(x)) - std::ldexp(std::exp2(real), 30)));
  }
  std::printf("fixed_exp_q26, all int32 <= 0: max error %.6f lsb of Q1.30 (bound 1)\n", exp_worst);
  std::printf("exp2_neg_q26, all int32 <= 0: max error %.6f lsb of Q1.30 (bound 1)\n", exp2_worst);
  failures += !(exp_worst < 1.0) + !(exp2_worst < 1.0);

  for (int32_t one : {32767, 127}) {
    double worst = 0.0;
    for (uint64_t u = 0; u <= (uint64_t(1) << 31); ++u) {
      const double ref = one * std::exp2(-std::ldexp(double(u), -26));
      worst = std::fmax(worst, std::fabs(softmax_exp2(uint32_t(u), one) - ref));
    }
    const double bound = 0.5 + std::ldexp(1.0, -softmax_table_shift(one)) + 4e-6 * one;
    std::printf("softmax_exp2 P=%d, every u in [0, 2^31]: max |e - P 2^-x| %.6f (bound %.6f)\n",
                one, worst, bound);
    failures += !(worst <= bound);
  }
  return failures == 0 ? 0 : 1;
}
