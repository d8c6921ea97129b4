// The camera-image preparation (vedet/image_resize.h) against Pillow: resize with PIL's default
// filter for colour images (bicubic) and the bottom / centred crop, on images whose factors
// truncate, downscale by up to 5x and upscale, byte for byte. The expected bytes were computed
// by Pillow (tests/unit/make_pil_resize_cases.py, data/pil_resize_cases.bin), so every target
// that runs this test (x86-64, aarch64 under qemu) is checked against the same reference.
#include <gtest/gtest.h>

#include <cstdint>
#include <fstream>
#include <vector>

#include "vedet/image_resize.h"
#include "vedet/rig.h"

namespace vedet {
namespace {

std::vector<uint8_t> lcg_image(int index, int h, int w) {
  uint64_t x = static_cast<uint64_t>(index) + 1;
  std::vector<uint8_t> out(static_cast<size_t>(h) * w * 3);
  for (uint8_t& v : out) {
    x = (1103515245ULL * x + 12345ULL) % (1ULL << 31);
    v = static_cast<uint8_t>((x >> 16) & 255);
  }
  return out;
}

TEST(ImageResize, EqualsPillow) {
  std::ifstream f(VEDET_UNIT_DATA_DIR "/pil_resize_cases.bin", std::ios::binary);
  ASSERT_TRUE(f) << "missing " VEDET_UNIT_DATA_DIR "/pil_resize_cases.bin";
  int cases = 0;
  for (int index = 0;; ++index) {
    int32_t dims[4];
    if (!f.read(reinterpret_cast<char*>(dims), sizeof dims)) break;
    const int h = dims[0], w = dims[1], ih = dims[2], iw = dims[3];
    std::vector<uint8_t> want(static_cast<size_t>(ih) * iw * 3);
    ASSERT_TRUE(f.read(reinterpret_cast<char*>(want.data()), static_cast<std::streamsize>(want.size())));
    Rig rig;
    rig.original_h = h, rig.original_w = w, rig.input_h = ih, rig.input_w = iw, rig.pad_divisor = 32;
    const ImageLayout l = image_layout(rig, 16);
    CameraImageResizer r;
    ASSERT_EQ(r.prepare(h, w, l), "");
    const std::vector<uint8_t> src = lcg_image(index, h, w);
    // Output rows wider than the image: the stride is respected, the gap untouched.
    const int64_t stride = static_cast<int64_t>(iw) * 3 + 7;
    std::vector<uint8_t> got(static_cast<size_t>(stride) * ih, 0xAB), scratch(r.scratch_bytes());
    r.run(src.data(), static_cast<int64_t>(w) * 3, got.data(), stride, scratch.data());
    for (int y = 0; y < ih; ++y) {
      for (int x = 0; x < iw * 3; ++x)
        ASSERT_EQ(got[y * stride + x], want[(static_cast<size_t>(y) * iw) * 3 + x])
            << h << "x" << w << " -> " << ih << "x" << iw << " at row " << y << ", byte " << x;
      for (int x = iw * 3; x < stride; ++x) ASSERT_EQ(got[y * stride + x], 0xAB);
    }
    ++cases;
  }
  EXPECT_EQ(cases, 5);
}

TEST(ImageResize, ScaleOneIsACrop) {
  Rig rig;
  rig.original_h = 9, rig.original_w = 16, rig.input_h = 5, rig.input_w = 16, rig.pad_divisor = 32;
  const ImageLayout l = image_layout(rig, 16);
  CameraImageResizer r;
  ASSERT_EQ(r.prepare(9, 16, l), "");
  EXPECT_TRUE(r.identity_scale());
  const std::vector<uint8_t> src = lcg_image(9, 9, 16);
  std::vector<uint8_t> got(5 * 16 * 3);
  r.run(src.data(), 16 * 3, got.data(), 16 * 3, nullptr);
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 16 * 3; ++x) ASSERT_EQ(got[y * 48 + x], src[(y + 4) * 48 + x]);  // bottom rows
}

TEST(ImageResize, RefusesLayoutsOutsideTheImage) {
  ImageLayout l;
  l.resized_h = 10, l.resized_w = 10, l.input_h = 8, l.input_w = 8, l.crop_top = 3;
  CameraImageResizer r;
  EXPECT_NE(r.prepare(20, 20, l), "");
  EXPECT_NE(r.prepare(0, 20, ImageLayout{}), "");
}

}  // namespace
}  // namespace vedet
