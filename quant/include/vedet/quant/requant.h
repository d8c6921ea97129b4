// Rounding and requantisation: the project's one rounding rule.
//
// THE RULE (single rounding, round half toward +infinity):
//   a real value v = acc * M * 2^-n, with acc and M integers and n >= 1, is rounded to
//   floor(v + 1/2), computed exactly as (int64(acc) * M + 2^(n-1)) >> n, in one step from the
//   exact 64-bit product. Ties go up: 2.5 -> 3, -2.5 -> -2, -0.5 -> 0.
// Every requantisation, every rounding shift and every host-side quantisation of a real number
// in vedet uses this rule (host side: round_half_up below). There is no double rounding
// (TFLite's SaturatingRoundingDoublingHighMul followed by RoundingDivideByPOT is NOT used).
//
// Right shifts of negative int64 values are arithmetic (guaranteed by C++20, and by GCC and
// Clang in C++17 as their documented implementation-defined behaviour).
//
// Run-time functions (everything inline in this header) use only integer arithmetic, never
// allocate and never fail; their preconditions are guaranteed by the host-side constructors.
#pragma once

#include <cassert>
#include <cmath>
#include <cstdint>

namespace vedet::quant {

// ---------------------------------------------------------------------------------------------
// Rounding shifts
// ---------------------------------------------------------------------------------------------

// floor(x / 2^n + 1/2) for n in [0, 62]. Precondition (no overflow): x <= INT64_MAX - 2^(n-1),
// which holds for every |x| <= 2^62. n = 0 returns x.
inline int64_t rounding_shift_right(int64_t x, int n) {
  assert(n >= 0 && n <= 62);
  if (n == 0) return x;
  return (x + (int64_t(1) << (n - 1))) >> n;
}

// Same rule for unsigned values and shifts in [1, 63]; precondition x <= 2^63.
inline uint64_t rounding_shift_right_u64(uint64_t x, int n) {
  assert(n >= 1 && n <= 63);
  return (x + (uint64_t(1) << (n - 1))) >> n;
}

// Clamp an int64 to [lo, hi].
inline int64_t clamp_i64(int64_t v, int64_t lo, int64_t hi) {
  return v < lo ? lo : (v > hi ? hi : v);
}

// Index of the highest set bit of x (x != 0): 0 for 1, 62 for 2^62. Portable C++17 (no builtin).
inline int highest_bit(uint64_t x) {
  assert(x != 0);
  int b = 0;
  if (x >> 32) { x >>= 32; b += 32; }
  if (x >> 16) { x >>= 16; b += 16; }
  if (x >> 8) { x >>= 8; b += 8; }
  if (x >> 4) { x >>= 4; b += 4; }
  if (x >> 2) { x >>= 2; b += 2; }
  if (x >> 1) { b += 1; }
  return b;
}

// ---------------------------------------------------------------------------------------------
// QuantMultiplier: a positive real scale s represented as M * 2^-n
// ---------------------------------------------------------------------------------------------
//
// Invariant (enforced by every constructor): either
//   * M in [2^30, 2^31 - 1] and n in [1, 62]  (so s in [2^-32, 2^30)), or
//   * M = 0 (the zero multiplier: every input maps to 0; n is then 62).
// `shift` is the TFLite-style exponent: s = M * 2^(shift - 31), i.e. n = 31 - shift, shift in
// [-31, 30].
//
// Overflow-freedom of requantize_wide: |acc * M| <= 2^31 * (2^31 - 1) < 2^62 and
// 2^(n-1) <= 2^61, so acc * M + 2^(n-1) < 2^63 for every int32 acc.
class QuantMultiplier {
 public:
  static constexpr int32_t kMinMultiplier = int32_t(1) << 30;
  static constexpr int32_t kMaxMultiplier = 0x7fffffff;
  static constexpr int kMinRightShift = 1;
  static constexpr int kMaxRightShift = 62;

  // The zero multiplier.
  constexpr QuantMultiplier() = default;

  // True when (multiplier, shift) satisfies the invariant above.
  static constexpr bool is_valid(int32_t multiplier, int32_t shift) {
    if (multiplier == 0) return true;
    const int64_t n = 31 - int64_t{shift};  // any int32 shift from a file: no overflow
    return multiplier >= kMinMultiplier && n >= kMinRightShift && n <= kMaxRightShift;
  }

  // Checked construction from stored parts (e.g. read from a model file). Returns false and
  // leaves *out untouched when the parts violate the invariant.
  static bool from_parts(int32_t multiplier, int32_t shift, QuantMultiplier* out) {
    if (!is_valid(multiplier, shift)) return false;
    *out = make_unchecked(multiplier, shift);
    return true;
  }

