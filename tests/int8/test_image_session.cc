// A model with an image network (schema version 4; the fixture's images.vdet: the synthetic
// model converted with --calib-images): what the loader checks in it, patched in place, and
// the session's camera-image entry (sizes, strides, the resize from the rig's original size,
// the refusals).
//   VEDET_INT8_IMAGES_MODEL  the model with an image network
//   VEDET_INT8_MODEL         a model without one (the tiny 2-frame case)
#include <gtest/gtest.h>

#include <cstdlib>
#include <algorithm>
#include <cstring>
#include <fstream>
#include <functional>
#include <iterator>
#include <random>
#include <string>
#include <vector>

#include "int8/image_net_int8.h"
#include "vedet/aligned.h"
#include "vedet/image_resize.h"
#include "vedet/int8/model.h"
#include "vedet/int8/session.h"
#include "vedet/schema/vedet_generated.h"

namespace vedet::int8 {
namespace {

std::vector<uint8_t> read_env_file(const char* var) {
  const char* p = std::getenv(var);
  if (!p) return {};
  std::ifstream f(p, std::ios::binary);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

const std::vector<uint8_t>& images_model_bytes() {
  static const std::vector<uint8_t> b = read_env_file("VEDET_INT8_IMAGES_MODEL");
  return b;
}

#define REQUIRE_IMAGES_MODEL()                                                        \
  ASSERT_FALSE(images_model_bytes().empty())                                          \
      << "set VEDET_INT8_IMAGES_MODEL (ctest does, after the fixture int8.make_model)"

// The bytes at a 64-byte aligned address (the loader requires it).
struct Aligned {
  AlignedVector<uint8_t> v;
  explicit Aligned(const std::vector<uint8_t>& b) : v(b.begin(), b.end()) {}
  const void* data() const { return v.data(); }
  size_t size() const { return v.size(); }
};

std::string load_error(const std::vector<uint8_t>& bytes) {
  Aligned a(bytes);
  Model m;
  std::string err;
  if (m.load(a.data(), a.size(), &err)) return "";
  return err.empty() ? "(no message)" : err;
}

size_t offset_of(const std::vector<uint8_t>& b, const void* p) {
  return static_cast<size_t>(static_cast<const uint8_t*>(p) - b.data());
}

TEST(ImageModel, LoadsWithItsGraph) {
  REQUIRE_IMAGES_MODEL();
  Aligned a(images_model_bytes());
  Model m;
  std::string err;
  ASSERT_TRUE(m.load(a.data(), a.size(), &err)) << err;
  const ImageNetworkModel* img = m.image_network();
  ASSERT_NE(img, nullptr);
  EXPECT_EQ(m.config().backbone.kind, BackboneKind::kSynthetic);
  EXPECT_EQ(img->graph.tensors[img->graph.output].c, m.config().embed_dims);
  EXPECT_EQ(img->graph.tensors[img->graph.output].h, m.layout().feat_h);
  EXPECT_GT(img->memory.arena_bytes, 0u);
  EXPECT_EQ(img->params.tensors.size(), img->graph.tensors.size());
}

// Each patch of the image network's bytes is refused with one line naming what is wrong.
TEST(ImageModel, EveryPartIsVerified) {
  REQUIRE_IMAGES_MODEL();
  const std::vector<uint8_t>& orig = images_model_bytes();
  const fb::Model* m = fb::GetModel(orig.data());
  const fb::ImageNetwork* net = m->image_network();
  ASSERT_NE(net, nullptr);
  const auto* ts = m->tensors();
  auto tensor = [&](const std::string& name) -> const fb::Tensor* {
    for (const fb::Tensor* t : *ts)
      if (t->name()->str() == name) return t;
    return nullptr;
  };
  struct Case {
    const char* what;
    std::function<void(std::vector<uint8_t>&)> patch;
    const char* expect;
  };
  const fb::ImageOperator* conv0 = net->operators()->Get(0);  // the stem's convolution
  ASSERT_EQ(conv0->kind(), 0);
  ASSERT_EQ(conv0->constants()->size(), 3u);
  const fb::Tensor* w0 = ts->Get(static_cast<flatbuffers::uoffset_t>(conv0->constants()->Get(0)));
  const fb::Tensor* m0 = ts->Get(static_cast<flatbuffers::uoffset_t>(conv0->constants()->Get(2)));
  const fb::Tensor* tf = tensor(kImageToFeatures);
  ASSERT_NE(tf, nullptr);
  const fb::ImageActivation* act1 = net->activations()->Get(1);
  const std::vector<Case> cases = {
      {"an operator renamed",
       [&](std::vector<uint8_t>& b) { b[offset_of(orig, conv0->name()->data())] ^= 1; },
       "is not the graph's"},
      {"an activation renamed",
       [&](std::vector<uint8_t>& b) { b[offset_of(orig, act1->name()->data())] ^= 1; },
       "is not the graph's tensor"},
      {"a constant pointing at another tensor",
       [&](std::vector<uint8_t>& b) {
         const int32_t v = conv0->constants()->Get(1);
         std::memcpy(b.data() + offset_of(orig, conv0->constants()->data()), &v, 4);
       },
       "is not tensor"},
      {"a constant index out of range",
       [&](std::vector<uint8_t>& b) {
         const int32_t v = static_cast<int32_t>(ts->size());
         std::memcpy(b.data() + offset_of(orig, conv0->constants()->data()), &v, 4);
       },
       "out of range"},
      {"a weight of -128",
       [&](std::vector<uint8_t>& b) { b[offset_of(orig, w0->data()->data())] = 0x80; },
       "-128"},
      {"a multiplier below 2^30",
       [&](std::vector<uint8_t>& b) {
         const int32_t v = 5;
         std::memcpy(b.data() + offset_of(orig, m0->data()->data()), &v, 4);
       },
       "invalid requantisation multiplier"},
      {"a bad multiplier into the features",
       [&](std::vector<uint8_t>& b) {
         const int32_t v = 7;
         std::memcpy(b.data() + offset_of(orig, tf->data()->data()), &v, 4);
       },
       kImageToFeatures},
  };
  for (const Case& c : cases) {
    std::vector<uint8_t> b = orig;
    c.patch(b);
    const std::string err = load_error(b);
    EXPECT_NE(err.find(c.expect), std::string::npos) << c.what << ": " << err;
    EXPECT_EQ(err.find('\n'), std::string::npos) << c.what;
  }
  EXPECT_EQ(load_error(orig), "");
}

// Smooth random 8-bit BGR images (coarse grid plus noise), rows of `stride` bytes.
std::vector<uint8_t> image(std::mt19937& rng, int h, int w, int64_t stride) {
  std::vector<uint8_t> img(static_cast<size_t>(stride) * h, 0xEE);
  std::uniform_int_distribution<int> u(0, 255), n(-8, 8);
  const int gh = h / 16 + 2, gw = w / 16 + 2;
  std::vector<int> grid(static_cast<size_t>(gh) * gw * 3);
  for (int& v : grid) v = u(rng);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {
        const int v = grid[(static_cast<size_t>(y / 16) * gw + x / 16) * 3 + c] + n(rng);
        img[static_cast<size_t>(y) * stride + 3 * x + c] = static_cast<uint8_t>(std::min(255, std::max(0, v)));
      }
  return img;
}

struct Loaded {
  Aligned bytes;
  Model model;
  explicit Loaded(const std::vector<uint8_t>& b) : bytes(b) {
    std::string err;
    if (!model.load(bytes.data(), bytes.size(), &err)) ADD_FAILURE() << err;
  }
};

std::vector<Detection> run(Session& s, const FrameInput& in, const Model& m, const char** error) {
  std::vector<Detection> out(static_cast<size_t>(m.config().max_num));
  int n = 0;
  *error = s.run(in, out.data(), static_cast<int>(out.size()), &n);
  out.resize(static_cast<size_t>(n));
  return out;
}

void expect_same(const std::vector<Detection>& a, const std::vector<Detection>& b, const char* what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].label, b[i].label) << what;
    EXPECT_EQ(a[i].score, b[i].score) << what;
    EXPECT_EQ(std::memcmp(a[i].center, b[i].center, sizeof a[i].center), 0) << what;
  }
}

