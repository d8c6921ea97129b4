// The int8 decoder's frame loop (docs/architecture.md, docs/quantization.md).
#include "vedet/int8/session.h"

#include <sys/resource.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>

#include "../kernels/int8_kernels.h"
#include "image_net_int8.h"
#include "vedet/image_resize.h"
#include "vedet/geometry.h"
#include "vedet/int8/schedule.h"
#include "vedet/thread_pool.h"

namespace vedet {
namespace int8 {

namespace {

uint64_t align64(uint64_t n) { return (n + 63) / 64 * 64; }

// Where a model's image network lives in the session's arena: one camera's backbone
// activations, then the resized image and the resizer's rows. At offset 0, over the decoder's
// buffers, when that ends before the features buffer (the only decoder buffer the backbone
// writes); otherwise after the decoder's arena.
struct ImageRegion {
  uint64_t offset = 0, bytes = 0, resized = 0, resize_scratch = 0;
  uint64_t end() const { return offset + bytes; }
};

ImageRegion image_region(const Model& m, const CameraImageResizer* resizer) {
  ImageRegion r;
  const ImageNetworkModel* img = m.image_network();
  if (!img) return r;
  const ImageLayout& l = m.layout();
  r.resized = align64(static_cast<uint64_t>(l.input_h) * l.input_w * 3);
  r.resize_scratch = resizer ? align64(resizer->scratch_bytes()) : 0;
  r.bytes = align64(img->memory.arena_bytes) + r.resized + r.resize_scratch;
  const uint64_t features = m.buffer_offset(kBufFeatures);
  r.offset = r.bytes <= features ? 0 : align64(m.arena_size());
  return r;
}

// The resizer from the rig's original size, when the model's rig has one.
bool prepare_resizer(const Model& m, CameraImageResizer* r) {
  const ImageLayout& l = m.layout();
  if (!m.image_network() || l.resized_h == 0 || m.original_h() <= 0) return false;
  return r->prepare(m.original_h(), m.original_w(), l).empty();
}

// The most this process can hold, and what sets it: the machine's physical memory, or a
// smaller cgroup (v2) memory limit, address-space or data-size limit (ulimit -v / -d).
// UINT64_MAX when none is known. A pre-check only: memory already in use is not subtracted, so
// an allocation can still fail below it (then init says so, with the size).
uint64_t memory_limit(const char** what) {
  uint64_t lim = UINT64_MAX;
  *what = "";
  const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGESIZE);
  if (pages > 0 && page > 0) {
    lim = static_cast<uint64_t>(pages) * static_cast<uint64_t>(page);
    *what = "this machine's memory";
  }
  if (FILE* f = std::fopen("/sys/fs/cgroup/memory.max", "r")) {  // "max" or a byte count
    unsigned long long v = 0;
    if (std::fscanf(f, "%llu", &v) == 1 && v > 0 && v < lim) {
      lim = v;
      *what = "the cgroup's memory limit";
    }
    std::fclose(f);
  }
  struct rlimit r;
  if (::getrlimit(RLIMIT_AS, &r) == 0 && r.rlim_cur != RLIM_INFINITY && r.rlim_cur < lim) {
    lim = r.rlim_cur;
    *what = "the address-space limit (ulimit -v)";
  }
  if (::getrlimit(RLIMIT_DATA, &r) == 0 && r.rlim_cur != RLIM_INFINITY && r.rlim_cur < lim) {
    lim = r.rlim_cur;
    *what = "the data-size limit (ulimit -d)";
  }
  return lim;
}

std::string mib(uint64_t bytes) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f MiB", static_cast<double>(bytes) / (1024.0 * 1024.0));
  return b;
}
int ceil_div(int a, int b) { return (a + b - 1) / b; }

kernels::RequantParams requant_params(const LinearOp& op, const int32_t* bias = nullptr) {
  kernels::RequantParams p;
  p.bias = bias ? bias : op.bias;
  p.multiplier = op.mult.data();
  p.out_zero_point = op.zero_point;
  p.out_min = op.out_min;
  p.out_max = op.out_max;
  return p;
}

kernels::DualRequantParams dual_params(const DualLinearOp& op, bool past) {
  kernels::DualRequantParams p;
  p.bias = op.bias;
  p.multiplier = past ? op.mult_past.data() : op.mult.data();
  p.out_zero_point = op.zero_point;
  p.out_min = op.out_min;
  p.out_max = op.out_max;
  return p;
}

kernels::AttentionParams attention_params(const SoftmaxOp& s) {
  kernels::AttentionParams p;
  p.softmax = s.softmax;
  p.out_base = s.out_base;
  p.out_zero_point = s.out_zero_point;
  return p;
}

kernels::AddParams add_params(const AddOp& a) {
  kernels::AddParams p;
  p.multiplier = a.mult;
  p.a_zero_point = a.a_zero_point;
  p.b_zero_point = a.b_zero_point;
  p.out_zero_point = a.out_zero_point;
  return p;
}

// One row block of a requantised linear, one function per combination of input, weight and
// output widths: chosen once per operator when the session is prepared. a and c point at the
// block's first row.
using RowsFn = void (*)(const kernels::Int8Kernels& k, const void* a, int rows, int lda,
                        const LinearOp& op, const kernels::RequantParams& p, void* c, int ldc);

#define VEDET_ROWS_FN(fname, kernel, A, W, Cc, wfield)                                         \
  void fname(const kernels::Int8Kernels& k, const void* a, int rows, int lda, const LinearOp& op, \
             const kernels::RequantParams& p, void* c, int ldc) {                              \
    k.kernel(static_cast<const A*>(a), rows, op.k, lda, op.wfield, op.n, p, static_cast<Cc*>(c), \
             ldc);                                                                              \
  }
VEDET_ROWS_FN(rows_s16w16_s16, gemm_s16s16_requant_s16, int16_t, int16_t, int16_t, w16)
VEDET_ROWS_FN(rows_s16w16_s8, gemm_s16s16_requant, int16_t, int16_t, int8_t, w16)
VEDET_ROWS_FN(rows_s16w8_s16, gemm_s16s8_requant_s16, int16_t, int8_t, int16_t, w)
VEDET_ROWS_FN(rows_s16w8_s8, gemm_s16s8_requant, int16_t, int8_t, int8_t, w)
VEDET_ROWS_FN(rows_s8w8_s16, gemm_s8s8_requant_s16, int8_t, int8_t, int16_t, w)
VEDET_ROWS_FN(rows_s8w8_s8, gemm_s8s8_requant, int8_t, int8_t, int8_t, w)
#undef VEDET_ROWS_FN

RowsFn rows_fn(const LinearOp& op) {
  if (op.weight_bits == 16) return op.output_bits == 16 ? rows_s16w16_s16 : rows_s16w16_s8;
  if (op.input_bits == 16) return op.output_bits == 16 ? rows_s16w8_s16 : rows_s16w8_s8;
  return op.output_bits == 16 ? rows_s8w8_s16 : rows_s8w8_s8;
}

// A linear with everything resolved: kernel variant, requantisation parameters, element sizes.
struct BoundLinear {
  const LinearOp* op = nullptr;
  RowsFn fn = nullptr;
  kernels::RequantParams params;
  int in_bytes = 1, out_bytes = 1;
};

BoundLinear bind_linear(const LinearOp& op) {
  BoundLinear b;
  b.op = &op;
  b.fn = rows_fn(op);
  b.params = requant_params(op);
  b.in_bytes = op.input_bits == 16 || op.weight_bits == 16 ? 2 : 1;
  b.out_bytes = op.output_bits == 16 ? 2 : 1;
  return b;
}

// One operator of the schedule, prepared: buffers, parameters and kernel variants bound.
struct PreparedOp {
  const OpSpec* spec = nullptr;
  const LayerOps* layer = nullptr;  // the layer's parameters (null before the layers)
  BoundLinear linear;               // kLinear
  const AddOp* add = nullptr;       // kAddQueryPos, kAddNorm
  const quant::LayerNormParams* norm = nullptr;  // kAddNorm
  std::vector<BoundLinear> reg_hidden;           // kHeads
  void* in = nullptr;
  void* out = nullptr;
  int lda = 0, ldc = 0;
};

}  // namespace

