#include "vedet/float/image_net.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "float_kernels.h"
#include "vedet/aligned.h"
#include "vedet/error.h"
#include "vedet/plan.h"
#include "vedet/thread_pool.h"

namespace vedet {
namespace fp {

namespace {

// Where a tensor lives: channels-last rows of `ld` floats starting at `offset` floats into the
// arena (a concatenation's parts are channel slices of the concatenation's storage).
struct View {
  uint64_t offset = 0;
  int ld = 0;
};

// Output pixels per GEMM of a convolution: the im2col tile. Fixed (not derived from the thread
// count), so the blocking, and with it every rounding, is the same at any thread count.
int pixel_tile(int k_dim) { return std::max(32, std::min(256, 131072 / std::max(1, k_dim))); }

int ceil_div(int a, int b) { return (a + b - 1) / b; }

}  // namespace

struct FloatImageNet::Impl {
  BackboneConfig backbone;
  ImageGraph g;
  int input_h = 0, input_w = 0;
  // Per op: weights in the executor's layout. kConv: [cout][ky][kx][cin]; kGate: [c][c].
  std::vector<AlignedVector<float>> w, b;
  std::vector<View> views;
  AlignedVector<float> arena;
  uint64_t arena_floats = 0;
  ThreadPool pool;
  const FloatKernels* k = nullptr;
  std::vector<AlignedVector<float>> scratch;  // per worker: the im2col tile
  std::vector<float> gate_mean, gate_scale;  // sized in plan(): nothing is allocated per frame
  std::vector<double> gate_sum;

  Impl(const BackboneConfig& bb, ImageGraph graph, int ih, int iw, int threads)
      : backbone(bb), g(std::move(graph)), input_h(ih), input_w(iw), pool(threads) {}