// Images at the rig's original size are resized and cropped by the session exactly as the
// released pipeline's resize gives them (CameraImageResizer, tested equal to Pillow); any row
// stride; the result does not depend on the thread count.
TEST(ImageSession, OriginalSizeStridesAndThreads) {
  REQUIRE_IMAGES_MODEL();
  Loaded l(images_model_bytes());
  const Model& m = l.model;
  ASSERT_NE(m.image_network(), nullptr);
  const ImageLayout& lay = m.layout();
  const int oh = m.original_h(), ow = m.original_w(), cams = m.cameras();
  ASSERT_GT(oh, lay.input_h);
  std::mt19937 rng(3);
  std::vector<std::vector<uint8_t>> full, padded, small;
  CameraImageResizer rz;
  ASSERT_EQ(rz.prepare(oh, ow, lay), "");
  std::vector<uint8_t> scratch(rz.scratch_bytes());
  for (int c = 0; c < cams; ++c) {
    full.push_back(image(rng, oh, ow, 3LL * ow));
    padded.emplace_back(static_cast<size_t>(3 * ow + 40) * oh);
    for (int y = 0; y < oh; ++y)
      std::memcpy(padded.back().data() + static_cast<size_t>(y) * (3 * ow + 40), full.back().data() + static_cast<size_t>(y) * 3 * ow, 3 * ow);
    small.emplace_back(static_cast<size_t>(lay.input_h) * lay.input_w * 3);
    rz.run(full.back().data(), 3LL * ow, small.back().data(), 3LL * lay.input_w, scratch.data());
  }
  auto ptrs = [](const std::vector<std::vector<uint8_t>>& v) {
    std::vector<const uint8_t*> p;
    for (const auto& x : v) p.push_back(x.data());
    return p;
  };
  const auto pf = ptrs(full), pp = ptrs(padded), ps = ptrs(small);
  std::vector<Detection> want;
  for (int threads : {1, 2}) {
    Session s;
    std::string err;
    SessionOptions o;
    o.threads = threads;
    ASSERT_TRUE(s.init(m, o, &err)) << err;
    const char* e = nullptr;
    FrameInput a;
    a.images = {ps.data(), lay.input_h, lay.input_w, 0};
    const std::vector<Detection> at_input = run(s, a, m, &e);
    ASSERT_EQ(e, nullptr) << e;
    ASSERT_FALSE(at_input.empty());
    FrameInput b;
    b.images = {pf.data(), oh, ow, 0};
    expect_same(run(s, b, m, &e), at_input, "original size");
    ASSERT_EQ(e, nullptr) << e;
    FrameInput c;
    c.images = {pp.data(), oh, ow, 3LL * ow + 40};
    expect_same(run(s, c, m, &e), at_input, "original size, padded rows");
    if (want.empty()) want = at_input;
    expect_same(at_input, want, "2 threads");
  }
}

