// Geometry pieces that are easy to get subtly wrong: quaternion sign, rays, crop, mask.
#include <gtest/gtest.h>

#include <cmath>

#include "vedet/geometry.h"
#include "vedet/rig.h"

namespace vedet {
namespace {

Mat3 rot_z(double a) {
  return Mat3{{{std::cos(a), -std::sin(a), 0}, {std::sin(a), std::cos(a), 0}, {0, 0, 1}}};
}

TEST(Quaternion, IdentityIsUnitW) {
  const Quat q = quat_from_matrix(Mat3{{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}});
  EXPECT_DOUBLE_EQ(q[0], 1);
  EXPECT_DOUBLE_EQ(q[1], 0);
  EXPECT_DOUBLE_EQ(q[2], 0);
  EXPECT_DOUBLE_EQ(q[3], 0);
}

TEST(Quaternion, SignFollowsOffDiagonalDifference) {
  // +90 deg about z: m10 - m01 = 2 > 0, so z > 0.
  Quat q = quat_from_matrix(rot_z(M_PI / 2));
  EXPECT_NEAR(q[0], std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(q[3], std::sqrt(0.5), 1e-12);
  // -90 deg: z < 0, w stays positive (w is never negative by this rule).
  q = quat_from_matrix(rot_z(-M_PI / 2));
  EXPECT_NEAR(q[0], std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(q[3], -std::sqrt(0.5), 1e-12);
  // 180 deg about z: m10 - m01 is exactly 0 (not negative), so z = +1, not -1.
  const Mat3 half{{{-1, 0, 0}, {0, -1, 0}, {0, 0, 1}}};
  q = quat_from_matrix(half);
  EXPECT_NEAR(q[0], 0, 1e-12);
  EXPECT_DOUBLE_EQ(q[3], 1);
  // A -0.0 difference counts as not negative either.
  Mat3 neg_zero = half;
  neg_zero[1][0] = -0.0;
  neg_zero[0][1] = 0.0;
  EXPECT_DOUBLE_EQ(quat_from_matrix(neg_zero)[3], 1);
}

TEST(Quaternion, RoundTripsThroughMatrix) {
  const Quat in = {0.7, -0.1, 0.5, 0.3};
  const double n = std::sqrt(0.49 + 0.01 + 0.25 + 0.09);
  const Quat out = quat_from_matrix(matrix_from_quat(in));
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(out[i], in[i] / n, 1e-12);
}

TEST(CameraGeometry, UsesQuaternionOfTransposedRotation) {
  Mat4 e{};
  const Mat3 r = rot_z(0.3);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) e[i][j] = r[i][j];
  e[0][3] = 0.0;
  e[1][3] = 51.2;
  e[2][3] = -1.0;
  e[3][3] = 1;
  const std::array<double, 6> pc = {-51.2, -51.2, -5.0, 51.2, 51.2, 3.0};
  const auto g = camera_geometry(e, pc);
  EXPECT_NEAR(g[0], 0.5, 1e-12);
  EXPECT_NEAR(g[1], 1.0, 1e-12);
  EXPECT_NEAR(g[2], 0.5, 1e-12);
  // R^T is a rotation by -0.3 about z: z component negative.
  EXPECT_NEAR(g[3], std::cos(0.15), 1e-12);
  EXPECT_NEAR(g[6], -std::sin(0.15), 1e-12);
}

Rig test_rig(int oh, int ow, int ih, int iw) {
  Rig r;
  r.original_h = oh;
  r.original_w = ow;
  r.input_h = ih;
  r.input_w = iw;
  RigCamera c;
  c.intrinsic = Mat3{{{1000, 0, 800}, {0, 1000, 450}, {0, 0, 1}}};
  c.cam2lidar = Mat4{{{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}}};
  r.cameras.push_back(c);
  return r;
}

TEST(ImageLayout, ResizeAndBottomCropOfR50) {
  // 900x1600 -> 384x1056: s = 0.66, resized 1056x594, keep the bottom 384 rows.
  const ImageLayout l = image_layout(test_rig(900, 1600, 384, 1056), 16);
  EXPECT_DOUBLE_EQ(l.scale, 0.66);
  EXPECT_EQ(l.resized_w, 1056);
  EXPECT_EQ(l.resized_h, 594);
  EXPECT_EQ(l.crop_top, 210);
  EXPECT_EQ(l.crop_left, 0);
  EXPECT_EQ(l.feat_h, 24);
  EXPECT_EQ(l.feat_w, 66);
  const Mat3 k = intrinsics_as_used(Mat3{{{1000, 0, 800}, {0, 1000, 450}, {0, 0, 1}}}, l);
  EXPECT_DOUBLE_EQ(k[0][0], 660);
  EXPECT_DOUBLE_EQ(k[1][1], 660);
  EXPECT_DOUBLE_EQ(k[0][2], 528);
  EXPECT_DOUBLE_EQ(k[1][2], 450 * 0.66 - 210);
}

TEST(ImageLayout, IntrinsicsScalePerAxisWhenIntTruncates) {
  // 450x800 -> 230x680: s = max(230/450, 680/800) = 0.85, resized (int(800 s), int(450 s)) =
  // 680x382 (382.5 truncated). The released ResizeCropFlipImageFull3D scales K's rows by
  // 680/800 and 382/450 (the PIL image's size over the original's), not both by s.
  const ImageLayout l = image_layout(test_rig(450, 800, 230, 680), 16);
  EXPECT_EQ(l.resized_w, 680);
  EXPECT_EQ(l.resized_h, 382);
  EXPECT_EQ(l.crop_top, 152);
  const Mat3 k = intrinsics_as_used(Mat3{{{500, 0, 400}, {0, 500, 225}, {0, 0, 1}}}, l);
  EXPECT_DOUBLE_EQ(k[0][0], 500.0 * 680 / 800);
  EXPECT_DOUBLE_EQ(k[0][2], 400.0 * 680 / 800);
  EXPECT_DOUBLE_EQ(k[1][1], 500.0 * 382 / 450);
  EXPECT_DOUBLE_EQ(k[1][2], 225.0 * 382 / 450 - 152);
  EXPECT_NE(k[1][1], 500 * 0.85);
}

TEST(ImageLayout, HorizontalCropIsCentred) {
  // 900x1600 -> 900x1200: s = 1, crop_left = (1600 - 1200) / 2 = 200.
  const ImageLayout l = image_layout(test_rig(900, 1600, 900, 1200), 16);
  EXPECT_EQ(l.crop_top, 0);
  EXPECT_EQ(l.crop_left, 200);
  EXPECT_EQ(l.pad_h, 928);  // 900 padded to a multiple of 32
  const Mat3 k = intrinsics_as_used(Mat3{{{1000, 0, 800}, {0, 1000, 450}, {0, 0, 1}}}, l);
  EXPECT_DOUBLE_EQ(k[0][2], 600);
}

TEST(Rays, CellCornerConvention) {
  const Rig rig = test_rig(900, 1600, 640, 1600);
  const ImageLayout l = image_layout(rig, 16);
  const Mat3 k = intrinsics_as_used(rig.cameras[0].intrinsic, l);
  const Mat3 ki = mat3_inverse(k);
  const Mat3 id{{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  // Cell (0, 0) is pixel (0, 0), not (8, 8).
  Vec3 ray = cell_ray(ki, id, l, 0, 0);
  const double dx = (0 - k[0][2]) / k[0][0], dy = (0 - k[1][2]) / k[1][1];
  const double n = std::sqrt(dx * dx + dy * dy + 1);
  EXPECT_NEAR(ray[0], dx / n, 1e-12);
  EXPECT_NEAR(ray[1], dy / n, 1e-12);
  EXPECT_NEAR(ray[2], 1 / n, 1e-12);
  // Cell (r, c) is pixel (c * 16, r * 16) for stride 16 without padding.
  ray = cell_ray(ki, id, l, 3, 7);
  const double ex = (7 * 16 - k[0][2]) / k[0][0], ey = (3 * 16 - k[1][2]) / k[1][1];
  EXPECT_NEAR(ray[0] / ray[2], ex, 1e-12);
  EXPECT_NEAR(ray[1] / ray[2], ey, 1e-12);
  // The rotation maps the camera ray into the lidar frame.
  const Mat3 rz = rot_z(M_PI / 2);
  const Vec3 r2 = cell_ray(ki, rz, l, 3, 7);
  EXPECT_NEAR(r2[0], -ray[1], 1e-12);
  EXPECT_NEAR(r2[1], ray[0], 1e-12);
}

TEST(PaddingMask, OnlyCellsBeyondTheInputAreMasked) {
  // 120x300 input pads to 128x320 -> 8x20 cells of 16 px; column 19 starts at x = 304 >= 300.
  const ImageLayout l = image_layout(test_rig(900, 1600, 120, 300), 16);
  ASSERT_EQ(l.feat_h, 8);
  ASSERT_EQ(l.feat_w, 20);
  const auto m = padding_mask(l);
  for (int r = 0; r < 8; ++r)
    for (int c = 0; c < 20; ++c) EXPECT_EQ(m[r * 20 + c], c == 19 ? 1 : 0) << r << "," << c;
  // 900 rows pad to 928: rows starting at y >= 900 are masked (row 57 starts at 912).
  const ImageLayout l2 = image_layout(test_rig(900, 1600, 900, 1600), 16);
  const auto m2 = padding_mask(l2);
  ASSERT_EQ(l2.feat_h, 58);
  EXPECT_EQ(m2[56 * 100], 0);  // y = 896 < 900
  EXPECT_EQ(m2[57 * 100], 1);
}

TEST(Fourier, LinearBandsFromOneToMax) {
  EXPECT_DOUBLE_EQ(fourier_frequency(0, 64, 8), 1.0);
  EXPECT_DOUBLE_EQ(fourier_frequency(63, 64, 8), 8.0);
  EXPECT_DOUBLE_EQ(fourier_frequency(1, 8, 8), 2.0);
}

TEST(RigValidation, RefusesInputLargerThanResized) {
  Rig r = test_rig(900, 1600, 640, 1600);
  EXPECT_EQ(validate_rig(r, 16), "");
  r.cameras[0].intrinsic[2][2] = 2;
  EXPECT_NE(validate_rig(r, 16), "");
  r = test_rig(900, 1600, 640, 1600);
  r.pad_divisor = 8;
  EXPECT_EQ(validate_rig(r, 16), "");  // 640 x 1600 are multiples of 16 anyway
  r.input_h = 644;                     // pads to 648: not a multiple of the stride 16
  EXPECT_NE(validate_rig(r, 16), "");
}

}  // namespace
}  // namespace vedet
