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
class ThreadPool;
}

namespace vedet {
namespace int8 {

struct ImageTensorQuant {
  double scale = 1.0;
  int32_t zero_point = 0;  // -128 or 0
};

// One operator's integer parameters (the fields its kind uses), owned (the converter's
// quantiser builds them).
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

// The same parameters as the executor reads them: views (into an ImageNetQuant, or into a
// model file's tensors, used in place), sizes already checked by whoever made the view.
struct ImageOpParams {
  const int8_t* packed = nullptr;
  const int32_t* bias = nullptr;
  const quant::QuantMultiplier* multiplier = nullptr;
  quant::QuantMultiplier mean_multiplier, out_multiplier;
  int32_t mean_zero_point = 0;
  quant::DualMultiplier dual;
};

struct ImageNetParams {
  std::vector<ImageTensorQuant> tensors;
  std::vector<ImageOpParams> ops;
  const int8_t* input_table = nullptr;  // [3][256]: [network channel][pixel value]
  bool rgb = false;
};

constexpr int kGateBits = 14;  // the gate's fixed point: g / 2^14 in [0, 1]

// Why `q` cannot run `g` (empty when it can): sizes, zero points, multipliers, concatenations.
std::string image_net_quant_error(const ImageGraph& g, const ImageNetQuant& q);
// The same checks without the sizes (a view's arrays are sized by its maker).
std::string image_net_params_error(const ImageGraph& g, const ImageNetParams& p);
// Views into q (which must outlive them).
ImageNetParams image_net_params(const ImageNetQuant& q);

// The executor, allocation-free: it runs in memory it is given. Prepare once with bind(), then
// run_camera() per camera.
class ImageNetRunner {
 public:
  struct Memory {
    uint64_t arena_bytes = 0;         // activations of one camera (planned) + the gate's sums
    uint64_t scratch_per_worker = 0;  // im2col tiles
    std::string error;                // the plan failed (then the sizes are 0)
  };
  static Memory memory(const ImageGraph& g);

  // Every pointer must outlive the runner. arena: memory(g).arena_bytes, 64-byte aligned;
  // scratch: pool->size() blocks of scratch_stride (>= memory(g).scratch_per_worker) bytes.
  // input_h x input_w: the unpadded network input. Allocates the per-tensor offsets. Only for a
  // graph whose memory() has no error.
  void bind(const ImageGraph* g, const ImageNetParams* p, int input_h, int input_w,
            const kernels::Int8Kernels* k, ThreadPool* pool, uint8_t* arena, uint8_t* scratch,
            uint64_t scratch_stride);

  // Every tensor after it is computed (drift, tests): called with the int8 data.
  struct Observer {
    virtual ~Observer() = default;
    virtual void observe(int tensor, const int8_t* data, int64_t pixels, int c, int ld) = 0;
  };
  // One camera: bgr rows (3 bytes per pixel, row_stride bytes apart) at the input size.
  void run_camera(const uint8_t* bgr, int64_t row_stride, Observer* observer = nullptr) const;
  // Tensor t of the last run, channels-last with row stride *ld (the output always; another
  // tensor only until a later op reuses its bytes).
  const int8_t* tensor(int t, int* ld) const;

 private:
  void input(const uint8_t* bgr, int64_t stride) const;
  void op(size_t i) const;
  int8_t* at(int t) const { return reinterpret_cast<int8_t*>(arena_) + offset_[t]; }

  const ImageGraph* g_ = nullptr;
  const ImageNetParams* p_ = nullptr;
  int input_h_ = 0, input_w_ = 0;
  const kernels::Int8Kernels* k_ = nullptr;
  ThreadPool* pool_ = nullptr;
  uint8_t* arena_ = nullptr;
  uint8_t* scratch_ = nullptr;
  uint64_t scratch_stride_ = 0;
  std::vector<uint64_t> offset_;  // per tensor, bytes into the arena (a concat part: its slice)
  std::vector<int> ld_;
  int32_t *sums_ = nullptr, *acc_ = nullptr, *gate_ = nullptr;  // the gate's, in the arena
  int8_t* mean_ = nullptr;
};

// ---- in a model file (schema version 4; docs/model-format.md) ----

// The tensors a model file stores for graph op i, in the order its kind reads them:
// kConv "img.<output>.w" (int8 [cout, k*k*cin] packed), ".b" (int32 [cout]), ".m" (int32
// [cout, 2]); kGate the same for its fc plus ".p" (int32 [5]: the mean's multiplier and shift,
// its zero point, the output's multiplier and shift); kAdd and kUpsampleAdd ".p" (int32 [3]:
// the dual multiplier); kMaxPool and kConcat none.
std::vector<std::string> image_op_constants(const ImageGraph& g, size_t op);
constexpr const char* kImageInputTable = "img.input_table";  // int8 [3, 256]
constexpr const char* kImageToFeatures = "img.to_features";  // int32 [C, 2]

// What a loaded model holds for its image network (Model::image_network()).
struct ImageNetworkModel {
  ImageGraph graph;        // built from the configuration for the rig's padded input
  ImageNetParams params;   // views into the file, multipliers below
  std::vector<std::vector<quant::QuantMultiplier>> multipliers;  // per op (kConv, kGate)
  // Per channel: the neck output (minus its zero point) to the decoder's feature tokens.
  std::vector<quant::QuantMultiplier> to_features;
  ImageNetRunner::Memory memory;
  std::vector<double> float_min, float_max;  // per tensor, the calibrated range
  int calib_images = 0;
};

// The runner with its own copy of the parameters, threads and memory (the converter, tools,
// tests).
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

  using Observer = ImageNetRunner::Observer;
  void set_observer(Observer* o);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace int8
}  // namespace vedet
