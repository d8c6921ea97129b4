// The readers of user files: each bad input gives one line naming the file and the problem.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>

#include "vedet/host/inputs.h"

namespace vedet {
namespace {

std::string temp_file(const std::string& name, const std::string& content) {
  const std::string path = ::testing::TempDir() + "vedet_unit_" + name;
  std::ofstream(path, std::ios::binary) << content;
  return path;
}

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

void expect_one_line_naming(const std::string& msg, const std::string& path,
                            const std::string& needle) {
  EXPECT_EQ(msg.rfind(path + ": ", 0), 0u) << msg;
  EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  EXPECT_NE(msg.find(needle), std::string::npos) << msg;
}

const char kConfig[] = R"({"embed_dims": 32, "num_layers": 2, "num_heads": 4, "ffn_dims": 64,
 "num_query": 40, "classes": ["car", "truck"], "fourier_bands": 4, "max_frequency": 8,
 "pe_hidden_dims": [48], "reg_hidden_dims": [32, 32],
 "pc_range": [-51.2, -51.2, -5.0, 51.2, 51.2, 3.0],
 "post_center_range": [-61.2, -61.2, -10.0, 61.2, 61.2, 10.0],
 "max_num": 50, "frames": 2, "time_range": 3.0, "feature_stride": 16})";

TEST(ConfigJson, ReadsEveryField) {
  const ModelConfig c = load_config(temp_file("cfg.json", kConfig));
  EXPECT_EQ(c.embed_dims, 32);
  EXPECT_EQ(c.num_classes(), 2);
  EXPECT_EQ(c.pe_hidden_dims, std::vector<int>{48});
  EXPECT_EQ(c.frames, 2);
  EXPECT_DOUBLE_EQ(c.pc_range[5], 3.0);
}

TEST(ConfigJson, RefusesBadFiles) {
  std::string p = temp_file("bad.json", "{\"embed_dims\": 32,");
  expect_one_line_naming(error_of([&] { load_config(p); }), p, "not valid JSON");
  std::string s = kConfig;
  s.replace(s.find("\"ffn_dims\""), 10, "\"ffn_dimz\"");
  p = temp_file("missing.json", s);
  expect_one_line_naming(error_of([&] { load_config(p); }), p, "missing key 'ffn_dims'");
  s = kConfig;
  s.replace(s.find("\"num_heads\": 4"), 14, "\"num_heads\": 5");
  p = temp_file("heads.json", s);
  expect_one_line_naming(error_of([&] { load_config(p); }), p, "multiple of num_heads");
  s = kConfig;
  s.replace(s.find("\"num_query\": 40"), 15, "\"num_query\": \"40\"");
  p = temp_file("type.json", s);
  expect_one_line_naming(error_of([&] { load_config(p); }), p, "'num_query' must be an integer");
  const std::string none = ::testing::TempDir() + "does_not_exist.json";
  expect_one_line_naming(error_of([&] { load_config(none); }), none, "cannot open");
}

const char kRig[] = R"({"original_size": [900, 1600], "input_size": [640, 1600],
 "cameras": [{"name": "CAM_FRONT",
   "intrinsic": [[1266.4, 0.0, 816.3], [0.0, 1266.4, 491.5], [0.0, 0.0, 1.0]],
   "cam2lidar": {"rotation_wxyz": [0.5, -0.5, 0.5, -0.5], "translation": [0.1, 0.2, 0.3]}},
  {"name": "CAM_BACK",
   "intrinsic": [[809.2, 0.0, 829.2], [0.0, 809.2, 481.8], [0.0, 0.0, 1.0]],
   "cam2lidar": {"matrix": [[1,0,0,1],[0,1,0,2],[0,0,1,3],[0,0,0,1]]}}]})";

TEST(RigJson, BothExtrinsicFormsAndDefaults) {
  const Rig r = load_rig(temp_file("rig.json", kRig));
  ASSERT_EQ(r.cameras.size(), 2u);
  EXPECT_EQ(r.pad_divisor, 32);
  // (0.5, -0.5, 0.5, -0.5): camera z (forward) maps to lidar x, camera x (right) to lidar -y.
  const Mat4& e = r.cameras[0].cam2lidar;
  EXPECT_NEAR(e[0][2], 1, 1e-12);
  EXPECT_NEAR(e[1][0], -1, 1e-12);
  EXPECT_NEAR(e[2][1], -1, 1e-12);
  EXPECT_DOUBLE_EQ(e[2][3], 0.3);
  EXPECT_DOUBLE_EQ(r.cameras[1].cam2lidar[1][3], 2);
}

