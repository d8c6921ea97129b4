// The int8 image backbone and neck (runtime/src/int8/image_net_int8.h) with parameters from the
// post-training quantiser (converter/convert/image_quant.h): on every backend this CPU runs and
// at 1 and 3 threads every tensor is byte-identical (the integer semantics do not depend on
// kernels or threads), and the output tracks the float path (SQNR over images that were not
// used in calibration).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <map>
#include <random>

#include "image_quant.h"
#include "int8/image_net_int8.h"
#include "image_test_weights.h"
#include "kernels/int8_kernels.h"
#include "vedet/error.h"

namespace vedet {
namespace {

BackboneConfig synthetic_backbone() {
  BackboneConfig b;
  b.kind = BackboneKind::kSynthetic;
  b.widths = {8, 12, 16, 24, 20};
  b.mean = {128, 128, 128};
  b.std = {64, 64, 64};
  return b;
}

BackboneConfig vovnet_backbone() {
  BackboneConfig b;
  b.kind = BackboneKind::kVoVNetCP;
  b.spec = "V-19-slim-eSE";
  b.mean = {103.530, 116.280, 123.675};
  b.std = {57.375, 57.120, 58.395};
  return b;
}

fp::ImageNetWeights random_weights(const ImageGraph& g, uint32_t seed) {
  return test::random_image_weights(g, seed, 0.1f);
}

// Smooth random images (a coarse grid, bilinearly interpolated, plus fine noise).
std::vector<uint8_t> smooth_image(std::mt19937& rng, int h, int w) {
  const int gh = h / 8 + 2, gw = w / 8 + 2;
  std::uniform_real_distribution<float> u(0.f, 255.f);
  std::vector<float> grid(static_cast<size_t>(gh) * gw * 3);
  for (float& v : grid) v = u(rng);
  std::normal_distribution<float> noise(0.f, 6.f);
  std::vector<uint8_t> img(static_cast<size_t>(h) * w * 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const float fy = y / 8.f, fx = x / 8.f;
      const int y0 = static_cast<int>(fy), x0 = static_cast<int>(fx);
      const float ay = fy - y0, ax = fx - x0;
      for (int c = 0; c < 3; ++c) {
        auto at = [&](int yy, int xx) { return grid[(static_cast<size_t>(yy) * gw + xx) * 3 + c]; };
        const float v = (1 - ay) * ((1 - ax) * at(y0, x0) + ax * at(y0, x0 + 1)) +
                        ay * ((1 - ax) * at(y0 + 1, x0) + ax * at(y0 + 1, x0 + 1)) + noise(rng);
        img[(static_cast<size_t>(y) * w + x) * 3 + c] = static_cast<uint8_t>(std::min(255.f, std::max(0.f, v)));
      }
    }
  return img;
}

struct Recorder : int8::Int8ImageNet::Observer {
  std::map<int, std::vector<int8_t>> seen;
  void observe(int t, const int8_t* data, int64_t pixels, int c, int ld) override {
    std::vector<int8_t>& v = seen[t];
    v.clear();
    for (int64_t p = 0; p < pixels; ++p) v.insert(v.end(), data + p * ld, data + p * ld + c);
  }
};

void check_int8_image_net(const BackboneConfig& bb, int embed, int in_h, int in_w, double min_sqnr) {
  const int pad_h = (in_h + 31) / 32 * 32, pad_w = (in_w + 31) / 32 * 32;
  ImageGraph g;
  ASSERT_EQ(build_image_graph(bb, embed, pad_h, pad_w, &g), "");
  const fp::ImageNetWeights w = random_weights(g, 3);
  fp::FloatImageNet fnet(bb, g, w, in_h, in_w);
  std::mt19937 rng(11);
  std::vector<std::vector<uint8_t>> images;
  for (int i = 0; i < 6; ++i) images.push_back(smooth_image(rng, in_h, in_w));
  const ImageTensor& o = g.tensors[g.output];
  const size_t per_cam = static_cast<size_t>(o.numel());

  // Calibrate on images 0-3; measure on 4-5.
  ImageRangeObserver ranges(g.tensors.size());
  std::vector<float> f(per_cam);
  for (int i = 0; i < 4; ++i)
    fnet.run({{images[i].data(), in_h, in_w, 3LL * in_w}}, f.data(), &ranges);
  const int8::ImageNetQuant q = quantize_image_net(g, bb, w, ranges);
  ASSERT_EQ(int8::image_net_quant_error(g, q), "");

  double sig = 0, err = 0;
  std::vector<std::map<int, std::vector<int8_t>>> reference;  // per test image: scalar, 1 thread
  for (int i = 4; i < 6; ++i) {
    fnet.run({{images[i].data(), in_h, in_w, 3LL * in_w}}, f.data());
    int8::Int8ImageNet net(g, q, in_h, in_w, kernels::int8_kernels_scalar(), 1);
    Recorder rec;
    net.set_observer(&rec);
    net.run_camera(images[i].data(), 3LL * in_w);
    std::vector<float> y(per_cam);
    net.output_float(y.data());
    for (size_t k = 0; k < per_cam; ++k) {
      sig += double(f[k]) * f[k];
      err += double(y[k] - f[k]) * (y[k] - f[k]);
    }
    reference.push_back(rec.seen);
  }
  const double sqnr = 10 * std::log10(sig / std::max(err, 1e-30));
  EXPECT_GE(sqnr, min_sqnr) << "output SQNR against the float path";
  std::printf("int8 %s output: SQNR %.1f dB against float over 2 images\n",
              bb.kind == BackboneKind::kVoVNetCP ? bb.spec.c_str() : "synthetic", sqnr);

  for (int i = 0; i < kernels::int8_backend_count(); ++i) {
    const char* why = nullptr;
    const kernels::Int8Kernels* k = kernels::select_int8_kernels(kernels::int8_backend_name(i), &why);
    if (!k) continue;
    for (int threads : {1, 3}) {
      int8::Int8ImageNet net(g, q, in_h, in_w, *k, threads);
      for (int img = 4; img < 6; ++img) {
        Recorder rec;
        net.set_observer(&rec);
        net.run_camera(images[img].data(), 3LL * in_w);
        for (const auto& [t, v] : reference[img - 4])
          ASSERT_EQ(rec.seen.at(t), v) << k->name << ", " << threads << " threads: " << g.tensors[t].name;
      }
    }
  }
}

TEST(Int8ImageNet, SyntheticBackendsIdenticalAndTracksFloat) {
  check_int8_image_net(synthetic_backbone(), 16, 90, 150, 25.0);  // measured 28.9 dB
}

TEST(Int8ImageNet, VoVNetBackendsIdenticalAndTracksFloat) {
  check_int8_image_net(vovnet_backbone(), 24, 40, 96, 27.0);  // measured 31.6 dB
}

TEST(Int8ImageNet, RefusesInconsistentParameters) {
  const BackboneConfig bb = synthetic_backbone();
  ImageGraph g;
  ASSERT_EQ(build_image_graph(bb, 16, 64, 64, &g), "");
  const fp::ImageNetWeights w = random_weights(g, 1);
  fp::FloatImageNet fnet(bb, g, w, 64, 64);
  ImageRangeObserver ranges(g.tensors.size());
  std::mt19937 rng(2);
  const std::vector<uint8_t> img = smooth_image(rng, 64, 64);
  std::vector<float> f(static_cast<size_t>(g.tensors[g.output].numel()));
  fnet.run({{img.data(), 64, 64, 192}}, f.data(), &ranges);
  int8::ImageNetQuant q = quantize_image_net(g, bb, w, ranges);
  ASSERT_EQ(int8::image_net_quant_error(g, q), "");
  int8::ImageNetQuant bad = q;
  bad.tensors[0].zero_point = -128;
  EXPECT_NE(int8::image_net_quant_error(g, bad), "");
  bad = q;
  bad.ops[0].bias.pop_back();
  EXPECT_NE(int8::image_net_quant_error(g, bad), "");
  bad = q;
  bad.tensors.pop_back();
  EXPECT_NE(int8::image_net_quant_error(g, bad), "");
  EXPECT_THROW({ int8::Int8ImageNet n(g, bad, 64, 64, kernels::int8_kernels_scalar(), 1); }, Error);
  ImageRangeObserver unseen(g.tensors.size());
  EXPECT_THROW(quantize_image_net(g, bb, w, unseen), Error);
}

}  // namespace
}  // namespace vedet
