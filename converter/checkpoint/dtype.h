// Element types a checkpoint can store, and their conversion to float32.
#pragma once
#include <cstddef>
#include <cstdint>

namespace vedet::checkpoint {

// Integer and bool types are accepted because real state dicts carry them (BatchNorm's
// num_batches_tracked is int64); they are converted to float32 like the rest.
enum class DType { F32, F16, BF16, F64, I64, I32, I16, I8, U8, Bool, Unsupported };

size_t dtype_size(DType dtype);  // bytes per element; 0 for Unsupported
const char* dtype_name(DType dtype);  // "float32", "float16", ...

// Converts `count` little-endian elements starting at `src` to float32.
void to_float(DType dtype, const uint8_t* src, size_t count, float* dst);

}  // namespace vedet::checkpoint