struct Session::Impl {
  const Model* model = nullptr;
  double image_ms = 0;  // the image network's time in the last frame (last_image_network_ms)
  const kernels::Int8Kernels* k = &kernels::int8_kernels_scalar();
  DecoderDims d;
  std::unique_ptr<ThreadPool> pool;
  void* owned_arena = nullptr;
  uint8_t* arena = nullptr;
  uint8_t* scratch = nullptr;  // workers' blocks
  uint64_t scratch_stride = 0;

  int8_t* feat = nullptr;
  int8_t* kp_past = nullptr;
  int32_t* cam_bias = nullptr;
  void *q = nullptr, *ks = nullptr, *kc = nullptr;  // int8 or int16 (qk_bits)
  int8_t *vs = nullptr, *vc = nullptr;
  void *reg_a = nullptr, *reg_b = nullptr;  // int8 or int16 (reg_hidden_bits)
  int16_t *ffn_h = nullptr, *att = nullptr, *sub = nullptr, *res = nullptr, *x16 = nullptr, *qin = nullptr,
          *o = nullptr;
  int64_t *cls_acc = nullptr, *box_acc = nullptr;
  int32_t* order = nullptr;
  float *cls_f = nullptr, *box_f = nullptr;

  std::vector<PreparedOp> prepared;  // model->schedule()[i], prepared

  // The image network (models that have one).
  const ImageNetworkModel* img = nullptr;
  ImageNetRunner runner;
  CameraImageResizer resizer;
  bool can_resize = false;
  uint8_t* resized = nullptr;
  uint8_t* resize_scratch = nullptr;

  ~Impl() { std::free(owned_arena); }

  template <class T>
  T* buf(BufferId id) const {
    return reinterpret_cast<T*>(arena + model->buffer_offset(id));
  }
  uint8_t* worker_scratch(int w) const { return scratch + static_cast<uint64_t>(w) * scratch_stride; }

  // f(r0, n, worker) for the blocks of `block` rows of [0, rows), one task per block (fixed
  // blocks: results do not depend on the thread count).
  template <class F>
  void for_row_blocks(int rows, int block, F&& f) {
    pool->parallel_for(ceil_div(rows, block), [&](int t, int worker) {
      const int r0 = t * block;
      f(r0, rows - r0 < block ? rows - r0 : block, worker);
    });
  }

  const char* quantize_features(const FrameInput& in);
  const char* features_from_images(const CameraImages& images, int8_t* tokens);
  const char* run_frame(const FrameInput& in, bool tokens_ready, Detection* out, int capacity,
                        int* count, const DumpSink* sink);
  size_t frame_tokens_bytes() const { return static_cast<size_t>(d.cameras) * d.valid_cells * d.C; }

  // Streams (SessionOptions::stream, 2-frame models with an image network): the feature tokens
  // of the last ring_slots frames, their times and poses.
  int ring_slots = 0;
  int8_t* ring = nullptr;
  uint64_t ring_stride = 0;
  std::vector<double> ring_time;
  std::vector<Mat4> ring_pose, past_e;
  int64_t seen = 0;
  bool stream = false;
  const char* past_encoding(const FrameInput& in);
  void prepare();
  void rows_linear(const void* a, int lda, int rows, const BoundLinear& l, void* c, int ldc);
  void rows_add(const AddOp& a, const int16_t* x, const int16_t* y, int16_t* out);
  void rows_acc(const void* a, int rows, const AccLinearOp& op, int64_t* acc, float* out);
  void tokens_head_major(const int8_t* a, const int8_t* b, int frame, const LayerOps& ops,
                         bool key);
  void attention(const void* kk, const int8_t* vv, int tokens, int ldkv, size_t head_stride,
                 const SoftmaxOp& s);
  void add_norm(const AddOp& a, const quant::LayerNormParams& ln);
  void heads(const PreparedOp& op, float velocity_divisor);
};

Session::Session() : impl_(new Impl) {}
Session::~Session() = default;

