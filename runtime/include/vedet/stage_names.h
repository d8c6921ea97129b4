// The names of the decoder's stages, written here once: the activations the float path's
// observers report, the int8 session dumps (--dump-stages), the converter calibrates and
// vedet-drift compares, and the stems of the model file's constants ("l3.self.q.w": layer 3's
// self-attention query weights). Every consumer uses these constants, so a name cannot be
// misspelt in one place and not in another; layer_tensor(l, name) gives "l<l>.<name>".
#pragma once

namespace vedet {
namespace stage {

// Token side, before the layers.
constexpr const char* kFeatures = "features";      // the image features, token-major
constexpr const char* kTokensXp = "tokens_xp";     // features + key_pos: the key GEMM's input
constexpr const char* kKeyPosCur = "key_pos_cur";  // the current frame's positional encoding
constexpr const char* kKeyPosPast = "key_pos_past";
constexpr const char* kQueryPos = "query_pos";
// The positional-encoding MLP's layers, followed by their index: "pe.pre0", "pe.h0".
constexpr const char* kPePre = "pe.pre";  // before the GELU
constexpr const char* kPeHidden = "pe.h";  // after it

// A layer, in execution order.
constexpr const char* kSelfQin = "self.qin";  // x + query_pos
constexpr const char* kSelfQ = "self.q";
constexpr const char* kSelfK = "self.k";
constexpr const char* kSelfV = "self.v";
constexpr const char* kSelfAtt = "self.att";
constexpr const char* kSelfOut = "self.out";
constexpr const char* kRes0 = "res0";  // x + self.out, before the LayerNorm
constexpr const char* kX0 = "x0";      // after it
constexpr const char* kCrossQin = "cross.qin";
constexpr const char* kCrossQ = "cross.q";
constexpr const char* kCrossK = "cross.k";
constexpr const char* kCrossV = "cross.v";
constexpr const char* kCrossAtt = "cross.att";
constexpr const char* kCrossOut = "cross.out";
constexpr const char* kRes1 = "res1";
constexpr const char* kX1 = "x1";
constexpr const char* kFfnHidden = "ffn.h";
constexpr const char* kFfnOut = "ffn.out";
constexpr const char* kRes2 = "res2";
constexpr const char* kX2 = "x2";
constexpr const char* kLayerOut = "o";  // the post-norm output the heads read
// The box branch's hidden layers, followed by their index: "reg.h0".
constexpr const char* kRegHidden = "reg.h";

}  // namespace stage

// The model file's constants: each operator lists the tensors it reads (Operator.constants),
// named "<stem><suffix>", a layer's prefixed by layer_tensor(): "l3.ffn1.w". Stems that are not
// stage names are written here; the suffixes of each parameter group are the order in which
// decoder_schedule() lists them and Model::prepare binds them.
namespace constant {

constexpr const char* kValidCells = "valid_cells";    // int32: the unpadded cells of a camera
constexpr const char* kTokenSmooth = "token_smooth";  // float: per-channel smoothing factors
constexpr const char* kQueryPoints = "query_points";  // float [M x 3]: the reference points
// The past frame's positional encoding.
constexpr const char* kPeFreq = "pe.freq";
constexpr const char* kPeSin = "pe.sin";
constexpr const char* kPeDirs = "pe.dirs";
constexpr const char* kPeCameraWeights = "pe.l0.cam.w";
constexpr const char* kPeLinear = "pe.l";  // followed by the layer index: "pe.l0"
constexpr const char* kPeGelu = "pe.gelu";  // followed by the hidden layer index
// Layer 0's constants.
constexpr const char* kX0Const = "x0.const";
constexpr const char* kCrossQConst = "cross.q.const";
// A layer's other parameter groups.
constexpr const char* kSelfSoftmax = "self.softmax";
constexpr const char* kCrossSoftmax = "cross.softmax";
constexpr const char* kAdd0 = "add0";
constexpr const char* kAdd1 = "add1";
constexpr const char* kAdd2 = "add2";
constexpr const char* kNorm0 = "norm0";
constexpr const char* kNorm1 = "norm1";
constexpr const char* kNorm2 = "norm2";
constexpr const char* kFfn1 = "ffn1";
constexpr const char* kFfn2 = "ffn2";
constexpr const char* kPostNorm = "post_norm";
constexpr const char* kCls = "cls";
constexpr const char* kReg = "reg";  // followed by the layer index: "reg0"
// 12-bit token weights: the key as one GEMM over [X | P], per frame.
constexpr const char* kCrossKCat = "cross.k.cat";
constexpr const char* kCrossKCatPast = "cross.k.cat_past";

// Suffixes. A requantised linear: weights, bias, multipliers, output zero point and clamp.
constexpr const char* kWeights = ".w";
constexpr const char* kBias = ".b";
constexpr const char* kMultipliers = ".m";
constexpr const char* kMultipliersPast = ".m_past";  // a dual linear's past-frame multipliers
constexpr const char* kOutput = ".out";
constexpr const char* kScale = ".scale";  // a linear whose accumulator leaves the integers
// LayerNorm: gamma, beta, the epsilon term, and (input bits, gamma shift, output zero point).
constexpr const char* kGamma = ".g";
constexpr const char* kBeta = ".b";
constexpr const char* kEpsilon = ".eps";
constexpr const char* kLayerNormParams = ".p";

}  // namespace constant
}  // namespace vedet