TEST(RigJson, RefusesBadRotationAndShapes) {
  std::string s = kRig;
  s.replace(s.find("[[1,0,0,1]"), 10, "[[2,0,0,1]");
  std::string p = temp_file("rig_scaled.json", s);
  expect_one_line_naming(error_of([&] { load_rig(p); }), p, "not orthonormal");
  s = kRig;
  s.replace(s.find("[0.0, 0.0, 1.0]]"), 16, "[0.0, 1.0]]");
  p = temp_file("rig_k.json", s);
  expect_one_line_naming(error_of([&] { load_rig(p); }), p, "intrinsic");
}

TEST(MotionJson, CurFromPastComposesWithTheRig) {
  const Rig r = load_rig(temp_file("rig2.json", kRig));
  const std::string p = temp_file("motion.json",
      R"({"cur_from_past": [[1,0,0,-2],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "dt": [0.4, 0.6]})");
  const Motion m = load_motion(p, r);
  ASSERT_EQ(m.past_cam2lidar.size(), 2u);
  EXPECT_DOUBLE_EQ(m.past_cam2lidar[1][0][3], -1);
  EXPECT_DOUBLE_EQ(m.mean_dt(), 0.5);
  const std::string bad = temp_file("motion_bad.json", R"({"cur_from_past": [[1,0,0,0]], "dt": 0.5})");
  expect_one_line_naming(error_of([&] { load_motion(bad, r); }), bad, "cur_from_past");
  const std::string dt = temp_file("motion_dt.json",
      R"({"cur_from_past": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "dt": [0.5]})");
  expect_one_line_naming(error_of([&] { load_motion(dt, r); }), dt, "'dt'");
}

// motion_json writes what load_motion reads back bit for bit (values with 17 significant
// digits' worth of information: a rotation about z by an irrational angle, dt of 1/3).
TEST(MotionJson, WrittenFileReadsBackExactly) {
  const Rig r = load_rig(temp_file("rig3.json", kRig));
  Motion m;
  const double a = 0.1234567890123456789, c = std::cos(a), s = std::sin(a);
  for (int cam = 0; cam < 2; ++cam)
    m.past_cam2lidar.push_back(
        Mat4{{{c, -s, 0, 1.0 / 7 + cam}, {s, c, 0, -2.0 / 3}, {0, 0, 1, 1e-17}, {0, 0, 0, 1}}});
  m.dt = {1.0 / 3, 0.5 + 1e-15};
  const std::string p = temp_file("motion_rt.json", motion_json(m));
  const Motion back = load_motion(p, r);
  ASSERT_EQ(back.past_cam2lidar.size(), 2u);
  for (int cam = 0; cam < 2; ++cam)
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j)
        EXPECT_EQ(back.past_cam2lidar[cam][i][j], m.past_cam2lidar[cam][i][j]) << cam << i << j;
  EXPECT_EQ(back.dt, m.dt);
}

TEST(Npy, RoundTripAndRefusals) {
  const std::string p = ::testing::TempDir() + "vedet_unit_a.npy";
  std::vector<float> v = {1, 2, 3, 4, 5, 6};
  save_npy(p, v.data(), {2, 3});
  const NpyArray a = load_npy(p);
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(a.data, v);
  expect_one_line_naming(error_of([&] { check_features(p, a, 6, 3, 1, 1); }), p,
                         "expected [6, 3, 1, 1]");
  // float64 is refused by name, truncated data by size.
  std::ifstream in(p, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::string f8 = bytes;
  f8.replace(f8.find("<f4"), 3, "<f8");
  const std::string p8 = temp_file("f8.npy", f8);
  expect_one_line_naming(error_of([&] { load_npy(p8); }), p8, "'<f8'");
  const std::string pt = temp_file("trunc.npy", bytes.substr(0, bytes.size() - 5));
  expect_one_line_naming(error_of([&] { load_npy(pt); }), pt, "does not match shape");
  const std::string pj = temp_file("junk.npy", "hello");
  expect_one_line_naming(error_of([&] { load_npy(pj); }), pj, "not a .npy");
}

}  // namespace
}  // namespace vedet