namespace {

uint64_t scratch_stride_of(const Model& model) {
  uint64_t s = model.scratch_per_worker();
  if (const ImageNetworkModel* img = model.image_network())
    s = std::max<uint64_t>(s, img->memory.scratch_per_worker);
  return align64(s);
}

uint64_t activation_bytes(const Model& model) {
  CameraImageResizer r;
  const bool resize = prepare_resizer(model, &r);
  return std::max(align64(model.arena_size()), align64(image_region(model, resize ? &r : nullptr).end()));
}

// A stream's ring of feature tokens: the current frame and every earlier one the past frame can
// be (2-frame models with an image network; none otherwise).
int ring_slots_of(const Model& model) {
  if (model.config().frames != 2 || !model.image_network()) return 0;
  const std::array<int, 2>& r = model.config().past_sweep_range;
  return past_sweep_index(INT32_MAX, r[0], r[1]) + 2;
}

uint64_t ring_stride_of(const Model& model) {
  const DecoderDims& d = model.dims();
  return align64(static_cast<uint64_t>(d.cameras) * d.valid_cells * d.C);
}

uint64_t ring_bytes(const Model& model, bool stream) {
  return stream ? static_cast<uint64_t>(ring_slots_of(model)) * ring_stride_of(model) : 0;
}

}  // namespace

int past_sweep_index(int earlier_frames, int lo, int hi) {
  if (earlier_frames <= 0) return -1;
  const int n = std::min(earlier_frames, hi);
  const int k = lo + (n - lo) / 2;  // int() of the released code: truncation toward zero
  return std::max(0, std::min(k, earlier_frames - 1));
}

uint64_t Session::required_arena_bytes(const Model& model, int threads, bool stream) {
  if (threads <= 0) threads = ThreadPool::hardware_threads();
  return activation_bytes(model) + ring_bytes(model, stream) +
         static_cast<uint64_t>(threads) * scratch_stride_of(model);
}

bool Session::init(const Model& model, const SessionOptions& o, std::string* error) {
  Impl& s = *impl_;
  const int threads = o.threads <= 0 ? ThreadPool::hardware_threads() : o.threads;
  const char* why = nullptr;
  const kernels::Int8Kernels* table = kernels::select_int8_kernels(o.backend, &why);
  if (!table) {
    *error = std::string("backend ") + o.backend + ": " + why;
    return false;
  }
  s.k = table;
  const uint64_t need = required_arena_bytes(model, threads, o.stream);
  if (o.arena) {
    if (reinterpret_cast<uintptr_t>(o.arena) % 64 != 0) {
      *error = "arena must be 64-byte aligned";
      return false;
    }
    if (o.arena_bytes < need) {
      *error = "arena too small: " + std::to_string(o.arena_bytes) + " bytes given, the model needs " +
               std::to_string(need) + " for " + std::to_string(threads) + " thread(s)";
      return false;
    }
    s.arena = static_cast<uint8_t*>(o.arena);
  } else {
    // Refused by arithmetic before any allocation when it cannot fit (a board with less memory
    // than the model asks for, or a model file declaring an absurd arena).
    const std::string parts = " (" + mib(activation_bytes(model) + ring_bytes(model, o.stream)) +
                              " of activations + " +
                              std::to_string(threads) + " thread(s) x " +
                              mib(scratch_stride_of(model)) + " of scratch)";
    const char* what = "";
    const uint64_t limit = memory_limit(&what);
    if (need > limit) {
      *error = "the arena needs " + mib(need) + parts + ", more than " + what + " of " +
               mib(limit);
      return false;
    }
    s.owned_arena = std::aligned_alloc(64, align64(need));
    if (!s.owned_arena) {
      *error = "cannot allocate the arena of " + mib(need) + parts;
      return false;
    }
    s.arena = static_cast<uint8_t*>(s.owned_arena);
  }
  s.model = &model;
  s.d = model.dims();
  s.ring_slots = o.stream ? ring_slots_of(model) : 0;
  s.ring_stride = ring_stride_of(model);
  s.ring = reinterpret_cast<int8_t*>(s.arena + activation_bytes(model));
  s.ring_time.assign(static_cast<size_t>(s.ring_slots), 0.0);
  s.ring_pose.assign(static_cast<size_t>(s.ring_slots), Mat4{});
  s.past_e.assign(static_cast<size_t>(model.cameras()), Mat4{});
  s.seen = 0;
  s.stream = o.stream;
  s.scratch = s.arena + activation_bytes(model) + ring_bytes(model, o.stream);
  s.scratch_stride = scratch_stride_of(model);
  s.pool.reset(new ThreadPool(threads));
  s.img = model.image_network();
  if (s.img) {
    s.can_resize = prepare_resizer(model, &s.resizer);
    const ImageRegion r = image_region(model, s.can_resize ? &s.resizer : nullptr);
    uint8_t* base = s.arena + r.offset;
    const ImageLayout& l = model.layout();
    s.runner.bind(&s.img->graph, &s.img->params, l.input_h, l.input_w, s.k, s.pool.get(), base,
                  s.scratch, s.scratch_stride);
    s.resized = base + align64(s.img->memory.arena_bytes);
    s.resize_scratch = s.resized + r.resized;
  }
  s.feat = s.buf<int8_t>(kBufFeatures);
  s.kp_past = s.buf<int8_t>(kBufKeyPosPast);
  s.cam_bias = s.buf<int32_t>(kBufCamBias);
  s.q = s.buf<void>(kBufQ);
  s.ks = s.buf<void>(kBufKSelf);
  s.vs = s.buf<int8_t>(kBufVSelf);
  s.kc = s.buf<void>(kBufKCross);
  s.vc = s.buf<int8_t>(kBufVCross);
  s.att = s.buf<int16_t>(kBufAttention);
  s.sub = s.buf<int16_t>(kBufSublayer);
  s.res = s.buf<int16_t>(kBufResidual);
  s.x16 = s.buf<int16_t>(kBufX16);
  s.qin = s.buf<int16_t>(kBufQueryIn);
  s.ffn_h = s.buf<int16_t>(kBufFfnHidden);
  s.o = s.buf<int16_t>(kBufLayerOut);
  s.reg_a = s.buf<int8_t>(kBufRegA);
  s.reg_b = s.buf<int8_t>(kBufRegB);
  s.cls_acc = s.buf<int64_t>(kBufClsAcc);
  s.box_acc = s.buf<int64_t>(kBufBoxAcc);
  s.cls_f = s.buf<float>(kBufClsFloat);
  s.box_f = s.buf<float>(kBufBoxFloat);
  s.order = s.buf<int32_t>(kBufOrder);
  s.prepare();
  return true;
}

