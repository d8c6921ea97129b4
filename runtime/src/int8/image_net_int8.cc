#include "image_net_int8.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "image_ops.h"
#include "vedet/aligned.h"
#include "vedet/error.h"
#include "vedet/plan.h"
#include "vedet/thread_pool.h"

namespace vedet {
namespace int8 {

namespace {

constexpr int kTilePixels = 64;  // output pixels per im2col GEMM (fixed: results never depend on it)

bool nonneg_zero_point(int32_t z) { return z == -128; }

int64_t packed_size(int n, int k) { return static_cast<int64_t>(kernels::packed_weight_bytes(n, k)); }

}  // namespace

std::string image_net_quant_error(const ImageGraph& g, const ImageNetQuant& q) {
  if (q.tensors.size() != g.tensors.size() || q.ops.size() != g.ops.size())
    return "quantisation parameters for " + std::to_string(q.tensors.size()) + " tensors and " +
           std::to_string(q.ops.size()) + " operators; the graph has " +
           std::to_string(g.tensors.size()) + " and " + std::to_string(g.ops.size());
  for (size_t t = 0; t < q.tensors.size(); ++t) {
    const ImageTensorQuant& x = q.tensors[t];
    if (!(x.scale > 0) || !std::isfinite(x.scale) || (x.zero_point != 0 && x.zero_point != -128))
      return g.tensors[t].name + ": scale must be positive and the zero point 0 or -128";
  }
  if (q.tensors[0].zero_point != 0) return "the input's zero point must be 0 (padding is 0)";
  std::vector<int> in_concat(g.tensors.size(), -1);
  for (size_t i = 0; i < g.ops.size(); ++i) {
    const ImageOp& op = g.ops[i];
    const ImageOpQuant& p = q.ops[i];
    const ImageTensor& x = g.tensors[op.inputs[0]];
    const ImageTensor& y = g.tensors[op.output];
    const ImageTensorQuant& qx = q.tensors[op.inputs[0]];
    const ImageTensorQuant& qy = q.tensors[op.output];
    const std::string where = y.name + ": ";
    switch (op.kind) {
      case ImageOpKind::kConv:
        if (p.packed.size() != static_cast<size_t>(packed_size(y.c, op.kernel * op.kernel * x.c)) ||
            p.bias.size() != static_cast<size_t>(y.c) || p.multiplier.size() != static_cast<size_t>(y.c))
          return where + "convolution parameters of the wrong size";
        break;
      case ImageOpKind::kMaxPool:
        if (qx.scale != qy.scale || qx.zero_point != qy.zero_point)
          return where + "a max pool keeps its input's scale and zero point";
        break;
      case ImageOpKind::kConcat:
        for (int t : op.inputs) {
          if (q.tensors[t].scale != qy.scale || q.tensors[t].zero_point != qy.zero_point)
            return where + "the parts of a concatenation share its scale and zero point";
          if (in_concat[t] >= 0) return where + g.tensors[t].name + " is part of two concatenations";
          in_concat[t] = static_cast<int>(i);
        }
        break;
      case ImageOpKind::kGate:
        if (p.packed.size() != static_cast<size_t>(packed_size(x.c, x.c)) ||
            p.bias.size() != static_cast<size_t>(x.c) || p.multiplier.size() != static_cast<size_t>(x.c))
          return where + "gate parameters of the wrong size";
        if (p.mean_zero_point != 0 && p.mean_zero_point != -128) return where + "mean zero point must be 0 or -128";
        if (static_cast<int64_t>(x.h) * x.w * 256 >= (int64_t{1} << 31))
          return where + "map too large for the gate's int32 channel sums";
        break;
      case ImageOpKind::kAdd:
      case ImageOpKind::kUpsampleAdd:
        if (!quant::DualMultiplier::is_valid(p.dual.ma, p.dual.mb, p.dual.n))
          return where + "invalid dual multiplier";
        break;
    }
  }
  return {};
}

struct Int8ImageNet::Impl {
  ImageGraph g;
  ImageNetQuant q;
  int input_h = 0, input_w = 0;
  const kernels::Int8Kernels& k;
  ThreadPool pool;
  std::vector<uint64_t> offset;  // per tensor, bytes into the arena (a concat part: its slice)
  std::vector<int> ld;
  AlignedVector<int8_t> arena;
  std::vector<AlignedVector<int8_t>> scratch;  // per worker: im2col tiles
  std::vector<int32_t> sums, acc, gate;
  std::vector<int8_t> mean;
  Observer* observer = nullptr;

