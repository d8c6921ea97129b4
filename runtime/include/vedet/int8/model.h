// A read-only view of an int8 model file (.vdet), used in place.
//
// load() treats the bytes as untrusted: the flatbuffers Verifier first, then semantic checks
// (schema version, configuration and rig consistency, every tensor the decoder needs present
// with the dtype and shape the configuration implies and data of exactly that size, every
// requantisation, LayerNorm, softmax and add parameter inside the range the kernels are proven
// for, the memory plan equal to the decoder's schedule and free of overlaps). A file that fails
// is rejected with one line saying why; nothing in it is trusted before that.
//
// The bytes are not copied: they must stay valid and unchanged while the Model (and every
// Session made from it) exists, and start at a 64-byte aligned address (mmap gives that; see
// MappedFile). Weights are read in place, in the packing the kernels use.
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "vedet/config.h"
#include "vedet/int8/layout.h"
#include "vedet/int8/schedule.h"
#include "vedet/plan.h"
#include "vedet/quant/gelu_lut.h"
#include "vedet/quant/layernorm.h"
#include "vedet/quant/requant.h"
#include "vedet/quant/softmax.h"
#include "vedet/rig.h"

namespace vedet {

namespace kernels {
struct RequantParams;
struct DualRequantParams;
}  // namespace kernels

namespace fb {
struct Model;
}

namespace int8 {

struct ImageNetworkModel;  // runtime/src/int8/image_net_int8.h

// Version of the file layout this runtime reads; files with a larger version are refused, and
// so are files older than kOldestSchemaVersion (layout 1: a memory plan whose lifetimes were
// not the operator schedule's; layout 2: constants looked up by name, not listed by the
// operators), with a line that says to convert again.
// Version 4 added the image backbone and neck (Model::image_network(); optional: a model may
// start from features). Version 5 redefined the attention's softmax as one pass over key tiles
// of Model::attention_key_tile() keys (quant/README.md); versions 3 and 4 defined it in two
// passes, which this runtime no longer computes, so they are refused with the same line.
constexpr uint32_t kSchemaVersion = 5;
constexpr uint32_t kOldestSchemaVersion = 5;

// FNV-1a 64 over the rig as the converter used it (sizes and every camera's intrinsics as used
// and extrinsics); stored in the file and re-checked on load.
uint64_t rig_hash(const Rig& rig, const ImageLayout& layout);
// The same from the values as stored: sizes (original h, w, input h, w, pad h, w, feature h, w)
// and per camera 25 doubles (intrinsics as used, 3x3, then cam2lidar, 4x4, row-major).
uint64_t rig_hash_values(const int64_t (&sizes)[8], const std::vector<double>& cameras);

// Activation quantisation: real = scale * (q - zero_point).
struct ActQuant {
  double scale = 1;
  int32_t zero_point = 0;
};

// out = requant(W a + bias); a and out are int8, or int16 on the query side (input_bits,
// output_bits).
struct LinearOp {
  const int8_t* w = nullptr;     // canonical packing (weight_bits 8)
  const int16_t* w16 = nullptr;  // int16 canonical packing, |w| <= 2047 (weight_bits 16)
  int n = 0, k = 0;
  int input_bits = 8, output_bits = 8, weight_bits = 8;
  const int32_t* bias = nullptr;
  std::vector<quant::QuantMultiplier> mult;
  int32_t zero_point = 0, out_min = -128, out_max = 127;
};

// int8 out = requant_dual(W a + bias, W b): K = W X + W P with separate scales.
struct DualLinearOp {
  const int8_t* w = nullptr;
  int n = 0, k = 0;
  const int32_t* bias = nullptr;
  std::vector<quant::DualMultiplier> mult;       // b = the table of the current frame / queries
  std::vector<quant::DualMultiplier> mult_past;  // b = the past frame's encoding (cross.k only)
  int32_t zero_point = 0, out_min = -128, out_max = 127;
  int output_bits = 8;
  // int16 (12-bit) token weights (DecoderDims::token_weight_bits 16): the key is one s16s16
  // GEMM over the row [X | P] widened to int16, K = 2C, with the inputs' scales folded into the
  // two halves of the weights, so each frame has its own weights, bias and multipliers:
  // cat[0] for the current frame (P = the table), cat[1] for the past frame (w above unused).
  LinearOp cat[2];
};

// The accumulator leaves the integer domain: value = (acc + bias) * scale[o].
struct AccLinearOp {
  const int8_t* w = nullptr;
  const int16_t* w16 = nullptr;  // int16 (12-bit) weights, int16 input (weight_bits 16)
  int n = 0, k = 0;
  int input_bits = 8, weight_bits = 8;
  const int32_t* bias = nullptr;
  const float* scale = nullptr;
};

struct SoftmaxOp {
  quant::SoftmaxParams softmax;
  quant::QuantMultiplier out_base;
  int32_t out_zero_point = 0;
};

struct AddOp {
  quant::DualMultiplier mult;
  int32_t a_zero_point = 0, b_zero_point = 0, out_zero_point = 0;
};

// One decoder layer. The query side (x, query_pos, x + query_pos, o_l) is int16, the token
// side (features, positional encodings, K, V) and the attention outputs int8.
struct LayerOps {
  // Layer 0 only: the frame-independent self-attention block and cross-attention query are
  // constants (x0 one int16 row shared by all queries; the query [M x C] int8).
  const int16_t* x0_const = nullptr;
  const void* cross_q_const = nullptr;  // int8 or int16 (qk_bits)
  AddOp self_qin;                  // x + query_pos (int16 + int16 -> int16)
  LinearOp self_q, self_k, self_v;  // int16 inputs; q, k int8 or 13-bit int16 outputs
  SoftmaxOp self_softmax;          // int16 output
  LinearOp self_out;               // int16 in, int16 out
  AddOp add0;                      // x + self.out (int16 + int16 -> int16)
  quant::LayerNormParams norm0;    // int16 -> int16
  AddOp cross_qin;
  LinearOp cross_q;                // int16 input
  DualLinearOp cross_k;            // W X + W P, int8 inputs
  LinearOp cross_v;                // int8 input
  LinearOp cross_out;              // int16 in, int16 out
  SoftmaxOp cross_softmax;
  AddOp add1;
  quant::LayerNormParams norm1;
  LinearOp ffn1;                   // int16 in, int16 out (ReLU)
  LinearOp ffn2;                   // int16 in, int16 out
  AddOp add2;
  quant::LayerNormParams norm2;
  quant::LayerNormParams post_norm;  // int16 -> int16
  AccLinearOp cls;                 // int16 input
  std::vector<LinearOp> reg_hidden;  // the first with int16 input
  AccLinearOp reg_out;
  ActQuant layer_out;              // o_l, for dumps
};

// The past frame's positional encoding, computed at run time (2-frame models).
struct PastEncodingOps {
  const int8_t* w1_camera = nullptr;  // [hidden0 x camera_fourier], packed
  LinearOp l0;                         // ray columns; its bias is the per-camera term
  std::vector<quant::Int8Lut> gelu;    // one per hidden layer
  std::vector<LinearOp> rest;          // layers 1..
  const int64_t* freq = nullptr;       // [bands], Q.24
  const int8_t* sin_table = nullptr;   // [2^16]
  const int32_t* dirs = nullptr;       // [cameras, valid cells, 3], Q.30 camera-frame rays
};

class Model {
 public:
  Model();
  ~Model();
  Model(const Model&) = delete;
  Model& operator=(const Model&) = delete;