// Binds every operator of the schedule to its parameters, buffers and kernel variant (once;
// run() only loops).
void Session::Impl::prepare() {
  const std::vector<OpSpec>& schedule = model->schedule();
  prepared.assign(schedule.size(), PreparedOp{});
  for (size_t i = 0; i < schedule.size(); ++i) {
    const OpSpec& sp = schedule[i];
    PreparedOp& p = prepared[i];
    p.spec = &sp;
    if (sp.layer < 0) continue;
    const LayerOps& L = model->layers()[static_cast<size_t>(sp.layer)];
    p.layer = &L;
    if (!sp.reads.empty()) p.in = buf<void>(sp.reads[0]);
    if (!sp.writes.empty()) p.out = buf<void>(sp.writes[0]);
    auto lin = [&](const LinearOp& op) {
      p.linear = bind_linear(op);
      p.lda = op.k;
      p.ldc = op.n;
    };
    switch (sp.param) {
      case LayerParam::kSelfQin: p.add = &L.self_qin; break;
      case LayerParam::kCrossQin: p.add = &L.cross_qin; break;
      case LayerParam::kSelfQ: lin(L.self_q); break;
      case LayerParam::kSelfK: lin(L.self_k); break;
      case LayerParam::kSelfV: lin(L.self_v); break;
      case LayerParam::kSelfOut: lin(L.self_out); break;
      case LayerParam::kCrossQ: lin(L.cross_q); break;
      case LayerParam::kCrossOut: lin(L.cross_out); break;
      case LayerParam::kFfn1: lin(L.ffn1); break;
      case LayerParam::kFfn2: lin(L.ffn2); break;
      case LayerParam::kAdd0: p.add = &L.add0; p.norm = &L.norm0; break;
      case LayerParam::kAdd1: p.add = &L.add1; p.norm = &L.norm1; break;
      case LayerParam::kAdd2: p.add = &L.add2; p.norm = &L.norm2; break;
      case LayerParam::kNone: break;
    }
    if (sp.kind == OpKind::kHeads)
      for (const LinearOp& op : L.reg_hidden) p.reg_hidden.push_back(bind_linear(op));
  }
}

int Session::threads() const { return impl_->pool ? impl_->pool->size() : 0; }
const char* Session::backend() const { return impl_->k->name; }
double Session::last_image_network_ms() const { return impl_->image_ms; }

int int8_backend_count() { return kernels::int8_backend_count(); }
BackendInfo int8_backend(int i) {
  BackendInfo b{kernels::int8_backend_name(i), false};
  const char* why = nullptr;
  b.runs_here = b.name && kernels::select_int8_kernels(b.name, &why) != nullptr;
  return b;
}
const int8_t* Session::key_pos_past() const { return impl_->kp_past; }

// Entry: features [cameras, C, H, W] float -> int8 token-major, padding cells dropped.
const char* Session::Impl::quantize_features(const FrameInput& in) {
  const ActQuant fq = model->features_quant();
  const int C = d.C, nv = d.valid_cells, cells = d.cells;
  const int32_t* valid = model->valid_cells();
  int bad = -1;  // the frame with a non-finite value
  pool->parallel_for(d.frames * d.cameras, [&](int fc, int) {
    const int f = fc / d.cameras, cam = fc % d.cameras;
    const float* src = (f == 0 ? in.features : in.prev_features) + static_cast<size_t>(cam) * C * cells;
    int8_t* dst = feat + static_cast<size_t>(fc) * nv * C;
    bool local_bad = false;
    const float* smooth = model->token_smoothing();
    for (int c = 0; c < C; ++c) {
      const float* plane = src + static_cast<size_t>(c) * cells;
      // Smoothed: x / s[c] quantised at the tensor's scale, i.e. x at the channel's scale
      // scale * s[c] (one IEEE product, then the quantiser's division).
      const double scale = smooth ? fq.scale * static_cast<double>(smooth[c]) : fq.scale;
      for (int i = 0; i < nv; ++i) {
        const float v = plane[valid[i]];
        if (!std::isfinite(v)) local_bad = true;
        dst[static_cast<size_t>(i) * C + c] = quant::quantize_to_int8(v, scale, fq.zero_point);
      }
    }
    if (local_bad) __atomic_store_n(&bad, f, __ATOMIC_RELAXED);
  });
  if (bad == 0) return "features: non-finite value (NaN or Inf)";
  if (bad == 1) return "prev-features: non-finite value (NaN or Inf)";
  return nullptr;
}

// Entry from camera images: per camera the image (resized and cropped when it comes at the
// rig's original size) through the int8 backbone and neck, whose output is requantised channel
// by channel into the frame's feature tokens (padding cells dropped).
namespace {
// Adds the time of its scope to *ms (steady_clock: no allocation, no system call on Linux).
struct ScopeTimer {
  double* ms;
  std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
  ~ScopeTimer() {
    *ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  }
};
}  // namespace

