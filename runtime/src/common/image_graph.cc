#include "vedet/image_graph.h"

#include <algorithm>
#include <climits>
#include <cmath>

namespace vedet {

namespace {

// The stage specs of TRI-ML/VEDet's vovnetcp.py (_STAGE_SPECS), the depthwise ones included
// so that they can be refused by name.
struct VoVNetSpec {
  const char* name;
  int stem[3];
  int stage_conv_ch[4];
  int stage_out_ch[4];
  int layer_per_block;
  int block_per_stage[4];
  bool depthwise;
};

constexpr VoVNetSpec kVoVNetSpecs[] = {
    {"V-19-slim-dw-eSE", {64, 64, 64}, {64, 80, 96, 112}, {112, 256, 384, 512}, 3, {1, 1, 1, 1}, true},
    {"V-19-dw-eSE", {64, 64, 64}, {128, 160, 192, 224}, {256, 512, 768, 1024}, 3, {1, 1, 1, 1}, true},
    {"V-19-slim-eSE", {64, 64, 128}, {64, 80, 96, 112}, {112, 256, 384, 512}, 3, {1, 1, 1, 1}, false},
    {"V-19-eSE", {64, 64, 128}, {128, 160, 192, 224}, {256, 512, 768, 1024}, 3, {1, 1, 1, 1}, false},
    {"V-39-eSE", {64, 64, 128}, {128, 160, 192, 224}, {256, 512, 768, 1024}, 5, {1, 1, 2, 2}, false},
    {"V-57-eSE", {64, 64, 128}, {128, 160, 192, 224}, {256, 512, 768, 1024}, 5, {1, 1, 4, 3}, false},
    {"V-99-eSE", {64, 64, 128}, {128, 160, 192, 224}, {256, 512, 768, 1024}, 5, {1, 3, 9, 3}, false},
};

const VoVNetSpec* find_spec(const std::string& name) {
  for (const VoVNetSpec& s : kVoVNetSpecs)
    if (name == s.name) return &s;
  return nullptr;
}

constexpr int kMaxWidth = 8192;    // channels of any tensor
constexpr int kMaxInputSide = 16384;

class Builder {
 public:
  explicit Builder(ImageGraph* g) : g_(g) {}

  int tensor(const std::string& name, int c, int h, int w) {
    g_->tensors.push_back(ImageTensor{name, c, h, w});
    return static_cast<int>(g_->tensors.size()) - 1;
  }
  const ImageTensor& at(int t) const { return g_->tensors[t]; }

