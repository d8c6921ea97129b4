#include "image_net_int8.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "image_ops.h"
#include "vedet/aligned.h"
#include "vedet/plan.h"
#include "vedet/thread_pool.h"

namespace vedet {
namespace int8 {

namespace {

constexpr int kTilePixels = 64;  // output pixels per im2col GEMM (fixed: results never depend on it)

uint64_t align64(uint64_t n) { return (n + 63) / 64 * 64; }

bool nonneg_zero_point(int32_t z) { return z == -128; }

int64_t packed_size(int n, int k) { return static_cast<int64_t>(kernels::packed_weight_bytes(n, k)); }

}  // namespace

std::string image_net_quant_error(const ImageGraph& g, const ImageNetQuant& q) {
  if (q.tensors.size() != g.tensors.size() || q.ops.size() != g.ops.size())
    return "quantisation parameters for " + std::to_string(q.tensors.size()) + " tensors and " +
           std::to_string(q.ops.size()) + " operators; the graph has " +
           std::to_string(g.tensors.size()) + " and " + std::to_string(g.ops.size());
  for (size_t i = 0; i < g.ops.size(); ++i) {
    const ImageOp& op = g.ops[i];
    const ImageOpQuant& p = q.ops[i];
    const ImageTensor& x = g.tensors[op.inputs[0]];
    const ImageTensor& y = g.tensors[op.output];
    const size_t n = static_cast<size_t>(y.c);
    if (op.kind == ImageOpKind::kConv &&
        (p.packed.size() != static_cast<size_t>(packed_size(y.c, op.kernel * op.kernel * x.c)) ||
         p.bias.size() != n || p.multiplier.size() != n))
      return y.name + ": convolution parameters of the wrong size";
    if (op.kind == ImageOpKind::kGate &&
        (p.packed.size() != static_cast<size_t>(packed_size(x.c, x.c)) || p.bias.size() != n ||
         p.multiplier.size() != n))
      return y.name + ": gate parameters of the wrong size";
  }
  return image_net_params_error(g, image_net_params(q));
}

ImageNetParams image_net_params(const ImageNetQuant& q) {
  ImageNetParams p;
  p.tensors = q.tensors;
  p.rgb = q.rgb;
  p.input_table = q.input_table[0].data();
  p.ops.resize(q.ops.size());
  for (size_t i = 0; i < q.ops.size(); ++i) {
    const ImageOpQuant& o = q.ops[i];
    ImageOpParams& v = p.ops[i];
    v.packed = o.packed.empty() ? nullptr : o.packed.data();
    v.bias = o.bias.empty() ? nullptr : o.bias.data();
    v.multiplier = o.multiplier.empty() ? nullptr : o.multiplier.data();
    v.mean_multiplier = o.mean_multiplier;
    v.out_multiplier = o.out_multiplier;
    v.mean_zero_point = o.mean_zero_point;
    v.dual = o.dual;
  }
  return p;
}

std::string image_net_params_error(const ImageGraph& g, const ImageNetParams& q) {
  if (q.tensors.size() != g.tensors.size() || q.ops.size() != g.ops.size())
    return "quantisation parameters for " + std::to_string(q.tensors.size()) + " tensors and " +
           std::to_string(q.ops.size()) + " operators; the graph has " +
           std::to_string(g.tensors.size()) + " and " + std::to_string(g.ops.size());
  if (!q.input_table) return "no input table";
  for (size_t t = 0; t < q.tensors.size(); ++t) {
    const ImageTensorQuant& x = q.tensors[t];
    if (!(x.scale > 0) || !std::isfinite(x.scale) || (x.zero_point != 0 && x.zero_point != -128))
      return g.tensors[t].name + ": scale must be positive and the zero point 0 or -128";
  }
  if (q.tensors[0].zero_point != 0) return "the input's zero point must be 0 (padding is 0)";
  std::vector<int> in_concat(g.tensors.size(), -1);
  for (size_t i = 0; i < g.ops.size(); ++i) {
    const ImageOp& op = g.ops[i];
    const ImageOpParams& p = q.ops[i];
    const ImageTensor& x = g.tensors[op.inputs[0]];
    const ImageTensor& y = g.tensors[op.output];
    const ImageTensorQuant& qx = q.tensors[op.inputs[0]];
    const ImageTensorQuant& qy = q.tensors[op.output];
    const std::string where = y.name + ": ";
    switch (op.kind) {
      case ImageOpKind::kConv:
        if (!p.packed || !p.bias || !p.multiplier) return where + "convolution parameters missing";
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
        if (!p.packed || !p.bias || !p.multiplier) return where + "gate parameters missing";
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

std::vector<std::string> image_op_constants(const ImageGraph& g, size_t i) {
  const ImageOp& op = g.ops[i];
  const std::string n = "img." + g.tensors[op.output].name;
  switch (op.kind) {
    case ImageOpKind::kConv: return {n + ".w", n + ".b", n + ".m"};
    case ImageOpKind::kGate: return {n + ".w", n + ".b", n + ".m", n + ".p"};
    case ImageOpKind::kAdd:
    case ImageOpKind::kUpsampleAdd: return {n + ".p"};
    case ImageOpKind::kMaxPool:
    case ImageOpKind::kConcat: break;
  }
  return {};
}

// ---- the runner ----------------------------------------------------------------------------

namespace {

// As the float path: image_storage (the parts of a concatenation written in place; no tensor
// is part of two, image_net_params_error checks), buffers placed by the arena planner; the
// gate's channel sums after them.
struct RunnerPlan {
  ArenaPlan arena;
  ImageStorage storage;
  int max_c = 0;
  uint64_t gate_offset = 0, total = 0;
  uint64_t tile = 0;
  std::string error;
};

RunnerPlan runner_plan(const ImageGraph& g) {
  RunnerPlan r;
  r.storage = image_storage(g, 1);
  r.error = try_plan_arena(r.storage.buffers, &r.arena);
  if (!r.error.empty()) return r;
  for (const ImageOp& op : g.ops) {
    r.max_c = std::max(r.max_c, g.tensors[op.output].c);
    if (op.kind != ImageOpKind::kConv) continue;
    Conv2dShape s;
    s.cin = g.tensors[op.inputs[0]].c, s.kernel = op.kernel, s.stride = op.stride, s.pad = op.pad;
    r.tile = std::max<uint64_t>(r.tile, conv2d_scratch_bytes(s, kTilePixels));
  }
  r.gate_offset = align64(r.arena.arena_size);
  // sums, acc, gate (int32) and the mean (int8), each 64-byte aligned.
  r.total = r.gate_offset + 3 * align64(4ull * r.max_c) + align64(static_cast<uint64_t>(r.max_c));
  r.tile = std::max<uint64_t>(align64(r.tile), 64);
  return r;
}

}  // namespace

ImageNetRunner::Memory ImageNetRunner::memory(const ImageGraph& g) {
  const RunnerPlan r = runner_plan(g);
  if (!r.error.empty()) return {0, 0, r.error};
  return {r.total, r.tile, {}};
}

void ImageNetRunner::bind(const ImageGraph* g, const ImageNetParams* p, int input_h, int input_w,
                          const kernels::Int8Kernels* k, ThreadPool* pool, uint8_t* arena,
                          uint8_t* scratch, uint64_t scratch_stride) {
  g_ = g, p_ = p, input_h_ = input_h, input_w_ = input_w, k_ = k, pool_ = pool;
  arena_ = arena, scratch_ = scratch, scratch_stride_ = scratch_stride;
  const RunnerPlan r = runner_plan(*g);
  const int nt = static_cast<int>(g->tensors.size());
  offset_.assign(nt, 0);
  ld_.assign(nt, 0);
  for (int t = 0; t < nt; ++t) {
    const int root = r.storage.root[t];
    offset_[t] = r.arena.offsets[r.storage.buffer_of[root]] + static_cast<uint64_t>(r.storage.channel_offset[t]);
    ld_[t] = g->tensors[root].c;
  }
  const uint64_t i32 = align64(4ull * r.max_c);
  sums_ = reinterpret_cast<int32_t*>(arena + r.gate_offset);
  acc_ = reinterpret_cast<int32_t*>(arena + r.gate_offset + i32);
  gate_ = reinterpret_cast<int32_t*>(arena + r.gate_offset + 2 * i32);
  mean_ = reinterpret_cast<int8_t*>(arena + r.gate_offset + 3 * i32);
}

const int8_t* ImageNetRunner::tensor(int t, int* ld) const {
  *ld = ld_[t];
  return at(t);
}

void ImageNetRunner::input(const uint8_t* bgr, int64_t stride) const {
  const ImageTensor& t = g_->tensors[0];
  int8_t* out = at(0);
  const int l = ld_[0];
  const int8_t* table = p_->input_table;
  const bool rgb = p_->rgb;
  pool_->parallel_for(t.h, [&](int r, int) {
    for (int x = 0; x < t.w; ++x) {
      int8_t* o = out + (static_cast<size_t>(r) * t.w + x) * l;
      if (r >= input_h_ || x >= input_w_) {
        o[0] = o[1] = o[2] = 0;
        continue;
      }
      const uint8_t* px = bgr + r * stride + 3 * x;
      for (int c = 0; c < 3; ++c) o[c] = table[c * 256 + px[rgb ? 2 - c : c]];
    }
  });
}

void ImageNetRunner::op(size_t i) const {
  const ImageGraph& g = *g_;
  const ImageOp& op = g.ops[i];
  const ImageOpParams& p = p_->ops[i];
  const ImageTensor& y = g.tensors[op.output];
  const ImageTensorQuant& qy = p_->tensors[op.output];
  int8_t* out = at(op.output);
  const int ldy = ld_[op.output];
  const int64_t pixels = static_cast<int64_t>(y.h) * y.w;
  switch (op.kind) {
    case ImageOpKind::kConv: {
      const ImageTensor& x = g.tensors[op.inputs[0]];
      Conv2dShape s;
      s.in_h = x.h, s.in_w = x.w, s.cin = x.c, s.cout = y.c;
      s.kernel = op.kernel, s.stride = op.stride, s.pad = op.pad;
      kernels::RequantParams rp;
      rp.bias = p.bias;
      rp.multiplier = p.multiplier;
      rp.out_zero_point = qy.zero_point;
      rp.out_min = op.relu ? qy.zero_point : -128;
      const int8_t zx = static_cast<int8_t>(p_->tensors[op.inputs[0]].zero_point);
      const int n = y.h * y.w;
      const int tasks = (n + kTilePixels - 1) / kTilePixels;
      const int8_t* in = at(op.inputs[0]);
      const int ldx = ld_[op.inputs[0]];
      pool_->parallel_for(tasks, [&](int task, int worker) {
        const int p0 = task * kTilePixels, p1 = std::min(n, p0 + kTilePixels);
        conv2d_s8_requant(*k_, s, in, ldx, zx, p.packed, rp, out, ldy, p0, p1,
                          reinterpret_cast<int8_t*>(scratch_ + static_cast<uint64_t>(worker) * scratch_stride_),
                          kTilePixels);
      });
      break;
    }
    case ImageOpKind::kMaxPool: {
      const ImageTensor& x = g.tensors[op.inputs[0]];
      const int8_t* in = at(op.inputs[0]);
      const int ldx = ld_[op.inputs[0]];
      pool_->parallel_for(y.h, [&](int r, int) {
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
      const int lda = ld_[a_t], ldb = ld_[b_t];
      const int32_t za = p_->tensors[a_t].zero_point, zb = p_->tensors[b_t].zero_point;
      const int32_t lo = op.relu ? qy.zero_point : -128;
      const bool up = op.kind == ImageOpKind::kUpsampleAdd;
      const float sy = static_cast<float>(a.h) / y.h, sx = static_cast<float>(a.w) / y.w;
      pool_->parallel_for(y.h, [&](int r, int) {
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
      const int ldx = ld_[xt], c = y.c;
      const int32_t zx = p_->tensors[xt].zero_point;
      std::fill(sums_, sums_ + c, 0);
      for (int64_t px = 0; px < pixels; ++px) {
        const int8_t* v = in + px * ldx;
        for (int ch = 0; ch < c; ++ch) sums_[ch] += v[ch] - zx;
      }
      for (int ch = 0; ch < c; ++ch)
        mean_[ch] = static_cast<int8_t>(quant::requantize_clamped(sums_[ch], p.mean_multiplier,
                                                                  p.mean_zero_point, -128, 127));
      k_->gemm_s8s8_s32(mean_, 1, c, c, p.packed, c, acc_, c);
      for (int ch = 0; ch < c; ++ch)
        gate_[ch] = quant::requantize_clamped(acc_[ch] + p.bias[ch], p.multiplier[ch], 0, 0, 1 << kGateBits);
      const int32_t lo = nonneg_zero_point(zx) ? qy.zero_point : -128;
      const int32_t* gate = gate_;
      pool_->parallel_for(y.h, [&](int r, int) {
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

void ImageNetRunner::run_camera(const uint8_t* bgr, int64_t row_stride, Observer* observer) const {
  input(bgr, row_stride);
  auto observe = [&](int t) {
    if (!observer) return;
    const ImageTensor& x = g_->tensors[t];
    observer->observe(t, at(t), static_cast<int64_t>(x.h) * x.w, x.c, ld_[t]);
  };
  observe(0);
  for (size_t i = 0; i < g_->ops.size(); ++i) {
    op(i);
    observe(g_->ops[i].output);
  }
}

}  // namespace int8
}  // namespace vedet
