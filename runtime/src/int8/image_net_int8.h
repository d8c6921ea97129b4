// The int8 image backbone and neck: an ImageGraph (vedet/image_graph.h) executed with integers
// only, one camera at a time, on the backends' packed GEMM kernels. The integer semantics are
// specified in quant/README.md ("Image backbone and neck"); in short:
//  - every tensor t is int8 with a scale s_t and a zero point z_t (-128 for tensors that are
//    never negative: ReLU outputs, pools, gates and sums of them; 0 otherwise);
//  - the input is a table per channel (pixel -> round((pixel - mean) / std / s_0)), padding 0;
//  - a convolution is the requantised GEMM of its im2col rows (cells outside the map take z_x);
//  - the parts of a concatenation share its scale and zero point (written in place);
//  - the eSE gate: the channel sums of (x - z_x), requantised to the int8 mean, the fc as a
//    GEMM, requantised once to a gate g in [0, 2^14] (relu6(u + 3) / 6 in 14-bit fixed point),
//    then (x - z_x) * g requantised to the output;
//  - sums (residual adds, the FPN's upsample-add) by one dual requantisation.
// Each requantisation is the project's single rounding rule (quant/requant.h). The result does
// not depend on the backend or the thread count.
#pragma once
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "../kernels/int8_kernels.h"
#include "vedet/image_graph.h"
#include "vedet/quant/requant.h"

namespace vedet {
namespace int8 {

struct ImageTensorQuant {
  double scale = 1.0;
  int32_t zero_point = 0;  // -128 or 0
};

// One operator's integer parameters (the fields its kind uses).
struct ImageOpQuant {
  // kConv: weights [cout][ky][kx][cin] in the canonical packing, bias with the input's zero
  // point folded in, one multiplier per output channel. kGate: the fc (k = c) likewise, the
  // bias with the +3 of the hard sigmoid folded in, multipliers to the 14-bit gate.
  std::vector<int8_t> packed;
  std::vector<int32_t> bias;
  std::vector<quant::QuantMultiplier> multiplier;
  // kGate: the channel sums to the int8 mean (m = requant(sum, mean_multiplier) + mean_zp), and
  // (x - z_x) * g to the output.
  quant::QuantMultiplier mean_multiplier, out_multiplier;
  int32_t mean_zero_point = 0;
  // kAdd, kUpsampleAdd: both inputs to the output, one rounding.
  quant::DualMultiplier dual;
};

struct ImageNetQuant {
  std::vector<ImageTensorQuant> tensors;  // per graph tensor
  std::vector<ImageOpQuant> ops;          // per graph op
  std::array<std::array<int8_t, 256>, 3> input_table{};  // [network channel][pixel value]
  bool rgb = false;                                      // network channel c reads pixel 2 - c
};

constexpr int kGateBits = 14;  // the gate's fixed point: g / 2^14 in [0, 1]

// Why `q` cannot run `g` (empty when it can): sizes, zero points, multipliers, concatenations.
std::string image_net_quant_error(const ImageGraph& g, const ImageNetQuant& q);

class Int8ImageNet {
 public:
  // input_h x input_w: the unpadded network input (the graph's input is the padded size).
  // Throws vedet::Error when q does not fit g.
  Int8ImageNet(ImageGraph graph, ImageNetQuant q, int input_h, int input_w,
               const kernels::Int8Kernels& kernels, int threads);
  ~Int8ImageNet();
  Int8ImageNet(const Int8ImageNet&) = delete;
  Int8ImageNet& operator=(const Int8ImageNet&) = delete;

  uint64_t arena_bytes() const;
  const ImageGraph& graph() const;

  // One camera: bgr rows (3 bytes per pixel, row_stride bytes apart) at the input size. Then
  // tensor(t) holds every tensor the plan keeps alive to the end (the output always).
  void run_camera(const uint8_t* bgr, int64_t row_stride);
  // The output of the last run_camera, dequantised, [C, H, W].
  void output_float(float* chw) const;
  // Tensor t of the last run, channels-last with row stride ld (valid while no later op has
  // reused its bytes: the output, or any tensor inside an observer-free run is not guaranteed).
  const int8_t* tensor(int t, int* ld) const;

  // Every tensor after it is computed (drift, tests): called with the int8 data.
  struct Observer {
    virtual ~Observer() = default;
    virtual void observe(int tensor, const int8_t* data, int64_t pixels, int c, int ld) = 0;
  };
  void set_observer(Observer* o);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace int8
}  // namespace vedet