  float* at(int t) { return arena.data() + views[t].offset; }
  void plan();
  void pack(ImageNetWeights& weights);
  void run_op(const ImageOp& op);
  void conv(const ImageOp& op, size_t index);
  void normalise(const CameraImage& img);
};

void FloatImageNet::Impl::pack(ImageNetWeights& weights) {
  const size_t n = g.ops.size();
  if (weights.weight.size() != n || weights.bias.size() != n)
    throw Error("image network weights: " + std::to_string(weights.weight.size()) +
                " entries for " + std::to_string(n) + " operators");
  w.resize(n);
  b.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const ImageOp& op = g.ops[i];
    const int cin = g.tensors[op.inputs[0]].c, cout = g.tensors[op.output].c;
    const std::vector<float>& src = weights.weight[i];
    if (op.kind == ImageOpKind::kConv) {
      const int kk = op.kernel * op.kernel;
      if (src.size() != static_cast<size_t>(cout) * cin * kk || weights.bias[i].size() != static_cast<size_t>(cout))
        throw Error("image network weights: " + g.tensors[op.output].name + " has the wrong size");
      w[i].resize(src.size());
      // [cout][cin][ky][kx] -> [cout][ky][kx][cin], the order of an im2col row.
      for (int o = 0; o < cout; ++o)
        for (int c = 0; c < cin; ++c)
          for (int t = 0; t < kk; ++t)
            w[i][(static_cast<size_t>(o) * kk + t) * cin + c] =
                src[(static_cast<size_t>(o) * cin + c) * kk + t];
      b[i].assign(weights.bias[i].begin(), weights.bias[i].end());
    } else if (op.kind == ImageOpKind::kGate) {
      if (src.size() != static_cast<size_t>(cin) * cin || weights.bias[i].size() != static_cast<size_t>(cin))
        throw Error("image network weights: " + g.tensors[op.output].name + " has the wrong size");
      w[i].assign(src.begin(), src.end());
      b[i].assign(weights.bias[i].begin(), weights.bias[i].end());
    }
  }
}

// Storage: image_storage (the parts of a concatenation written in place), buffers placed by
// the arena planner.
void FloatImageNet::Impl::plan() {
  const int nt = static_cast<int>(g.tensors.size());
  const ImageStorage st = image_storage(g, sizeof(float));
  const ArenaPlan p = plan_arena(st.buffers);
  arena_floats = p.arena_size / sizeof(float);
  views.resize(nt);
  for (int t = 0; t < nt; ++t) {
    const int r = st.root[t];
    views[t].offset = p.offsets[st.buffer_of[r]] / sizeof(float) + st.channel_offset[t];
    views[t].ld = g.tensors[r].c;
  }
  arena.assign(arena_floats, 0.f);
  scratch.resize(pool.size());
  size_t tile = 0;
  for (const ImageOp& op : g.ops)
    if (op.kind == ImageOpKind::kConv && !(op.kernel == 1 && op.stride == 1)) {
      const int kd = op.kernel * op.kernel * g.tensors[op.inputs[0]].c;
      tile = std::max(tile, static_cast<size_t>(pixel_tile(kd)) * kd);
    }
  for (auto& s : scratch) s.assign(tile, 0.f);
  int max_c = 0;
  for (const ImageTensor& t : g.tensors) max_c = std::max(max_c, t.c);
  gate_mean.assign(max_c, 0.f);
  gate_scale.assign(max_c, 0.f);
  gate_sum.assign(max_c, 0.0);
}

void FloatImageNet::Impl::conv(const ImageOp& op, size_t index) {
  const ImageTensor& x = g.tensors[op.inputs[0]];
  const ImageTensor& y = g.tensors[op.output];
  const float* in = at(op.inputs[0]);
  float* out = at(op.output);
  const int ldx = views[op.inputs[0]].ld, ldy = views[op.output].ld;
  const int pixels = y.h * y.w, cin = x.c, kk = op.kernel, kd = kk * kk * cin;
  const Act act = op.relu ? Act::kRelu : Act::kNone;
  const float* wt = w[index].data();
  const float* bias = b[index].data();
  const int tile = pixel_tile(kd);
  if (kk == 1 && op.stride == 1) {  // the input rows are the GEMM rows
    pool.parallel_for(ceil_div(pixels, tile), [&](int task, int) {
      const int p0 = task * tile, n = std::min(tile, pixels - p0);
      k->linear(in + static_cast<size_t>(p0) * ldx, n, cin, ldx, wt, bias, y.c,
                out + static_cast<size_t>(p0) * ldy, ldy, act);
    });
    return;
  }
  pool.parallel_for(ceil_div(pixels, tile), [&](int task, int worker) {
    const int p0 = task * tile, n = std::min(tile, pixels - p0);
    float* patch = scratch[worker].data();
    for (int i = 0; i < n; ++i) {
      const int oy = (p0 + i) / y.w, ox = (p0 + i) % y.w;
      float* row = patch + static_cast<size_t>(i) * kd;
      for (int ky = 0; ky < kk; ++ky) {
        const int iy = oy * op.stride - op.pad + ky;
        for (int kx = 0; kx < kk; ++kx, row += cin) {
          const int ix = ox * op.stride - op.pad + kx;
          if (iy < 0 || iy >= x.h || ix < 0 || ix >= x.w)
            std::memset(row, 0, sizeof(float) * cin);
          else
            std::memcpy(row, in + (static_cast<size_t>(iy) * x.w + ix) * ldx, sizeof(float) * cin);
        }
      }
    }
    k->linear(patch, n, kd, kd, wt, bias, y.c, out + static_cast<size_t>(p0) * ldy, ldy, act);
  });
}

void FloatImageNet::Impl::run_op(const ImageOp& op) {
  const ImageTensor& y = g.tensors[op.output];
  float* out = at(op.output);
  const int ldy = views[op.output].ld;
  switch (op.kind) {
    case ImageOpKind::kConv: break;  // conv() has the op index
    case ImageOpKind::kMaxPool: {
      const ImageTensor& x = g.tensors[op.inputs[0]];
      const float* in = at(op.inputs[0]);
      const int ldx = views[op.inputs[0]].ld;
      pool.parallel_for(y.h, [&](int oy, int) {
        const int y0 = std::max(0, oy * op.stride - op.pad);
        const int y1 = std::min(x.h, oy * op.stride - op.pad + op.kernel);
        for (int ox = 0; ox < y.w; ++ox) {
          const int x0 = std::max(0, ox * op.stride - op.pad);
          const int x1 = std::min(x.w, ox * op.stride - op.pad + op.kernel);
          float* o = out + (static_cast<size_t>(oy) * y.w + ox) * ldy;
          for (int c = 0; c < y.c; ++c) o[c] = -INFINITY;
          for (int iy = y0; iy < y1; ++iy)
            for (int ix = x0; ix < x1; ++ix) {
              const float* p = in + (static_cast<size_t>(iy) * x.w + ix) * ldx;
              for (int c = 0; c < y.c; ++c) o[c] = std::max(o[c], p[c]);
            }
        }
      });
      break;
    }
    case ImageOpKind::kAdd: {
      const float* a = at(op.inputs[0]);
      const float* bb = at(op.inputs[1]);
      const int lda = views[op.inputs[0]].ld, ldb = views[op.inputs[1]].ld;
      pool.parallel_for(y.h, [&](int r, int) {
        for (int xx = 0; xx < y.w; ++xx) {
          const size_t p = static_cast<size_t>(r) * y.w + xx;
          const float* pa = a + p * lda;
          const float* pb = bb + p * ldb;
          float* o = out + p * ldy;
          for (int c = 0; c < y.c; ++c) {
            const float v = pa[c] + pb[c];
            o[c] = op.relu ? std::max(v, 0.f) : v;
          }
        }
      });
      break;
    }
    case ImageOpKind::kConcat: {
      int c0 = 0;
      for (int t : op.inputs) {
        const ImageTensor& x = g.tensors[t];
        const float* in = at(t);
        if (in != out + c0) {  // not written in place: copy the channels
          const int ldx = views[t].ld;
          const size_t pixels = static_cast<size_t>(x.h) * x.w;
          for (size_t p = 0; p < pixels; ++p)
            std::memcpy(out + p * ldy + c0, in + p * ldx, sizeof(float) * x.c);
        }
        c0 += x.c;
      }
      break;
    }
    case ImageOpKind::kGate: {
      // The mean in a fixed order (pixel by pixel, in double), then the fc and the hard sigmoid.
      const float* in = at(op.inputs[0]);
      const int ldx = views[op.inputs[0]].ld;
      const size_t pixels = static_cast<size_t>(y.h) * y.w;
      const int c = y.c;
      std::fill(gate_sum.begin(), gate_sum.begin() + c, 0.0);
      for (size_t p = 0; p < pixels; ++p)
        for (int ch = 0; ch < c; ++ch) gate_sum[ch] += in[p * ldx + ch];
      for (int ch = 0; ch < c; ++ch) gate_mean[ch] = static_cast<float>(gate_sum[ch] / pixels);
      const size_t index = static_cast<size_t>(&op - g.ops.data());
      k->linear(gate_mean.data(), 1, c, c, w[index].data(), b[index].data(), c,
                gate_scale.data(), c, Act::kNone);
      for (int ch = 0; ch < c; ++ch)
        gate_scale[ch] = std::min(std::max(gate_scale[ch] + 3.f, 0.f), 6.f) / 6.f;
      pool.parallel_for(y.h, [&](int r, int) {
        for (int xx = 0; xx < y.w; ++xx) {
          const size_t p = static_cast<size_t>(r) * y.w + xx;
          const float* pi = in + p * ldx;
          float* o = out + p * ldy;
          for (int ch = 0; ch < c; ++ch) o[ch] = pi[ch] * gate_scale[ch];
        }
      });
      break;
    }
    case ImageOpKind::kUpsampleAdd: {
      const ImageTensor& s = g.tensors[op.inputs[0]];
      const float* small = at(op.inputs[0]);
      const float* big = at(op.inputs[1]);
      const int lds = views[op.inputs[0]].ld, ldb = views[op.inputs[1]].ld;
      // torch's "nearest" with an output size: src = min(floor(dst * (in / out)), in - 1), the
      // scale in float.
      const float sy = static_cast<float>(s.h) / y.h, sx = static_cast<float>(s.w) / y.w;
      pool.parallel_for(y.h, [&](int r, int) {
        const int ry = std::min(static_cast<int>(std::floor(r * sy)), s.h - 1);
        for (int xx = 0; xx < y.w; ++xx) {
          const int rx = std::min(static_cast<int>(std::floor(xx * sx)), s.w - 1);
          const float* ps = small + (static_cast<size_t>(ry) * s.w + rx) * lds;
          const size_t p = static_cast<size_t>(r) * y.w + xx;
          const float* pb = big + p * ldb;
          float* o = out + p * ldy;
          for (int c = 0; c < y.c; ++c) {
            const float v = pb[c] + ps[c];
            o[c] = op.relu ? std::max(v, 0.f) : v;
          }
        }
      });
      break;
    }
  }
}

// The input tensor: (pixel - mean) / std per channel in the network's order, zero padding.
void FloatImageNet::Impl::normalise(const CameraImage& img) {
  const ImageTensor& t = g.tensors[0];
  float* out = at(0);
  const int ld = views[0].ld;
  float mean[3], inv[3];
  for (int c = 0; c < 3; ++c) {
    mean[c] = static_cast<float>(backbone.mean[c]);
    inv[c] = static_cast<float>(backbone.std[c]);
  }
  for (int r = 0; r < t.h; ++r)
    for (int x = 0; x < t.w; ++x) {
      float* o = out + (static_cast<size_t>(r) * t.w + x) * ld;
      if (r >= img.height || x >= img.width) {
        o[0] = o[1] = o[2] = 0.f;
        continue;
      }
      const uint8_t* p = img.bgr + r * img.row_stride + 3 * x;
      for (int c = 0; c < 3; ++c) {
        const int src = backbone.rgb ? 2 - c : c;
        o[c] = (static_cast<float>(p[src]) - mean[c]) / inv[c];
      }
    }
}

FloatImageNet::FloatImageNet(const BackboneConfig& backbone, ImageGraph graph,
                             ImageNetWeights weights, int input_h, int input_w,
                             const FloatOptions& options)
    : impl_(new Impl(backbone, std::move(graph), input_h, input_w, options.threads)) {
  Impl& m = *impl_;
  if (input_h < 1 || input_w < 1 || input_h > m.g.tensors[0].h || input_w > m.g.tensors[0].w)
    throw Error("image network: input " + std::to_string(input_h) + "x" + std::to_string(input_w) +
                " does not fit the graph's padded input");
  m.k = select_float_kernels(options.kernels.c_str());
  if (!m.k)
    throw Error("float kernels '" + options.kernels + "' are unknown or not supported by this CPU");
  m.pack(weights);
  m.plan();
}

FloatImageNet::~FloatImageNet() = default;

const ImageGraph& FloatImageNet::graph() const { return impl_->g; }
int FloatImageNet::threads() const { return impl_->pool.size(); }
uint64_t FloatImageNet::arena_bytes() const { return impl_->arena_floats * sizeof(float); }

void FloatImageNet::run(const std::vector<CameraImage>& images, float* features,
                        ImageObserver* observer) {
  Impl& m = *impl_;
  const ImageTensor& o = m.g.tensors[m.g.output];
  const size_t per_cam = static_cast<size_t>(o.numel());
  for (size_t cam = 0; cam < images.size(); ++cam) {
    const CameraImage& img = images[cam];
    if (img.height != m.input_h || img.width != m.input_w || !img.bgr ||
        img.row_stride < 3 * static_cast<int64_t>(img.width))
      throw Error("camera " + std::to_string(cam) + ": image is " + std::to_string(img.height) +
                  "x" + std::to_string(img.width) + ", the network input is " +
                  std::to_string(m.input_h) + "x" + std::to_string(m.input_w));
    m.normalise(img);
    auto observe = [&](int t) {
      if (!observer) return;
      const ImageTensor& x = m.g.tensors[t];
      observer->observe(t, m.at(t), static_cast<int64_t>(x.h) * x.w, x.c, m.views[t].ld);
    };
    observe(0);
    for (size_t i = 0; i < m.g.ops.size(); ++i) {
      const ImageOp& op = m.g.ops[i];
      if (op.kind == ImageOpKind::kConv)
        m.conv(op, i);
      else
        m.run_op(op);
      observe(op.output);
    }
    // channels-last -> the decoder's [C, H, W]
    const float* src = m.at(m.g.output);
    const int ld = m.views[m.g.output].ld;
    float* dst = features + cam * per_cam;
    const size_t pixels = static_cast<size_t>(o.h) * o.w;
    for (size_t p = 0; p < pixels; ++p)
      for (int c = 0; c < o.c; ++c) dst[c * pixels + p] = src[p * ld + c];
  }
}

}  // namespace fp
}  // namespace vedet
