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
}  // namespace vedet
