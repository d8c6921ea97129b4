// vpmaddwd + vpaddd on 256-bit registers: 16 int16 multiply-adds per pair of instructions (the
// exact product AVX2 kernels use; vpmaddubsw is faster but saturates, so it is not used).
#include <immintrin.h>

#include <cstdint>

namespace vedet {
namespace bench {

uint64_t peak_avx2(uint64_t iterations) {
  __m256i acc[10];
  for (auto& a : acc) a = _mm256_setzero_si256();
  __m256i x = _mm256_set1_epi16(3), y = _mm256_set1_epi16(-2);
  for (uint64_t i = 0; i < iterations; ++i) {
    asm volatile("" : "+x"(x), "+x"(y));
    for (auto& a : acc) a = _mm256_add_epi32(a, _mm256_madd_epi16(x, y));
  }
  __m256i s = acc[0];
  for (int j = 1; j < 10; ++j) s = _mm256_add_epi32(s, acc[j]);
  volatile int sink = _mm256_extract_epi32(s, 0);
  (void)sink;
  return iterations * 10 * 16;
}

}  // namespace bench
}  // namespace vedet
