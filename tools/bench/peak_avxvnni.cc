// vpdpbusd on 256-bit registers (VEX-encoded AVX-VNNI): 32 u8 x s8 multiply-adds.
#include <immintrin.h>

#include <cstdint>

namespace vedet {
namespace bench {

uint64_t peak_avxvnni(uint64_t iterations) {
  __m256i acc[12];
  for (auto& a : acc) a = _mm256_setzero_si256();
  __m256i x = _mm256_set1_epi8(3), y = _mm256_set1_epi8(-2);
  for (uint64_t i = 0; i < iterations; ++i) {
    asm volatile("" : "+x"(x), "+x"(y));
    // Inline assembly: GCC 12 wraps the intrinsic in register copies that halve the rate.
    for (auto& a : acc) asm("%{vex%} vpdpbusd %2, %1, %0" : "+x"(a) : "x"(x), "x"(y));
  }
  __m256i s = acc[0];
  for (int j = 1; j < 12; ++j) s = _mm256_add_epi32(s, acc[j]);
  volatile int sink = _mm256_extract_epi32(s, 0);
  (void)sink;
  return iterations * 12 * 32;
}

}  // namespace bench
}  // namespace vedet