TEST(ImageSession, BadInputsAreRefused) {
  REQUIRE_IMAGES_MODEL();
  Loaded l(images_model_bytes());
  const Model& m = l.model;
  const ImageLayout& lay = m.layout();
  Session s;
  std::string err;
  ASSERT_TRUE(s.init(m, SessionOptions{}, &err)) << err;
  std::vector<uint8_t> img(static_cast<size_t>(lay.input_h) * lay.input_w * 3, 128);
  std::vector<const uint8_t*> p(static_cast<size_t>(m.cameras()), img.data());
  std::vector<float> features(static_cast<size_t>(m.cameras()) * m.config().embed_dims * lay.feat_h * lay.feat_w);
  const char* e = nullptr;
  struct Bad {
    const char* what;
    FrameInput in;
    const char* expect;
  };
  std::vector<Bad> bad(4);
  bad[0] = {"wrong size", {}, "network input size"};
  bad[0].in.images = {p.data(), lay.input_h + 1, lay.input_w, 0};
  bad[1] = {"stride below the width", {}, "row stride"};
  bad[1].in.images = {p.data(), lay.input_h, lay.input_w, 3LL * lay.input_w - 1};
  bad[2] = {"images and features", {}, "one source"};
  bad[2].in.images = {p.data(), lay.input_h, lay.input_w, 0};
  bad[2].in.features = features.data();
  std::vector<const uint8_t*> missing = p;
  missing[2] = nullptr;
  bad[3] = {"a camera missing", {}, "missing camera image"};
  bad[3].in.images = {missing.data(), lay.input_h, lay.input_w, 0};
  for (const Bad& b : bad) {
    run(s, b.in, m, &e);
    ASSERT_NE(e, nullptr) << b.what;
    EXPECT_NE(std::string(e).find(b.expect), std::string::npos) << b.what << ": " << e;
  }
  // A model without an image network refuses images, naming the reason.
  const std::vector<uint8_t> plain = read_env_file("VEDET_INT8_MODEL");
  ASSERT_FALSE(plain.empty()) << "set VEDET_INT8_MODEL";
  Loaded q(plain);
  ASSERT_EQ(q.model.image_network(), nullptr);
  Session s2;
  ASSERT_TRUE(s2.init(q.model, SessionOptions{}, &err)) << err;
  FrameInput in;
  in.images = {p.data(), lay.input_h, lay.input_w, 0};
  run(s2, in, q.model, &e);
  ASSERT_NE(e, nullptr);
  EXPECT_NE(std::string(e).find("no image network"), std::string::npos) << e;
}

}  // namespace
}  // namespace vedet::int8
