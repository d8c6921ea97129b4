// The int8 image operators (runtime/src/int8/image_ops.h) on every backend this CPU runs,
// against plain loops over the definition (the project's rounding rule from quant/requant.h):
// byte-equal outputs on edge shapes (3 input channels, channel counts off the 4-byte groups and
// the 16-wide blocks, one-pixel maps, strides 1 and 2, padding 0 and 1, a 1x1 at stride 2, a
// map that is a channel slice of a wider one), whatever the tile size and the split of the
// output pixels.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <random>
#include <vector>

#include "../../runtime/src/int8/image_ops.h"
#include "../../runtime/src/kernels/int8_kernels.h"
#include "vedet/quant/requant.h"

namespace vedet {
namespace int8 {
namespace {

using kernels::Int8Kernels;

std::vector<const Int8Kernels*> runnable_backends() {
  std::vector<const Int8Kernels*> out;
  for (int i = 0; i < kernels::int8_backend_count(); ++i) {
    const char* why = nullptr;
    if (const Int8Kernels* k = kernels::select_int8_kernels(kernels::int8_backend_name(i), &why))
      out.push_back(k);
  }
  return out;
}

struct ConvCase {
  int in_h, in_w, cin, cout, kernel, stride, pad, extra_ld;
};

TEST(Conv2dS8, EqualsPlainLoopsOnEveryBackend) {
  const std::vector<ConvCase> cases = {
      {9, 11, 3, 16, 3, 2, 1, 0},   // the stem: 3 channels, stride 2
      {4, 4, 5, 17, 3, 1, 1, 0},    // channels off the groups and blocks
      {3, 9, 64, 33, 3, 1, 1, 0},
      {6, 5, 24, 8, 1, 1, 0, 13},   // direct 1x1 on a channel slice of a wider map
      {1, 1, 7, 1, 3, 1, 1, 0},     // one pixel: every tap but the centre is padding
      {7, 3, 16, 31, 3, 2, 0, 0},   // stride 2 without padding
      {2, 3, 130, 20, 1, 2, 0, 2},  // a 1x1 at stride 2 goes through im2col
      {5, 6, 96, 64, 3, 1, 1, 0},
  };
  std::mt19937 g(7);
  const auto backends = runnable_backends();
  ASSERT_FALSE(backends.empty());
  for (const ConvCase& c : cases) {
    Conv2dShape s;
    s.in_h = c.in_h, s.in_w = c.in_w, s.cin = c.cin, s.cout = c.cout;
    s.kernel = c.kernel, s.stride = c.stride, s.pad = c.pad;
    const int in_ld = c.cin + c.extra_ld, oh = s.out_h(), ow = s.out_w(), npx = oh * ow;
    const int kd = s.k_dim(), out_ld = c.cout + 3;
    std::vector<int8_t> in(static_cast<size_t>(c.in_h) * c.in_w * in_ld);
    for (auto& v : in) v = static_cast<int8_t>(static_cast<int>(g() % 256) - 128);
    std::vector<int8_t> w(static_cast<size_t>(c.cout) * kd);  // [o][ky][kx][c]
    for (auto& v : w) v = static_cast<int8_t>(static_cast<int>(g() % 255) - 127);
    std::vector<int8_t> packed(kernels::packed_weight_bytes(c.cout, kd));
    kernels::pack_weights_s8(w.data(), c.cout, kd, packed.data());
    std::vector<int32_t> bias(c.cout);
    std::vector<quant::QuantMultiplier> mult(c.cout);
    std::uniform_real_distribution<double> scale(2e-5, 3e-3);
    for (int o = 0; o < c.cout; ++o) {
      bias[o] = static_cast<int32_t>(g() % 40001) - 20000;
      mult[o] = quant::quantize_multiplier(scale(g));
    }
    const int8_t zp = -128;  // an input after ReLU: everything at or above its zero point
    kernels::RequantParams p;
    p.bias = bias.data();
    p.multiplier = mult.data();
    p.out_zero_point = -128;
    p.out_min = -128;  // ReLU fused: the output zero point is the floor

    // Plain loops over the definition.
    std::vector<int8_t> want(static_cast<size_t>(npx) * out_ld, 77);
    for (int y = 0; y < oh; ++y)
      for (int x = 0; x < ow; ++x)
        for (int o = 0; o < c.cout; ++o) {
          int32_t acc = bias[o];
          for (int ky = 0; ky < c.kernel; ++ky)
            for (int kx = 0; kx < c.kernel; ++kx)
              for (int ch = 0; ch < c.cin; ++ch) {
                const int iy = y * c.stride - c.pad + ky, ix = x * c.stride - c.pad + kx;
                const int v = (iy < 0 || ix < 0 || iy >= c.in_h || ix >= c.in_w)
                                  ? zp
                                  : in[(static_cast<size_t>(iy) * c.in_w + ix) * in_ld + ch];
                acc += v * w[static_cast<size_t>(o) * kd + (ky * c.kernel + kx) * c.cin + ch];
              }
          want[static_cast<size_t>(y * ow + x) * out_ld + o] =
              static_cast<int8_t>(quant::requantize_clamped(acc, mult[o], p.out_zero_point, p.out_min, 127));
        }

    for (const Int8Kernels* k : backends)
      for (int tile : {1, 5, 64}) {
        std::vector<int8_t> out(static_cast<size_t>(npx) * out_ld, 77);
        std::vector<int8_t> scratch(std::max<size_t>(1, conv2d_scratch_bytes(s, tile)));
        const int split = npx > 1 ? static_cast<int>(g() % npx) : 0;  // two calls, as two threads
        conv2d_s8_requant(*k, s, in.data(), in_ld, zp, packed.data(), p, out.data(), out_ld, 0,
                          split, scratch.data(), tile);
        conv2d_s8_requant(*k, s, in.data(), in_ld, zp, packed.data(), p, out.data(), out_ld,
                          split, npx, scratch.data(), tile);
        ASSERT_EQ(out, want) << k->name << " kernels, tile " << tile << ", " << c.in_h << "x"
                             << c.in_w << "x" << c.cin << " -> " << c.cout << " k" << c.kernel
                             << " s" << c.stride << " p" << c.pad;
      }
  }
}

TEST(MaxPoolS8, CeilModeEqualsPlainLoops) {
  std::mt19937 g(3);
  // Output sizes of torch.nn.MaxPool2d(3, 2, ceil_mode=True): 6 -> 3, 5 -> 2, 4 -> 2 (the
  // last window overhangs), 3 -> 1, 22 -> 11, 2 -> 1.
  EXPECT_EQ(max_pool_out(6, 3, 2), 3);
  EXPECT_EQ(max_pool_out(5, 3, 2), 2);
  EXPECT_EQ(max_pool_out(4, 3, 2), 2);
  EXPECT_EQ(max_pool_out(3, 3, 2), 1);
  EXPECT_EQ(max_pool_out(22, 3, 2), 11);
  EXPECT_EQ(max_pool_out(2, 3, 2), 1);
  for (int h : {1, 2, 4, 5, 6})
    for (int w : {3, 4, 7}) {
      const int c = 19, ld = 23, oh = max_pool_out(h, 3, 2), ow = max_pool_out(w, 3, 2);
      std::vector<int8_t> in(static_cast<size_t>(h) * w * ld);
      for (auto& v : in) v = static_cast<int8_t>(static_cast<int>(g() % 256) - 128);
      std::vector<int8_t> out(static_cast<size_t>(oh) * ow * c, 0);
      max_pool_s8(in.data(), h, w, c, ld, 3, 2, 0, ow, out.data(), c, 0, oh * ow);
      for (int y = 0; y < oh; ++y)
        for (int x = 0; x < ow; ++x)
          for (int ch = 0; ch < c; ++ch) {
            int m = -1000;
            for (int dy = 0; dy < 3; ++dy)
              for (int dx = 0; dx < 3; ++dx) {
                const int iy = 2 * y + dy, ix = 2 * x + dx;
                if (iy < h && ix < w) m = std::max<int>(m, in[(static_cast<size_t>(iy) * w + ix) * ld + ch]);
              }
            ASSERT_EQ(out[(static_cast<size_t>(y) * ow + x) * c + ch], m) << h << "x" << w;
          }
    }
}

TEST(MaxPoolS8, PaddedFloorModeEqualsPlainLoops) {
  // ResNet's stem pool: 3x3, stride 2, padding 1, floor mode: floor((n + 2 - 3) / 2) + 1.
  std::mt19937 g(5);
  for (int h : {1, 2, 5, 8})
    for (int w : {3, 6, 9}) {
      const int c = 7, ld = 9, oh = (h + 2 - 3) / 2 + 1, ow = (w + 2 - 3) / 2 + 1;
      std::vector<int8_t> in(static_cast<size_t>(h) * w * ld);
      for (auto& v : in) v = static_cast<int8_t>(static_cast<int>(g() % 256) - 128);
      std::vector<int8_t> out(static_cast<size_t>(oh) * ow * c, 0);
      max_pool_s8(in.data(), h, w, c, ld, 3, 2, 1, ow, out.data(), c, 0, oh * ow);
      for (int y = 0; y < oh; ++y)
        for (int x = 0; x < ow; ++x)
          for (int ch = 0; ch < c; ++ch) {
            int m = -1000;
            for (int dy = 0; dy < 3; ++dy)
              for (int dx = 0; dx < 3; ++dx) {
                const int iy = 2 * y - 1 + dy, ix = 2 * x - 1 + dx;
                if (iy >= 0 && ix >= 0 && iy < h && ix < w)
                  m = std::max<int>(m, in[(static_cast<size_t>(iy) * w + ix) * ld + ch]);
              }
            ASSERT_EQ(out[(static_cast<size_t>(y) * ow + x) * c + ch], m) << h << "x" << w;
          }
    }
}

}  // namespace
}  // namespace int8
}  // namespace vedet
