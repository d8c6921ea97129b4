#include <algorithm>
#include "vedet/geometry.h"

#include <cmath>

namespace vedet {

Quat quat_from_matrix(const Mat3& m) {
  // copysign(a, b) with the sign negative only when b < 0 (b == -0.0 keeps a positive).
  auto sign_of = [](double a, double b) { return b < 0 ? -a : a; };
  const double w = 0.5 * std::sqrt(std::max(0.0, 1 + m[0][0] + m[1][1] + m[2][2]));
  const double x = sign_of(0.5 * std::sqrt(std::max(0.0, 1 + m[0][0] - m[1][1] - m[2][2])),
                           m[2][1] - m[1][2]);
  const double y = sign_of(0.5 * std::sqrt(std::max(0.0, 1 - m[0][0] + m[1][1] - m[2][2])),
                           m[0][2] - m[2][0]);
  const double z = sign_of(0.5 * std::sqrt(std::max(0.0, 1 - m[0][0] - m[1][1] + m[2][2])),
                           m[1][0] - m[0][1]);
  return {w, x, y, z};
}

Mat3 matrix_from_quat(const Quat& q_in) {
  const double n = std::sqrt(q_in[0] * q_in[0] + q_in[1] * q_in[1] + q_in[2] * q_in[2] +
                             q_in[3] * q_in[3]);
  const double w = q_in[0] / n, x = q_in[1] / n, y = q_in[2] / n, z = q_in[3] / n;
  Mat3 r;
  r[0] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)};
  r[1] = {2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)};
  r[2] = {2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)};
  return r;
}

Mat3 rotation_of(const Mat4& e) {
  Mat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r[i][j] = e[i][j];
  return r;
}

Vec3 translation_of(const Mat4& e) { return {e[0][3], e[1][3], e[2][3]}; }

Mat4 mat4_mul(const Mat4& a, const Mat4& b) {
  Mat4 c{};
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) {
      double s = 0;
      for (int k = 0; k < 4; ++k) s += a[i][k] * b[k][j];
      c[i][j] = s;
    }
  return c;
}

Mat3 mat3_inverse(const Mat3& m) {
  const double det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
                     m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
                     m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
  const double s = 1.0 / det;
  Mat3 r;
  r[0][0] = (m[1][1] * m[2][2] - m[1][2] * m[2][1]) * s;
  r[0][1] = (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * s;
  r[0][2] = (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * s;
  r[1][0] = (m[1][2] * m[2][0] - m[1][0] * m[2][2]) * s;
  r[1][1] = (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * s;
  r[1][2] = (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * s;
  r[2][0] = (m[1][0] * m[2][1] - m[1][1] * m[2][0]) * s;
  r[2][1] = (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * s;
  r[2][2] = (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * s;
  return r;
}

std::array<double, 7> camera_geometry(const Mat4& e, const std::array<double, 6>& pc) {
  std::array<double, 7> g{};
  for (int i = 0; i < 3; ++i) g[i] = (e[i][3] - pc[i]) / (pc[i + 3] - pc[i]);
  const Mat3 r = rotation_of(e);
  Mat3 rt;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) rt[i][j] = r[j][i];
  const Quat q = quat_from_matrix(rt);  // of R^T, as the released implementation
  for (int i = 0; i < 4; ++i) g[3 + i] = q[i];
  return g;
}

Vec3 cell_ray(const Mat3& k_inv, const Mat3& rot, const ImageLayout& l, int row, int col) {
  // Cell corner, no half-cell offset (released implementation).
  const double u = static_cast<double>(col) * l.pad_w / l.feat_w;
  const double v = static_cast<double>(row) * l.pad_h / l.feat_h;
  Vec3 d;
  for (int i = 0; i < 3; ++i) d[i] = k_inv[i][0] * u + k_inv[i][1] * v + k_inv[i][2];
  const double n = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  Vec3 ray;
  for (int i = 0; i < 3; ++i)
    ray[i] = (rot[i][0] * d[0] + rot[i][1] * d[1] + rot[i][2] * d[2]) / n;
  return ray;
}

double fourier_frequency(int band, int bands, double max_frequency) {
  return 1.0 + band * (max_frequency - 1.0) / (bands - 1);
}

}  // namespace vedet
