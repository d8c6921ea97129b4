// vpdpbusd on 512-bit registers: 64 u8 x s8 multiply-adds per instruction.
#include <immintrin.h>

#include <cstdint>

namespace vedet {
namespace bench {

uint64_t peak_avx512vnni(uint64_t iterations) {
  __m512i acc[12];
  for (auto& a : acc) a = _mm512_setzero_si512();
  __m512i x = _mm512_set1_epi8(3), y = _mm512_set1_epi8(-2);
  for (uint64_t i = 0; i < iterations; ++i) {
    asm volatile("" : "+v"(x), "+v"(y));  // operands unknown to the compiler: no folding
    for (auto& a : acc) a = _mm512_dpbusd_epi32(a, x, y);
  }
  __m512i s = acc[0];
  for (int j = 1; j < 12; ++j) s = _mm512_add_epi32(s, acc[j]);
  alignas(64) int32_t lanes[16];
  _mm512_store_si512(lanes, s);
  volatile int32_t sink = lanes[0];
  (void)sink;
  return iterations * 12 * 64;
}

}  // namespace bench
}  // namespace vedet
