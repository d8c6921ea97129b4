// The image backbone and neck as one flat list of operators over per-camera tensors, built
// from the configuration's backbone section for one padded input size. It is the single
// description of the network's structure: the float path executes it, the checkpoint binder
// reads the keys it names, and the shapes it infers are the ones every consumer checks.
// Plain data, no allocation after building; never throws (errors are returned as text).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "vedet/config.h"
#include "vedet/plan.h"

namespace vedet {

enum class ImageOpKind : int {
  // Convolution, square kernel, zero padding `pad` on every side, then the folded BatchNorm
  // (`norm`) or the bias (`bias`), then ReLU if `relu`.
  kConv = 0,
  // Max over kernel x kernel windows at `stride`, starting `pad` cells before the map (padding
  // never wins); VoVNet's pools are ceil mode without padding (the last window may hang over
  // the bottom/right edge), ResNet's stem pool floor mode with padding 1.
  kMaxPool = 1,
  // inputs[0] + inputs[1] (same shape), then ReLU if `relu`.
  kAdd = 2,
  // The channels of every input, in order (same H x W).
  kConcat = 3,
  // The effective squeeze-excitation gate (eSE): x * relu6(fc(mean_hw(x)) + 3) / 6, the mean
  // over every cell of the map (padding included), fc a 1x1 convolution C -> C with bias.
  kGate = 4,
  // inputs[1] + nearest-neighbour upsampling of inputs[0] to inputs[1]'s H x W (source cell
  // floor(dst * in / out), as torch's mode="nearest"), then ReLU if `relu`.
  kUpsampleAdd = 5,
};

const char* image_op_kind_name(ImageOpKind k);

// One tensor of one camera, [c, h, w].
struct ImageTensor {
  std::string name;  // the module that produces it, e.g. "img_backbone.stage4" (dumps, drift)
  int c = 0, h = 0, w = 0;
  int64_t numel() const { return static_cast<int64_t>(c) * h * w; }
};

struct ImageOp {
  ImageOpKind kind = ImageOpKind::kConv;
  std::vector<int> inputs;  // indices into ImageGraph::tensors
  int output = -1;
  int kernel = 1, stride = 1, pad = 0;  // kConv, kMaxPool (output sizes are the graph's)
  bool relu = false;                    // kConv, kAdd, kUpsampleAdd
  // Checkpoint keys. kConv: `weight` [cout, cin, k, k]; `bias` [cout] or ""; `norm` the prefix
  // of a BatchNorm2d (+ ".weight", ".bias", ".running_mean", ".running_var"; eps 1e-5) or "".
  // kGate: the fc's `weight` [c, c, 1, 1] and `bias` [c].
  std::string weight, bias, norm;
};

struct ImageGraph {
  // Tensor 0 is the normalised, zero-padded input [3, input_h, input_w].
  std::vector<ImageTensor> tensors;
  std::vector<ImageOp> ops;  // in execution order; each op's inputs are produced before it
  int output = -1;           // the feature map the head reads: [embed_dims, h / 16, w / 16]
  // Tensors every later op has finished with, for planners: last_use[t] = index of the last op
  // that reads tensor t (-1: none; the output is read after the last op).
  std::vector<int> last_use() const;
  int64_t multiply_adds() const;  // convolutions and gates, one camera
  int64_t parameters() const;     // weights and biases as stored (BatchNorm counted as 4 x C)
};

// Where an executor keeps the graph's tensors: every tensor in its own buffer, except the parts
// of a concatenation, which are channel slices of the concatenation's buffer (the first
// concatenation a tensor is part of claims it; a later one must copy it). Each buffer's
// lifetime is in steps (step 0 writes the input, op i is step i + 1; the output lives past the
// last op), for plan_arena.
struct ImageStorage {
  std::vector<int> root;            // per tensor: the tensor whose buffer holds it
  std::vector<int> channel_offset;  // per tensor: its first channel in that buffer
  std::vector<int> buffer_of;       // per root tensor: its index in `buffers` (-1 otherwise)
  std::vector<BufferRequest> buffers;  // numel x element_bytes, 64-byte aligned
};
ImageStorage image_storage(const ImageGraph& g, uint64_t element_bytes);

// Empty when the backbone section is consistent (kind, spec, widths, normalisation).
std::string backbone_config_error(const BackboneConfig& b);

// The graph of `b` for a padded input of input_h x input_w (multiples of 32) whose head reads
// embed_dims channels. Empty string on success; otherwise why not (and *out is unspecified).
std::string build_image_graph(const BackboneConfig& b, int embed_dims, int input_h, int input_w,
                              ImageGraph* out);

}  // namespace vedet
