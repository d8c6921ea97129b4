#include "vedet/int8/schedule.h"

namespace vedet {
namespace int8 {

std::vector<OpSpec> decoder_schedule(const DecoderDims& d) {
  const uint64_t M = d.M, C = d.C, T = d.tokens(), T1 = d.tokens_per_frame();
  const uint64_t mc = M * C;
  const int qkb = d.qk_bits == 8 ? 8 : 16;
  std::vector<OpSpec> s;
  auto op = [&](OpKind kind, int layer, const char* name, LayerParam param,
                std::vector<BufferId> reads, std::vector<BufferId> writes,
                std::vector<StageSpec> stages) {
    OpSpec o;
    o.kind = kind;
    o.layer = layer;
    o.name = name;
    o.param = param;
    o.reads = std::move(reads);
    o.writes = std::move(writes);
    o.stages = std::move(stages);
    s.push_back(std::move(o));
  };
  auto linear = [&](int l, const char* name, LayerParam p, BufferId in, BufferId out, int bits,
                    uint64_t count) {
    op(OpKind::kLinear, l, name, p, {in}, {out}, {{name, out, bits, count}});
  };
  op(OpKind::kQuantizeFeatures, -1, "features", LayerParam::kNone, {}, {kBufFeatures},
     {{"features", kBufFeatures, 8, T * C}});
  if (d.frames == 2)
    op(OpKind::kPastEncoding, -1, "key_pos_past", LayerParam::kNone, {},
       {kBufCamBias, kBufKeyPosPast}, {{"key_pos_past", kBufKeyPosPast, 8, T1 * C}});
  const std::vector<BufferId> kv_reads =
      d.frames == 2 ? std::vector<BufferId>{kBufFeatures, kBufKeyPosPast}
                    : std::vector<BufferId>{kBufFeatures};
  for (int l = 0; l < d.L; ++l) {
    if (l == 0) {
      op(OpKind::kLayerZeroConstants, l, "x0", LayerParam::kNone, {}, {kBufX16, kBufQ},
         {{"x0", kBufX16, 16, mc}, {"cross.q", kBufQ, qkb, mc}});
    } else {
      // 1. self-attention: query = key = x + query_pos, value = x
      op(OpKind::kAddQueryPos, l, "self.qin", LayerParam::kSelfQin, {kBufX16}, {kBufQueryIn},
         {{"self.qin", kBufQueryIn, 16, mc}});
      linear(l, "self.q", LayerParam::kSelfQ, kBufQueryIn, kBufQ, qkb, mc);
      linear(l, "self.k", LayerParam::kSelfK, kBufQueryIn, kBufKSelf, qkb, mc);
      linear(l, "self.v", LayerParam::kSelfV, kBufX16, kBufVSelf, 8, mc);
      op(OpKind::kSelfAttention, l, "self.att", LayerParam::kNone, {kBufQ, kBufKSelf, kBufVSelf},
         {kBufAttention}, {{"self.att", kBufAttention, 16, mc}});
      linear(l, "self.out", LayerParam::kSelfOut, kBufAttention, kBufSublayer, 16, mc);
      op(OpKind::kAddNorm, l, "res0", LayerParam::kAdd0, {kBufX16, kBufSublayer},
         {kBufResidual, kBufX16}, {{"res0", kBufResidual, 16, mc}, {"x0", kBufX16, 16, mc}});
      // 2. cross-attention over the tokens of every frame: query = x + query_pos
      op(OpKind::kAddQueryPos, l, "cross.qin", LayerParam::kCrossQin, {kBufX16}, {kBufQueryIn},
         {{"cross.qin", kBufQueryIn, 16, mc}});
      linear(l, "cross.q", LayerParam::kCrossQ, kBufQueryIn, kBufQ, qkb, mc);
    }
    op(OpKind::kTokenProjection, l, "cross.k", LayerParam::kNone, kv_reads,
       {kBufKCross, kBufVCross},
       {{"cross.k", kBufKCross, qkb, T * C}, {"cross.v", kBufVCross, 8, T * C}});
    op(OpKind::kCrossAttention, l, "cross.att", LayerParam::kNone, {kBufQ, kBufKCross, kBufVCross},
       {kBufAttention}, {{"cross.att", kBufAttention, 16, mc}});
    linear(l, "cross.out", LayerParam::kCrossOut, kBufAttention, kBufSublayer, 16, mc);
    op(OpKind::kAddNorm, l, "res1", LayerParam::kAdd1, {kBufX16, kBufSublayer},
       {kBufResidual, kBufX16}, {{"res1", kBufResidual, 16, mc}, {"x1", kBufX16, 16, mc}});
    // 3. FFN
    linear(l, "ffn.h", LayerParam::kFfn1, kBufX16, kBufFfnHidden, 16, M * d.ffn);
    linear(l, "ffn.out", LayerParam::kFfn2, kBufFfnHidden, kBufSublayer, 16, mc);
    op(OpKind::kAddNorm, l, "res2", LayerParam::kAdd2, {kBufX16, kBufSublayer},
       {kBufResidual, kBufX16}, {{"res2", kBufResidual, 16, mc}, {"x2", kBufX16, 16, mc}});
    // 4. heads: every layer for dumps, else the last only
    op(OpKind::kHeads, l, "o", LayerParam::kNone, {kBufX16},
       {kBufLayerOut, kBufClsAcc, kBufClsFloat, kBufRegA, kBufRegB, kBufBoxAcc, kBufBoxFloat},
       {{"o", kBufLayerOut, 16, mc}});
    s.back().dumps_only = l + 1 < d.L;
  }
  op(OpKind::kDecode, -1, "decode", LayerParam::kNone, {kBufClsFloat, kBufBoxFloat}, {kBufOrder},
     {});
  return s;
}

}  // namespace int8
}  // namespace vedet