  // For multipliers derived at run time inside this library, whose range is proven where they
  // are built (asserted in debug builds).
  static constexpr QuantMultiplier make_unchecked(int32_t multiplier, int32_t shift) {
    assert(is_valid(multiplier, shift));
    QuantMultiplier m;
    if (multiplier != 0) {
      m.multiplier_ = multiplier;
      m.right_shift_ = 31 - shift;
    }
    return m;
  }

  constexpr int32_t multiplier() const { return multiplier_; }
  constexpr int32_t shift() const { return 31 - right_shift_; }      // TFLite convention
  constexpr int right_shift() const { return right_shift_; }         // n
  constexpr bool is_zero() const { return multiplier_ == 0; }

 private:
  int32_t multiplier_ = 0;
  int32_t right_shift_ = kMaxRightShift;
};

// Host side (uses floating point): M = round_half_up(s * 2^n) with n chosen so that M lies in
// [2^30, 2^31). Exactness: with s = f * 2^e (frexp, f in [0.5, 1)), n = 31 - e and
// M = round_half_up(f * 2^31), an exact operation on the double s; when it rounds up to 2^31
// (the carry case) M becomes 2^30 and n decreases by one. Hence |M * 2^-n - s| <= 2^-(n+1),
// a relative error <= 2^-31.
// Valid scales: s = 0 and every s < 2^-32 give the zero multiplier, which is exact in the sense
// that round_half_up(acc * s) = 0 for every int32 acc when s < 2^-32; 2^-32 <= s < 2^30 gives
// M in [2^30, 2^31); s >= 2^30 (or after carry 2^30 - 2^-2), negative, NaN or infinite scales
// are rejected (returns false, *out untouched).
bool try_quantize_multiplier(double scale, QuantMultiplier* out);

// As try_quantize_multiplier, for scales known to be valid: calls std::abort() otherwise.
QuantMultiplier quantize_multiplier(double scale);

// The real value M * 2^-n (host side, for tests and diagnostics).
double multiplier_to_double(QuantMultiplier m);

// ---------------------------------------------------------------------------------------------
// Requantisation (run time)
// ---------------------------------------------------------------------------------------------

// floor(acc * M / 2^n + 1/2), exact, no saturation. |result| <= 2^61.
inline int64_t requantize_wide(int32_t acc, QuantMultiplier m) {
  return (int64_t(acc) * m.multiplier() + (int64_t(1) << (m.right_shift() - 1))) >>
         m.right_shift();
}

// requantize_wide saturated to [INT32_MIN, INT32_MAX].
inline int32_t requantize(int32_t acc, QuantMultiplier m) {
  return int32_t(clamp_i64(requantize_wide(acc, m), INT32_MIN, INT32_MAX));
}

// clamp(requantize_wide(acc, m) + zero_point, lo, hi), computed exactly in int64 (a fused
// ReLU is lo = zero_point). Preconditions: lo <= hi.
inline int32_t requantize_clamped(int32_t acc, QuantMultiplier m, int32_t zero_point, int32_t lo,
                                  int32_t hi) {
  return int32_t(clamp_i64(requantize_wide(acc, m) + zero_point, lo, hi));
}

// Activation outputs: the full int8 range [-128, 127] with a zero point.
inline int8_t requantize_to_int8(int32_t acc, QuantMultiplier m, int32_t zero_point) {
  return int8_t(requantize_clamped(acc, m, zero_point, -128, 127));
}

// int16 outputs: [-32768, 32767] with a zero point.
inline int16_t requantize_to_int16(int32_t acc, QuantMultiplier m, int32_t zero_point) {
  return int16_t(requantize_clamped(acc, m, zero_point, -32768, 32767));
}

// int64 accumulators (e.g. P*V over many keys with int16 probabilities): the same exact
// floor(acc * M / 2^n + 1/2), saturated to int32, for |acc| < 2^62, without 128-bit products:
// acc = hi 2^31 + lo (0 <= lo < 2^31) and, for n >= 31,
//   floor((hi M 2^31 + lo M + 2^(n-1)) / 2^n) = (hi M + ((lo M + 2^(n-1)) >> 31)) >> (n - 31)
// (nested floors). For n <= 30 the scale is >= 1, so any acc outside int32 saturates.
inline int32_t requantize_i64(int64_t acc, QuantMultiplier m) {
  if (acc >= INT32_MIN && acc <= INT32_MAX) return requantize(int32_t(acc), m);
  const int n = m.right_shift();
  if (n <= 30) return acc > 0 ? INT32_MAX : INT32_MIN;
  const int64_t hi = acc >> 31;           // |hi| < 2^31
  const int64_t lo = acc & 0x7fffffff;    // [0, 2^31)
  const int64_t low_part = lo * m.multiplier() + (int64_t(1) << (n - 1));  // < 2^62 + 2^61
  const int64_t sum = hi * m.multiplier() + (low_part >> 31);               // |.| < 2^62 + 2^32
  return int32_t(clamp_i64(sum >> (n - 31), INT32_MIN, INT32_MAX));
}

inline int8_t requantize_i64_to_int8(int64_t acc, QuantMultiplier m, int32_t zero_point) {
  return int8_t(clamp_i64(int64_t(requantize_i64(acc, m)) + zero_point, -128, 127));
}

// ---------------------------------------------------------------------------------------------
// DualMultiplier: two scales sharing one shift, for sums of two differently scaled terms
// ---------------------------------------------------------------------------------------------
//
// v = a * sa + b * sb is rounded ONCE as (a * Ma + b * Mb + 2^(n-1)) >> n, with Ma, Mb in
// [0, 2^31) and the shift n in [1, 62] chosen so that the larger of Ma, Mb lies in [2^30, 2^31)
// (the smaller keeps fewer significant bits: its relative error is <= 2^-31 of the larger scale).
// Used where two int8 tensors of different scales meet: the residual adds, and K = W (X + P)
// computed as W X + W P with separate scales for features and positional encoding.
// Overflow-freedom: |a|, |b| < 2^30 gives |a Ma + b Mb| < 2^62 and the rounding term <= 2^61.
struct DualMultiplier {
  int32_t ma = 0, mb = 0;
  int32_t n = 62;

