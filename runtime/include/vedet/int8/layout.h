// The structure of the int8 decoder, shared by the converter (which writes a model) and the
// runtime (which checks one): dimensions, the names and shapes of the model file's tensors,
// the activation buffers of the memory plan with their lifetimes, and the per-worker scratch.
// Everything here is derived from the configuration and the rig; a model file must agree.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "vedet/config.h"
#include "vedet/rig.h"

namespace vedet {
namespace int8 {

struct DecoderDims {
  int C = 0, M = 0, L = 0, heads = 0, hd = 0, ffn = 0, classes = 0;
  int frames = 1, cameras = 0;
  int cells = 0;          // feature cells per camera (feat_h * feat_w)
  int valid_cells = 0;    // unpadded cells per camera: the tokens of one camera
  int bands = 0;
  std::vector<int> pe_hidden, reg_hidden;
  int qk_bits = 8;  // attention queries and keys: 8, or 13 (stored as int16)

  int qk_bytes() const { return qk_bits == 8 ? 1 : 2; }
  int reg_hidden_bits = 8;  // the box branch's hidden activations: 8, or 16 (int16)
  int reg_hidden_bytes() const { return reg_hidden_bits == 8 ? 1 : 2; }
  // Cross-attention key/value projection weights: 8, or 16 (12-bit in int16; the token rows
  // are widened to int16 in the worker's scratch and run through the s16s16 GEMMs).
  int token_weight_bits = 8;
  // Token-side smoothing (vedet-convert --smooth): the features' operator reads the factors.
  bool smoothing = false;
  int tokens_per_frame() const { return cameras * valid_cells; }
  int tokens() const { return frames * tokens_per_frame(); }
  int camera_fourier() const { return 2 * ModelConfig::kCameraGeomDims * bands; }
  int ray_fourier() const {
    return 2 * (ModelConfig::kGeomDims - ModelConfig::kCameraGeomDims) * bands;
  }
  int max_reg_hidden() const;
  int max_pe_hidden() const;
};

// valid_cells: the number of unmasked cells per camera (padding_mask of the rig's layout).
DecoderDims decoder_dims(const ModelConfig& cfg, int cameras, const ImageLayout& layout,
                         int valid_cells, int qk_bits, int reg_hidden_bits = 8,
                         int token_weight_bits = 8);

// Rows per task of the run-time positional-encoding MLP and of the token projections, and
// query rows per attention task. Fixed, so that results never depend on the thread count.
constexpr int kTokenRowBlock = 64;
constexpr int kQueryRowBlock = 64;

// Activation buffers of the memory plan, in this order (the file's MemoryPlan lists them by
// these names).
enum BufferId {
  kBufFeatures,    // int8 [tokens x C]: the quantised image features of all frames, token-major
  kBufKeyPosPast,  // int8 [tokens_per_frame x C]: the past frame's positional encoding
  kBufCamBias,     // int32 [cameras x pe_hidden[0]]: per-camera part of the PE MLP's first layer
  kBufQ,           // [M x C], int8 or int16 (qk_bits)
  kBufKSelf,       // [M x C], int8 or int16 (qk_bits)
  kBufVSelf,       // int8 [M x C]
  kBufKCross,      // [heads][tokens][hd], int8 or int16 (qk_bits)
  kBufVCross,      // int8 [heads][tokens][hd]
  kBufAttention,   // int16 [M x C]
  kBufSublayer,    // int16 [M x C]: output projection / FFN output
  kBufResidual,    // int16 [M x C]: residual sum, the LayerNorm input
  kBufX16,         // int16 [M x C]: the query content, the residual stream
  kBufQueryIn,     // int16 [M x C]: x + query_pos, the query (and self-attention key) input
  kBufFfnHidden,   // int16 [M x ffn]
  kBufLayerOut,    // int16 [M x C]: o_l
  kBufRegA,        // int8 [M x max reg hidden]
  kBufRegB,        // int8 [M x max reg hidden]
  kBufClsAcc,      // int64 [M x classes]
  kBufBoxAcc,      // int64 [M x 10]
  kBufClsFloat,    // float [M x classes]: dequantised logits (detections leave here)
  kBufBoxFloat,    // float [M x 10]
  kBufOrder,       // int32 [M x classes]: decode scratch
  kNumBuffers
};

struct BufferSpec {
  const char* name;
  uint64_t size;       // bytes (0: not used by this configuration)
  uint32_t alignment;
  int32_t first_op, last_op;
};

// The activation buffers with their lifetimes over the operators of decoder_schedule (each
// buffer from the first operator that writes or reads it to the last).
std::vector<BufferSpec> decoder_buffers(const DecoderDims& d);

// Per-worker scratch: attention state and the PE MLP's row blocks.
uint64_t worker_scratch_bytes(const DecoderDims& d);

// FNV-1a 64, the hash of the model file's rig and calibration data: feed bytes to h, starting
// from kFnvOffset.
constexpr uint64_t kFnvOffset = 1469598103934665603ull;
uint64_t fnv1a(uint64_t h, const void* data, size_t n);

// Names of the model file's constants (docs/model-format.md lists them all).
std::string layer_tensor(int layer, const char* what);  // "l3.cross.k"

}  // namespace int8
}  // namespace vedet