  // Verifies and indexes `size` bytes at `data`. False with *error = the reason (one line).
  bool load(const void* data, size_t size, std::string* error);

  const ModelConfig& config() const { return cfg_; }
  const ImageLayout& layout() const { return layout_; }
  const DecoderDims& dims() const { return dims_; }
  int cameras() const { return dims_.cameras; }
  const std::string& rig_name() const { return rig_name_; }
  uint64_t rig_hash_value() const { return rig_hash_; }
  const std::vector<Mat4>& cam2lidar() const { return cam2lidar_; }
  // Per camera: the intrinsics as used (of the network input image, after resize and crop)
  // and the name, as the file stores them.
  const std::vector<Mat3>& intrinsics_used() const { return intrinsics_used_; }
  const std::vector<std::string>& camera_names() const { return camera_names_; }
  // The camera images' size before the test-time resize and crop. layout() holds the resize
  // and crop too (scale, resized_*, crop_*), derived from the two sizes as image_layout()
  // does, when they are consistent (original_h/w > 0 and the resized image covers the
  // input); otherwise layout().resized_h/w stay 0.
  int original_h() const { return original_h_; }
  int original_w() const { return original_w_; }

  // Memory plan.
  uint64_t arena_size() const { return arena_size_; }
  uint64_t arena_lower_bound() const { return lower_bound_; }
  uint64_t scratch_per_worker() const { return scratch_size_; }
  uint64_t buffer_offset(BufferId id) const { return offsets_[id]; }

