#include "vedet/float/decoder.h"
#include "vedet/stage_names.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "float_kernels.h"
#include "vedet/aligned.h"
#include "vedet/error.h"
#include "vedet/geometry.h"
#include "vedet/thread_pool.h"

namespace vedet {
namespace fp {

namespace {

constexpr int kRowBlock = 64;    // rows per task of a row-split GEMM (fixed: results do not
                                 // depend on the thread count)
constexpr int kQueryBlock = 256;  // query rows per attention task

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

int ceil_div(int a, int b) { return (a + b - 1) / b; }

}  // namespace

struct FloatDecoder::Impl {
  ModelConfig cfg;
  Rig rig;
  ImageLayout layout;
  FloatWeights w;
  const FloatKernels* k = nullptr;
  ThreadPool pool;

  int C = 0, M = 0, L = 0, heads = 0, hd = 0, bands = 0, cams = 0, frames = 1;
  int hw = 0;             // tokens per camera
  int valid_per_cam = 0;  // unmasked tokens per camera
  std::vector<int> valid_cells;  // unmasked cell indices of one camera (same for all)
  std::vector<Mat3> k_inv;       // per camera, of the intrinsics as used
  std::vector<Mat4> cur_cam2lidar;

  // First PE layer split: ray columns (3 channels x sin/cos x bands) and the rest.
  int ray_cols = 0;
  AlignedVector<float> pe_w1_ray;  // hidden0 x ray_cols
  int max_hidden = 0;

  AlignedVector<float> key_pos_cur;   // [cams*hw x C], constant of the rig
  AlignedVector<float> key_pos_past;  // [cams*hw x C], per run
  AlignedVector<float> query_pos;     // [M x C]

  // Working buffers, allocated once.
  using Buf = AlignedVector<float>;
  Buf X, XP;        // [valid tokens x C]
  Buf Kt, Vt;        // head-major [heads][valid tokens][hd]
  Buf proj_tmp;      // [valid tokens x C], a projection before its head-major repack
  Buf x, qin, q, ks, vs, att, tmp, ffn_h, reg_a, reg_b, ol, cls_buf, box_buf;
  std::vector<Buf> worker_enc, worker_h1, worker_h2, worker_att;
  std::vector<int> order;
  StageTimes times;
  TensorObserver* observer = nullptr;
  std::vector<unsigned char> cell_mask;  // 1 = padding
  Buf obs_tmp;                           // residual sums while observing

  void observe(const std::string& name, const float* data, size_t n) {
    if (observer) observer->observe(name, data, n);
  }
  // A layer's tensor "<prefix><what>": the name is built only when observing.
  void observe(const std::string& prefix, const char* what, const float* data, size_t n) {
    if (observer) observer->observe(prefix + what, data, n);
  }
  // Rows of a token block that are not padding cells: one observation per run of consecutive
  // valid rows (rows are contiguous, ld values each).
  void observe_rows(const std::string& name, const float* data, int cell0, int rows, int ld) {
    for (int i = 0; i < rows;) {
      if (cell_mask[cell0 + i]) {
        ++i;
        continue;
      }
      int end = i + 1;
      while (end < rows && !cell_mask[cell0 + end]) ++end;
      observer->observe(name, data + static_cast<size_t>(i) * ld, static_cast<size_t>(end - i) * ld);
      i = end;
    }
  }
  void observe_residual(const std::string& prefix, const char* what, const float* a,
                        const float* b, size_t n) {
    if (!observer) return;
    for (size_t i = 0; i < n; ++i) obs_tmp[i] = a[i] + b[i];
    observer->observe(prefix + what, obs_tmp.data(), n);
  }

  Impl(const ModelConfig& c, const Rig& r, FloatWeights weights, const FloatOptions& opt)
      : cfg(c), rig(r), w(std::move(weights)), pool(opt.threads) {}

  int valid_tokens() const { return frames * cams * valid_per_cam; }

