// Camera geometry of the VEDet positional encoding, in double precision.
#pragma once
#include <array>

#include "vedet/config.h"
#include "vedet/rig.h"

namespace vedet {

using Vec3 = std::array<double, 3>;
using Quat = std::array<double, 4>;  // w, x, y, z

// Quaternion of a rotation matrix by the released implementation's rule (sign via copysign,
// negative only when the off-diagonal difference is negative).
Quat quat_from_matrix(const Mat3& m);

// Rotation matrix of a (not necessarily unit) quaternion w, x, y, z.
Mat3 matrix_from_quat(const Quat& q);

Mat3 rotation_of(const Mat4& e);
Vec3 translation_of(const Mat4& e);
Mat4 mat4_mul(const Mat4& a, const Mat4& b);
Mat3 mat3_inverse(const Mat3& m);  // throws nothing; caller checks the rig is sane

// The per-camera geometry channels: centre (3, normalised by pc_range) then the quaternion
// of R^T (4). Output has ModelConfig::kCameraGeomDims values.
std::array<double, 7> camera_geometry(const Mat4& cam2lidar, const std::array<double, 6>& pc_range);

// Unit ray in the lidar frame of feature cell (row, col): pixel = cell corner
// (col * pad_w / feat_w, row * pad_h / feat_h).
Vec3 cell_ray(const Mat3& k_inv, const Mat3& rotation, const ImageLayout& layout, int row, int col);

// Fourier frequencies linspace(1, max_frequency, bands).
double fourier_frequency(int band, int bands, double max_frequency);

}  // namespace vedet