  Impl(ImageGraph graph, ImageNetQuant quant, int h, int w, const kernels::Int8Kernels& kern, int threads)
      : g(std::move(graph)), q(std::move(quant)), input_h(h), input_w(w), k(kern), pool(threads) {}

  int8_t* at(int t) { return arena.data() + offset[t]; }
  void plan();
  void input(const uint8_t* bgr, int64_t stride);
  void conv(size_t i);
  void op(size_t i);
};

// As the float path: image_storage (the parts of a concatenation written in place; no tensor
// is part of two, image_net_quant_error checks), buffers placed by the arena planner.
void Int8ImageNet::Impl::plan() {
  const int nt = static_cast<int>(g.tensors.size());
  const ImageStorage st = image_storage(g, 1);
  const ArenaPlan p = plan_arena(st.buffers);
  arena.assign(p.arena_size, 0);
  offset.resize(nt);
  ld.resize(nt);
  for (int t = 0; t < nt; ++t) {
    offset[t] = p.offsets[st.buffer_of[st.root[t]]] + static_cast<uint64_t>(st.channel_offset[t]);
    ld[t] = g.tensors[st.root[t]].c;
  }
  size_t tile = 0;
  int max_c = 0;
  for (const ImageOp& op : g.ops) {
    max_c = std::max(max_c, g.tensors[op.output].c);
    if (op.kind != ImageOpKind::kConv) continue;
    Conv2dShape s;
    s.cin = g.tensors[op.inputs[0]].c, s.kernel = op.kernel, s.stride = op.stride, s.pad = op.pad;
    tile = std::max(tile, conv2d_scratch_bytes(s, kTilePixels));
  }
  scratch.resize(pool.size());
  for (auto& s : scratch) s.assign(std::max<size_t>(tile, 1), 0);
  sums.assign(max_c, 0);
  acc.assign(max_c, 0);
  gate.assign(max_c, 0);
  mean.assign(max_c, 0);
}

void Int8ImageNet::Impl::input(const uint8_t* bgr, int64_t stride) {
  const ImageTensor& t = g.tensors[0];
  int8_t* out = at(0);
  const int l = ld[0];
  for (int r = 0; r < t.h; ++r)
    for (int x = 0; x < t.w; ++x) {
      int8_t* o = out + (static_cast<size_t>(r) * t.w + x) * l;
      if (r >= input_h || x >= input_w) {
        o[0] = o[1] = o[2] = 0;
        continue;
      }
      const uint8_t* p = bgr + r * stride + 3 * x;
      for (int c = 0; c < 3; ++c) o[c] = q.input_table[c][p[q.rgb ? 2 - c : c]];
    }
}

void Int8ImageNet::Impl::conv(size_t i) {
  const ImageOp& op = g.ops[i];
  const ImageOpQuant& p = q.ops[i];
  const ImageTensor& x = g.tensors[op.inputs[0]];
  const ImageTensor& y = g.tensors[op.output];
  Conv2dShape s;
  s.in_h = x.h, s.in_w = x.w, s.cin = x.c, s.cout = y.c;
  s.kernel = op.kernel, s.stride = op.stride, s.pad = op.pad;
  const int32_t zy = q.tensors[op.output].zero_point;
  kernels::RequantParams rp;
  rp.bias = p.bias.data();
  rp.multiplier = p.multiplier.data();
  rp.out_zero_point = zy;
  rp.out_min = op.relu ? zy : -128;
  const int8_t zx = static_cast<int8_t>(q.tensors[op.inputs[0]].zero_point);
  const int pixels = y.h * y.w;
  const int tasks = (pixels + kTilePixels - 1) / kTilePixels;
  const int8_t* in = at(op.inputs[0]);
  int8_t* out = at(op.output);
  const int ldx = ld[op.inputs[0]], ldy = ld[op.output];
  pool.parallel_for(tasks, [&](int task, int worker) {
    const int p0 = task * kTilePixels, p1 = std::min(pixels, p0 + kTilePixels);
    conv2d_s8_requant(k, s, in, ldx, zx, p.packed.data(), rp, out, ldy, p0, p1,
                      scratch[worker].data(), kTilePixels);
  });
}

void Int8ImageNet::Impl::op(size_t i) {
  const ImageOp& op = g.ops[i];
  const ImageOpQuant& p = q.ops[i];
  const ImageTensor& y = g.tensors[op.output];
  const ImageTensorQuant& qy = q.tensors[op.output];
  int8_t* out = at(op.output);
  const int ldy = ld[op.output];
  const int64_t pixels = static_cast<int64_t>(y.h) * y.w;
  switch (op.kind) {
    case ImageOpKind::kConv: conv(i); break;
    case ImageOpKind::kMaxPool: {
      const ImageTensor& x = g.tensors[op.inputs[0]];
      const int8_t* in = at(op.inputs[0]);
      const int ldx = ld[op.inputs[0]];
      pool.parallel_for(y.h, [&](int r, int) {
        max_pool_s8(in, x.h, x.w, x.c, ldx, op.kernel, op.stride, op.pad, y.w, out, ldy, r * y.w,
                    (r + 1) * y.w);
      });
      break;
    }
    case ImageOpKind::kConcat: break;  // the parts were written in place (plan)
    case ImageOpKind::kAdd:
    case ImageOpKind::kUpsampleAdd: {
      const int a_t = op.inputs[0], b_t = op.inputs[1];
      const ImageTensor& a = g.tensors[a_t];
      const int8_t* pa = at(a_t);
      const int8_t* pb = at(b_t);
      const int lda = ld[a_t], ldb = ld[b_t];
      const int32_t za = q.tensors[a_t].zero_point, zb = q.tensors[b_t].zero_point;
      const int32_t lo = op.relu ? qy.zero_point : -128;
      const bool up = op.kind == ImageOpKind::kUpsampleAdd;
      const float sy = static_cast<float>(a.h) / y.h, sx = static_cast<float>(a.w) / y.w;
      pool.parallel_for(y.h, [&](int r, int) {
        const int ry = up ? std::min(static_cast<int>(std::floor(r * sy)), a.h - 1) : r;
        for (int xx = 0; xx < y.w; ++xx) {
          const int rx = up ? std::min(static_cast<int>(std::floor(xx * sx)), a.w - 1) : xx;
          const int8_t* va = pa + (static_cast<size_t>(ry) * a.w + rx) * lda;
          const int8_t* vb = pb + (static_cast<size_t>(r) * y.w + xx) * ldb;
          int8_t* o = out + (static_cast<size_t>(r) * y.w + xx) * ldy;
          for (int c = 0; c < y.c; ++c)
            o[c] = static_cast<int8_t>(quant::requantize_dual_clamped(va[c] - za, vb[c] - zb, p.dual,
                                                                     qy.zero_point, lo, 127));
        }
      });
      break;
    }
    case ImageOpKind::kGate: {
      const int xt = op.inputs[0];
      const int8_t* in = at(xt);
      const int ldx = ld[xt], c = y.c;
      const int32_t zx = q.tensors[xt].zero_point;
      std::fill(sums.begin(), sums.begin() + c, 0);
      for (int64_t px = 0; px < pixels; ++px) {
        const int8_t* v = in + px * ldx;
        for (int ch = 0; ch < c; ++ch) sums[ch] += v[ch] - zx;
      }
      for (int ch = 0; ch < c; ++ch)
        mean[ch] = static_cast<int8_t>(quant::requantize_clamped(sums[ch], p.mean_multiplier,
                                                                 p.mean_zero_point, -128, 127));
      k.gemm_s8s8_s32(mean.data(), 1, c, c, p.packed.data(), c, acc.data(), c);
      for (int ch = 0; ch < c; ++ch)
        gate[ch] = quant::requantize_clamped(acc[ch] + p.bias[ch], p.multiplier[ch], 0, 0, 1 << kGateBits);
      const int32_t lo = nonneg_zero_point(zx) ? qy.zero_point : -128;
      pool.parallel_for(y.h, [&](int r, int) {
        for (int xx = 0; xx < y.w; ++xx) {
          const size_t px = static_cast<size_t>(r) * y.w + xx;
          const int8_t* v = in + px * ldx;
          int8_t* o = out + px * ldy;
          for (int ch = 0; ch < c; ++ch)
            o[ch] = static_cast<int8_t>(quant::requantize_clamped((v[ch] - zx) * gate[ch], p.out_multiplier,
                                                                 qy.zero_point, lo, 127));
        }
      });
      break;
    }
  }
}

Int8ImageNet::Int8ImageNet(ImageGraph graph, ImageNetQuant q, int input_h, int input_w,
                           const kernels::Int8Kernels& kernels, int threads)
    : impl_(new Impl(std::move(graph), std::move(q), input_h, input_w, kernels, threads)) {
  Impl& m = *impl_;
  if (const std::string e = image_net_quant_error(m.g, m.q); !e.empty())
    throw Error("int8 image network: " + e);
  if (input_h < 1 || input_w < 1 || input_h > m.g.tensors[0].h || input_w > m.g.tensors[0].w)
    throw Error("int8 image network: input larger than the graph's");
  m.plan();
}

Int8ImageNet::~Int8ImageNet() = default;

uint64_t Int8ImageNet::arena_bytes() const { return impl_->arena.size(); }
const ImageGraph& Int8ImageNet::graph() const { return impl_->g; }
void Int8ImageNet::set_observer(Observer* o) { impl_->observer = o; }

const int8_t* Int8ImageNet::tensor(int t, int* ld) const {
  *ld = impl_->ld[t];
  return impl_->arena.data() + impl_->offset[t];
}

void Int8ImageNet::run_camera(const uint8_t* bgr, int64_t row_stride) {
  Impl& m = *impl_;
  m.input(bgr, row_stride);
  auto observe = [&](int t) {
    if (!m.observer) return;
    const ImageTensor& x = m.g.tensors[t];
    m.observer->observe(t, m.at(t), static_cast<int64_t>(x.h) * x.w, x.c, m.ld[t]);
  };
  observe(0);
  for (size_t i = 0; i < m.g.ops.size(); ++i) {
    m.op(i);
    observe(m.g.ops[i].output);
  }
}

void Int8ImageNet::output_float(float* chw) const {
  const Impl& m = *impl_;
  const int t = m.g.output;
  const ImageTensor& o = m.g.tensors[t];
  const ImageTensorQuant& qo = m.q.tensors[t];
  const int8_t* src = m.arena.data() + m.offset[t];
  const size_t pixels = static_cast<size_t>(o.h) * o.w;
  for (size_t p = 0; p < pixels; ++p)
    for (int c = 0; c < o.c; ++c)
      chw[c * pixels + p] = static_cast<float>(qo.scale * (src[p * m.ld[t] + c] - qo.zero_point));
}

}  // namespace int8
}  // namespace vedet
