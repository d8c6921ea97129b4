#include "dtype.h"

#include <cmath>
#include <cstring>

namespace vedet::checkpoint {
namespace {

// Little-endian loads written with shifts, so they are right whatever the host's byte order.
uint16_t load_u16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }

uint32_t load_u32(const uint8_t* p) {
  return uint32_t{p[0]} | (uint32_t{p[1]} << 8) | (uint32_t{p[2]} << 16) | (uint32_t{p[3]} << 24);
}

uint64_t load_u64(const uint8_t* p) { return uint64_t{load_u32(p)} | (uint64_t{load_u32(p + 4)} << 32); }

float bits_to_float(uint32_t bits) {
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

float half_to_float(uint16_t h) {
  const uint32_t sign = uint32_t{h & 0x8000u} << 16;
  const uint32_t exponent = (h >> 10) & 0x1fu;
  const uint32_t mantissa = h & 0x3ffu;
  if (exponent == 0) {
    // Zero or subnormal: the value is mantissa * 2^-24, exactly representable in float32.
    const float magnitude = std::ldexp(static_cast<float>(mantissa), -24);
    return sign ? -magnitude : magnitude;
  }
  if (exponent == 0x1f) return bits_to_float(sign | 0x7f800000u | (mantissa << 13));  // inf, NaN
  return bits_to_float(sign | ((exponent + 112) << 23) | (mantissa << 13));
}

}  // namespace

size_t dtype_size(DType dtype) {
  switch (dtype) {
    case DType::F32: return 4;
    case DType::F16: return 2;
    case DType::BF16: return 2;
    case DType::F64: return 8;
    case DType::I64: return 8;
    case DType::I32: return 4;
    case DType::I16: return 2;
    case DType::I8: return 1;
    case DType::U8: return 1;
    case DType::Bool: return 1;
    case DType::Unsupported: return 0;
  }
  return 0;
}

const char* dtype_name(DType dtype) {
  switch (dtype) {
    case DType::F32: return "float32";
    case DType::F16: return "float16";
    case DType::BF16: return "bfloat16";
    case DType::F64: return "float64";
    case DType::I64: return "int64";
    case DType::I32: return "int32";
    case DType::I16: return "int16";
    case DType::I8: return "int8";
    case DType::U8: return "uint8";
    case DType::Bool: return "bool";
    case DType::Unsupported: return "unsupported";
  }
  return "unsupported";
}

void to_float(DType dtype, const uint8_t* src, size_t count, float* dst) {
  switch (dtype) {
    case DType::F32:
      for (size_t i = 0; i < count; ++i) dst[i] = bits_to_float(load_u32(src + 4 * i));
      return;
    case DType::F16:
      for (size_t i = 0; i < count; ++i) dst[i] = half_to_float(load_u16(src + 2 * i));
      return;
    case DType::BF16:
      // bfloat16 is the upper half of a float32.
      for (size_t i = 0; i < count; ++i) dst[i] = bits_to_float(uint32_t{load_u16(src + 2 * i)} << 16);
      return;
    case DType::F64:
      for (size_t i = 0; i < count; ++i) {
        const uint64_t bits = load_u64(src + 8 * i);
        double d;
        std::memcpy(&d, &bits, sizeof d);
        dst[i] = static_cast<float>(d);
      }
      return;
    case DType::I64:
      for (size_t i = 0; i < count; ++i) dst[i] = static_cast<float>(static_cast<int64_t>(load_u64(src + 8 * i)));
      return;
    case DType::I32:
      for (size_t i = 0; i < count; ++i) dst[i] = static_cast<float>(static_cast<int32_t>(load_u32(src + 4 * i)));
      return;
    case DType::I16:
      for (size_t i = 0; i < count; ++i) dst[i] = static_cast<float>(static_cast<int16_t>(load_u16(src + 2 * i)));
      return;
    case DType::I8:
      for (size_t i = 0; i < count; ++i) dst[i] = static_cast<float>(static_cast<int8_t>(src[i]));
      return;
    case DType::U8:
      for (size_t i = 0; i < count; ++i) dst[i] = static_cast<float>(src[i]);
      return;
    case DType::Bool:
      for (size_t i = 0; i < count; ++i) dst[i] = src[i] != 0 ? 1.0f : 0.0f;
      return;
    case DType::Unsupported:
      return;  // callers refuse Unsupported before converting
  }
}

}  // namespace vedet::checkpoint
