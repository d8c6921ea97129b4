// vedet-convert: checkpoint + configuration + rig + calibration frames -> one int8 model file.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace vedet {

// One calibration frame's camera images, read by the caller: one per camera in rig order, BGR,
// at the network input size (after the rig's resize and crop), rows of 3 x input width bytes.
struct CalibrationImages {
  std::string name;  // for messages (e.g. the directory)
  std::vector<std::vector<uint8_t>> bgr;
};

struct ConvertOptions {
  std::string checkpoint, config, rig, out;
  std::vector<std::string> calib, calib_prev, calib_motion;  // one per calibration frame
  // Camera images instead of features (a configuration with a backbone section): the int8
  // backbone and neck go into the model file too, calibrated on these images, and the decoder
  // is calibrated on the features the float backbone makes of them. calib_prev_images: the past
  // frames of a 2-frame model (calib_motion as with features).
  std::vector<CalibrationImages> calib_images, calib_prev_images;
  std::string method = "mse";  // minmax | percentile[:P] | mse | entropy
  // The image network's calibration (with calib_images): the same methods. minmax by default:
  // on the synthetic model's 100 further frames mse measured the same (mAP +0.08 against +0.05
  // points of float, neck SQNR 33.4 against 33.3 dB) and entropy clipped the neck to 6 dB
  // (docs/quantization.md).
  std::string image_method = "minmax";
  int threads = 0;                          // float path threads during calibration
  int softmax_prob_one = 32767;             // e_j at the row maximum (quant/softmax.h)
  int qk_bits = 13;                         // attention queries and keys: 8 or 13 (int16)
  std::string weight_rounding = "gptq";     // gptq (output-error-aware rounding) | nearest
  // Tensor groups stored as int16 (docs/quantization.md):
  //   "box-hidden": the box branch's hidden activations (after each ReLU). On by default: the
  //     box centres are the most sensitive output (docs/quantization.md has the measurement).
  //   "query-weights": the query-side projections' weights as 12-bit values in int16. Off by
  //     default: with GPTQ rounding it measured +0.7 dB at the last layer for 40% more file.
  //   "token-weights": the cross-attention key and value weights as 12-bit int16 (the token
  //     rows widened to int16 per row block). "head-weights": the heads' weights, where their
  //     input is int16. Off by default: +2.7 dB and 95% agreement on the tests' random-weight
  //     cases (not on every seed), no gain on the trained model, 8% more time per frame.
  std::vector<std::string> int16 = {"box-hidden"};
  // SmoothQuant-style migration on the token side (--smooth ALPHA; 0: off, the default): per
  // feature channel c, s[c] = max|X_c|^alpha / max|W_c|^(1 - alpha) over the calibration
  // features and the columns of every layer's W_k, W_v; X and P are stored divided by s, the
  // columns of W_k, W_v multiplied by it (docs/quantization.md).
  double smooth_alpha = 0;
  std::function<void(const std::string&)> progress;  // one line per step (may be empty)
};

struct ActivationSummary {
  std::string name;
  int bits = 8;  // 8, 13 (int16 storage, clamped to +-4095) or 16
  double scale = 0;
  int zero_point = 0;
  double saturation = 0;  // fraction of calibration values outside the representable range
  double min = 0, max = 0;
};

// The image network in the summary.
struct ImageNetSummary {
  int tensors = 0, operators = 0;
  std::string method;              // its calibration method
  uint64_t weight_bytes = 0;       // int8 weights, int32 biases and multipliers
  uint64_t arena_bytes = 0;        // one camera's activations
  uint64_t scratch_per_worker = 0;
  int64_t multiply_adds = 0;       // per camera
  std::vector<ActivationSummary> activations;
};

struct ConvertSummary {
  uint64_t file_bytes = 0;
  uint64_t weight_bytes = 0;       // int8 weights and int32 biases
  uint64_t table_bytes = 0;        // rig and lookup tables
  uint64_t arena_bytes = 0;        // activations (the memory plan)
  uint64_t arena_lower_bound = 0;  // largest total of buffers alive at once
  uint64_t scratch_per_worker = 0;
  int frames = 0;
  std::string method;
  std::vector<ActivationSummary> activations;
  std::vector<std::string> int16_tensors;
  double smooth_alpha = 0;              // 0: no smoothing
  double smooth_min = 1, smooth_max = 1;  // the range of the factors s[c]
  double seconds = 0;
  bool images = false;  // the model has an image network
  ImageNetSummary image;
};

// Throws vedet::Error naming the file and the problem.
ConvertSummary convert_model(const ConvertOptions& options);

// The summary as printed by vedet-convert.
std::string format_summary(const ConvertSummary& s);

}  // namespace vedet
