#include "vedet/int8/schedule.h"
#include "vedet/stage_names.h"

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
  op(OpKind::kQuantizeFeatures, -1, stage::kFeatures, LayerParam::kNone, {}, {kBufFeatures},
     {{stage::kFeatures, kBufFeatures, 8, T * C}});
  if (d.frames == 2)
    op(OpKind::kPastEncoding, -1, stage::kKeyPosPast, LayerParam::kNone, {},
       {kBufCamBias, kBufKeyPosPast}, {{stage::kKeyPosPast, kBufKeyPosPast, 8, T1 * C}});
  const std::vector<BufferId> kv_reads =
      d.frames == 2 ? std::vector<BufferId>{kBufFeatures, kBufKeyPosPast}
                    : std::vector<BufferId>{kBufFeatures};
  for (int l = 0; l < d.L; ++l) {
    if (l == 0) {
      op(OpKind::kLayerZeroConstants, l, stage::kX0, LayerParam::kNone, {}, {kBufX16, kBufQ},
         {{stage::kX0, kBufX16, 16, mc}, {stage::kCrossQ, kBufQ, qkb, mc}});
    } else {
      // 1. self-attention: query = key = x + query_pos, value = x
      op(OpKind::kAddQueryPos, l, stage::kSelfQin, LayerParam::kSelfQin, {kBufX16}, {kBufQueryIn},
         {{stage::kSelfQin, kBufQueryIn, 16, mc}});
      linear(l, stage::kSelfQ, LayerParam::kSelfQ, kBufQueryIn, kBufQ, qkb, mc);
      linear(l, stage::kSelfK, LayerParam::kSelfK, kBufQueryIn, kBufKSelf, qkb, mc);
      linear(l, stage::kSelfV, LayerParam::kSelfV, kBufX16, kBufVSelf, 8, mc);
      op(OpKind::kSelfAttention, l, stage::kSelfAtt, LayerParam::kNone, {kBufQ, kBufKSelf, kBufVSelf},
         {kBufAttention}, {{stage::kSelfAtt, kBufAttention, 16, mc}});
      linear(l, stage::kSelfOut, LayerParam::kSelfOut, kBufAttention, kBufSublayer, 16, mc);
      op(OpKind::kAddNorm, l, stage::kRes0, LayerParam::kAdd0, {kBufX16, kBufSublayer},
         {kBufResidual, kBufX16}, {{stage::kRes0, kBufResidual, 16, mc}, {stage::kX0, kBufX16, 16, mc}});
      // 2. cross-attention over the tokens of every frame: query = x + query_pos
      op(OpKind::kAddQueryPos, l, stage::kCrossQin, LayerParam::kCrossQin, {kBufX16}, {kBufQueryIn},
         {{stage::kCrossQin, kBufQueryIn, 16, mc}});
      linear(l, stage::kCrossQ, LayerParam::kCrossQ, kBufQueryIn, kBufQ, qkb, mc);
    }
    op(OpKind::kTokenProjection, l, stage::kCrossK, LayerParam::kNone, kv_reads,
       {kBufKCross, kBufVCross},
       {{stage::kCrossK, kBufKCross, qkb, T * C}, {stage::kCrossV, kBufVCross, 8, T * C}});
    op(OpKind::kCrossAttention, l, stage::kCrossAtt, LayerParam::kNone, {kBufQ, kBufKCross, kBufVCross},
       {kBufAttention}, {{stage::kCrossAtt, kBufAttention, 16, mc}});
    linear(l, stage::kCrossOut, LayerParam::kCrossOut, kBufAttention, kBufSublayer, 16, mc);
    op(OpKind::kAddNorm, l, stage::kRes1, LayerParam::kAdd1, {kBufX16, kBufSublayer},
       {kBufResidual, kBufX16}, {{stage::kRes1, kBufResidual, 16, mc}, {stage::kX1, kBufX16, 16, mc}});
    // 3. FFN
    linear(l, stage::kFfnHidden, LayerParam::kFfn1, kBufX16, kBufFfnHidden, 16, M * d.ffn);
    linear(l, stage::kFfnOut, LayerParam::kFfn2, kBufFfnHidden, kBufSublayer, 16, mc);
    op(OpKind::kAddNorm, l, stage::kRes2, LayerParam::kAdd2, {kBufX16, kBufSublayer},
       {kBufResidual, kBufX16}, {{stage::kRes2, kBufResidual, 16, mc}, {stage::kX2, kBufX16, 16, mc}});
    // 4. heads: every layer for dumps, else the last only
    op(OpKind::kHeads, l, stage::kLayerOut, LayerParam::kNone, {kBufX16},
       {kBufLayerOut, kBufClsAcc, kBufClsFloat, kBufRegA, kBufRegB, kBufBoxAcc, kBufBoxFloat},
       {{stage::kLayerOut, kBufLayerOut, 16, mc}});
    s.back().dumps_only = l + 1 < d.L;
  }
  op(OpKind::kDecode, -1, "decode", LayerParam::kNone, {kBufClsFloat, kBufBoxFloat}, {kBufOrder},
     {});
  return s;
}

}  // namespace int8
}  // namespace vedet
