// Buffer requests of a synthetic int8 decoder schedule shaped like VEDet's transformer decoder:
// per layer self-attention, cross-attention to the image tokens, FFN, each followed by a residual
// add and a layernorm, with the scratch a tiled int8 kernel would need.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "vedet/plan.h"

namespace vedet::test {

struct DecoderShape {
  std::string name;
  int64_t queries = 900;      // M
  int64_t keys = 48000;       // N image tokens (all cameras, all frames)
  int64_t embed = 256;        // C
  int64_t ffn = 2048;         // F
  int64_t layers = 6;
  int64_t query_tile = 32;    // queries per cross-attention tile (bounds the score scratch)
  int64_t classes = 10;
  uint32_t alignment = 64;
  bool heads_on_every_layer = false;  // keep every layer's output for the heads (PETR style)
};

std::vector<BufferRequest> transformer_schedule(const DecoderShape& shape);

// Shapes from a tiny test model to the released one, and a two-frame variant.
std::vector<DecoderShape> decoder_shapes();

// A shape with every dimension drawn at random around the realistic ranges.
DecoderShape random_decoder_shape(uint64_t seed);

}  // namespace vedet::test
