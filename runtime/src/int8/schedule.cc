#include "vedet/int8/schedule.h"
#include "vedet/stage_names.h"

namespace vedet {
namespace int8 {

namespace {

using Names = std::vector<std::string>;
namespace k = constant;

void group(Names* v, const std::string& stem, std::initializer_list<const char*> suffixes) {
  for (const char* s : suffixes) v->push_back(stem + s);
}
// The parameter groups, in the order Model::prepare binds them.
void linear_group(Names* v, const std::string& stem) {
  group(v, stem, {k::kWeights, k::kBias, k::kMultipliers, k::kOutput});
}
void layernorm_group(Names* v, const std::string& stem) {
  group(v, stem, {k::kGamma, k::kBeta, k::kEpsilon, k::kLayerNormParams});
}
void acc_group(Names* v, const std::string& stem) {
  group(v, stem, {k::kWeights, k::kBias, k::kScale});
}

// The tensor stem of a layer's linear operator.
const char* linear_stem(LayerParam p) {
  switch (p) {
    case LayerParam::kSelfQ: return stage::kSelfQ;
    case LayerParam::kSelfK: return stage::kSelfK;
    case LayerParam::kSelfV: return stage::kSelfV;
    case LayerParam::kSelfOut: return stage::kSelfOut;
    case LayerParam::kCrossQ: return stage::kCrossQ;
    case LayerParam::kCrossOut: return stage::kCrossOut;
    case LayerParam::kFfn1: return k::kFfn1;
    case LayerParam::kFfn2: return k::kFfn2;
    default: return "";
  }
}

// The constants each operator reads.
Names op_constants(const DecoderDims& d, const OpSpec& o) {
  Names v;
  const int l = o.layer;
  auto n = [&](const char* what) { return layer_tensor(l, what); };
  switch (o.kind) {
    case OpKind::kQuantizeFeatures:
      v.push_back(k::kValidCells);
      if (d.smoothing) v.push_back(k::kTokenSmooth);
      break;
    case OpKind::kPastEncoding: {
      v = {k::kPeFreq, k::kPeSin, k::kPeDirs, k::kPeCameraWeights};
      linear_group(&v, std::string(k::kPeLinear) + "0");
      const size_t nh = d.pe_hidden.size();
      for (size_t i = 0; i < nh; ++i) v.push_back(k::kPeGelu + std::to_string(i));
      for (size_t i = 1; i <= nh; ++i) linear_group(&v, k::kPeLinear + std::to_string(i));
      break;
    }
    case OpKind::kLayerZeroConstants:
      // query_pos too: the query side's positional encoding, dumped as a stage of its own
      // (the only reader in a one-layer decoder).
      v = {n(k::kX0Const), n(k::kCrossQConst), stage::kQueryPos};
      break;
    case OpKind::kAddQueryPos:
      v = {stage::kQueryPos, n(o.param == LayerParam::kSelfQin ? stage::kSelfQin : stage::kCrossQin)};
      break;
    case OpKind::kLinear:
      linear_group(&v, n(linear_stem(o.param)));
      break;
    case OpKind::kSelfAttention:
      v = {n(k::kSelfSoftmax)};
      break;
    case OpKind::kTokenProjection:
      v = {stage::kKeyPosCur};
      if (d.token_weight_bits == 16) {
        linear_group(&v, n(k::kCrossKCat));
        if (d.frames == 2) linear_group(&v, n(k::kCrossKCatPast));
      } else {
        group(&v, n(stage::kCrossK), {k::kWeights, k::kBias, k::kMultipliers});
        if (d.frames == 2) v.push_back(n(stage::kCrossK) + k::kMultipliersPast);
        v.push_back(n(stage::kCrossK) + k::kOutput);
      }
      linear_group(&v, n(stage::kCrossV));
      break;
    case OpKind::kCrossAttention:
      v = {n(k::kCrossSoftmax)};
      break;
    case OpKind::kAddNorm: {
      const bool a0 = o.param == LayerParam::kAdd0, a1 = o.param == LayerParam::kAdd1;
      v = {n(a0 ? k::kAdd0 : a1 ? k::kAdd1 : k::kAdd2)};
      layernorm_group(&v, n(a0 ? k::kNorm0 : a1 ? k::kNorm1 : k::kNorm2));
      break;
    }
    case OpKind::kHeads: {
      layernorm_group(&v, n(k::kPostNorm));
      acc_group(&v, n(k::kCls));
      const size_t nr = d.reg_hidden.size();
      for (size_t i = 0; i < nr; ++i) linear_group(&v, n(k::kReg) + std::to_string(i));
      acc_group(&v, n(k::kReg) + std::to_string(nr));
      v.push_back(k::kQueryPoints);
      break;
    }
    case OpKind::kDecode:
      break;
  }
  return v;
}

}  // namespace

std::vector<OpSpec> decoder_schedule(const DecoderDims& d) {
  const uint64_t M = d.M, C = d.C, T = d.tokens(), T1 = d.tokens_per_frame();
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
  // A stage of `rows` x `cols`, or head-major over `rows` tokens (the cross-attention K and V).
  auto rows = [&](const char* name, BufferId b, int bits, uint64_t r, uint64_t cols) {
    return StageSpec{name, b, bits, r * cols, {int64_t(r), int64_t(cols)}};
  };
  auto head_major = [&](const char* name, BufferId b, int bits, uint64_t tokens) {
    return StageSpec{name, b, bits, tokens * C, {d.heads, int64_t(tokens), d.hd}};
  };
  auto linear = [&](int l, const char* name, LayerParam p, BufferId in, BufferId out, int bits,
                    uint64_t cols) {
    op(OpKind::kLinear, l, name, p, {in}, {out}, {rows(name, out, bits, M, cols)});
  };
  op(OpKind::kQuantizeFeatures, -1, stage::kFeatures, LayerParam::kNone, {}, {kBufFeatures},
     {rows(stage::kFeatures, kBufFeatures, 8, T, C)});
  if (d.frames == 2)
    op(OpKind::kPastEncoding, -1, stage::kKeyPosPast, LayerParam::kNone, {},
       {kBufCamBias, kBufKeyPosPast}, {rows(stage::kKeyPosPast, kBufKeyPosPast, 8, T1, C)});
  const std::vector<BufferId> kv_reads =
      d.frames == 2 ? std::vector<BufferId>{kBufFeatures, kBufKeyPosPast}
                    : std::vector<BufferId>{kBufFeatures};
  for (int l = 0; l < d.L; ++l) {
    if (l == 0) {
      op(OpKind::kLayerZeroConstants, l, stage::kX0, LayerParam::kNone, {}, {kBufX16, kBufQ},
         {rows(stage::kX0, kBufX16, 16, M, C), rows(stage::kCrossQ, kBufQ, qkb, M, C)});
    } else {
      // 1. self-attention: query = key = x + query_pos, value = x
      op(OpKind::kAddQueryPos, l, stage::kSelfQin, LayerParam::kSelfQin, {kBufX16}, {kBufQueryIn},
         {rows(stage::kSelfQin, kBufQueryIn, 16, M, C)});
      linear(l, stage::kSelfQ, LayerParam::kSelfQ, kBufQueryIn, kBufQ, qkb, C);
      linear(l, stage::kSelfK, LayerParam::kSelfK, kBufQueryIn, kBufKSelf, qkb, C);
      linear(l, stage::kSelfV, LayerParam::kSelfV, kBufX16, kBufVSelf, 8, C);
      op(OpKind::kSelfAttention, l, stage::kSelfAtt, LayerParam::kNone, {kBufQ, kBufKSelf, kBufVSelf},
         {kBufAttention}, {rows(stage::kSelfAtt, kBufAttention, 16, M, C)});
      linear(l, stage::kSelfOut, LayerParam::kSelfOut, kBufAttention, kBufSublayer, 16, C);
      op(OpKind::kAddNorm, l, stage::kRes0, LayerParam::kAdd0, {kBufX16, kBufSublayer},
         {kBufResidual, kBufX16}, {rows(stage::kRes0, kBufResidual, 16, M, C), rows(stage::kX0, kBufX16, 16, M, C)});
      // 2. cross-attention over the tokens of every frame: query = x + query_pos
      op(OpKind::kAddQueryPos, l, stage::kCrossQin, LayerParam::kCrossQin, {kBufX16}, {kBufQueryIn},
         {rows(stage::kCrossQin, kBufQueryIn, 16, M, C)});
      linear(l, stage::kCrossQ, LayerParam::kCrossQ, kBufQueryIn, kBufQ, qkb, C);
    }
    op(OpKind::kTokenProjection, l, stage::kCrossK, LayerParam::kNone, kv_reads,
       {kBufKCross, kBufVCross},
       {head_major(stage::kCrossK, kBufKCross, qkb, T), head_major(stage::kCrossV, kBufVCross, 8, T)});
    op(OpKind::kCrossAttention, l, stage::kCrossAtt, LayerParam::kNone, {kBufQ, kBufKCross, kBufVCross},
       {kBufAttention}, {rows(stage::kCrossAtt, kBufAttention, 16, M, C)});
    linear(l, stage::kCrossOut, LayerParam::kCrossOut, kBufAttention, kBufSublayer, 16, C);
    op(OpKind::kAddNorm, l, stage::kRes1, LayerParam::kAdd1, {kBufX16, kBufSublayer},
       {kBufResidual, kBufX16}, {rows(stage::kRes1, kBufResidual, 16, M, C), rows(stage::kX1, kBufX16, 16, M, C)});
    // 3. FFN
    linear(l, stage::kFfnHidden, LayerParam::kFfn1, kBufX16, kBufFfnHidden, 16, d.ffn);
    linear(l, stage::kFfnOut, LayerParam::kFfn2, kBufFfnHidden, kBufSublayer, 16, C);
    op(OpKind::kAddNorm, l, stage::kRes2, LayerParam::kAdd2, {kBufX16, kBufSublayer},
       {kBufResidual, kBufX16}, {rows(stage::kRes2, kBufResidual, 16, M, C), rows(stage::kX2, kBufX16, 16, M, C)});
    // 4. heads: every layer for dumps, else the last only
    op(OpKind::kHeads, l, stage::kLayerOut, LayerParam::kNone, {kBufX16},
       {kBufLayerOut, kBufClsAcc, kBufClsFloat, kBufRegA, kBufRegB, kBufBoxAcc, kBufBoxFloat},
       {rows(stage::kLayerOut, kBufLayerOut, 16, M, C)});
    s.back().dumps_only = l + 1 < d.L;
  }
  op(OpKind::kDecode, -1, "decode", LayerParam::kNone, {kBufClsFloat, kBufBoxFloat}, {kBufOrder},
     {});
  for (OpSpec& o : s) o.constants = op_constants(d, o);
  return s;
}

}  // namespace int8
}  // namespace vedet