  static constexpr bool is_valid(int32_t ma, int32_t mb, int32_t n) {
    return ma >= 0 && mb >= 0 && n >= 1 && n <= 62 &&
           (ma >= (int32_t(1) << 30) || mb >= (int32_t(1) << 30) || (ma == 0 && mb == 0));
  }
};

// floor((a Ma + b Mb) / 2^n + 1/2), exact. Preconditions: |a|, |b| < 2^30.
inline int64_t requantize_dual_wide(int32_t a, int32_t b, DualMultiplier m) {
  return (int64_t(a) * m.ma + int64_t(b) * m.mb + (int64_t(1) << (m.n - 1))) >> m.n;
}

inline int32_t requantize_dual_clamped(int32_t a, int32_t b, DualMultiplier m, int32_t zero_point,
                                       int32_t lo, int32_t hi) {
  return int32_t(clamp_i64(requantize_dual_wide(a, b, m) + zero_point, lo, hi));
}

// Host side: both scales with one shift; false when a scale is negative, not finite, or the
// larger one is outside [2^-32, 2^30) (both below 2^-32: the zero multiplier).
bool try_quantize_dual_multiplier(double sa, double sb, DualMultiplier* out);

// ---------------------------------------------------------------------------------------------
// Host-side quantisation of real numbers (same rule)
// ---------------------------------------------------------------------------------------------

// Weights are int8 symmetric per output channel in [-127, 127] (zero point 0).
constexpr int32_t kWeightMin = -127;
constexpr int32_t kWeightMax = 127;

// floor(x + 1/2), exact for every finite double (no x + 0.5 cancellation error), saturated to
// the int64 range; NaN gives 0.
int64_t round_half_up(double x);

// clamp(round_half_up(x / scale) + zero_point, lo, hi): quantise one real value.
int32_t quantize_value(double x, double scale, int32_t zero_point, int32_t lo, int32_t hi);

// The same into [-128, 127], inline for the runtime's per-frame feature quantisation (a
// frame's features are about 12 M values at full size): for every finite x, scale > 0 and
// zero_point in [-128, 127] it equals quantize_value(x, scale, zero_point, -128, 127)
// (tests/quant/test_requant.cc). Non-finite x gives some value in range (the caller
// rejects the frame).
inline int8_t quantize_to_int8(double x, double scale, int32_t zero_point) {
  double q = x / scale;  // the same IEEE division as quantize_value
  // Beyond +-1024 every result clamps: bounding first keeps the conversion defined (NaN -> -1024).
  q = q > 1024.0 ? 1024.0 : q;
  q = q >= -1024.0 ? q : -1024.0;
  const double f = std::floor(q);  // exact
  const int32_t r = static_cast<int32_t>(f) + (q - f >= 0.5 ? 1 : 0) + zero_point;
  return static_cast<int8_t>(r < -128 ? -128 : (r > 127 ? 127 : r));
}

}  // namespace vedet::quant