const char* Session::Impl::features_from_images(const CameraImages& images, int8_t* tokens) {
  const ScopeTimer timer{&image_ms};
  const ImageLayout& l = model->layout();
  const bool input_size = images.height == l.input_h && images.width == l.input_w;
  const bool original = can_resize && images.height == model->original_h() &&
                        images.width == model->original_w();
  if (!input_size && !original)
    return can_resize ? "images: each must be the rig's original size or the network input size"
                      : "images: each must be the network input size";
  const int64_t stride = images.row_stride ? images.row_stride : 3 * static_cast<int64_t>(images.width);
  if (stride < 3 * static_cast<int64_t>(images.width)) return "images: row stride below 3 x width";
  for (int cam = 0; cam < d.cameras; ++cam)
    if (!images.bgr[cam]) return "images: missing camera image";
  const ImageGraph& g = img->graph;
  const int out_t = g.output;
  const ImageTensorQuant& qo = img->params.tensors[static_cast<size_t>(out_t)];
  const ActQuant fq = model->features_quant();
  const int C = d.C, nv = d.valid_cells;
  const int32_t* valid = model->valid_cells();
  const quant::QuantMultiplier* tf = img->to_features.data();
  for (int cam = 0; cam < d.cameras; ++cam) {
    const uint8_t* src = images.bgr[cam];
    int64_t src_stride = stride;
    if (!input_size) {
      resizer.run(src, stride, resized, 3 * static_cast<int64_t>(l.input_w), resize_scratch);
      src = resized;
      src_stride = 3 * static_cast<int64_t>(l.input_w);
    }
    runner.run_camera(src, src_stride);
    int ld = 0;
    const int8_t* y = runner.tensor(out_t, &ld);
    int8_t* dst = tokens + static_cast<size_t>(cam) * nv * C;
    const int32_t zo = qo.zero_point, zf = fq.zero_point;
    pool->parallel_for(ceil_div(nv, kTokenRowBlock), [&](int task, int) {
      const int i1 = std::min(nv, (task + 1) * kTokenRowBlock);
      for (int i = task * kTokenRowBlock; i < i1; ++i) {
        const int8_t* v = y + static_cast<size_t>(valid[i]) * ld;
        int8_t* tok = dst + static_cast<size_t>(i) * C;
        for (int c = 0; c < C; ++c)
          tok[c] = static_cast<int8_t>(quant::requantize_clamped(v[c] - zo, tf[c], zf, -128, 127));
      }
    });
  }
  return nullptr;
}

// The past frame's positional encoding: per-camera first-layer term, then per token the
// integer Fourier encoding of the rotated viewing direction through the int8 MLP.
const char* Session::Impl::past_encoding(const FrameInput& in) {
  const PastEncodingOps& pe = model->past_encoding();
  const ModelConfig& cfg = model->config();
  const int h0 = d.pe_hidden[0], kc_cam = d.camera_fourier(), kr = d.ray_fourier();
  const int C = d.C, nv = d.valid_cells;
  int32_t rot[64][9];  // Q.30, at most 64 cameras (checked by Model::load)
  for (int cam = 0; cam < d.cameras; ++cam) {
    const Mat4& e = in.past_cam2lidar[cam];
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j)
        if (!std::isfinite(e[i][j])) return "motion: non-finite past extrinsic";
    const std::array<double, 7> g = camera_geometry(e, cfg.pc_range);
    int64_t gq[ModelConfig::kCameraGeomDims];
    for (int j = 0; j < ModelConfig::kCameraGeomDims; ++j) {
      if (!(std::fabs(g[j]) < 7.5)) return "motion: a past camera lies outside the encodable range";
      gq[j] = quant::round_half_up(std::ldexp(g[j], kernels::kGeomFracBits));
    }
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        const double r = e[i][j];
        if (!(std::fabs(r) <= 1.0 + 1e-6)) return "motion: past extrinsic is not a rotation";
        rot[cam][i * 3 + j] = static_cast<int32_t>(quant::round_half_up(
            std::ldexp(r > 1 ? 1.0 : (r < -1 ? -1.0 : r), kernels::kGeomFracBits)));
      }
    int8_t* enc = reinterpret_cast<int8_t*>(worker_scratch(0));
    kernels::fourier_s8_scalar(gq, ModelConfig::kCameraGeomDims, pe.freq, d.bands, pe.sin_table, enc);
    int32_t* cb = cam_bias + static_cast<size_t>(cam) * h0;
    k->gemm_s8s8_s32(enc, 1, kc_cam, kc_cam, pe.w1_camera, h0, cb, h0);
    for (int j = 0; j < h0; ++j) cb[j] += pe.l0.bias[j];
  }

  const int blocks = ceil_div(nv, kTokenRowBlock);
  const int maxh = d.max_pe_hidden();
  pool->parallel_for(d.cameras * blocks, [&](int task, int worker) {
    const int cam = task / blocks;
    const int r0 = (task % blocks) * kTokenRowBlock;
    const int rows = nv - r0 < kTokenRowBlock ? nv - r0 : kTokenRowBlock;
    uint8_t* base = worker_scratch(worker);
    int8_t* enc = reinterpret_cast<int8_t*>(base);
    int8_t* ha = enc + align64(static_cast<uint64_t>(kTokenRowBlock) * kr);
    int8_t* hb = ha + align64(static_cast<uint64_t>(kTokenRowBlock) * maxh);
    const int32_t* R = rot[cam];
    for (int i = 0; i < rows; ++i) {
      const int32_t* dir = pe.dirs + (static_cast<size_t>(cam) * nv + r0 + i) * 3;
      int64_t ray[3];
      for (int j = 0; j < 3; ++j) {
        const int64_t acc = int64_t(R[j * 3]) * dir[0] + int64_t(R[j * 3 + 1]) * dir[1] +
                            int64_t(R[j * 3 + 2]) * dir[2];  // Q.60, |acc| < 2^62
        ray[j] = quant::rounding_shift_right(acc, kernels::kGeomFracBits);
      }
      kernels::fourier_s8_scalar(ray, 3, pe.freq, d.bands, pe.sin_table,
                                 enc + static_cast<size_t>(i) * kr);
    }
    k->gemm_s8s8_requant(enc, rows, kr, kr, pe.l0.w, h0,
                                      requant_params(pe.l0, cam_bias + static_cast<size_t>(cam) * h0),
                                      ha, h0);
    quant::lut_apply(pe.gelu[0], ha, ha, static_cast<int64_t>(rows) * h0);
    int8_t* cur = ha;
    int8_t* nxt = hb;
    int width = h0;
    for (size_t li = 0; li < pe.rest.size(); ++li) {
      const LinearOp& op = pe.rest[li];
      const bool last = li + 1 == pe.rest.size();
      int8_t* dst = last ? kp_past + (static_cast<size_t>(cam) * nv + r0) * C : nxt;
      k->gemm_s8s8_requant(cur, rows, width, width, op.w, op.n, requant_params(op),
                                        dst, op.n);
      if (!last) {
        quant::lut_apply(pe.gelu[li + 1], dst, dst, static_cast<int64_t>(rows) * op.n);
        nxt = cur;
        cur = dst;
        width = op.n;
      }
    }
  });
  return nullptr;
}

