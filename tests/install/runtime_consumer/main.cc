// The same program as tests/install/c_consumer/detect.c through the C++ runtime API
// (vedet::int8::Model and Session), linked statically: the model file mapped into memory, a
// session on one worker thread, one frame from raw float32 inputs, one line per detection.
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "vedet/int8/model.h"
#include "vedet/int8/session.h"

namespace {

bool read_floats(const char* path, size_t n, std::vector<float>* v) {
  std::ifstream f(path, std::ios::binary);
  v->assign(n, 0.f);
  f.read(reinterpret_cast<char*>(v->data()), static_cast<std::streamsize>(n * sizeof(float)));
  if (!f || f.peek() != EOF) {
    std::fprintf(stderr, "detect_cpp: %s: expected exactly %zu float32 values\n", path, n);
    return false;
  }
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3 && argc != 6) {
    std::fprintf(stderr, "usage: detect_cpp MODEL FEATURES.f32 [PREV.f32 PAST.txt MEAN_DT]\n");
    return 2;
  }
  std::ifstream mf(argv[1], std::ios::binary);
  const std::vector<char> file((std::istreambuf_iterator<char>(mf)), std::istreambuf_iterator<char>());
  // The model is used in place: 64-byte aligned bytes that outlive the model.
  void* bytes = std::aligned_alloc(64, (file.size() + 63) / 64 * 64);
  std::copy(file.begin(), file.end(), static_cast<char*>(bytes));
  vedet::int8::Model model;
  std::string error;
  if (!model.load(bytes, file.size(), &error)) {
    std::fprintf(stderr, "detect_cpp: %s: %s\n", argv[1], error.c_str());
    return 1;
  }
  const vedet::ImageLayout& l = model.layout();
  const int cams = model.cameras();
  const size_t n = static_cast<size_t>(cams) * model.config().embed_dims * l.feat_h * l.feat_w;
  std::vector<float> feat, prev;
  std::vector<vedet::Mat4> past(static_cast<size_t>(cams));
  vedet::int8::FrameInput in;
  if (!read_floats(argv[2], n, &feat)) return 1;
  in.features = feat.data();
  if (argc == 6) {
    if (!read_floats(argv[3], n, &prev)) return 1;
    std::ifstream pf(argv[4]);
    for (vedet::Mat4& m : past)
      for (auto& row : m)
        for (double& v : row) pf >> v;
    if (!pf) {
      std::fprintf(stderr, "detect_cpp: %s: expected %d numbers\n", argv[4], cams * 16);
      return 1;
    }
    in.prev_features = prev.data();
    in.past_cam2lidar = past.data();
    in.past_cameras = cams;
    in.mean_dt = std::strtod(argv[5], nullptr);
  }
  vedet::int8::Session session;
  vedet::int8::SessionOptions opt;
  opt.threads = 1;
  if (!session.init(model, opt, &error)) {
    std::fprintf(stderr, "detect_cpp: %s\n", error.c_str());
    return 1;
  }
  std::vector<vedet::Detection> det(static_cast<size_t>(model.config().max_num));
  int count = 0;
  if (const char* e = session.run(in, det.data(), static_cast<int>(det.size()), &count)) {
    std::fprintf(stderr, "detect_cpp: %s\n", e);
    return 1;
  }
  for (int i = 0; i < count; ++i) {
    const vedet::Detection& d = det[static_cast<size_t>(i)];
    std::printf("%s %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n",
                model.config().classes[static_cast<size_t>(d.label)].c_str(), d.score, d.center[0],
                d.center[1], d.center[2], d.size[0], d.size[1], d.size[2], d.yaw, d.velocity[0],
                d.velocity[1]);
  }
  std::free(bytes);
  return 0;
}
