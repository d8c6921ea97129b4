// The float path's positional encodings against the formula of docs/inference.md written out plainly:
// the full 2*10*bands Fourier vector (band order j*bands+k, sines then cosines) through the
// whole first layer, in double. The decoder computes the same sum split per camera / token.
#include <gtest/gtest.h>

#include <cmath>

#include "vedet/host/random_weights.h"
#include "vedet/float/decoder.h"
#include "vedet/error.h"
#include "vedet/geometry.h"

namespace vedet {
namespace {

std::vector<double> fourier_full(const double g[10], int bands, double fmax) {
  std::vector<double> e(2 * 10 * bands);
  for (int j = 0; j < 10; ++j)
    for (int k = 0; k < bands; ++k) {
      const double f = 1 + k * (fmax - 1) / (bands - 1);
      e[j * bands + k] = std::sin(M_PI * g[j] * f);
      e[10 * bands + j * bands + k] = std::cos(M_PI * g[j] * f);
    }
  return e;
}

std::vector<double> mlp_ref(const std::vector<fp::LinearW>& m, std::vector<double> x) {
  for (size_t i = 0; i < m.size(); ++i) {
    std::vector<double> y(m[i].out);
    for (int o = 0; o < m[i].out; ++o) {
      double s = m[i].b[o];
      for (int k = 0; k < m[i].in; ++k) s += m[i].w[static_cast<size_t>(o) * m[i].in + k] * x[k];
      if (i + 1 < m.size()) s = 0.5 * s * (1 + std::erf(s / std::sqrt(2.0)));
      y[o] = s;
    }
    x = y;
  }
  return x;
}

Rig two_camera_rig() {
  Rig r;
  r.original_h = 900;
  r.original_w = 1600;
  r.input_h = 120;
  r.input_w = 300;
  for (int i = 0; i < 2; ++i) {
    RigCamera c;
    c.name = "cam" + std::to_string(i);
    c.intrinsic = Mat3{{{1260.0 + 10 * i, 0, 800}, {0, 1260.0 + 10 * i, 470}, {0, 0, 1}}};
    const double a = 0.4 + 2.5 * i;
    // Camera looking along lidar direction (cos a, sin a, 0): z_cam -> that, x_cam -> right.
    const Mat3 r3{{{std::sin(a), 0, std::cos(a)}, {-std::cos(a), 0, std::sin(a)}, {0, -1, 0}}};
    for (int p = 0; p < 3; ++p)
      for (int q = 0; q < 3; ++q) c.cam2lidar[p][q] = r3[p][q];
    c.cam2lidar[0][3] = 1.0 - i;
    c.cam2lidar[1][3] = 0.3 * i;
    c.cam2lidar[2][3] = 1.6;
    c.cam2lidar[3][3] = 1;
    r.cameras.push_back(c);
  }
  return r;
}

TEST(PositionalEncoding, TokenAndQueryEncodingsMatchTheFormula) {
  const ModelConfig cfg = random_model::tiny_config(1);
  const Rig rig = two_camera_rig();
  fp::FloatWeights w = random_model::random_weights(cfg, 11);
  const fp::FloatWeights wcopy = w;
  fp::FloatDecoder dec(cfg, rig, std::move(w), {1, "auto"});
  const ImageLayout l = image_layout(rig, cfg.feature_stride);
  const int hw = l.feat_h * l.feat_w, C = cfg.embed_dims;

  std::vector<float> feats(static_cast<size_t>(2) * C * hw, 0.25f);
  fp::FrameInput in;
  in.features = feats.data();
  fp::FrameOutput out;
  dec.run(in, out);
  ASSERT_EQ(out.key_pos.size(), static_cast<size_t>(2) * hw * C);

  double max_err = 0, rms = 0;
  for (int cam = 0; cam < 2; ++cam) {
    const Mat3 ki = mat3_inverse(intrinsics_as_used(rig.cameras[cam].intrinsic, l));
    const auto cg = camera_geometry(rig.cameras[cam].cam2lidar, cfg.pc_range);
    for (int cell = 0; cell < hw; ++cell) {
      const Vec3 ray = cell_ray(ki, rotation_of(rig.cameras[cam].cam2lidar), l,
                                cell / l.feat_w, cell % l.feat_w);
      double g[10];
      for (int i = 0; i < 7; ++i) g[i] = cg[i];
      for (int i = 0; i < 3; ++i) g[7 + i] = ray[i];
      const auto p = mlp_ref(wcopy.input_pe, fourier_full(g, cfg.fourier_bands, cfg.max_frequency));
      for (int c = 0; c < C; ++c) {
        const double got = out.key_pos[(static_cast<size_t>(cam) * hw + cell) * C + c];
        max_err = std::max(max_err, std::abs(got - p[c]));
        rms += p[c] * p[c];
      }
    }
  }
  rms = std::sqrt(rms / (2.0 * hw * C));
  EXPECT_LT(max_err / rms, 1e-5) << "max err " << max_err << " rms " << rms;

  for (int m = 0; m < cfg.num_query; ++m) {
    const double g[10] = {wcopy.query_points[m * 3], wcopy.query_points[m * 3 + 1],
                          wcopy.query_points[m * 3 + 2], 1, 0, 0, 0, 0, 0, 0};
    const auto p = mlp_ref(wcopy.output_pe, fourier_full(g, cfg.fourier_bands, cfg.max_frequency));
    for (int c = 0; c < C; ++c) EXPECT_NEAR(out.query_pos[m * C + c], p[c], 1e-4);
  }
}

TEST(FloatDecoder, ResultDoesNotDependOnThreadsOrKernels) {
  const ModelConfig cfg = random_model::tiny_config(2);
  const Rig rig = two_camera_rig();
  const ImageLayout l = image_layout(rig, cfg.feature_stride);
  const size_t n = static_cast<size_t>(2) * cfg.embed_dims * l.feat_h * l.feat_w;
  std::vector<float> f0(n), f1(n);
  std::mt19937 g(5);
  std::normal_distribution<float> d;
  for (float& v : f0) v = d(g);
  for (float& v : f1) v = d(g);
  fp::FrameInput in;
  in.features = f0.data();
  in.prev_features = f1.data();
  for (const RigCamera& c : rig.cameras) {
    Mat4 e = c.cam2lidar;
    e[0][3] -= 2.0;  // the vehicle moved 2 m forward since the past frame
    in.past_cam2lidar.push_back(e);
  }
  in.mean_dt = 0.5;
  fp::FrameOutput ref;
  {
    fp::FloatDecoder dec(cfg, rig, random_model::random_weights(cfg, 3), {1, "generic"});
    dec.run(in, ref);
  }
  std::vector<float> auto_one_thread;
  for (int threads : {1, 2, 3}) {
    fp::FloatDecoder dec(cfg, rig, random_model::random_weights(cfg, 3), {threads, "auto"});
    fp::FrameOutput out;
    dec.run(in, out);
    ASSERT_EQ(out.layer_out.size(), ref.layer_out.size());
    double worst = 0;
    for (size_t i = 0; i < out.layer_out.size(); ++i)
      worst = std::max(worst, double(std::abs(out.layer_out[i] - ref.layer_out[i])));
    EXPECT_LT(worst, 1e-4) << threads << " threads, " << dec.kernels_name();
    // Threads never change a result bit within one kernel table.
    fp::FrameOutput again;
    dec.run(in, again);
    EXPECT_EQ(again.layer_out, out.layer_out);
    if (threads == 1) auto_one_thread = out.layer_out;
    EXPECT_EQ(out.layer_out, auto_one_thread) << threads << " threads";
  }
}

TEST(FloatDecoder, RefusesNonFiniteFeaturesAndMissingPastFrame) {
  const ModelConfig cfg = random_model::tiny_config(2);
  const Rig rig = two_camera_rig();
  fp::FloatDecoder dec(cfg, rig, random_model::random_weights(cfg, 3), {1, "auto"});
  const ImageLayout l = image_layout(rig, cfg.feature_stride);
  std::vector<float> f(static_cast<size_t>(2) * cfg.embed_dims * l.feat_h * l.feat_w, 0.f);
  fp::FrameInput in;
  in.features = f.data();
  fp::FrameOutput out;
  EXPECT_THROW(dec.run(in, out), Error);
  in.prev_features = f.data();
  in.past_cam2lidar = {rig.cameras[0].cam2lidar, rig.cameras[1].cam2lidar};
  in.mean_dt = 0.5;
  f[17] = std::nanf("");
  EXPECT_THROW(dec.run(in, out), Error);
}

}  // namespace
}  // namespace vedet
