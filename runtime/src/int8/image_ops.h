// int8 operators of the image backbone and neck over channels-last maps of one camera, built on
// the backends' packed GEMM kernels (kernels/int8_kernels.h), so that every backend gives the
// scalar table's bytes. A pixel's channels start at map + pixel * ld (ld >= channels: the parts
// of a concatenation are channel slices of one map).
//
// Convolution as implicit GEMM: output pixels in tiles, each tile's receptive fields copied
// into rows of k*k*cin bytes ([ky][kx][cin], the weights' packing order; cells outside the map
// take the input's zero point, the value that dequantises to 0), then one requantised GEMM
// per tile. A 1x1 convolution at stride 1 reads the map in place. No allocation: the caller
// passes the im2col scratch (conv2d_scratch_bytes).
#pragma once
#include <cstddef>
#include <cstdint>

#include "../kernels/int8_kernels.h"

namespace vedet {
namespace int8 {

struct Conv2dShape {
  int in_h = 0, in_w = 0, cin = 0;
  int cout = 0, kernel = 1, stride = 1, pad = 0;
  int out_h() const { return (in_h + 2 * pad - kernel) / stride + 1; }
  int out_w() const { return (in_w + 2 * pad - kernel) / stride + 1; }
  int k_dim() const { return kernel * kernel * cin; }
  bool direct() const { return kernel == 1 && stride == 1 && pad == 0; }
};

// Bytes of im2col scratch for tiles of `tile_pixels` output pixels (0 for a direct 1x1).
size_t conv2d_scratch_bytes(const Conv2dShape& s, int tile_pixels);

// Output pixels [p0, p1) (row-major over out_h x out_w): out[p * out_ld + o] =
// requant(bias[o] + sum W[o][ky][kx][c] * in(y * stride - pad + ky, x * stride - pad + kx, c)).
// packed_w: [cout x k_dim] in the canonical packing (kernels::pack_weights_s8). The result
// does not depend on p0, p1 or tile_pixels (each output is one GEMM row's dot products).
void conv2d_s8_requant(const kernels::Int8Kernels& k, const Conv2dShape& s, const int8_t* in,
                       int in_ld, int8_t in_zero_point, const int8_t* packed_w,
                       const kernels::RequantParams& p, int8_t* out, int out_ld, int p0, int p1,
                       int8_t* scratch, int tile_pixels);

// Max over kernel x kernel windows at `stride` starting at (y * stride - pad, x * stride - pad);
// each window takes the max of the cells it covers inside the map (padding never wins, and in
// ceil mode the last window may hang over the bottom / right edge). Input and output share one
// scale and zero point. Output pixels [p0, p1) of a map out_w wide.
int max_pool_out(int in, int kernel, int stride);  // ceil mode, no padding: ceil((in - kernel) / stride) + 1
void max_pool_s8(const int8_t* in, int in_h, int in_w, int c, int in_ld, int kernel, int stride,
                 int pad, int out_w, int8_t* out, int out_ld, int p0, int p1);

}  // namespace int8
}  // namespace vedet
