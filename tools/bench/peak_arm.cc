// aarch64 peaks: smlal (NEON, int16: 8 multiply-adds per pair), sdot (dotprod: 16 int8) and
// smmla (i8mm: 32 int8). The fast loops carry their own target attribute; the file is built for
// the armv8-a baseline.
#include <arm_neon.h>

#include <cstdint>

namespace vedet {
namespace bench {

uint64_t peak_neon(uint64_t iterations) {
  int32x4_t acc[12];
  for (auto& a : acc) a = vdupq_n_s32(0);
  int16x8_t x = vdupq_n_s16(3), y = vdupq_n_s16(-2);
  for (uint64_t i = 0; i < iterations; ++i) {
    asm volatile("" : "+w"(x), "+w"(y));
    for (int j = 0; j < 12; j += 2) {
      acc[j] = vmlal_s16(acc[j], vget_low_s16(x), vget_low_s16(y));
      acc[j + 1] = vmlal_high_s16(acc[j + 1], x, y);
    }
  }
  int32x4_t s = acc[0];
  for (int j = 1; j < 12; ++j) s = vaddq_s32(s, acc[j]);
  volatile int sink = vaddvq_s32(s);
  (void)sink;
  return iterations * 12 * 4;
}

__attribute__((target("arch=armv8.2-a+dotprod"))) uint64_t peak_dotprod(uint64_t iterations) {
  int32x4_t acc[12];
  for (auto& a : acc) a = vdupq_n_s32(0);
  int8x16_t x = vdupq_n_s8(3), y = vdupq_n_s8(-2);
  for (uint64_t i = 0; i < iterations; ++i) {
    asm volatile("" : "+w"(x), "+w"(y));
    for (auto& a : acc) a = vdotq_s32(a, x, y);
  }
  int32x4_t s = acc[0];
  for (int j = 1; j < 12; ++j) s = vaddq_s32(s, acc[j]);
  volatile int sink = vaddvq_s32(s);
  (void)sink;
  return iterations * 12 * 16;
}

__attribute__((target("arch=armv8.6-a+i8mm"))) uint64_t peak_i8mm(uint64_t iterations) {
  int32x4_t acc[12];
  for (auto& a : acc) a = vdupq_n_s32(0);
  int8x16_t x = vdupq_n_s8(3), y = vdupq_n_s8(-2);
  for (uint64_t i = 0; i < iterations; ++i) {
    asm volatile("" : "+w"(x), "+w"(y));
    for (auto& a : acc) a = vmmlaq_s32(a, x, y);
  }
  int32x4_t s = acc[0];
  for (int j = 1; j < 12; ++j) s = vaddq_s32(s, acc[j]);
  volatile int sink = vaddvq_s32(s);
  (void)sink;
  return iterations * 12 * 32;
}

}  // namespace bench
}  // namespace vedet