void Session::Impl::rows_linear(const void* a, int lda, int rows, const BoundLinear& l, void* c,
                                int ldc) {
  for_row_blocks(rows, kQueryRowBlock, [&](int r0, int n, int) {
    const size_t ia = static_cast<size_t>(r0) * lda * l.in_bytes;
    const size_t ic = static_cast<size_t>(r0) * ldc * l.out_bytes;
    l.fn(*k, static_cast<const uint8_t*>(a) + ia, n, lda, *l.op, l.params,
         static_cast<uint8_t*>(c) + ic, ldc);
  });
}

// out = x + y on the query side (int16 + int16 -> int16).
void Session::Impl::rows_add(const AddOp& a, const int16_t* xa, const int16_t* yb, int16_t* out) {
  const kernels::AddParams p = add_params(a);
  const int C = d.C;
  for_row_blocks(d.M, kQueryRowBlock, [&](int r0, int n, int) {
    const size_t off = static_cast<size_t>(r0) * C;
    k->add_s16s16_s16(xa + off, yb + off, static_cast<size_t>(n) * C, p, out + off);
  });
}

// Heads' last layers: exact accumulators, dequantised on the way out.
void Session::Impl::rows_acc(const void* a, int rows, const AccLinearOp& op, int64_t* acc,
                             float* out) {
  for_row_blocks(rows, kQueryRowBlock, [&](int r0, int n, int) {
    int64_t* ar = acc + static_cast<size_t>(r0) * op.n;
    const size_t off = static_cast<size_t>(r0) * op.k;
    if (op.weight_bits == 16) {
      kernels::gemm_s16s16_s64_scalar(static_cast<const int16_t*>(a) + off, n, op.k, op.k,
                                      op.w16, op.n, ar, op.n);
    } else if (op.input_bits == 16) {
      k->gemm_s16s8_s64(static_cast<const int16_t*>(a) + off, n, op.k, op.k, op.w,
                                     op.n, ar, op.n);
    } else {
      // int8 inputs: int32 accumulators, widened in place (the row block's int32 values fit in
      // the first half of its int64 slots and are read before being overwritten, back to front).
      int32_t* a32 = reinterpret_cast<int32_t*>(ar);
      k->gemm_s8s8_s32(static_cast<const int8_t*>(a) + off, n, op.k, op.k, op.w,
                                    op.n, a32, op.n);
      for (size_t i = static_cast<size_t>(n) * op.n; i-- > 0;) ar[i] = a32[i];
    }
    float* orow = out + static_cast<size_t>(r0) * op.n;
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < op.n; ++j) {
        const size_t idx = static_cast<size_t>(i) * op.n + j;
        orow[idx] = static_cast<float>(ar[idx] + op.bias[j]) * op.scale[j];
      }
  });
}

// Cross-attention keys (key = true: W X + W P of this frame) or values (W X) of one frame's
// tokens, stored head-major [heads][tokens][hd] so that a head's key tiles are dense.
void Session::Impl::tokens_head_major(const int8_t* a, const int8_t* b, int frame,
                                      const LayerOps& ops, bool key) {
  const int T1 = d.tokens_per_frame(), T = d.tokens(), C = d.C, hd = d.hd;
  const size_t t0 = static_cast<size_t>(frame) * T1;
  const size_t elem = key ? d.qk_bytes() : 1;
  uint8_t* dst = static_cast<uint8_t*>(key ? kc : vc);
  const kernels::DualRequantParams dp = dual_params(ops.cross_k, frame == 1);
  const kernels::RequantParams vp = requant_params(ops.cross_v);
  const bool k16 = key && ops.cross_k.output_bits == 16;
  const bool w16 = d.token_weight_bits == 16;
  const LinearOp& cat = ops.cross_k.cat[frame];
  // int16 token weights: the rows widened to int16 after the projection's output block.
  const size_t wide_off = (static_cast<size_t>(kTokenRowBlock) * C * d.qk_bytes() + 63) / 64 * 64;
  for_row_blocks(T1, kTokenRowBlock, [&](int r0, int n, int worker) {
    uint8_t* tmp = worker_scratch(worker);
    const int8_t* ar = a + (t0 + r0) * C;
    if (w16) {
      int16_t* wide = reinterpret_cast<int16_t*>(tmp + wide_off);
      const int wk = key ? 2 * C : C;
      const int8_t* br = key ? b + static_cast<size_t>(r0) * C : nullptr;
      for (int i = 0; i < n; ++i) {
        int16_t* row = wide + static_cast<size_t>(i) * wk;
        const int8_t* x = ar + static_cast<size_t>(i) * C;
        for (int c = 0; c < C; ++c) row[c] = x[c];
        if (key) {
          const int8_t* pr = br + static_cast<size_t>(i) * C;
          for (int c = 0; c < C; ++c) row[C + c] = pr[c];
        }
      }
      const LinearOp& op = key ? cat : ops.cross_v;
      const kernels::RequantParams p = requant_params(op);
      if (k16)
        k->gemm_s16s16_requant_s16(wide, n, wk, wk, op.w16, C, p, reinterpret_cast<int16_t*>(tmp), C);
      else
        k->gemm_s16s16_requant(wide, n, wk, wk, op.w16, C, p, reinterpret_cast<int8_t*>(tmp), C);
    } else if (k16)
      k->gemm_dual_s8s8_requant_s16(ar, C, b + static_cast<size_t>(r0) * C, C, n, C,
                                                 ops.cross_k.w, C, dp,
                                                 reinterpret_cast<int16_t*>(tmp), C);
    else if (key)
      k->gemm_dual_s8s8_requant(ar, C, b + static_cast<size_t>(r0) * C, C, n, C,
                                             ops.cross_k.w, C, dp, reinterpret_cast<int8_t*>(tmp), C);
    else
      k->gemm_s8s8_requant(ar, n, C, C, ops.cross_v.w, C, vp,
                                        reinterpret_cast<int8_t*>(tmp), C);
    for (int h = 0; h < d.heads; ++h)
      for (int i = 0; i < n; ++i)
        std::memcpy(dst + ((static_cast<size_t>(h) * T + t0 + r0 + i) * hd) * elem,
                    tmp + (static_cast<size_t>(i) * C + h * hd) * elem, hd * elem);
  });
}