  int conv(int in, const std::string& name, int cout, int k, int stride, bool relu,
           const std::string& weight, const std::string& bias, const std::string& norm) {
    const ImageTensor& x = at(in);
    const int pad = k / 2;
    const int h = (x.h + 2 * pad - k) / stride + 1, w = (x.w + 2 * pad - k) / stride + 1;
    const int out = tensor(name, cout, h, w);
    ImageOp op;
    op.kind = ImageOpKind::kConv;
    op.inputs = {in};
    op.output = out;
    op.kernel = k;
    op.stride = stride;
    op.pad = pad;
    op.relu = relu;
    op.weight = weight;
    op.bias = bias;
    op.norm = norm;
    g_->ops.push_back(op);
    return out;
  }
  // Conv2d(bias=False) + BatchNorm2d (+ ReLU) with the keys <conv>.weight and the norm prefix.
  int conv_bn(int in, const std::string& name, int cout, int k, int stride, bool relu,
              const std::string& conv_key, const std::string& norm_key) {
    return conv(in, name, cout, k, stride, relu, conv_key + ".weight", "", norm_key);
  }
  // Conv2d with bias, no norm.
  int conv_bias(int in, const std::string& name, int cout, int k, int stride, bool relu,
                const std::string& conv_key) {
    return conv(in, name, cout, k, stride, relu, conv_key + ".weight", conv_key + ".bias", "");
  }
  // ceil: torch's ceil mode (VoVNet, no padding); otherwise floor mode with `pad` (ResNet).
  int max_pool(int in, const std::string& name, int k, int stride, int pad = 0, bool ceil = true) {
    const ImageTensor& x = at(in);
    auto side = [&](int n) {
      if (!ceil) return (n + 2 * pad - k) / stride + 1;
      // torch's ceil mode without padding: ceil((n - k) / stride) + 1, and the last window
      // must start inside the input.
      int o = (n - k + stride - 1 >= 0 ? (n - k + stride - 1) / stride : -1) + 1;
      if (o < 1) o = 1;
      if ((o - 1) * stride >= n) --o;
      return o;
    };
    const int out = tensor(name, x.c, side(x.h), side(x.w));
    ImageOp op;
    op.kind = ImageOpKind::kMaxPool;
    op.inputs = {in};
    op.output = out;
    op.kernel = k;
    op.stride = stride;
    op.pad = pad;
    g_->ops.push_back(op);
    return out;
  }
  int add(int a, int b, const std::string& name, bool relu) {
    const ImageTensor& x = at(a);
    const int out = tensor(name, x.c, x.h, x.w);
    ImageOp op;
    op.kind = ImageOpKind::kAdd;
    op.inputs = {a, b};
    op.output = out;
    op.relu = relu;
    g_->ops.push_back(op);
    return out;
  }
  int concat(const std::vector<int>& in, const std::string& name) {
    int c = 0;
    for (int t : in) c += at(t).c;
    const int out = tensor(name, c, at(in[0]).h, at(in[0]).w);
    ImageOp op;
    op.kind = ImageOpKind::kConcat;
    op.inputs = in;
    op.output = out;
    g_->ops.push_back(op);
    return out;
  }
  int gate(int in, const std::string& name, const std::string& fc_key) {
    const ImageTensor& x = at(in);
    const int out = tensor(name, x.c, x.h, x.w);
    ImageOp op;
    op.kind = ImageOpKind::kGate;
    op.inputs = {in};
    op.output = out;
    op.weight = fc_key + ".weight";
    op.bias = fc_key + ".bias";
    g_->ops.push_back(op);
    return out;
  }
  int upsample_add(int small, int big, const std::string& name, bool relu) {
    const ImageTensor& x = at(big);
    const int out = tensor(name, x.c, x.h, x.w);
    ImageOp op;
    op.kind = ImageOpKind::kUpsampleAdd;
    op.inputs = {small, big};
    op.output = out;
    op.relu = relu;
    g_->ops.push_back(op);
    return out;
  }

