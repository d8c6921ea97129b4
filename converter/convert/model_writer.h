// Builds the flatbuffer model file: tensors (64-byte aligned data), configuration, rig, memory
// plan, calibration provenance and activation quantisation.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "vedet/config.h"
#include "vedet/host/convert.h"
#include "vedet/int8/layout.h"
#include "vedet/int8/schedule.h"
#include "vedet/rig.h"
#include "vedet/schema/vedet_generated.h"

namespace vedet {

class ModelWriter {
 public:
  // The image network (schema version 4), in the graph's order.
  struct ImageOperator {
    int kind = 0;
    std::string name;
    std::vector<std::string> constants;
  };
  struct ImageNetwork {
    bool present = false;
    std::vector<ActivationSummary> activations;  // per graph tensor
    std::vector<ImageOperator> operators;        // per graph op
    uint64_t arena_size = 0, scratch_size = 0;
    int calib_images = 0;
    std::string calib_method;
  };
  struct Meta {
    ModelConfig cfg;
    Rig rig;
    ImageLayout layout;
    std::vector<int8::OpSpec> operators;  // the decoder's schedule, in execution order
    std::vector<int8::BufferSpec> buffers;
    std::vector<uint64_t> offsets;
    uint64_t arena_size = 0, lower_bound = 0, scratch_size = 0;
    std::string calib_method;
    int calib_frames = 0;
    uint64_t calib_hash = 0;
    std::vector<std::string> int16_tensors;
    int qk_bits = 8;
    int reg_hidden_bits = 8;
    int token_weight_bits = 8;
    bool smoothing = false;  // tensor token_smooth present
    double smoothing_alpha = 0;
    std::vector<ActivationSummary> activations;
    ImageNetwork image;
  };

  void add_tensor(const std::string& name, fb::DType dtype, std::vector<int64_t> shape,
                  std::vector<uint8_t> bytes);
  // Writes the file; returns its size. Throws vedet::Error.
  uint64_t write(const std::string& path, const Meta& meta);

 private:
  struct Pending {
    std::string name;
    fb::DType dtype;
    std::vector<int64_t> shape;
    std::vector<uint8_t> bytes;
  };
  std::vector<Pending> tensors_;
};

}  // namespace vedet