// Attention of every head over `tokens` keys: element (t, h, i) of kk / vv at
// kk[h * head_stride + t * ldkv + i]. Reads q, writes att.
void Session::Impl::attention(const void* kk, const int8_t* vv, int tokens, int ldkv,
                              size_t head_stride, const SoftmaxOp& s) {
  const kernels::AttentionParams p = attention_params(s);
  const int qblocks = ceil_div(d.M, kQueryRowBlock);
  const int C = d.C, hd = d.hd;
  const bool qk16 = d.qk_bits != 8;
  pool->parallel_for(d.heads * qblocks, [&](int t, int worker) {
    const int h = t / qblocks;
    const int r0 = (t % qblocks) * kQueryRowBlock;
    const int rows = d.M - r0 < kQueryRowBlock ? d.M - r0 : kQueryRowBlock;
    const size_t qoff = static_cast<size_t>(r0) * C + h * hd;
    int16_t* out = att + static_cast<size_t>(r0) * C + h * hd;
    if (qk16)
      k->attention_s16(static_cast<const int16_t*>(q) + qoff, C, rows,
                                    static_cast<const int16_t*>(kk) + h * head_stride, ldkv,
                                    vv + h * head_stride, ldkv, tokens, hd, p, out, C,
                                    worker_scratch(worker));
    else
      k->attention_s8(static_cast<const int8_t*>(q) + qoff, C, rows,
                                   static_cast<const int8_t*>(kk) + h * head_stride, ldkv,
                                   vv + h * head_stride, ldkv, tokens, hd, p, out, C,
                                   worker_scratch(worker));
  });
}

// x = LN(x + sub): the residual sum in int16, then the integer LayerNorm into the int16
// residual stream.
void Session::Impl::add_norm(const AddOp& a, const quant::LayerNormParams& ln) {
  const kernels::AddParams p = add_params(a);
  const int C = d.C;
  for_row_blocks(d.M, kQueryRowBlock, [&](int r0, int n, int) {
    const size_t off = static_cast<size_t>(r0) * C;
    const size_t len = static_cast<size_t>(n) * C;
    k->add_s16s16_s16(x16 + off, sub + off, len, p, res + off);
    k->layernorm_s16s16(res + off, n, ln, x16 + off);
  });
}

void Session::Impl::heads(const PreparedOp& op, float velocity_divisor) {
  const LayerOps& ops = *op.layer;
  const int C = d.C, M = d.M;
  for_row_blocks(M, kQueryRowBlock, [&](int r0, int n, int) {
    const size_t off = static_cast<size_t>(r0) * C;
    k->layernorm_s16s16(x16 + off, n, ops.post_norm, o + off);
  });
  rows_acc(o, M, ops.cls, cls_acc, cls_f);
  const void* cur = o;
  void* bufs[2] = {reg_a, reg_b};
  for (size_t i = 0; i < op.reg_hidden.size(); ++i) {
    const BoundLinear& l = op.reg_hidden[i];
    rows_linear(cur, l.op->k, M, l, bufs[i % 2], l.op->n);
    cur = bufs[i % 2];
  }
  rows_acc(cur, M, ops.reg_out, box_acc, box_f);
  const ModelConfig& cfg = model->config();
  const float* qp = model->query_points();
  for (int m = 0; m < M; ++m)
    correct_box_code(cfg, qp + 3 * m, velocity_divisor, box_f + static_cast<size_t>(m) * ModelConfig::kCodeSize);
}

const char* Session::run(const FrameInput& in, Detection* out, int capacity, int* count,
                         const DumpSink* sink) {
  if (!impl_->model) return "session not initialised";
  impl_->image_ms = 0;
  return impl_->run_frame(in, false, out, capacity, count, sink);
}