 private:
  ImageGraph* g_;
};

// models/synthetic/train.py: Backbone (stem /2, stages /4 .. /32, a residual block at /8, /16,
// /32) and Neck (lateral 1x1 of /16 + upsampled lateral 1x1 of /32 + strided 3x3 of /8, ReLU,
// 3x3 out).
// CPFPN (TRI-ML/VEDet's cp_fpn.py, two inputs): 1x1 laterals with bias, lateral0 += the
// nearest upsampling of lateral1, and the 3x3 output conv of level 0 (stride 16), which the
// head reads.
void build_cpfpn(Builder& b, int in16, int in32, int embed_dims) {
  const std::string nk = "img_neck.";
  const int lat0 = b.conv_bias(in16, nk + "lateral_convs.0", embed_dims, 1, 1, false,
                               nk + "lateral_convs.0.conv");
  const int lat1 = b.conv_bias(in32, nk + "lateral_convs.1", embed_dims, 1, 1, false,
                               nk + "lateral_convs.1.conv");
  const int merged = b.upsample_add(lat1, lat0, nk + "lateral_convs.0.merged", false);
  b.conv_bias(merged, nk + "fpn_convs.0", embed_dims, 3, 1, false, nk + "fpn_convs.0.conv");
}

void build_synthetic(Builder& b, const std::vector<int>& widths, int embed_dims) {
  const std::string bb = "img_backbone.", nk = "img_neck.";
  int x = b.conv_bn(0, bb + "stem", widths[0], 3, 2, true, bb + "stem.0", bb + "stem.1");
  std::vector<int> stage_out;
  for (int i = 0; i < 4; ++i) {
    const std::string s = bb + "stages." + std::to_string(i);
    x = b.conv_bn(x, s + ".0", widths[i + 1], 3, 2, true, s + ".0.0", s + ".0.1");
    if (i > 0) {
      const std::string blk = s + ".1";
      const int y = b.conv_bn(x, blk + ".conv1", widths[i + 1], 3, 1, true, blk + ".conv1.0",
                              blk + ".conv1.1");
      const int z = b.conv_bn(y, blk + ".conv2", widths[i + 1], 3, 1, false, blk + ".conv2.0",
                              blk + ".conv2.1");
      x = b.add(x, z, blk, true);
    }
    stage_out.push_back(x);
  }
  const int f8 = stage_out[1], f16 = stage_out[2], f32 = stage_out[3];
  const int lat0 = b.conv_bias(f16, nk + "lateral_convs.0", embed_dims, 1, 1, false,
                               nk + "lateral_convs.0");
  const int lat1 = b.conv_bias(f32, nk + "lateral_convs.1", embed_dims, 1, 1, false,
                               nk + "lateral_convs.1");
  const int down = b.conv_bias(f8, nk + "down_convs.0", embed_dims, 3, 2, false,
                               nk + "down_convs.0");
  const int merged = b.upsample_add(lat1, lat0, nk + "merge16", false);
  const int summed = b.add(merged, down, nk + "merge8", true);
  b.conv_bias(summed, nk + "fpn_convs.0", embed_dims, 3, 1, false, nk + "fpn_convs.0");
}

// TRI-ML/VEDet vovnetcp.py (VoVNetCP, eval mode) with out_features stage4 and stage5, and
// cp_fpn.py (CPFPN, in [stage4, stage5], num_outs 2); the head reads the neck's level 0.
void build_vovnet_cp(Builder& b, const VoVNetSpec& s, int embed_dims) {
  const std::string bb = "img_backbone.";
  int x = 0;
  for (int i = 0; i < 3; ++i) {
    const std::string m = bb + "stem.stem_" + std::to_string(i + 1);
    x = b.conv_bn(x, m, s.stem[i], 3, i == 1 ? 1 : 2, true, m + "/conv", m + "/norm");
  }
  std::vector<int> stage_out;
  for (int st = 0; st < 4; ++st) {
    const int n = st + 2;
    const std::string stage = bb + "stage" + std::to_string(n);
    if (n != 2) x = b.max_pool(x, stage + ".Pooling", 3, 2);
    for (int blk = 1; blk <= s.block_per_stage[st]; ++blk) {
      const std::string mod = "OSA" + std::to_string(n) + "_" + std::to_string(blk);
      const std::string path = stage + "." + mod;
      std::vector<int> parts = {x};
      int y = x;
      for (int l = 0; l < s.layer_per_block; ++l) {
        // The released module tree: OSA{n}_{b}.layers.{l}.OSA{n}_{b}_{l}/conv, .../norm.
        const std::string layer =
            path + ".layers." + std::to_string(l) + "." + mod + "_" + std::to_string(l);
        y = b.conv_bn(y, layer, s.stage_conv_ch[st], 3, 1, true, layer + "/conv", layer + "/norm");
        parts.push_back(y);
      }
      const int cat = b.concat(parts, path + ".cat");
      const std::string agg = path + ".concat." + mod + "_concat";
      const int z = b.conv_bn(cat, agg, s.stage_out_ch[st], 1, 1, true, agg + "/conv",
                              agg + "/norm");
      const int gated = b.gate(z, path + ".ese", path + ".ese.fc");
      x = blk > 1 ? b.add(gated, x, path, false) : gated;
    }
    stage_out.push_back(x);
  }
  build_cpfpn(b, stage_out[2], stage_out[3], embed_dims);
}

// ResNet as mmdet's ResNet builds it (BasicBlock for 18 / 34, Bottleneck for 50 / 101 / 152;
// the stem conv 7x7/2 + BN + ReLU and max pool 3x3/2 with padding 1; the first block of a
// stage downsamples its identity by a 1x1 conv + BN), layer3 and layer4 into the CPFPN.
void build_resnet(Builder& b, int depth, bool caffe, int embed_dims) {
  const int* blocks = nullptr;
  static const int k18[4] = {2, 2, 2, 2}, k34[4] = {3, 4, 6, 3}, k101[4] = {3, 4, 23, 3},
                   k152[4] = {3, 8, 36, 3};
  blocks = depth == 18 ? k18 : depth == 101 ? k101 : depth == 152 ? k152 : k34;  // 34 and 50
  const bool bottleneck = depth >= 50;
  const int expansion = bottleneck ? 4 : 1;
  const std::string bb = "img_backbone.";
  int x = b.conv_bn(0, bb + "conv1", 64, 7, 2, true, bb + "conv1", bb + "bn1");
  x = b.max_pool(x, bb + "maxpool", 3, 2, 1, false);
  int inplanes = 64;
  std::vector<int> stage_out;
  for (int st = 0; st < 4; ++st) {
    const int planes = 64 << st;
    for (int j = 0; j < blocks[st]; ++j) {
      const std::string n = bb + "layer" + std::to_string(st + 1) + "." + std::to_string(j);
      const int s = j == 0 && st > 0 ? 2 : 1;
      int y;
      if (bottleneck) {
        y = b.conv_bn(x, n + ".conv1", planes, 1, caffe ? s : 1, true, n + ".conv1", n + ".bn1");
        y = b.conv_bn(y, n + ".conv2", planes, 3, caffe ? 1 : s, true, n + ".conv2", n + ".bn2");
        y = b.conv_bn(y, n + ".conv3", planes * 4, 1, 1, false, n + ".conv3", n + ".bn3");
      } else {
        y = b.conv_bn(x, n + ".conv1", planes, 3, s, true, n + ".conv1", n + ".bn1");
        y = b.conv_bn(y, n + ".conv2", planes, 3, 1, false, n + ".conv2", n + ".bn2");
      }
      int identity = x;
      if (j == 0 && (s != 1 || inplanes != planes * expansion))
        identity = b.conv_bn(x, n + ".downsample", planes * expansion, 1, s, false,
                             n + ".downsample.0", n + ".downsample.1");
      x = b.add(y, identity, n, true);
      inplanes = planes * expansion;
    }
    stage_out.push_back(x);
  }
  build_cpfpn(b, stage_out[2], stage_out[3], embed_dims);
}

}  // namespace

const char* image_op_kind_name(ImageOpKind k) {
  switch (k) {
    case ImageOpKind::kConv: return "conv";
    case ImageOpKind::kMaxPool: return "max_pool";
    case ImageOpKind::kAdd: return "add";
    case ImageOpKind::kConcat: return "concat";
    case ImageOpKind::kGate: return "ese_gate";
    case ImageOpKind::kUpsampleAdd: return "upsample_add";
  }
  return "?";
}

std::string backbone_config_error(const BackboneConfig& b) {
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(b.mean[i])) return "backbone mean must be finite";
    if (!(b.std[i] > 0) || !std::isfinite(b.std[i])) return "backbone std must be positive";
  }
  switch (b.kind) {
    case BackboneKind::kVoVNetCP: {
      const VoVNetSpec* s = find_spec(b.spec);
      if (!s) return "backbone spec '" + b.spec + "' is not a VoVNetCP spec (V-19-eSE, "
                     "V-19-slim-eSE, V-39-eSE, V-57-eSE, V-99-eSE)";
      if (s->depthwise)
        return "backbone spec " + b.spec + " uses depthwise convolutions, which vedet-rt "
               "does not run";
      return {};
    }
    case BackboneKind::kSynthetic:
      if (b.widths.size() != 5) return "backbone widths must list 5 channel counts";
      for (int w : b.widths)
        if (w <= 0 || w > kMaxWidth) return "backbone widths must be in 1.." + std::to_string(kMaxWidth);
      return {};
    case BackboneKind::kResNet:
      if (b.depth != 18 && b.depth != 34 && b.depth != 50 && b.depth != 101 && b.depth != 152)
        return "backbone depth " + std::to_string(b.depth) + " is not a ResNet depth (18, 34, 50, 101, 152)";
      return {};
    case BackboneKind::kNone: return "backbone kind missing";
  }
  return "backbone kind unknown";
}

