// The fp32 compute kernels of the float path. The same source (float_kernels_impl.h) is
// compiled once per instruction set, each in its own translation unit with its own flags and
// its own copy of Eigen (renamed namespace), and one table is chosen at run time.
#pragma once

namespace vedet {
namespace fp {

enum class Act { kNone = 0, kRelu = 1, kGelu = 2 };

struct FloatKernels {
  const char* name;
  // y[rows x out] (row stride ldy) = act(x[rows x in] (row stride ldx) * w^T + b),
  // w is [out x in] row-major, b may be null.
  void (*linear)(const float* x, int rows, int in, int ldx, const float* w, const float* b,
                 int out, float* y, int ldy, Act act);
  // x[rows x c] = LayerNorm(x + res) (res may be null), eps 1e-5.
  void (*add_layernorm)(float* x, const float* res, int rows, int c, const float* gamma,
                        const float* beta);
  // Streaming softmax attention of one head: out[rows x hd] = softmax(q k^T) v, with q already
  // scaled; q, k, v, out are row-major with row strides ldq, ldk (shared by v), ldo.
  // scratch: rows * (kAttentionBlock + hd + 2) floats.
  void (*attention)(const float* q, int ldq, int rows, const float* k, const float* v, int ldk,
                    int tokens, int hd, float* out, int ldo, float* scratch);
};

constexpr int kAttentionBlock = 256;  // keys per streamed tile

const FloatKernels& float_kernels_generic();
#if defined(__x86_64__)
const FloatKernels& float_kernels_avx2();
const FloatKernels& float_kernels_avx512();
#endif

// The best table this CPU can run (or the named one: "generic", "avx2", "avx512"; nullptr
// when that one is unknown or not supported here).
const FloatKernels* select_float_kernels(const char* name);

}  // namespace fp
}  // namespace vedet