  // Activation quantisation by name (nullptr if absent).
  const ActQuant* activation(const std::string& name) const;
  const ActQuant& features_quant() const { return features_; }
  const ActQuant& key_pos_cur_quant() const { return key_pos_cur_q_; }
  const ActQuant& key_pos_past_quant() const { return key_pos_past_q_; }
  const ActQuant& query_pos_quant() const { return query_pos_q_; }  // int16

  // Prepared operators (pointers into the file's bytes).
  const std::vector<LayerOps>& layers() const { return layers_; }
  // The operators, in execution order (the file's list, verified to be the decoder's schedule).
  const std::vector<OpSpec>& schedule() const { return schedule_; }
  const PastEncodingOps& past_encoding() const { return pe_; }
  const int8_t* key_pos_cur() const { return key_pos_cur_; }  // [tokens_per_frame x C]
  const int16_t* query_pos() const { return query_pos_; }     // [M x C]
  const float* query_points() const { return query_points_; }  // [M x 3]
  const int32_t* valid_cells() const { return valid_cells_; }   // [valid cells]
  // Token-side smoothing (vedet-convert --smooth): per channel c the features and the token
  // positional encodings are stored as x / s[c]; nullptr for a model without it.
  const float* token_smoothing() const { return token_smooth_; }
  // The factor that turns element i of a dequantised stage back into the float path's units:
  // s[i mod C] for "features", "key_pos_cur" and "key_pos_past" of a smoothed model, else 1.
  double stage_unsmooth(const std::string& name, size_t i) const;

  // The int8 image backbone and neck (camera images in), or nullptr for a model that starts
  // from features.
  const ImageNetworkModel* image_network() const { return image_.get(); }

  std::string calibration_method() const { return calib_method_; }
  int calibration_frames() const { return calib_frames_; }

 private:
  bool fail(std::string* error, const std::string& what);
  struct TensorRef;
  bool prepare(std::string* error);
  bool verify_operators(const fb::Model* m, const std::vector<BufferRequest>& plan,
                        std::string* error);
  bool load_image_network(const fb::Model* m, std::string* error);

  const fb::Model* root_ = nullptr;
  ModelConfig cfg_;
  ImageLayout layout_;
  DecoderDims dims_;
  std::string rig_name_;
  uint64_t rig_hash_ = 0;
  std::vector<Mat4> cam2lidar_;
  std::vector<Mat3> intrinsics_used_;
  std::vector<std::string> camera_names_;
  int original_h_ = 0, original_w_ = 0;
  uint64_t arena_size_ = 0, lower_bound_ = 0, scratch_size_ = 0;
  uint64_t offsets_[kNumBuffers] = {};
  std::unordered_map<std::string, int> tensor_index_;
  std::unordered_map<std::string, ActQuant> activations_;
  ActQuant features_, key_pos_cur_q_, key_pos_past_q_, query_pos_q_;
  std::vector<LayerOps> layers_;
  std::vector<OpSpec> schedule_;
  PastEncodingOps pe_;
  const int8_t* key_pos_cur_ = nullptr;
  const int16_t* query_pos_ = nullptr;
  const float* query_points_ = nullptr;
  const int32_t* valid_cells_ = nullptr;
  const float* token_smooth_ = nullptr;
  std::string calib_method_;
  int calib_frames_ = 0;
  std::unique_ptr<ImageNetworkModel> image_;
  std::vector<int> image_constants_;  // tensors the image network reads
};

// A model file mapped read-only (page aligned), for Model::load.
class MappedFile {
 public:
  MappedFile() = default;
  ~MappedFile();
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  bool open(const std::string& path, std::string* error);
  const void* data() const { return data_; }
  size_t size() const { return size_; }

 private:
  void* data_ = nullptr;
  size_t size_ = 0;
};

}  // namespace int8
}  // namespace vedet
