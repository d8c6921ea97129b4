#include "vedet/int8/layout.h"
#include "vedet/stage_names.h"

#include <algorithm>

#include "../kernels/attention.h"
#include "vedet/int8/schedule.h"

namespace vedet {
namespace int8 {

int DecoderDims::max_reg_hidden() const {
  int m = ModelConfig::kCodeSize;
  for (int h : reg_hidden) m = std::max(m, h);
  return m;
}

int DecoderDims::max_pe_hidden() const {
  int m = C;
  for (int h : pe_hidden) m = std::max(m, h);
  return m;
}

DecoderDims decoder_dims(const ModelConfig& cfg, int cameras, const ImageLayout& layout,
                         int valid_cells, int qk_bits, int reg_hidden_bits,
                         int token_weight_bits) {
  DecoderDims d;
  d.token_weight_bits = token_weight_bits;
  d.qk_bits = qk_bits;
  d.reg_hidden_bits = reg_hidden_bits;
  d.C = cfg.embed_dims;
  d.M = cfg.num_query;
  d.L = cfg.num_layers;
  d.heads = cfg.num_heads;
  d.hd = cfg.num_heads > 0 ? cfg.embed_dims / cfg.num_heads : 0;
  d.ffn = cfg.ffn_dims;
  d.classes = cfg.num_classes();
  d.frames = cfg.frames;
  d.cameras = cameras;
  d.cells = layout.tokens_per_camera();
  d.valid_cells = valid_cells;
  d.bands = cfg.fourier_bands;
  d.pe_hidden = cfg.pe_hidden_dims;
  d.reg_hidden = cfg.reg_hidden_dims;
  return d;
}

std::vector<BufferSpec> decoder_buffers(const DecoderDims& d) {
  const uint64_t M = d.M, C = d.C, T = d.tokens(), T1 = d.tokens_per_frame();
  const bool two = d.frames == 2;
  const uint64_t h0 = d.pe_hidden.empty() ? 0 : d.pe_hidden[0];
  std::vector<BufferSpec> b(kNumBuffers);
  auto set = [&](BufferId id, const char* name, uint64_t bytes) {
    b[id] = BufferSpec{name, bytes, 64, 0, 0};
  };
  set(kBufFeatures, stage::kFeatures, T * C);
  set(kBufKeyPosPast, stage::kKeyPosPast, two ? T1 * C : 0);
  set(kBufCamBias, "camera_bias", two ? 4 * d.cameras * h0 : 0);
  const uint64_t qk = d.qk_bytes();
  set(kBufQ, "q", qk * M * C);
  set(kBufKSelf, "k_self", qk * M * C);
  set(kBufVSelf, "v_self", M * C);
  set(kBufKCross, "k_cross", qk * T * C);
  set(kBufVCross, "v_cross", T * C);
  set(kBufAttention, "attention", 2 * M * C);
  set(kBufSublayer, "sublayer", 2 * M * C);
  set(kBufResidual, "residual", 2 * M * C);
  set(kBufX16, "x16", 2 * M * C);
  set(kBufQueryIn, "query_in", 2 * M * C);
  set(kBufFfnHidden, "ffn_hidden", 2 * M * d.ffn);
  set(kBufLayerOut, "layer_out", 2 * M * C);
  const uint64_t rb = d.reg_hidden_bytes();
  set(kBufRegA, "reg_a", rb * M * d.max_reg_hidden());
  set(kBufRegB, "reg_b", rb * M * d.max_reg_hidden());
  set(kBufClsAcc, "cls_acc", 8 * M * d.classes);
  set(kBufBoxAcc, "box_acc", 8 * M * ModelConfig::kCodeSize);
  set(kBufClsFloat, "cls_float", 4 * M * d.classes);
  set(kBufBoxFloat, "box_float", 4 * M * ModelConfig::kCodeSize);
  set(kBufOrder, "order", 4 * M * d.classes);
  // Lifetimes: from the first operator that touches a buffer to the last (a buffer reused by
  // every layer lives across all of them).
  std::vector<bool> seen(kNumBuffers, false);
  const std::vector<OpSpec> ops = decoder_schedule(d);
  for (size_t i = 0; i < ops.size(); ++i) {
    const int32_t at = static_cast<int32_t>(i);
    for (const std::vector<BufferId>* list : {&ops[i].reads, &ops[i].writes})
      for (BufferId id : *list) {
        if (!seen[id]) b[id].first_op = at;
        seen[id] = true;
        b[id].last_op = at;
      }
  }
  return b;
}

namespace {
uint64_t align64(uint64_t n) { return (n + 63) / 64 * 64; }
}  // namespace

uint64_t worker_scratch_bytes(const DecoderDims& d) {
  const uint64_t att = align64(kernels::attention_scratch_bytes(kQueryRowBlock, d.hd));
  uint64_t pe = 0;
  if (d.frames == 2) {
    const uint64_t rows = kTokenRowBlock;
    // Fourier features of a row block, then two ping-pong hidden blocks.
    pe = align64(rows * d.ray_fourier()) + 2 * align64(rows * d.max_pe_hidden()) +
         align64(d.camera_fourier());
  }
  // Token projections of the cross-attention: a row block before its head-major scatter.
  // With int16 token weights, followed by the row block widened to int16: [X | P] for the
  // keys (2C values per row), X for the values.
  uint64_t proj = align64(uint64_t(kTokenRowBlock) * d.C * d.qk_bytes());
  if (d.token_weight_bits == 16) proj += align64(uint64_t(kTokenRowBlock) * 2 * d.C * 2);
  return std::max<uint64_t>(std::max(att, pe), proj);
}

uint64_t fnv1a(uint64_t h, const void* data, size_t n) {
  const unsigned char* c = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < n; ++i) {
    h ^= c[i];
    h *= 1099511628211ull;
  }
  return h;
}

std::string layer_tensor(int layer, const char* what) {
  return "l" + std::to_string(layer) + "." + what;
}

}  // namespace int8
}  // namespace vedet
