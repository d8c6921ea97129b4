// The model configuration: every dimension and constant of a VEDet decoder.
// Plain data; the JSON reader lives in the host library (converter/io).
#pragma once
#include <array>
#include <string>
#include <vector>

namespace vedet {

// What the decoded yaw means, i.e. the box convention the weights were trained with. Both keep
// size = (w, l, h); they differ in which way the box points.
enum class BoxYaw : int {
  // yaw is the heading of the length axis, (cos yaw, sin yaw) in the lidar frame: the nuScenes
  // box convention (and mmdet3d >= 1.0). The bundled synthetic model.
  kHeading = 0,
  // mmdet3d < 1.0 (the released VEDet): heading = -yaw - pi/2, as its nuScenes export
  // (output_to_nusc_box) converts it.
  kMmdet3dV0 = 1,
};

// The image backbone and neck that turn camera images into the decoder's features (the
// configuration's "backbone" section; docs/formats.md). Without it the model starts from
// features.
enum class BackboneKind : int {
  kNone = 0,
  // VoVNetCP (TRI-ML/VEDet's vovnetcp.py) with a named stage spec, stage4 and stage5 into a
  // CPFPN neck whose level 0 (stride 16) feeds the head: the released models.
  kVoVNetCP = 1,
  // The bundled synthetic model's ResNet-like backbone and FPN-like neck
  // (models/synthetic/train.py), widths as listed.
  kSynthetic = 2,
  // ResNet as mmdet builds it (ResNet-18/34/50/101/152, style "pytorch" or "caffe"), layer3 and
  // layer4 into the same CPFPN neck.
  kResNet = 3,
};

struct BackboneConfig {
  BackboneKind kind = BackboneKind::kNone;
  std::string spec;           // kVoVNetCP: "V-99-eSE", "V-57-eSE", "V-39-eSE", "V-19-eSE", ...
  std::vector<int> widths;    // kSynthetic: stem, /4, /8, /16, /32 channels
  int depth = 0;              // kResNet: 18, 34, 50, 101, 152
  bool caffe_style = false;   // kResNet: the stride in a bottleneck's first 1x1 (else its 3x3)
  // Input normalisation, per channel in the order the network reads (channel_order):
  // (pixel - mean) / std, in float32, before zero padding.
  std::array<double, 3> mean{}, std{};
  bool rgb = false;           // false: the network reads B, G, R (mmcv to_rgb=False)
};

struct ModelConfig {
  std::string name;
  int embed_dims = 0;    // C
  int num_layers = 0;    // L
  int num_heads = 0;
  int ffn_dims = 0;
  int num_query = 0;     // M
  std::vector<std::string> classes;
  int fourier_bands = 0;
  double max_frequency = 0;
  std::vector<int> pe_hidden_dims;   // hidden widths of both positional-encoding MLPs
  std::vector<int> reg_hidden_dims;  // hidden widths of the box-regression MLP
  std::array<double, 6> pc_range{};           // x, y, z min, then x, y, z max (metres)
  std::array<double, 6> post_center_range{};  // decode filter on box centres
  int max_num = 0;       // detections kept
  int frames = 1;        // 1, or 2 (current + one past frame)
  double time_range = 3.0;
  int feature_stride = 16;
  BoxYaw box_yaw = BoxYaw::kHeading;
  BackboneConfig backbone;  // kind kNone: the model starts from features
  // 2-frame models run as a stream (int8::Session::run_stream): the camera sweep range of the
  // released test pipeline's past frame (LoadMultiViewImageFromMultiSweepsFiles sweep_range).
  std::array<int, 2> past_sweep_range{3, 27};

  // Length of the geometry vector g = [centre(3), quat(4), ray(3)]: fixed by its definition.
  static constexpr int kGeomDims = 10;
  // Channels of g that are constant per camera (centre and quat) vs per token (ray).
  static constexpr int kCameraGeomDims = 7;
  // Box code: cx, cy, w, l, cz, h, sin, cos, vx, vy.
  static constexpr int kCodeSize = 10;

  int num_classes() const { return static_cast<int>(classes.size()); }
  int head_dim() const { return embed_dims / num_heads; }
  int fourier_dims() const { return 2 * kGeomDims * fourier_bands; }
};

// The heading (nuScenes convention, radians) of a decoded yaw, and back.
double heading_of_yaw(const ModelConfig& cfg, double yaw);
double yaw_of_heading(const ModelConfig& cfg, double heading);
// "heading" / "mmdet3d_v0", the configuration JSON's spelling; nullptr for an unknown value.
const char* box_yaw_name(BoxYaw b);

// "vovnet_cp" / "synthetic" / "resnet", the configuration JSON's spelling; nullptr for kNone or unknown.
const char* backbone_kind_name(BackboneKind k);

// Empty when the configuration is consistent; otherwise what is wrong with it.
std::string validate_config(const ModelConfig& cfg);

}  // namespace vedet