namespace {

// The inverse of a rigid transform.
Mat4 rigid_inverse(const Mat4& a) {
  Mat4 r{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r[i][j] = a[j][i];
  for (int i = 0; i < 3; ++i) r[i][3] = -(r[i][0] * a[0][3] + r[i][1] * a[1][3] + r[i][2] * a[2][3]);
  r[3][3] = 1;
  return r;
}

}  // namespace

void Session::start_scene() { impl_->seen = 0; }

const char* Session::run_stream(const StreamFrame& f, Detection* out, int capacity, int* count,
                                const DumpSink* sink) {
  Impl& s = *impl_;
  if (!s.model) return "session not initialised";
  s.image_ms = 0;
  if (count) *count = 0;
  if (!s.img) return "images: this model has no image network (convert it with --calib-images)";
  if (!s.stream) return "stream: the session was not initialised for streams (SessionOptions::stream)";
  if (!f.images.bgr) return "images: missing";
  FrameInput in;
  if (s.d.frames == 1) {
    in.images = f.images;
    return s.run_frame(in, false, out, capacity, count, sink);
  }
  if (!f.lidar2global) return "stream: the frame's pose (lidar2global) is missing";
  if (!std::isfinite(f.timestamp)) return "stream: the frame's timestamp is not a number";
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      if (!std::isfinite((*f.lidar2global)[i][j])) return "stream: non-finite pose";
  const int slots = s.ring_slots;
  if (s.seen > 0 && !(f.timestamp > s.ring_time[static_cast<size_t>((s.seen - 1) % slots)]))
    return "stream: timestamps must increase within a scene (start_scene() begins another)";
  const int slot = static_cast<int>(s.seen % slots);
  int8_t* cur = s.ring + static_cast<uint64_t>(slot) * s.ring_stride;
  if (const char* e = s.features_from_images(f.images, cur)) return e;
  s.ring_time[static_cast<size_t>(slot)] = f.timestamp;
  s.ring_pose[static_cast<size_t>(slot)] = *f.lidar2global;
  const std::array<int, 2>& range = s.model->config().past_sweep_range;
  const int k = past_sweep_index(static_cast<int>(std::min<int64_t>(s.seen, INT32_MAX)), range[0], range[1]);
  const size_t bytes = s.frame_tokens_bytes();
  std::memcpy(s.feat, cur, bytes);
  const std::vector<Mat4>& cams = s.model->cam2lidar();
  if (k < 0) {
    // The scene's first frame: the current images stand in for the past, (lo + hi) / 2 sweeps
    // of 0.083 s earlier (the released pipeline's pad_empty_sweeps).
    std::memcpy(s.feat + bytes, cur, bytes);
    for (int c = 0; c < s.d.cameras; ++c) s.past_e[static_cast<size_t>(c)] = cams[static_cast<size_t>(c)];
    in.mean_dt = (range[0] + range[1]) / 2.0 * 0.083;
  } else {
    const int ps = static_cast<int>((s.seen - (k + 1)) % slots);
    std::memcpy(s.feat + bytes, s.ring + static_cast<uint64_t>(ps) * s.ring_stride, bytes);
    const Mat4 cur_from_past = mat4_mul(rigid_inverse(*f.lidar2global), s.ring_pose[static_cast<size_t>(ps)]);
    for (int c = 0; c < s.d.cameras; ++c)
      s.past_e[static_cast<size_t>(c)] = mat4_mul(cur_from_past, cams[static_cast<size_t>(c)]);
    in.mean_dt = f.timestamp - s.ring_time[static_cast<size_t>(ps)];
  }
  ++s.seen;
  in.past_cam2lidar = s.past_e.data();
  in.past_cameras = s.d.cameras;
  return s.run_frame(in, true, out, capacity, count, sink);
}

// tokens_ready: the feature tokens of both frames are in the features buffer already (streams).
const char* Session::Impl::run_frame(const FrameInput& in, bool tokens_ready, Detection* out,
                                     int capacity, int* count, const DumpSink* sink) {
  Impl& s = *this;
  if (count) *count = 0;
  const ModelConfig& cfg = s.model->config();
  const bool from_images = in.images.bgr != nullptr;
  if (tokens_ready) {
  } else if (from_images) {
    if (!s.img) return "images: this model has no image network (convert it with --calib-images)";
    if (in.features || in.prev_features) return "images and features: give one source of the frame";
    if (d.frames == 2 && !in.prev_images.bgr) return "a 2-frame model needs the past frame's images";
  } else if (in.prev_images.bgr) {
    return "prev-images: the current frame is given as features";
  } else if (!in.features) {
    return "features: missing";
  }
  if (!out || capacity < cfg.max_num || !count) return "detections: output capacity below max_num";
  if (d.frames == 2) {
    if (!from_images && !tokens_ready && !in.prev_features)
      return "a 2-frame model needs the past frame's features";
    if (!in.past_cam2lidar || in.past_cameras != d.cameras)
      return "motion: expected one past extrinsic per camera";
    if (!(in.mean_dt > 0) || !std::isfinite(in.mean_dt))
      return "motion: mean dt must be a positive number of seconds";
  }
  const float vel_div = d.frames == 2 ? static_cast<float>(in.mean_dt / cfg.time_range) : 1.f;
  const bool every_layer = sink && sink->on_layer;
  const int C = d.C, M = d.M, T = d.tokens();
  const size_t mc = static_cast<size_t>(M) * C;
  const int16_t* qpos = s.model->query_pos();
  for (const PreparedOp& op : s.prepared) {
    const OpSpec& sp = *op.spec;
    if (sp.dumps_only && !every_layer) continue;
    switch (sp.kind) {
      case OpKind::kQuantizeFeatures:
        if (tokens_ready) {
        } else if (from_images) {
          if (const char* e = s.features_from_images(in.images, s.feat)) return e;
          if (d.frames == 2)
            if (const char* e = s.features_from_images(in.prev_images, s.feat + s.frame_tokens_bytes())) return e;
        } else if (const char* e = s.quantize_features(in)) {
          return e;
        }
        break;
      case OpKind::kPastEncoding:
        if (const char* e = s.past_encoding(in)) return e;
        break;
      case OpKind::kLayerZeroConstants:
        // Constants of the checkpoint (the query content starts as zeros).
        for (int m = 0; m < M; ++m)
          std::memcpy(s.x16 + static_cast<size_t>(m) * C, op.layer->x0_const, sizeof(int16_t) * C);
        std::memcpy(s.q, op.layer->cross_q_const, mc * d.qk_bytes());
        break;
      case OpKind::kAddQueryPos:
        s.rows_add(*op.add, static_cast<const int16_t*>(op.in), qpos, static_cast<int16_t*>(op.out));
        break;
      case OpKind::kLinear:
        s.rows_linear(op.in, op.lda, M, op.linear, op.out, op.ldc);
        break;
      case OpKind::kSelfAttention:
        s.attention(s.ks, s.vs, M, C, static_cast<size_t>(d.hd), op.layer->self_softmax);
        break;
      case OpKind::kTokenProjection:
        for (int f = 0; f < d.frames; ++f) {
          const int8_t* kp = f == 0 ? s.model->key_pos_cur() : s.kp_past;
          s.tokens_head_major(s.feat, kp, f, *op.layer, true);
          s.tokens_head_major(s.feat, nullptr, f, *op.layer, false);
        }
        break;
      case OpKind::kCrossAttention:
        s.attention(s.kc, s.vc, T, d.hd, static_cast<size_t>(T) * d.hd, op.layer->cross_softmax);
        break;
      case OpKind::kAddNorm:
        s.add_norm(*op.add, *op.norm);
        break;
      case OpKind::kHeads:
        s.heads(op, vel_div);
        break;
      case OpKind::kDecode:
        *count = decode_detections(cfg, s.cls_f, s.box_f, s.order, out);
        break;
    }
    if (sink && sink->on_stage)
      for (const StageSpec& st : sp.stages) {
        StageTensor t;
        t.layer = sp.layer;
        t.stage = st.name;
        t.data = s.buf<void>(st.buffer);
        t.bits = st.bits;
        t.count = static_cast<size_t>(st.count);
        sink->on_stage(sink->ctx, t);
      }
    if (sp.kind == OpKind::kHeads && every_layer) {
      LayerDump dump;
      dump.layer = sp.layer;
      dump.layer_out = s.o;
      dump.layer_out_quant = op.layer->layer_out;
      dump.cls = s.cls_f;
      dump.box = s.box_f;
      sink->on_layer(sink->ctx, dump);
    }
  }
  return nullptr;
}

}  // namespace int8
}  // namespace vedet
