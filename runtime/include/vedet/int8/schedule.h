// The int8 decoder as one list of operators, built from the dimensions: each operator's kind,
// its stable name stem (e.g. "self.q" of layer 3: "l3.self.q"), the activation buffers it reads
// and writes, the constants of the model file it reads (by name here; the file stores their
// indices) and the stages it hands to a dump sink. Every consumer reads this list: the
// session prepares it once (kernel variants chosen, buffers and parameters bound) and runs it
// as a loop; the memory plan takes each buffer's lifetime from the operators that write and
// read it; --dump-stages and vedet-drift take the stage names from it.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "vedet/int8/layout.h"

namespace vedet {
namespace int8 {

enum class OpKind : uint8_t {
  kQuantizeFeatures,    // float features -> int8 tokens (padding cells dropped)
  kPastEncoding,        // the past frame's positional encoding (2-frame models)
  kLayerZeroConstants,  // layer 0: the query content and cross-attention query are constants
  kAddQueryPos,         // x + query_pos (int16)
  kLinear,              // rows of a requantised GEMM
  kSelfAttention,       // attention of the queries over themselves
  kTokenProjection,     // cross-attention keys and values of every frame, head-major
  kCrossAttention,      // attention of the queries over the tokens
  kAddNorm,             // x = LayerNorm(x + sublayer)
  kHeads,               // post-norm, classification and box branches of one layer
  kDecode,              // top-k detections from the last layer's heads
};

// Which parameters of a layer (LayerOps) an operator uses.
enum class LayerParam : uint8_t {
  kNone, kSelfQin, kSelfQ, kSelfK, kSelfV, kSelfOut, kAdd0, kCrossQin, kCrossQ, kCrossOut,
  kAdd1, kFfn1, kFfn2, kAdd2,
};

// A tensor handed to the dump sink after its operator ran: one instance of an activation
// (the file's Activation entry of its layer's name records the same buffer, type and shape).
struct StageSpec {
  const char* name;  // "self.q", "x0", ...
  BufferId buffer;
  int bits;          // 8: int8_t, 16: int16_t
  uint64_t count;    // elements
  std::vector<int64_t> shape;  // as stored in the buffer: [rows, cols] or head-major [heads, tokens, hd]
};

struct OpSpec {
  OpKind kind;
  int layer = -1;  // -1: before the layers
  const char* name = "";
  LayerParam param = LayerParam::kNone;
  std::vector<BufferId> reads, writes;
  // The model file's tensors this operator reads, in the order Model::prepare binds them
  // (parameter groups in the suffix order of vedet/stage_names.h, namespace constant).
  std::vector<std::string> constants;
  std::vector<StageSpec> stages;
  // The heads of a layer before the last run only when a dump sink asks for every layer.
  bool dumps_only = false;
};

std::vector<OpSpec> decoder_schedule(const DecoderDims& d);

}  // namespace int8
}  // namespace vedet
