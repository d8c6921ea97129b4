#include <string>

#include "vedet/config.h"
#include "vedet/image_graph.h"

namespace vedet {

namespace {
constexpr double kHalfPi = 1.57079632679489661923;
}

double heading_of_yaw(const ModelConfig& cfg, double yaw) {
  return cfg.box_yaw == BoxYaw::kMmdet3dV0 ? -yaw - kHalfPi : yaw;
}

double yaw_of_heading(const ModelConfig& cfg, double heading) {
  return cfg.box_yaw == BoxYaw::kMmdet3dV0 ? -heading - kHalfPi : heading;
}

const char* box_yaw_name(BoxYaw b) {
  switch (b) {
    case BoxYaw::kHeading: return "heading";
    case BoxYaw::kMmdet3dV0: return "mmdet3d_v0";
  }
  return nullptr;
}

const char* backbone_kind_name(BackboneKind k) {
  switch (k) {
    case BackboneKind::kVoVNetCP: return "vovnet_cp";
    case BackboneKind::kSynthetic: return "synthetic";
    case BackboneKind::kResNet: return "resnet";
    case BackboneKind::kNone: break;
  }
  return nullptr;
}

std::string validate_config(const ModelConfig& c) {
  auto positive = [](int v) { return v > 0; };
  if (c.past_sweep_range[0] < 0 || c.past_sweep_range[0] > c.past_sweep_range[1] ||
      c.past_sweep_range[1] > 64)
    return "past_sweep_range must be [lo, hi] with 0 <= lo <= hi <= 64";
  if (!positive(c.embed_dims)) return "embed_dims must be positive";
  if (!positive(c.num_layers)) return "num_layers must be positive";
  if (!positive(c.num_heads)) return "num_heads must be positive";
  if (c.embed_dims % c.num_heads != 0) return "embed_dims must be a multiple of num_heads";
  if (!positive(c.ffn_dims)) return "ffn_dims must be positive";
  if (!positive(c.num_query)) return "num_query must be positive";
  if (c.classes.empty()) return "classes must not be empty";
  if (c.fourier_bands < 2) return "fourier_bands must be at least 2";
  if (!(c.max_frequency > 0)) return "max_frequency must be positive";
  if (c.pe_hidden_dims.empty()) return "pe_hidden_dims must list at least one width";
  for (int d : c.pe_hidden_dims)
    if (!positive(d)) return "pe_hidden_dims must be positive";
  for (int d : c.reg_hidden_dims)
    if (!positive(d)) return "reg_hidden_dims must be positive";
  for (int i = 0; i < 3; ++i) {
    if (!(c.pc_range[i] < c.pc_range[i + 3])) return "pc_range min must be below max";
    if (!(c.post_center_range[i] <= c.post_center_range[i + 3]))
      return "post_center_range min must not exceed max";
  }
  if (!positive(c.max_num)) return "max_num must be positive";
  if (c.frames != 1 && c.frames != 2) return "frames must be 1 or 2";
  if (!(c.time_range > 0)) return "time_range must be positive";
  if (!positive(c.feature_stride)) return "feature_stride must be positive";
  if (!box_yaw_name(c.box_yaw)) return "box_yaw must be heading or mmdet3d_v0";
  if (c.backbone.kind != BackboneKind::kNone) {
    if (std::string e = backbone_config_error(c.backbone); !e.empty()) return e;
  }
  // Guard the products that size buffers against overflow of int (computed in long long:
  // the values may come from an untrusted model file).
  const long long tokens_bound = 1LL << 30;
  if (c.fourier_bands > (1 << 20) || c.num_query > (1 << 24) || c.embed_dims > (1 << 20) ||
      c.ffn_dims > (1 << 24) || c.feature_stride > 1024 || c.max_num > (1 << 24))
    return "dimensions too large";
  const long long fourier = 2LL * ModelConfig::kGeomDims * c.fourier_bands;
  if (static_cast<long long>(c.num_query) * c.num_classes() > tokens_bound ||
      fourier * c.pe_hidden_dims[0] > tokens_bound)
    return "dimensions too large";
  return {};
}

}  // namespace vedet
