// Named float32 tensors read from a checkpoint (.pth or .safetensors).
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace vedet {

struct HostTensor {
  std::vector<int64_t> shape;
  std::vector<float> data;  // row-major (C order), converted to float32 whatever the stored dtype
  int64_t numel() const {
    int64_t n = 1;
    for (int64_t d : shape) n *= d;
    return n;
  }
};

std::string shape_str(const std::vector<int64_t>& shape);  // "[1920, 1280]"

using TensorMap = std::map<std::string, HostTensor>;

}  // namespace vedet