  void check_weights();
  void setup();
  void camera_pe_bias(const Mat4& e, std::vector<double>& bias) const;
  void encode_tokens(const std::vector<Mat4>& e, float* out, bool observed = false);
  void mlp_rest(const std::vector<LinearW>& mlp, float* h, int rows, float* scratch, float* out,
                int ldo, int observe_cell0 = -1);
  void par_linear(const float* xin, int rows, int ldx, const LinearW& lw, int w_row0, int out,
                  float* y, int ldy, Act act);
  void attention(const float* qq, const float* kk, const float* vv, int tokens, int ldk,
                 size_t head_stride, float* out);
  void project_head_major(const float* xin, int rows, const LinearW& lw, int w_row0, float* y);
  void run(const FrameInput& in, FrameOutput& out);
};

void FloatDecoder::Impl::check_weights() {
  auto need = [](bool ok, const std::string& what) {
    if (!ok) throw Error("weights: " + what);
  };
  auto lin = [&](const LinearW& l, int out, int in, const std::string& name) {
    need(l.out == out && l.in == in && l.w.size() == static_cast<size_t>(out) * in &&
             l.b.size() == static_cast<size_t>(out),
         name + " has the wrong shape");
  };
  auto mlp = [&](const std::vector<LinearW>& m, int in, const std::vector<int>& hidden, int out,
                 const std::string& name) {
    need(m.size() == hidden.size() + 1, name + " has the wrong number of layers");
    int d = in;
    for (size_t i = 0; i < m.size(); ++i) {
      const int o2 = i < hidden.size() ? hidden[i] : out;
      lin(m[i], o2, d, name + "." + std::to_string(i));
      d = o2;
    }
  };
  auto ln = [&](const LayerNormW& n, const std::string& name) {
    need(n.gamma.size() == static_cast<size_t>(C) && n.beta.size() == static_cast<size_t>(C),
         name + " has the wrong shape");
  };
  mlp(w.input_pe, cfg.fourier_dims(), cfg.pe_hidden_dims, C, "input_pe");
  mlp(w.output_pe, cfg.fourier_dims(), cfg.pe_hidden_dims, C, "output_pe");
  need(w.query_points.size() == static_cast<size_t>(M) * 3, "query_points has the wrong shape");
  need(w.layers.size() == static_cast<size_t>(L), "wrong number of decoder layers");
  for (int l = 0; l < L; ++l) {
    const DecoderLayerW& d = w.layers[l];
    const std::string p = "layer " + std::to_string(l) + " ";
    lin(d.self_attn.in_proj, 3 * C, C, p + "self in_proj");
    lin(d.self_attn.out_proj, C, C, p + "self out_proj");
    lin(d.cross_attn.in_proj, 3 * C, C, p + "cross in_proj");
    lin(d.cross_attn.out_proj, C, C, p + "cross out_proj");
    lin(d.ffn1, cfg.ffn_dims, C, p + "ffn1");
    lin(d.ffn2, C, cfg.ffn_dims, p + "ffn2");
    ln(d.norm_self, p + "norm 0");
    ln(d.norm_cross, p + "norm 1");
    ln(d.norm_ffn, p + "norm 2");
    lin(d.cls, cfg.num_classes(), C, p + "cls");
    mlp(d.reg, C, cfg.reg_hidden_dims, ModelConfig::kCodeSize, p + "reg");
  }
  ln(w.post_norm, "post_norm");
}

void FloatDecoder::Impl::setup() {
  if (std::string e = validate_config(cfg); !e.empty()) throw Error("config: " + e);
  if (std::string e = validate_rig(rig, cfg.feature_stride); !e.empty())
    throw Error("rig: " + e);
  C = cfg.embed_dims;
  M = cfg.num_query;
  L = cfg.num_layers;
  heads = cfg.num_heads;
  hd = cfg.head_dim();
  bands = cfg.fourier_bands;
  frames = cfg.frames;
  cams = static_cast<int>(rig.cameras.size());
  layout = image_layout(rig, cfg.feature_stride);
  hw = layout.tokens_per_camera();
  check_weights();

  const std::vector<unsigned char> mask = padding_mask(layout);
  cell_mask = mask;
  for (int i = 0; i < hw; ++i)
    if (!mask[i]) valid_cells.push_back(i);
  valid_per_cam = static_cast<int>(valid_cells.size());
  if (valid_per_cam == 0) throw Error("rig: every feature cell is padding");

  for (const RigCamera& cam : rig.cameras) {
    k_inv.push_back(mat3_inverse(intrinsics_as_used(cam.intrinsic, layout)));
    cur_cam2lidar.push_back(cam.cam2lidar);
  }

  // Gather the ray columns of the first PE layer: channels 7..9, sines then cosines.
  const LinearW& w1 = w.input_pe[0];
  const int g = ModelConfig::kGeomDims, gc = ModelConfig::kCameraGeomDims;
  ray_cols = 2 * (g - gc) * bands;
  pe_w1_ray.resize(static_cast<size_t>(w1.out) * ray_cols);
  for (int o = 0; o < w1.out; ++o)
    for (int half = 0; half < 2; ++half)
      for (int j = gc; j < g; ++j)
        for (int b = 0; b < bands; ++b) {
          const int src = half * g * bands + j * bands + b;
          const int dst = half * (g - gc) * bands + (j - gc) * bands + b;
          pe_w1_ray[static_cast<size_t>(o) * ray_cols + dst] =
              w1.w[static_cast<size_t>(o) * w1.in + src];
        }
  max_hidden = *std::max_element(cfg.pe_hidden_dims.begin(), cfg.pe_hidden_dims.end());
  max_hidden = std::max(max_hidden, C);

  const int nw = pool.size();
  worker_enc.assign(nw, Buf(static_cast<size_t>(kRowBlock) * ray_cols));
  worker_h1.assign(nw, Buf(static_cast<size_t>(kRowBlock) * max_hidden));
  worker_h2.assign(nw, Buf(static_cast<size_t>(kRowBlock) * max_hidden));
  worker_att.assign(nw, Buf(static_cast<size_t>(kQueryBlock) * (kAttentionBlock + hd + 2)));

  const size_t tv = static_cast<size_t>(valid_tokens()) * C;
  X.assign(tv, 0.f);
  XP.assign(tv, 0.f);
  Kt.assign(tv, 0.f);
  Vt.assign(tv, 0.f);
  proj_tmp.assign(tv, 0.f);
  const size_t mc = static_cast<size_t>(M) * C;
  for (auto* b : {&x, &qin, &q, &ks, &vs, &att, &tmp}) b->assign(mc, 0.f);
  ffn_h.assign(static_cast<size_t>(M) * cfg.ffn_dims, 0.f);
  int reg_max = ModelConfig::kCodeSize;
  for (int d : cfg.reg_hidden_dims) reg_max = std::max(reg_max, d);
  reg_a.assign(static_cast<size_t>(M) * reg_max, 0.f);
  reg_b.assign(static_cast<size_t>(M) * reg_max, 0.f);
  ol.assign(mc, 0.f);
  if (observer) obs_tmp.assign(mc, 0.f);
  cls_buf.assign(static_cast<size_t>(M) * cfg.num_classes(), 0.f);
  box_buf.assign(static_cast<size_t>(M) * ModelConfig::kCodeSize, 0.f);
  order.assign(static_cast<size_t>(M) * cfg.num_classes(), 0);
  key_pos_past.assign(frames == 2 ? static_cast<size_t>(cams) * hw * C : 0, 0.f);

  // Constants of the rig and checkpoint: the current frame's token encoding and the query
  // encoding.
  key_pos_cur.assign(static_cast<size_t>(cams) * hw * C, 0.f);
  encode_tokens(cur_cam2lidar, key_pos_cur.data());

  const int fd = cfg.fourier_dims();
  Buf qenc(static_cast<size_t>(M) * fd);
  for (int m = 0; m < M; ++m) {
    double geo[ModelConfig::kGeomDims] = {w.query_points[m * 3], w.query_points[m * 3 + 1],
                                          w.query_points[m * 3 + 2], 1, 0, 0, 0, 0, 0, 0};
    float* e = &qenc[static_cast<size_t>(m) * fd];
    for (int j = 0; j < g; ++j)
      for (int b = 0; b < bands; ++b) {
        const double a = geo[j] * fourier_frequency(b, bands, cfg.max_frequency);
        e[j * bands + b] = static_cast<float>(std::sin(M_PI * a));
        e[g * bands + j * bands + b] = static_cast<float>(std::cos(M_PI * a));
      }
  }
  query_pos.assign(static_cast<size_t>(M) * C, 0.f);
  Buf h(static_cast<size_t>(M) * max_hidden), h2(h.size());
  const LinearW& q1 = w.output_pe[0];
  par_linear(qenc.data(), M, fd, q1, 0, q1.out, h.data(), q1.out, Act::kGelu);
  mlp_rest(w.output_pe, h.data(), M, h2.data(), query_pos.data(), C);
}

// Per-camera part of the first PE layer: b1 + W1[:, centre and quat columns] * gamma(g_cam),
// in double.
void FloatDecoder::Impl::camera_pe_bias(const Mat4& e, std::vector<double>& bias) const {
  const LinearW& w1 = w.input_pe[0];
  const int g = ModelConfig::kGeomDims, gc = ModelConfig::kCameraGeomDims;
  const std::array<double, 7> geo = camera_geometry(e, cfg.pc_range);
  std::vector<double> s(gc * bands), c(gc * bands);
  for (int j = 0; j < gc; ++j)
    for (int b = 0; b < bands; ++b) {
      const double a = geo[j] * fourier_frequency(b, bands, cfg.max_frequency);
      s[j * bands + b] = std::sin(M_PI * a);
      c[j * bands + b] = std::cos(M_PI * a);
    }
  bias.assign(w1.out, 0.0);
  for (int o = 0; o < w1.out; ++o) {
    const float* row = &w1.w[static_cast<size_t>(o) * w1.in];
    double acc = w1.b[o];
    for (int i = 0; i < gc * bands; ++i) acc += row[i] * s[i] + row[g * bands + i] * c[i];
    bias[o] = acc;
  }
}

// Layers 1.. of a PE MLP: h [rows x hidden0] (already through GELU) -> out [rows x C].
// observe_cell0 >= 0: the rows are cells observe_cell0.. of a camera, observed (calibration).
void FloatDecoder::Impl::mlp_rest(const std::vector<LinearW>& mlp, float* h, int rows,
                                  float* scratch, float* out, int ldo, int observe_cell0) {
  float* cur = h;
  float* nxt = scratch;
  for (size_t i = 1; i < mlp.size(); ++i) {
    const LinearW& lw = mlp[i];
    const bool last = i + 1 == mlp.size();
    if (last) {
      k->linear(cur, rows, lw.in, lw.in, lw.w.data(), lw.b.data(), lw.out, out, ldo, Act::kNone);
    } else if (observe_cell0 >= 0) {
      k->linear(cur, rows, lw.in, lw.in, lw.w.data(), lw.b.data(), lw.out, nxt, lw.out,
                Act::kNone);
      observe_rows(stage::kPePre + std::to_string(i), nxt, observe_cell0, rows, lw.out);
      for (size_t j = 0; j < static_cast<size_t>(rows) * lw.out; ++j)
        nxt[j] = static_cast<float>(0.5 * nxt[j] * (1.0 + std::erf(nxt[j] / std::sqrt(2.0))));
      observe_rows(stage::kPeHidden + std::to_string(i), nxt, observe_cell0, rows, lw.out);
      std::swap(cur, nxt);
    } else {
      k->linear(cur, rows, lw.in, lw.in, lw.w.data(), lw.b.data(), lw.out, nxt, lw.out,
                Act::kGelu);
      std::swap(cur, nxt);
    }
  }
}

void FloatDecoder::Impl::encode_tokens(const std::vector<Mat4>& e, float* out, bool observed) {
  observed = observed && observer != nullptr;
  const int g = ModelConfig::kGeomDims, gc = ModelConfig::kCameraGeomDims;
  const LinearW& w1 = w.input_pe[0];
  std::vector<std::vector<float>> bias(cams);
  for (int c = 0; c < cams; ++c) {
    std::vector<double> b;
    camera_pe_bias(e[c], b);
    bias[c].assign(b.begin(), b.end());
  }
  const int blocks_per_cam = ceil_div(hw, kRowBlock);
  pool.parallel_for(cams * blocks_per_cam, [&](int task, int worker) {
    const int cam = task / blocks_per_cam;
    const int r0 = (task % blocks_per_cam) * kRowBlock;
    const int rows = std::min(kRowBlock, hw - r0);
    const Mat3 rot = rotation_of(e[cam]);
    float* enc = worker_enc[worker].data();
    const int rb = (g - gc) * bands;
    for (int i = 0; i < rows; ++i) {
      const int cell = r0 + i;
      const Vec3 ray = cell_ray(k_inv[cam], rot, layout, cell / layout.feat_w,
                                cell % layout.feat_w);
      float* er = enc + static_cast<size_t>(i) * ray_cols;
      for (int j = 0; j < g - gc; ++j)
        for (int b = 0; b < bands; ++b) {
          const double a = ray[j] * fourier_frequency(b, bands, cfg.max_frequency);
          er[j * bands + b] = static_cast<float>(std::sin(M_PI * a));
          er[rb + j * bands + b] = static_cast<float>(std::cos(M_PI * a));
        }
    }
    float* h1 = worker_h1[worker].data();
    if (observed) {
      k->linear(enc, rows, ray_cols, ray_cols, pe_w1_ray.data(), bias[cam].data(), w1.out, h1,
                w1.out, Act::kNone);
      observe_rows("pe.pre0", h1, r0, rows, w1.out);
      for (size_t j = 0; j < static_cast<size_t>(rows) * w1.out; ++j)
        h1[j] = static_cast<float>(0.5 * h1[j] * (1.0 + std::erf(h1[j] / std::sqrt(2.0))));
      observe_rows("pe.h0", h1, r0, rows, w1.out);
    } else {
      k->linear(enc, rows, ray_cols, ray_cols, pe_w1_ray.data(), bias[cam].data(), w1.out, h1,
                w1.out, Act::kGelu);
    }
    mlp_rest(w.input_pe, h1, rows, worker_h2[worker].data(),
             out + (static_cast<size_t>(cam) * hw + r0) * C, C, observed ? r0 : -1);
  });
}

void FloatDecoder::Impl::par_linear(const float* xin, int rows, int ldx, const LinearW& lw,
                                    int w_row0, int nout, float* y, int ldy, Act act) {
  const float* wp = lw.w.data() + static_cast<size_t>(w_row0) * lw.in;
  const float* bp = lw.b.data() + w_row0;
  pool.parallel_for(ceil_div(rows, kRowBlock), [&](int t, int) {
    const int r0 = t * kRowBlock;
    const int n = std::min(kRowBlock, rows - r0);
    k->linear(xin + static_cast<size_t>(r0) * ldx, n, lw.in, ldx, wp, bp, nout,
              y + static_cast<size_t>(r0) * ldy, ldy, act);
  });
}

// Multi-head attention core: qq [M x C] (scaled, token-major); kk / vv with element (t, h, i)
// at kk[h * head_stride + t * ldk + i] -> out [M x C].
void FloatDecoder::Impl::attention(const float* qq, const float* kk, const float* vv, int tokens,
                                   int ldk, size_t head_stride, float* out) {
  // Equal query blocks of at most kQueryBlock rows: every block streams all keys once, so a
  // short last block would cost a whole pass for a few rows.
  const int qblocks = ceil_div(M, kQueryBlock);
  const int qrows = ceil_div(M, qblocks);
  pool.parallel_for(heads * qblocks, [&](int t, int worker) {
    const int h = t / qblocks;
    const int r0 = (t % qblocks) * qrows;
    const int rows = std::min(qrows, M - r0);
    k->attention(qq + static_cast<size_t>(r0) * C + h * hd, C, rows, kk + h * head_stride,
                 vv + h * head_stride, ldk, tokens, hd,
                 out + static_cast<size_t>(r0) * C + h * hd, C, worker_att[worker].data());
  });
}

// Token projection rows x C (one GEMM, all heads) repacked head-major [heads][rows][hd], so
// that every streamed key tile of a head is one dense block.
void FloatDecoder::Impl::project_head_major(const float* xin, int rows, const LinearW& lw,
                                            int w_row0, float* y) {
  par_linear(xin, rows, C, lw, w_row0, C, proj_tmp.data(), C, Act::kNone);
  pool.parallel_for(ceil_div(rows, kRowBlock), [&](int t, int) {
    const int r0 = t * kRowBlock;
    const int n = std::min(kRowBlock, rows - r0);
    for (int h = 0; h < heads; ++h)
      for (int r = r0; r < r0 + n; ++r)
        std::copy_n(&proj_tmp[static_cast<size_t>(r) * C + h * hd], hd,
                    y + (static_cast<size_t>(h) * rows + r) * hd);
  });
}

void FloatDecoder::Impl::run(const FrameInput& in, FrameOutput& out) {
  times = StageTimes{};
  auto t0 = Clock::now();
  if (!in.features) throw Error("features: missing");
  if (frames == 2) {
    if (!in.prev_features) throw Error("a 2-frame model needs the past frame's features");
    if (in.past_cam2lidar.size() != static_cast<size_t>(cams))
      throw Error("motion: expected " + std::to_string(cams) + " past extrinsics, got " +
                  std::to_string(in.past_cam2lidar.size()));
    if (!(in.mean_dt > 0) || !std::isfinite(in.mean_dt))
      throw Error("motion: mean dt must be a positive number of seconds");
  }
  const size_t frame_floats = static_cast<size_t>(cams) * C * hw;
  for (int f = 0; f < frames; ++f) {
    const float* feat = f == 0 ? in.features : in.prev_features;
    for (size_t i = 0; i < frame_floats; ++i)
      if (!std::isfinite(feat[i]))
        throw Error(std::string(f == 0 ? "features" : "prev-features") +
                    ": non-finite value at flat index " + std::to_string(i));
  }

  // Positional encoding of the past frame's tokens (the current frame's is a rig constant).
  if (frames == 2) {
    encode_tokens(in.past_cam2lidar, key_pos_past.data(), true);
    if (observer)
      for (int cam = 0; cam < cams; ++cam)
        observe_rows(stage::kKeyPosPast, key_pos_past.data() + static_cast<size_t>(cam) * hw * C, 0,
                     hw, C);
  }
  times.positional_encoding = seconds_since(t0);
  t0 = Clock::now();

  // Tokens: (frame, camera, row, column), padding cells dropped (they have zero weight).
  const int vt = valid_tokens();
  pool.parallel_for(frames * cams, [&](int fc, int) {
    const int f = fc / cams, cam = fc % cams;
    const float* feat = (f == 0 ? in.features : in.prev_features) +
                        static_cast<size_t>(cam) * C * hw;
    const float* kp = (f == 0 ? key_pos_cur.data() : key_pos_past.data()) +
                      static_cast<size_t>(cam) * hw * C;
    for (int i = 0; i < valid_per_cam; ++i) {
      const int cell = valid_cells[i];
      const size_t row = static_cast<size_t>(fc) * valid_per_cam + i;
      float* xr = &X[row * C];
      float* xpr = &XP[row * C];
      for (int c = 0; c < C; ++c) {
        xr[c] = feat[static_cast<size_t>(c) * hw + cell];
        xpr[c] = xr[c] + kp[static_cast<size_t>(cell) * C + c];
      }
    }
  });
  std::fill(x.begin(), x.end(), 0.f);
  observe(stage::kFeatures, X.data(), static_cast<size_t>(vt) * C);
  observe(stage::kTokensXp, XP.data(), static_cast<size_t>(vt) * C);  // X + key_pos: the key GEMM's input
  times.other += seconds_since(t0);

  const size_t mc = static_cast<size_t>(M) * C;
  const int ncls = cfg.num_classes();
  const int code = ModelConfig::kCodeSize;
  out.layer_out.resize(static_cast<size_t>(L) * mc);
  out.head_cls.resize(static_cast<size_t>(L) * M * ncls);
  out.head_box.resize(static_cast<size_t>(L) * M * code);
  const float scale = 1.f / std::sqrt(static_cast<float>(hd));
  const float vel_div = frames == 2 ? static_cast<float>(in.mean_dt / cfg.time_range) : 1.f;

  // Charges the time since the last lap to one stage.
  auto lap = [&t0](double& stage) {
    const auto now = Clock::now();
    stage += std::chrono::duration<double>(now - t0).count();
    t0 = now;
  };
  for (int l = 0; l < L; ++l) {
    const DecoderLayerW& d = w.layers[l];
    const std::string p = observer ? "l" + std::to_string(l) + "." : std::string();
    const size_t tvc = static_cast<size_t>(vt) * C;
    t0 = Clock::now();
    // 1. self-attention
    for (size_t i = 0; i < mc; ++i) qin[i] = x[i] + query_pos[i];
    observe(p, stage::kSelfQin, qin.data(), mc);
    lap(times.norms);
    par_linear(qin.data(), M, C, d.self_attn.in_proj, 0, C, q.data(), C, Act::kNone);
    par_linear(qin.data(), M, C, d.self_attn.in_proj, C, C, ks.data(), C, Act::kNone);
    par_linear(x.data(), M, C, d.self_attn.in_proj, 2 * C, C, vs.data(), C, Act::kNone);
    observe(p, stage::kSelfQ, q.data(), mc);
    observe(p, stage::kSelfK, ks.data(), mc);
    observe(p, stage::kSelfV, vs.data(), mc);
    for (float& v : q) v *= scale;
    lap(times.projections);
    attention(q.data(), ks.data(), vs.data(), M, C, hd, att.data());
    observe(p, stage::kSelfAtt, att.data(), mc);
    lap(times.attention);
    par_linear(att.data(), M, C, d.self_attn.out_proj, 0, C, tmp.data(), C, Act::kNone);
    observe(p, stage::kSelfOut, tmp.data(), mc);
    observe_residual(p, stage::kRes0, x.data(), tmp.data(), mc);
    lap(times.projections);
    k->add_layernorm(x.data(), tmp.data(), M, C, d.norm_self.gamma.data(), d.norm_self.beta.data());
    observe(p, stage::kX0, x.data(), mc);

    // 2. cross-attention over all (unpadded) tokens
    for (size_t i = 0; i < mc; ++i) qin[i] = x[i] + query_pos[i];
    observe(p, stage::kCrossQin, qin.data(), mc);
    lap(times.norms);
    par_linear(qin.data(), M, C, d.cross_attn.in_proj, 0, C, q.data(), C, Act::kNone);
    observe(p, stage::kCrossQ, q.data(), mc);
    for (float& v : q) v *= scale;
    project_head_major(XP.data(), vt, d.cross_attn.in_proj, C, Kt.data());
    project_head_major(X.data(), vt, d.cross_attn.in_proj, 2 * C, Vt.data());
    observe(p, stage::kCrossK, Kt.data(), tvc);
    observe(p, stage::kCrossV, Vt.data(), tvc);
    lap(times.projections);
    attention(q.data(), Kt.data(), Vt.data(), vt, hd, static_cast<size_t>(vt) * hd, att.data());
    observe(p, stage::kCrossAtt, att.data(), mc);
    lap(times.attention);
    par_linear(att.data(), M, C, d.cross_attn.out_proj, 0, C, tmp.data(), C, Act::kNone);
    observe(p, stage::kCrossOut, tmp.data(), mc);
    observe_residual(p, stage::kRes1, x.data(), tmp.data(), mc);
    lap(times.projections);
    k->add_layernorm(x.data(), tmp.data(), M, C, d.norm_cross.gamma.data(),
                     d.norm_cross.beta.data());
    observe(p, stage::kX1, x.data(), mc);
    lap(times.norms);

    // 3. FFN
    par_linear(x.data(), M, C, d.ffn1, 0, cfg.ffn_dims, ffn_h.data(), cfg.ffn_dims, Act::kRelu);
    par_linear(ffn_h.data(), M, cfg.ffn_dims, d.ffn2, 0, C, tmp.data(), C, Act::kNone);
    observe(p, stage::kFfnHidden, ffn_h.data(), static_cast<size_t>(M) * cfg.ffn_dims);
    observe(p, stage::kFfnOut, tmp.data(), mc);
    observe_residual(p, stage::kRes2, x.data(), tmp.data(), mc);
    lap(times.ffn);
    k->add_layernorm(x.data(), tmp.data(), M, C, d.norm_ffn.gamma.data(), d.norm_ffn.beta.data());
    observe(p, stage::kX2, x.data(), mc);
    lap(times.norms);

    // 4. post norm and heads (computed in the decoder's own aligned buffers, then copied out,
    //    so results never depend on where the caller's vectors happen to live)
    std::copy(x.begin(), x.end(), ol.begin());
    k->add_layernorm(ol.data(), nullptr, M, C, w.post_norm.gamma.data(), w.post_norm.beta.data());
    observe(p, stage::kLayerOut, ol.data(), mc);
    par_linear(ol.data(), M, C, d.cls, 0, ncls, cls_buf.data(), ncls, Act::kNone);
    const float* cur = ol.data();
    int cur_dim = C;
    float* bufs[2] = {reg_a.data(), reg_b.data()};
    for (size_t i = 0; i < d.reg.size(); ++i) {
      const LinearW& lw = d.reg[i];
      const bool last = i + 1 == d.reg.size();
      float* dst = last ? box_buf.data() : bufs[i % 2];
      par_linear(cur, M, cur_dim, lw, 0, lw.out, dst, lw.out, last ? Act::kNone : Act::kRelu);
      if (!last && observer)
        observe(p + stage::kRegHidden + std::to_string(i), dst, static_cast<size_t>(M) * lw.out);
      cur = dst;
      cur_dim = lw.out;
    }
    for (int m = 0; m < M; ++m)
      correct_box_code(cfg, &w.query_points[m * 3], vel_div,
                       box_buf.data() + static_cast<size_t>(m) * code);
    std::copy(ol.begin(), ol.end(), out.layer_out.begin() + static_cast<size_t>(l) * mc);
    std::copy(cls_buf.begin(), cls_buf.end(),
              out.head_cls.begin() + static_cast<size_t>(l) * M * ncls);
    std::copy(box_buf.begin(), box_buf.end(),
              out.head_box.begin() + static_cast<size_t>(l) * M * code);
    lap(times.heads);
  }

  t0 = Clock::now();
  out.query_pos.assign(query_pos.begin(), query_pos.end());
  out.key_pos.resize(static_cast<size_t>(frames) * cams * hw * C);
  std::copy(key_pos_cur.begin(), key_pos_cur.end(), out.key_pos.begin());
  if (frames == 2)
    std::copy(key_pos_past.begin(), key_pos_past.end(), out.key_pos.begin() + key_pos_cur.size());
  out.detections.resize(cfg.max_num);
  const int n = decode_detections(cfg, &out.head_cls[static_cast<size_t>(L - 1) * M * ncls],
                                  &out.head_box[static_cast<size_t>(L - 1) * M * code],
                                  order.data(), out.detections.data());
  out.detections.resize(n);
  times.other += seconds_since(t0);
}

FloatDecoder::FloatDecoder(const ModelConfig& cfg, const Rig& rig, FloatWeights weights,
                           const FloatOptions& options)
    : impl_(new Impl(cfg, rig, std::move(weights), options)) {
  impl_->observer = options.observer;
  impl_->k = select_float_kernels(options.kernels.c_str());
  if (!impl_->k)
    throw Error("float kernels '" + options.kernels + "' are unknown or not supported by this CPU");
  impl_->setup();
}

FloatDecoder::~FloatDecoder() = default;
int FloatDecoder::cameras() const { return impl_->cams; }
int FloatDecoder::feature_h() const { return impl_->layout.feat_h; }
int FloatDecoder::feature_w() const { return impl_->layout.feat_w; }
int FloatDecoder::tokens() const { return impl_->frames * impl_->cams * impl_->hw; }
const char* FloatDecoder::kernels_name() const { return impl_->k->name; }
int FloatDecoder::threads() const { return impl_->pool.size(); }
void FloatDecoder::run(const FrameInput& in, FrameOutput& out) { impl_->run(in, out); }
const StageTimes& FloatDecoder::last_times() const { return impl_->times; }
void FloatDecoder::encode_frame_tokens(const std::vector<Mat4>& e, float* out) {
  if (e.size() != static_cast<size_t>(impl_->cams)) throw Error("expected one extrinsic per camera");
  impl_->encode_tokens(e, out);
}

}  // namespace fp
}  // namespace vedet
