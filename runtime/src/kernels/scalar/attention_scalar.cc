// Reference fused attention: plain loops, one query row at a time, one pass over the key tiles
// (quant/softmax.h). Defines the result.
#include "../attention.h"

namespace vedet {
namespace kernels {

namespace {
struct Scratch {
  int32_t* scores;  // [kAttentionKeyTile]
  int32_t* part;    // [hd]: int32 partial sum of one tile
  int64_t* acc;     // [hd]
};

size_t align8(size_t n) { return (n + 7) / 8 * 8; }

Scratch carve(void* base, int hd) {
  char* p = static_cast<char*>(base);
  Scratch s;
  s.acc = reinterpret_cast<int64_t*>(p);
  p += align8(sizeof(int64_t) * hd);
  s.scores = reinterpret_cast<int32_t*>(p);
  p += align8(sizeof(int32_t) * kAttentionKeyTile);
  s.part = reinterpret_cast<int32_t*>(p);
  return s;
}

template <class T>
inline int32_t dot(const T* a, const T* b, int n) {
  int32_t acc = 0;
  for (int i = 0; i < n; ++i) acc += int32_t(a[i]) * int32_t(b[i]);
  return acc;
}

template <class T>
void attention_impl(const T* q, int ldq, int rows, const T* k, int ldk, const int8_t* v, int ldv,
                    int tokens, int hd, const AttentionParams& p, int16_t* out, int ldo,
                    void* scratch);
}  // namespace

size_t attention_scratch_bytes(int rows, int hd) {
  const size_t r = rows < 1 ? 1 : static_cast<size_t>(rows);
  const size_t hd16 = (static_cast<size_t>(hd) + 15) / 16 * 16;
  const size_t per_row = sizeof(int64_t) * hd16 + sizeof(int32_t) * kAttentionKeyTile + 64;
  const size_t tiles = 2 * sizeof(int32_t) * hd16 * kAttentionKeyTile;
  // The scalar kernel uses the first acc + scores + part bytes of this.
  return r * per_row + tiles + 256;
}

namespace {
template <class T>
void attention_impl(const T* q, int ldq, int rows, const T* k, int ldk, const int8_t* v, int ldv,
                    int tokens, int hd, const AttentionParams& p, int16_t* out, int ldo,
                    void* scratch) {
  static_assert(kAttentionKeyTile <= kAttentionMaxKeyTile, "int32 partial sums of P*V");
  Scratch s = carve(scratch, hd);
  for (int r = 0; r < rows; ++r) {
    const T* qr = q + static_cast<size_t>(r) * ldq;
    // One pass over the key tiles (quant/softmax.h): scores, the running maximum, the earlier
    // tiles' sums rescaled when it grows, then e_j, l and sum_j e_j v_j of the tile.
    int32_t row_max = INT32_MIN;
    int64_t sum = 0;
    for (int i = 0; i < hd; ++i) s.acc[i] = 0;
    for (int j0 = 0; j0 < tokens; j0 += kAttentionKeyTile) {
      const int n = tokens - j0 < kAttentionKeyTile ? tokens - j0 : kAttentionKeyTile;
      int32_t tile_max = row_max;
      for (int j = 0; j < n; ++j) {
        s.scores[j] = dot(qr, k + static_cast<size_t>(j0 + j) * ldk, hd);
        if (s.scores[j] > tile_max) tile_max = s.scores[j];
      }
      quant::softmax_take_tile_max(tile_max, p.softmax, &row_max, &sum, s.acc, hd);
      for (int i = 0; i < hd; ++i) s.part[i] = 0;
      for (int j = 0; j < n; ++j) {
        const int32_t e = quant::softmax_exp(s.scores[j], row_max, p.softmax);
        sum += e;
        const int8_t* vj = v + static_cast<size_t>(j0 + j) * ldv;
        for (int i = 0; i < hd; ++i) s.part[i] += e * int32_t(vj[i]);
      }
      for (int i = 0; i < hd; ++i) s.acc[i] += s.part[i];
    }
    const quant::QuantMultiplier m = quant::softmax_output_multiplier(sum, p.out_base);
    int16_t* o = out + static_cast<size_t>(r) * ldo;
    for (int i = 0; i < hd; ++i)
      o[i] = static_cast<int16_t>(quant::clamp_i64(
          int64_t(quant::requantize_i64(s.acc[i], m)) + p.out_zero_point, -32768, 32767));
  }
}

}  // namespace

void attention_s8_scalar(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                         const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                         int16_t* out, int ldo, void* scratch) {
  attention_impl(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
}

void attention_s16_scalar(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                          const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                          int16_t* out, int ldo, void* scratch) {
  attention_impl(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
}

}  // namespace kernels
}  // namespace vedet
