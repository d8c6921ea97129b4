// vpmaddwd on 256-bit registers: 16 int16 multiply-adds per instruction (the
// exact product AVX2 kernels use; vpmaddubsw is faster but saturates, so it is not used).
#include <immintrin.h>

#include <cstdint>

namespace vedet {
namespace bench {

uint64_t peak_avx2(uint64_t iterations) {
  __m256i acc[5];
  for (auto& a : acc) a = _mm256_setzero_si256();
  // A multiplier operand per product (with one shared pair the compiler computes the product
  // once), and two products summed before the accumulator (one add per two vpmaddwd, as the
  // GEMMs do: with an add per product the adds, not the multiplies, set the rate).
  __m256i x = _mm256_set1_epi16(3), x2 = _mm256_set1_epi16(5);
  __m256i y[10];
  for (int j = 0; j < 10; ++j) y[j] = _mm256_set1_epi16(static_cast<int16_t>(-2 - j));
  for (uint64_t i = 0; i < iterations; ++i) {
    asm volatile("" : "+x"(x), "+x"(x2));
    for (int j = 0; j < 5; ++j)
      acc[j] = _mm256_add_epi32(acc[j], _mm256_add_epi32(_mm256_madd_epi16(x, y[2 * j]),
                                                          _mm256_madd_epi16(x2, y[2 * j + 1])));
  }
  __m256i s = acc[0];
  for (int j = 1; j < 5; ++j) s = _mm256_add_epi32(s, acc[j]);
  volatile int sink = _mm256_extract_epi32(s, 0);
  (void)sink;
  return iterations * 10 * 16;  // 10 vpmaddwd of 16 multiply-adds
}

}  // namespace bench
}  // namespace vedet
