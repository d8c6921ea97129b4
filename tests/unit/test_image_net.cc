// The image backbone and neck: the graph's structure against figures computed by the PyTorch
// reference (tests/reference/vovnet_ref.py), and the float executor against a naive
// interpreter of the same graph (NCHW, double, direct loops) on every kernel backend, at
// shapes where the ceil-mode pooling windows overhang and the padding is non-empty.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>

#include "vedet/error.h"
#include "vedet/float/image_net.h"
#include "vedet/image_graph.h"
#include "image_test_weights.h"

namespace vedet {
namespace {

BackboneConfig vovnet(const std::string& spec) {
  BackboneConfig b;
  b.kind = BackboneKind::kVoVNetCP;
  b.spec = spec;
  b.mean = {103.530, 116.280, 123.675};
  b.std = {57.375, 57.120, 58.395};
  return b;
}

BackboneConfig synthetic(std::vector<int> widths) {
  BackboneConfig b;
  b.kind = BackboneKind::kSynthetic;
  b.widths = std::move(widths);
  b.mean = {128, 128, 128};
  b.std = {64, 64, 64};
  return b;
}

// Parameters (BatchNorm as 4 x C) and multiply-adds of convolutions (the eSE fc included) of
// one 640x1600 camera, with a 256-channel CPFPN, as counted on the torch.nn modules of
// tests/reference/vovnet_ref.py (state_dict numel without num_batches_tracked; Conv2d forward
// hooks, output numel x cin x k x k).
TEST(ImageGraph, VoVNetStructureMatchesPyTorchCounts) {
  struct Row { const char* spec; int64_t params, macs; };
  for (const Row& r : {Row{"V-99-eSE", 70627008, 339850330112},
                       Row{"V-39-eSE", 26253888, 147721748480},
                       Row{"V-19-slim-eSE", 3478256, 37153767680}}) {
    ImageGraph g;
    ASSERT_EQ(build_image_graph(vovnet(r.spec), 256, 640, 1600, &g), "") << r.spec;
    EXPECT_EQ(g.parameters(), r.params) << r.spec;
    EXPECT_EQ(g.multiply_adds(), r.macs) << r.spec;
    const ImageTensor& out = g.tensors[g.output];
    EXPECT_EQ(out.c, 256);
    EXPECT_EQ(out.h, 40);
    EXPECT_EQ(out.w, 100);
  }
}

// The same counts for mmdet's ResNet + CPFPN at 384x1056 (tests/reference/resnet_ref.py).
TEST(ImageGraph, ResNetStructureMatchesPyTorchCounts) {
  struct Row { int depth; bool caffe; int64_t params, macs; };
  for (const Row& r : {Row{50, false, 24938176, 34587869184}, Row{18, false, 11973312, 15746531328},
                       Row{101, true, 43982528, 62720114688}}) {
    BackboneConfig b;
    b.kind = BackboneKind::kResNet;
    b.depth = r.depth;
    b.caffe_style = r.caffe;
    b.mean = {123.675, 116.28, 103.53};
    b.std = {58.395, 57.12, 57.375};
    ImageGraph g;
    ASSERT_EQ(build_image_graph(b, 256, 384, 1056, &g), "") << r.depth;
    EXPECT_EQ(g.parameters(), r.params) << r.depth;
    EXPECT_EQ(g.multiply_adds(), r.macs) << r.depth;
    EXPECT_EQ(g.tensors[g.output].h, 24);
    EXPECT_EQ(g.tensors[g.output].w, 66);
  }
  BackboneConfig bad;
  bad.kind = BackboneKind::kResNet;
  bad.depth = 42;
  bad.mean = {0, 0, 0};
  bad.std = {1, 1, 1};
  ImageGraph g;
  EXPECT_NE(build_image_graph(bad, 256, 384, 1056, &g).find("ResNet depth"), std::string::npos);
}

TEST(ImageGraph, ReleasedKeys) {
  ImageGraph g;
  ASSERT_EQ(build_image_graph(vovnet("V-99-eSE"), 256, 640, 1600, &g), "");
  std::vector<std::string> keys;
  for (const ImageOp& op : g.ops) {
    if (!op.weight.empty()) keys.push_back(op.weight);
    if (!op.norm.empty()) keys.push_back(op.norm + ".running_var");
  }
  // Keys as the released checkpoint names them (mmdet3d state_dict of VoVNetCP + CPFPN).
  for (const char* k : {"img_backbone.stem.stem_1/conv.weight", "img_backbone.stem.stem_3/norm.running_var",
                        "img_backbone.stage2.OSA2_1.layers.0.OSA2_1_0/conv.weight",
                        "img_backbone.stage4.OSA4_9.layers.4.OSA4_9_4/norm.running_var",
                        "img_backbone.stage5.OSA5_3.concat.OSA5_3_concat/conv.weight",
                        "img_backbone.stage3.OSA3_2.ese.fc.weight", "img_neck.lateral_convs.1.conv.weight",
                        "img_neck.fpn_convs.0.conv.weight"})
    EXPECT_NE(std::find(keys.begin(), keys.end(), k), keys.end()) << k;
  EXPECT_EQ(std::find(keys.begin(), keys.end(), "img_backbone.stage5.OSA5_4.ese.fc.weight"), keys.end());
}

TEST(ImageGraph, RefusesBadSections) {
  ImageGraph g;
  EXPECT_NE(build_image_graph(vovnet("V-19-dw-eSE"), 64, 128, 128, &g).find("depthwise"), std::string::npos);
  EXPECT_NE(build_image_graph(vovnet("V-98-eSE"), 64, 128, 128, &g), "");
  EXPECT_NE(build_image_graph(synthetic({8, 8, 8, 8}), 16, 64, 64, &g), "");
  EXPECT_NE(build_image_graph(synthetic({8, 8, 0, 8, 8}), 16, 64, 64, &g), "");
  BackboneConfig b = synthetic({8, 8, 8, 8, 8});
  b.std[1] = 0;
  EXPECT_NE(build_image_graph(b, 16, 64, 64, &g).find("std"), std::string::npos);
  EXPECT_NE(build_image_graph(synthetic({8, 8, 8, 8, 8}), 16, 16, 64, &g), "");   // below 32
  EXPECT_NE(build_image_graph(synthetic({8, 8, 8, 8, 8}), 0, 64, 64, &g), "");
}

// ------------------------------------------------------------------------------------------
// A naive interpreter: NCHW, double, one loop nest per operator.

using Map = std::vector<double>;  // [c][h][w]

Map run_naive(const ImageGraph& g, const fp::ImageNetWeights& wt, const BackboneConfig& bb,
              const std::vector<uint8_t>& bgr, int in_h, int in_w) {
  std::vector<Map> t(g.tensors.size());
  const ImageTensor& x0 = g.tensors[0];
  t[0].assign(x0.numel(), 0.0);
  for (int c = 0; c < 3; ++c)
    for (int y = 0; y < in_h; ++y)
      for (int x = 0; x < in_w; ++x) {
        const int src = bb.rgb ? 2 - c : c;
        t[0][(static_cast<size_t>(c) * x0.h + y) * x0.w + x] =
            (bgr[(static_cast<size_t>(y) * in_w + x) * 3 + src] - bb.mean[c]) / bb.std[c];
      }
  for (size_t i = 0; i < g.ops.size(); ++i) {
    const ImageOp& op = g.ops[i];
    const ImageTensor& I = g.tensors[op.inputs[0]];
    const ImageTensor& O = g.tensors[op.output];
    const Map& a = t[op.inputs[0]];
    Map y(O.numel(), 0.0);
    auto in = [&](const Map& m, const ImageTensor& s, int c, int r, int q) {
      return m[(static_cast<size_t>(c) * s.h + r) * s.w + q];
    };
    double* out = y.data();
    switch (op.kind) {
      case ImageOpKind::kConv:
        for (int o = 0; o < O.c; ++o)
          for (int r = 0; r < O.h; ++r)
            for (int q = 0; q < O.w; ++q) {
              double s = wt.bias[i][o];
              for (int c = 0; c < I.c; ++c)
                for (int ky = 0; ky < op.kernel; ++ky)
                  for (int kx = 0; kx < op.kernel; ++kx) {
                    const int iy = r * op.stride - op.pad + ky, ix = q * op.stride - op.pad + kx;
                    if (iy < 0 || ix < 0 || iy >= I.h || ix >= I.w) continue;
                    s += wt.weight[i][((static_cast<size_t>(o) * I.c + c) * op.kernel + ky) * op.kernel + kx] *
                         in(a, I, c, iy, ix);
                  }
              out[(static_cast<size_t>(o) * O.h + r) * O.w + q] = op.relu ? std::max(0.0, s) : s;
            }
        break;
      case ImageOpKind::kMaxPool:
        for (int c = 0; c < O.c; ++c)
          for (int r = 0; r < O.h; ++r)
            for (int q = 0; q < O.w; ++q) {
              double m = -INFINITY;
              for (int ky = 0; ky < op.kernel; ++ky)
                for (int kx = 0; kx < op.kernel; ++kx) {
                  const int iy = r * op.stride - op.pad + ky, ix = q * op.stride - op.pad + kx;
                  if (iy >= 0 && ix >= 0 && iy < I.h && ix < I.w) m = std::max(m, in(a, I, c, iy, ix));
                }
              out[(static_cast<size_t>(c) * O.h + r) * O.w + q] = m;
            }
        break;
      case ImageOpKind::kAdd:
        for (size_t k = 0; k < y.size(); ++k) {
          const double s = a[k] + t[op.inputs[1]][k];
          y[k] = op.relu ? std::max(0.0, s) : s;
        }
        break;
      case ImageOpKind::kConcat: {
        size_t at = 0;
        for (int part : op.inputs) {
          std::copy(t[part].begin(), t[part].end(), y.begin() + at);
          at += t[part].size();
        }
        break;
      }
      case ImageOpKind::kGate: {
        const size_t hw = static_cast<size_t>(I.h) * I.w;
        std::vector<double> mean(I.c, 0.0);
        for (int c = 0; c < I.c; ++c) {
          for (size_t p = 0; p < hw; ++p) mean[c] += a[c * hw + p];
          mean[c] /= hw;
        }
        for (int o = 0; o < I.c; ++o) {
          double s = wt.bias[i][o];
          for (int c = 0; c < I.c; ++c) s += wt.weight[i][static_cast<size_t>(o) * I.c + c] * mean[c];
          const double gate = std::min(6.0, std::max(0.0, s + 3.0)) / 6.0;
          for (size_t p = 0; p < hw; ++p) y[o * hw + p] = a[o * hw + p] * gate;
        }
        break;
      }
      case ImageOpKind::kUpsampleAdd: {
        const ImageTensor& B = g.tensors[op.inputs[1]];
        const Map& b = t[op.inputs[1]];
        for (int c = 0; c < O.c; ++c)
          for (int r = 0; r < O.h; ++r)
            for (int q = 0; q < O.w; ++q) {
              const int sr = static_cast<int>(static_cast<int64_t>(r) * I.h / O.h);
              const int sq = static_cast<int>(static_cast<int64_t>(q) * I.w / O.w);
              const double s = in(b, B, c, r, q) + in(a, I, c, sr, sq);
              out[(static_cast<size_t>(c) * O.h + r) * O.w + q] = op.relu ? std::max(0.0, s) : s;
            }
        break;
      }
    }
    t[op.output] = std::move(y);
  }
  return t[g.output];
}

fp::ImageNetWeights random_weights(const ImageGraph& g, uint32_t seed) {
  return test::random_image_weights(g, seed, 0.2f);
}

void expect_matches_naive(const BackboneConfig& bb, int embed, int in_h, int in_w, int cams) {
  const int pad_h = (in_h + 31) / 32 * 32, pad_w = (in_w + 31) / 32 * 32;
  ImageGraph g;
  ASSERT_EQ(build_image_graph(bb, embed, pad_h, pad_w, &g), "");
  const fp::ImageNetWeights w = random_weights(g, 11);
  std::mt19937 rng(5);
  std::vector<std::vector<uint8_t>> images(cams, std::vector<uint8_t>(static_cast<size_t>(in_h) * in_w * 3));
  for (auto& im : images)
    for (uint8_t& p : im) p = static_cast<uint8_t>(rng() & 255);
  std::vector<Map> want;
  for (const auto& im : images) want.push_back(run_naive(g, w, bb, im, in_h, in_w));
  const ImageTensor& o = g.tensors[g.output];
  const size_t per_cam = static_cast<size_t>(o.numel());

  std::vector<std::vector<float>> results;
  for (const char* kernels : {"generic", "auto"})
    for (int threads : {1, 3}) {
      fp::FloatOptions opt;
      opt.kernels = kernels;
      opt.threads = threads;
      fp::FloatImageNet net(bb, g, w, in_h, in_w, opt);
      // Images with a row stride wider than the row, as a cropped cv::Mat has.
      std::vector<std::vector<uint8_t>> strided(cams);
      std::vector<fp::CameraImage> in;
      for (int c = 0; c < cams; ++c) {
        const int64_t stride = in_w * 3 + 5;
        strided[c].assign(static_cast<size_t>(stride) * in_h, 0xEE);
        for (int y = 0; y < in_h; ++y)
          std::memcpy(&strided[c][y * stride], &images[c][static_cast<size_t>(y) * in_w * 3], in_w * 3);
        in.push_back({strided[c].data(), in_h, in_w, stride});
      }
      std::vector<float> f(per_cam * cams, NAN);
      net.run(in, f.data());
      double worst = 0, rms = 0;
      for (int c = 0; c < cams; ++c)
        for (size_t k = 0; k < per_cam; ++k) {
          worst = std::max(worst, std::abs(f[c * per_cam + k] - want[c][k]));
          rms += want[c][k] * want[c][k];
        }
      rms = std::sqrt(rms / (per_cam * cams));
      ASSERT_GT(rms, 1e-3) << "degenerate case";
      EXPECT_LE(worst / rms, 1e-4) << kernels << " kernels, " << threads << " threads";
      results.push_back(f);
    }
  // Threads split output pixels, never a sum: the thread count does not change a bit.
  EXPECT_EQ(std::memcmp(results[0].data(), results[1].data(), results[0].size() * 4), 0);
  EXPECT_EQ(std::memcmp(results[2].data(), results[3].data(), results[2].size() * 4), 0);
}

TEST(FloatImageNet, SyntheticMatchesNaive) {
  expect_matches_naive(synthetic({8, 12, 16, 24, 20}), 16, 90, 150, 2);
}

TEST(FloatImageNet, VoVNetMatchesNaive) {
  // 40x96 pads to 64x96: stage4 4x6, stage5 2x3 (the last pooling window of the width hangs
  // over the edge); V-19-slim has every operator kind (stem, pooling, OSA concatenation, eSE,
  // CPFPN upsampling), here reading R, G, B.
  BackboneConfig bb = vovnet("V-19-slim-eSE");
  bb.rgb = true;
  expect_matches_naive(bb, 24, 40, 96, 1);
}

TEST(FloatImageNet, RefusesWrongImage) {
  const BackboneConfig bb = synthetic({8, 8, 8, 8, 8});
  ImageGraph g;
  ASSERT_EQ(build_image_graph(bb, 8, 64, 64, &g), "");
  fp::FloatImageNet net(bb, g, random_weights(g, 1), 60, 64);
  std::vector<uint8_t> px(64 * 64 * 3);
  std::vector<float> f(8 * 4 * 4);
  EXPECT_THROW(net.run({{px.data(), 64, 64, 64 * 3}}, f.data()), Error);
  fp::ImageNetWeights short_w = random_weights(g, 1);
  short_w.weight[0].pop_back();
  EXPECT_THROW({ fp::FloatImageNet bad(bb, g, short_w, 60, 64); }, Error);
}

}  // namespace
}  // namespace vedet