std::string build_image_graph(const BackboneConfig& b, int embed_dims, int input_h, int input_w,
                              ImageGraph* out) {
  if (std::string e = backbone_config_error(b); !e.empty()) return e;
  if (embed_dims <= 0 || embed_dims > kMaxWidth) return "embed_dims out of range for a neck";
  if (input_h < 32 || input_w < 32 || input_h > kMaxInputSide || input_w > kMaxInputSide)
    return "input size " + std::to_string(input_h) + "x" + std::to_string(input_w) +
           " out of range (32.." + std::to_string(kMaxInputSide) + ")";
  *out = ImageGraph{};
  Builder builder(out);
  builder.tensor("input", 3, input_h, input_w);
  if (b.kind == BackboneKind::kSynthetic)
    build_synthetic(builder, b.widths, embed_dims);
  else if (b.kind == BackboneKind::kResNet)
    build_resnet(builder, b.depth, b.caffe_style, embed_dims);
  else
    build_vovnet_cp(builder, *find_spec(b.spec), embed_dims);
  out->output = static_cast<int>(out->tensors.size()) - 1;
  for (const ImageTensor& t : out->tensors)
    if (t.h < 1 || t.w < 1) return "input size too small: " + t.name + " would be empty";
  // Names identify tensors in model files and dumps: one tensor per name.
  std::vector<std::string> names;
  for (const ImageTensor& t : out->tensors) names.push_back(t.name);
  std::sort(names.begin(), names.end());
  if (std::adjacent_find(names.begin(), names.end()) != names.end())
    return "internal: two tensors of the graph share a name";
  return {};
}

ImageStorage image_storage(const ImageGraph& g, uint64_t element_bytes) {
  const int nt = static_cast<int>(g.tensors.size());
  ImageStorage s;
  s.root.resize(nt);
  s.channel_offset.assign(nt, 0);
  std::vector<int> producer(nt, 0);
  for (int t = 0; t < nt; ++t) s.root[t] = t;
  for (size_t i = 0; i < g.ops.size(); ++i) {
    const ImageOp& op = g.ops[i];
    producer[op.output] = static_cast<int>(i) + 1;
    if (op.kind != ImageOpKind::kConcat) continue;
    int c0 = 0;
    for (int t : op.inputs) {
      if (s.root[t] == t) {
        s.root[t] = op.output;
        s.channel_offset[t] = c0;
      }
      c0 += g.tensors[t].c;
    }
  }
  const std::vector<int> last = g.last_use();
  std::vector<int> first_step(nt, INT32_MAX), last_step(nt, -1);
  for (int t = 0; t < nt; ++t) {
    const int r = s.root[t];
    const int end = t == g.output ? static_cast<int>(g.ops.size()) + 1 : last[t] + 1;
    first_step[r] = std::min(first_step[r], producer[t]);
    last_step[r] = std::max(last_step[r], std::max(end, producer[t]));
  }
  s.buffer_of.assign(nt, -1);
  for (int t = 0; t < nt; ++t) {
    if (s.root[t] != t) continue;
    s.buffer_of[t] = static_cast<int>(s.buffers.size());
    s.buffers.push_back(BufferRequest{static_cast<uint64_t>(g.tensors[t].numel()) * element_bytes, 64,
                                      first_step[t], last_step[t]});
  }
  return s;
}

std::vector<int> ImageGraph::last_use() const {
  std::vector<int> last(tensors.size(), -1);
  for (size_t i = 0; i < ops.size(); ++i)
    for (int t : ops[i].inputs) last[t] = static_cast<int>(i);
  return last;
}

int64_t ImageGraph::multiply_adds() const {
  int64_t n = 0;
  for (const ImageOp& op : ops) {
    const ImageTensor& x = tensors[op.inputs[0]];
    const ImageTensor& y = tensors[op.output];
    if (op.kind == ImageOpKind::kConv)
      n += y.numel() * x.c * op.kernel * op.kernel;
    else if (op.kind == ImageOpKind::kGate)
      n += static_cast<int64_t>(x.c) * x.c;
  }
  return n;
}

int64_t ImageGraph::parameters() const {
  int64_t n = 0;
  for (const ImageOp& op : ops) {
    const int64_t cin = tensors[op.inputs[0]].c, cout = tensors[op.output].c;
    if (op.kind == ImageOpKind::kConv) {
      n += cout * cin * op.kernel * op.kernel;
      if (!op.bias.empty()) n += cout;
      if (!op.norm.empty()) n += 4 * cout;
    } else if (op.kind == ImageOpKind::kGate) {
      n += cin * cin + cin;
    }
  }
  return n;
}

}  // namespace vedet
