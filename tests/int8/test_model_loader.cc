// Model::load on untrusted bytes: the real model loads; truncated, corrupted, mislabelled,
// future-versioned and misaligned bytes are refused with one line saying why, and nothing
// crashes. Session::init refuses an arena that is too small or misaligned, and run() refuses
// non-finite features naming the input.
//
// Inputs (set by tests/int8/CMakeLists.txt; the fixture test int8.make_model writes them):
//   VEDET_INT8_MODEL  the tiny 2-frame model (.vdet)
//   VEDET_INT8_CASE   its case directory: features.npy, prev_features.npy, motion.json
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdarg>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "vedet/host/inputs.h"
#include "vedet/int8/model.h"
#include "vedet/int8/session.h"
#include "vedet/schema/vedet_generated.h"

namespace vedet::int8 {
namespace {

// ---- inputs -------------------------------------------------------------------------------

std::string env_path(const char* name) {
  const char* v = std::getenv(name);
  return v ? std::string(v) : std::string();
}

std::vector<uint8_t> read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

// The model file's bytes and the frame of its case, read once.
struct Case {
  std::string model_path, dir;
  std::vector<uint8_t> bytes;
  NpyArray features, prev_features;
  std::string error;  // why the case could not be read
};

const Case& the_case() {
  static const Case* c = [] {
    auto* k = new Case;
    k->model_path = env_path("VEDET_INT8_MODEL");
    k->dir = env_path("VEDET_INT8_CASE");
    if (k->model_path.empty() || k->dir.empty()) {
      k->error = "set VEDET_INT8_MODEL and VEDET_INT8_CASE (ctest does, after the fixture "
                 "int8.make_model)";
      return k;
    }
    k->bytes = read_file(k->model_path);
    if (k->bytes.empty()) {
      k->error = "cannot read " + k->model_path;
      return k;
    }
    try {
      k->features = load_npy(k->dir + "/features.npy");
      k->prev_features = load_npy(k->dir + "/prev_features.npy");
    } catch (const std::exception& e) {
      k->error = e.what();
    }
    return k;
  }();
  return *c;
}

#define REQUIRE_CASE() ASSERT_TRUE(the_case().error.empty()) << the_case().error

// The past frame's extrinsics from the case's motion file (as vedet-run reads them).
Motion load_case_motion(const Model& m) {
  Rig rig;
  for (int c = 0; c < m.cameras(); ++c) {
    RigCamera cam;
    cam.name = "camera " + std::to_string(c);
    cam.cam2lidar = m.cam2lidar()[c];
    rig.cameras.push_back(cam);
  }
  return load_motion(the_case().dir + "/motion.json", rig);
}

// ---- memory whose end touches an inaccessible page ----------------------------------------

size_t round_up(size_t n, size_t a) { return (n + a - 1) / a * a; }

// Bytes are placed at a 64-byte aligned address ending at most 63 bytes before a PROT_NONE
// page, so that a read past the end of the data faults instead of passing unnoticed.
class GuardedBuffer {
 public:
  explicit GuardedBuffer(size_t capacity) {
    page_ = static_cast<size_t>(sysconf(_SC_PAGESIZE));
    bytes_ = round_up(capacity + 64, page_) + page_;
    void* p = mmap(nullptr, bytes_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) std::abort();
    base_ = static_cast<uint8_t*>(p);
    if (mprotect(base_ + bytes_ - page_, page_, PROT_NONE) != 0) std::abort();
  }
  ~GuardedBuffer() { munmap(base_, bytes_); }
  GuardedBuffer(const GuardedBuffer&) = delete;
  GuardedBuffer& operator=(const GuardedBuffer&) = delete;

  uint8_t* place(const uint8_t* src, size_t n) {
    uint8_t* guard = base_ + bytes_ - page_;
    uint8_t* p = guard - round_up(n, 64);
    if (n) std::memcpy(p, src, n);
    std::memset(p + n, 0xA5, round_up(n, 64) - n);
    return p;
  }

 private:
  uint8_t* base_ = nullptr;
  size_t bytes_ = 0, page_ = 0;
};

// ---- what was being tried when a signal arrives --------------------------------------------

char g_current[256] = "nothing";

__attribute__((format(printf, 1, 2))) void describe(const char* fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  std::vsnprintf(g_current, sizeof g_current, fmt, ap);
  va_end(ap);
}

extern "C" void on_fatal_signal(int sig) {
  const char head[] = "\nfatal signal while loading: ";
  ssize_t r = write(2, head, sizeof head - 1);
  r = write(2, g_current, std::strlen(g_current));
  r = write(2, "\n", 1);
  (void)r;
  signal(sig, SIG_DFL);
  raise(sig);
}

struct SignalReporter {
  SignalReporter() {
    for (int s : {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT}) signal(s, on_fatal_signal);
  }
};
const SignalReporter g_signal_reporter;

// A failed load's message: one non-empty line.
::testing::AssertionResult one_line(const std::string& e) {
  if (e.empty()) return ::testing::AssertionFailure() << "empty error message";
  if (e.find('\n') != std::string::npos)
    return ::testing::AssertionFailure() << "message has several lines: " << e;
  return ::testing::AssertionSuccess();
}

// ---- running a frame ------------------------------------------------------------------------

struct Outcome {
  std::string error;  // load, init or run error
  std::vector<Detection> dets;
  uint64_t arena = 0, scratch = 0;
  uint64_t offsets[kNumBuffers] = {};
  std::string config;  // every configuration and layout value the model reports
};

std::string describe_config(const Model& m) {
  const ModelConfig& c = m.config();
  const ImageLayout& l = m.layout();
  std::string s;
  for (int v : {c.embed_dims, c.num_layers, c.num_heads, c.ffn_dims, c.num_query,
                c.num_classes(), c.fourier_bands, c.max_num, c.frames, c.feature_stride,
                l.input_h, l.input_w, l.pad_h, l.pad_w, l.feat_h, l.feat_w, m.cameras()})
    s += std::to_string(v) + " ";
  for (int v : c.pe_hidden_dims) s += "pe" + std::to_string(v) + " ";
  for (int v : c.reg_hidden_dims) s += "reg" + std::to_string(v) + " ";
  char buf[64];
  for (double v : {c.max_frequency, c.time_range}) {
    std::snprintf(buf, sizeof buf, "%a ", v);
    s += buf;
  }
  for (int i = 0; i < 6; ++i) {
    std::snprintf(buf, sizeof buf, "%a %a ", c.pc_range[i], c.post_center_range[i]);
    s += buf;
  }
  return s;
}

// Loads `bytes` and decodes the case's frame with one thread.
Outcome decode(const uint8_t* bytes, size_t size) {
  Outcome o;
  Model m;
  if (!m.load(bytes, size, &o.error)) return o;
  const Case& c = the_case();
  if (m.cameras() * m.config().embed_dims * m.dims().cells !=
      static_cast<int64_t>(c.features.data.size())) {
    o.error = "features do not fit the model";
    return o;
  }
  Motion motion;
  try {
    motion = load_case_motion(m);
  } catch (const std::exception& e) {
    o.error = e.what();
    return o;
  }
  Session s;
  if (!s.init(m, SessionOptions{1, nullptr, 0}, &o.error)) return o;
  FrameInput in;
  in.features = c.features.data.data();
  in.prev_features = c.prev_features.data.data();
  in.past_cam2lidar = motion.past_cam2lidar.data();
  in.past_cameras = static_cast<int>(motion.past_cam2lidar.size());
  in.mean_dt = motion.mean_dt();
  std::vector<Detection> out(static_cast<size_t>(m.config().max_num));
  int n = 0;
  if (const char* e = s.run(in, out.data(), static_cast<int>(out.size()), &n)) {
    o.error = e;
    return o;
  }
  out.resize(static_cast<size_t>(n));
  o.dets = out;
  o.config = describe_config(m);
  o.arena = m.arena_size();
  o.scratch = m.scratch_per_worker();
  for (int i = 0; i < kNumBuffers; ++i) o.offsets[i] = m.buffer_offset(static_cast<BufferId>(i));
  return o;
}

bool same(const Outcome& a, const Outcome& b) {
  if (!a.error.empty() || !b.error.empty() || a.dets.size() != b.dets.size() ||
      a.arena != b.arena || a.scratch != b.scratch || a.config != b.config ||
      std::memcmp(a.offsets, b.offsets, sizeof a.offsets) != 0)
    return false;
  for (size_t i = 0; i < a.dets.size(); ++i) {
    const Detection &x = a.dets[i], &y = b.dets[i];
    if (x.label != y.label || x.query != y.query || x.score != y.score || x.yaw != y.yaw ||
        std::memcmp(x.center, y.center, sizeof x.center) != 0 ||
        std::memcmp(x.size, y.size, sizeof x.size) != 0 ||
        std::memcmp(x.velocity, y.velocity, sizeof x.velocity) != 0)
      return false;
  }
  return true;
}

// ---- a map of the file: what each byte is and how much the loader relies on it --------------

enum class Role : uint8_t {
  kUnmapped,   // alignment padding, or bytes no object claims
  kHeader,     // root table offset, file identifier: never loads when changed
  kStructure,  // offsets to vtables and sub-objects, vtable entries, vector and string lengths
  kChecked,    // values compared exactly (schema version, shapes, dtypes, names, rig, plan)
  kValue,      // values checked by range only, or used as they are (scales, plan offsets, ...)
  kPayload,    // tensor data: only some tensors' values are range-checked
  kIgnored,    // parts the runtime never reads (producer, calibration record, display names)
};

const char* role_name(Role r) {
  switch (r) {
    case Role::kUnmapped: return "unmapped";
    case Role::kHeader: return "header";
    case Role::kStructure: return "structure";
    case Role::kChecked: return "checked value";
    case Role::kValue: return "value";
    case Role::kPayload: return "tensor payload";
    case Role::kIgnored: return "ignored";
  }
  return "?";
}

// A change to these bytes must make load() fail, or leave a model that decodes the frame
// exactly as the original does.
bool must_fail_or_be_equivalent(Role r) {
  return r == Role::kHeader || r == Role::kStructure || r == Role::kChecked;
}

class ByteMap {
 public:
  ByteMap(const uint8_t* base, size_t size)
      : base_(base), roles_(size, Role::kUnmapped), owner_(size, -1) {}

  void mark(const void* p, size_t n, Role r, const std::string& what) {
    const size_t off = static_cast<size_t>(static_cast<const uint8_t*>(p) - base_);
    const int id = static_cast<int>(owners_.size());
    owners_.push_back(what);
    for (size_t i = off; i < off + n && i < roles_.size(); ++i) {
      roles_[i] = r;
      owner_[i] = id;
    }
  }
  size_t size() const { return roles_.size(); }
  Role role(size_t i) const { return roles_[i]; }
  std::string owner(size_t i) const { return owner_[i] < 0 ? "(padding)" : owners_[owner_[i]]; }

 private:
  const uint8_t* base_;
  std::vector<Role> roles_;
  std::vector<int> owner_;
  std::vector<std::string> owners_;
};

// One field of a table: its vtable slot, its inline size and the role of its inline bytes (an
// offset for strings, vectors and tables). Its vtable entry has the same role: pointing it
// elsewhere changes the value read.
struct Field {
  flatbuffers::voffset_t slot;
  size_t size;
  Role role;
  const char* name;
};

constexpr Role S = Role::kStructure, C = Role::kChecked, V = Role::kValue, I = Role::kIgnored;

const flatbuffers::Table* as_table(const void* t) {
  return reinterpret_cast<const flatbuffers::Table*>(t);
}

// The table's offset to its vtable, the vtable and the inline bytes of its present fields.
// `structure`: the role of the vtable offset and size (kIgnored for tables nobody reads).
void mark_table(ByteMap& map, const void* table, const std::string& what, Role structure,
                const std::vector<Field>& fields) {
  const flatbuffers::Table* t = as_table(table);
  const uint8_t* tp = static_cast<const uint8_t*>(table);
  const uint8_t* vt = t->GetVTable();
  const auto vsize = flatbuffers::ReadScalar<flatbuffers::voffset_t>(vt);
  map.mark(tp, 4, structure, what + ": offset to its vtable");
  map.mark(vt, 2, structure, what + ": vtable size");
  // The table's inline size: flatbuffers' Verifier and accessors never read it.
  map.mark(vt + 2, 2, structure == I ? I : V, what + ": vtable's table size (unused by readers)");
  for (const Field& f : fields) {
    if (f.slot + 2u <= vsize) map.mark(vt + f.slot, 2, f.role, what + ": vtable entry of " + f.name);
    if (const auto fo = t->GetOptionalFieldOffset(f.slot))
      map.mark(tp + fo, f.size, f.role, what + "." + f.name);
  }
}

void mark_string(ByteMap& map, const flatbuffers::String* s, Role structure, Role content,
                 const std::string& what) {
  if (!s) return;
  map.mark(s, 4, structure, what + ": string length");
  map.mark(s->data(), s->size(), content, what + ": characters");
  map.mark(s->data() + s->size(), 1, structure, what + ": string terminator");
}

template <class T>
void mark_vector(ByteMap& map, const flatbuffers::Vector<T>* v, Role length, Role elements,
                 const std::string& what) {
  if (!v) return;
  map.mark(v, 4, length, what + ": vector length");
  map.mark(v->Data(), v->size() * sizeof(T), elements, what + ": elements");
}

ByteMap map_model(const uint8_t* buf, size_t size) {
  ByteMap map(buf, size);
  map.mark(buf, 4, Role::kHeader, "root table offset");
  map.mark(buf + 4, 4, Role::kHeader, "file identifier");
  const fb::Model* m = fb::GetModel(buf);
  using M = fb::Model;
  mark_table(map, m, "model", S,
             {{M::VT_SCHEMA_VERSION, 4, C, "schema_version"},
              {M::VT_PRODUCER, 4, I, "producer"},
              {M::VT_CONFIG, 4, S, "config"},
              {M::VT_RIG, 4, S, "rig"},
              {M::VT_TENSORS, 4, S, "tensors"},
              {M::VT_MEMORY, 4, S, "memory"},
              {M::VT_CALIBRATION, 4, I, "calibration"},
              {M::VT_ACTIVATIONS, 4, S, "activations"},
              {M::VT_OPERATORS, 4, S, "operators"},
              {M::VT_ATTENTION_KEY_TILE, 4, C, "attention_key_tile"}});
  mark_string(map, m->producer(), I, I, "producer");

  if (const fb::ModelConfig* c = m->config()) {
    using K = fb::ModelConfig;
    mark_table(map, c, "config", S,
               {{K::VT_NAME, 4, I, "name"},
                {K::VT_EMBED_DIMS, 4, C, "embed_dims"},
                {K::VT_NUM_LAYERS, 4, C, "num_layers"},
                // Nothing in the file depends on the number of heads: another valid count loads.
                {K::VT_NUM_HEADS, 4, V, "num_heads"},
                {K::VT_FFN_DIMS, 4, C, "ffn_dims"},
                {K::VT_NUM_QUERY, 4, C, "num_query"},
                {K::VT_CLASSES, 4, S, "classes"},
                {K::VT_FOURIER_BANDS, 4, C, "fourier_bands"},
                {K::VT_MAX_FREQUENCY, 8, V, "max_frequency"},
                {K::VT_PE_HIDDEN_DIMS, 4, S, "pe_hidden_dims"},
                {K::VT_REG_HIDDEN_DIMS, 4, S, "reg_hidden_dims"},
                {K::VT_PC_RANGE, 4, S, "pc_range"},
                {K::VT_POST_CENTER_RANGE, 4, S, "post_center_range"},
                {K::VT_MAX_NUM, 4, V, "max_num"},
                {K::VT_FRAMES, 4, C, "frames"},
                {K::VT_TIME_RANGE, 8, V, "time_range"},
                {K::VT_FEATURE_STRIDE, 4, C, "feature_stride"},
                // Read by the nuScenes export only; an unknown value is refused.
                {K::VT_BOX_YAW, 1, V, "box_yaw"}});
    mark_string(map, c->name(), I, I, "config.name");
    if (const auto* cl = c->classes()) {
      // The number of classes is checked (head shapes); the names are only displayed.
      mark_vector(map, cl, C, V, "config.classes");
      for (flatbuffers::uoffset_t i = 0; i < cl->size(); ++i)
        mark_string(map, cl->Get(i), V, V, "config.classes[" + std::to_string(i) + "]");
    }
    mark_vector(map, c->pe_hidden_dims(), C, C, "config.pe_hidden_dims");
    mark_vector(map, c->reg_hidden_dims(), C, C, "config.reg_hidden_dims");
    mark_vector(map, c->pc_range(), C, V, "config.pc_range");
    mark_vector(map, c->post_center_range(), C, V, "config.post_center_range");
  }

  if (const fb::Rig* r = m->rig()) {
    using R = fb::Rig;
    // Every value of the rig but its name is covered by the stored hash.
    mark_table(map, r, "rig", S,
               {{R::VT_NAME, 4, I, "name"},
                {R::VT_ORIGINAL_H, 4, C, "original_h"},
                {R::VT_ORIGINAL_W, 4, C, "original_w"},
                {R::VT_INPUT_H, 4, C, "input_h"},
                {R::VT_INPUT_W, 4, C, "input_w"},
                {R::VT_PAD_H, 4, C, "pad_h"},
                {R::VT_PAD_W, 4, C, "pad_w"},
                {R::VT_FEAT_H, 4, C, "feat_h"},
                {R::VT_FEAT_W, 4, C, "feat_w"},
                {R::VT_CAMERAS, 4, S, "cameras"},
                {R::VT_HASH, 8, C, "hash"}});
    mark_string(map, r->name(), I, I, "rig.name");
    if (const auto* cams = r->cameras()) {
      mark_vector(map, cams, C, S, "rig.cameras");
      for (flatbuffers::uoffset_t i = 0; i < cams->size(); ++i) {
        const fb::Camera* cam = cams->Get(i);
        const std::string w = "rig.cameras[" + std::to_string(i) + "]";
        using K = fb::Camera;
        mark_table(map, cam, w, S,
                   {{K::VT_NAME, 4, I, "name"},
                    {K::VT_INTRINSIC, 4, S, "intrinsic"},
                    {K::VT_CAM2LIDAR, 4, S, "cam2lidar"}});
        mark_string(map, cam->name(), I, I, w + ".name");
        mark_vector(map, cam->intrinsic(), C, C, w + ".intrinsic");
        mark_vector(map, cam->cam2lidar(), C, C, w + ".cam2lidar");
      }
    }
  }

  if (const auto* ts = m->tensors()) {
    mark_vector(map, ts, S, S, "tensors");
    for (flatbuffers::uoffset_t i = 0; i < ts->size(); ++i) {
      const fb::Tensor* t = ts->Get(i);
      const std::string w = "tensor " + (t->name() ? t->name()->str() : std::to_string(i));
      using T = fb::Tensor;
      mark_table(map, t, w, S,
                 {{T::VT_NAME, 4, S, "name"},
                  {T::VT_DTYPE, 1, C, "dtype"},
                  {T::VT_SHAPE, 4, S, "shape"},
                  {T::VT_QUANT, 4, I, "quant"},
                  {T::VT_DATA, 4, S, "data"}});
      mark_string(map, t->name(), S, C, w + " name");
      mark_vector(map, t->shape(), C, C, w + " shape");
      mark_vector(map, t->data(), C, Role::kPayload, w + " data");
      if (const fb::QuantParams* q = t->quant()) {
        using Q = fb::QuantParams;
        mark_table(map, q, w + " quant", I,
                   {{Q::VT_SCALE, 4, I, "scale"},
                    {Q::VT_ZERO_POINT, 4, I, "zero_point"},
                    {Q::VT_AXIS, 4, I, "axis"},
                    {Q::VT_MULTIPLIER, 4, I, "multiplier"},
                    {Q::VT_SHIFT, 4, I, "shift"}});
        mark_vector(map, q->scale(), I, I, w + " quant.scale");
        mark_vector(map, q->zero_point(), I, I, w + " quant.zero_point");
        mark_vector(map, q->multiplier(), I, I, w + " quant.multiplier");
        mark_vector(map, q->shift(), I, I, w + " quant.shift");
      }
    }
  }

  if (const fb::MemoryPlan* p = m->memory()) {
    using P = fb::MemoryPlan;
    // Offsets and the arena size are checked for overlaps and bounds, not for equality: another
    // valid placement loads. The lower bound is only reported.
    mark_table(map, p, "memory", S,
               {{P::VT_BUFFERS, 4, S, "buffers"},
                {P::VT_ARENA_SIZE, 8, V, "arena_size"},
                {P::VT_LOWER_BOUND, 8, I, "lower_bound"},
                {P::VT_SCRATCH_SIZE, 8, C, "scratch_size"}});
    if (const auto* bs = p->buffers()) {
      mark_vector(map, bs, C, S, "memory.buffers");
      for (flatbuffers::uoffset_t i = 0; i < bs->size(); ++i) {
        const fb::ArenaBuffer* b = bs->Get(i);
        const std::string w = "buffer " + (b->name() ? b->name()->str() : std::to_string(i));
        using B = fb::ArenaBuffer;
        mark_table(map, b, w, S,
                   {{B::VT_NAME, 4, S, "name"},
                    {B::VT_OFFSET, 8, V, "offset"},
                    {B::VT_SIZE, 8, C, "size"},
                    {B::VT_ALIGNMENT, 4, C, "alignment"},
                    {B::VT_FIRST_OP, 4, C, "first_op"},
                    {B::VT_LAST_OP, 4, C, "last_op"}});
        mark_string(map, b->name(), S, C, w + " name");
      }
    }
  }

  if (const auto* as = m->activations()) {
    // The runtime needs the quantisation of some activations only: the others' entries (and
    // therefore the list's length and names) may change without effect.
    mark_vector(map, as, S, S, "activations");
    for (flatbuffers::uoffset_t i = 0; i < as->size(); ++i) {
      const fb::Activation* a = as->Get(i);
      const std::string w = "activation " + (a->name() ? a->name()->str() : std::to_string(i));
      using A = fb::Activation;
      mark_table(map, a, w, S,
                 {{A::VT_NAME, 4, S, "name"},
                  {A::VT_DTYPE, 1, I, "dtype"},
                  {A::VT_SCALE, 8, V, "scale"},
                  {A::VT_ZERO_POINT, 4, V, "zero_point"},
                  {A::VT_SATURATION, 8, I, "saturation"},
                  {A::VT_FLOAT_MIN, 8, I, "float_min"},
                  {A::VT_FLOAT_MAX, 8, I, "float_max"},
                  {A::VT_BUFFER, 4, C, "buffer"},
                  {A::VT_SHAPE, 4, S, "shape"}});
      mark_string(map, a->name(), S, V, w + " name");
      mark_vector(map, a->shape(), C, C, w + " shape");
    }
  }

  if (const auto* ops = m->operators()) {
    // The operator list must be the decoder's schedule, field for field.
    mark_vector(map, ops, C, S, "operators");
    for (flatbuffers::uoffset_t i = 0; i < ops->size(); ++i) {
      const fb::Operator* o = ops->Get(i);
      const std::string w = "operator " + std::to_string(i);
      using O = fb::Operator;
      mark_table(map, o, w, S,
                 {{O::VT_KIND, 1, C, "kind"},
                  {O::VT_NAME, 4, S, "name"},
                  {O::VT_LAYER, 4, C, "layer"},
                  {O::VT_INPUTS, 4, S, "inputs"},
                  {O::VT_OUTPUTS, 4, S, "outputs"},
                  {O::VT_DUMPS_ONLY, 1, C, "dumps_only"},
                  {O::VT_CONSTANTS, 4, S, "constants"}});
      mark_string(map, o->name(), S, C, w + " name");
      mark_vector(map, o->inputs(), C, C, w + " inputs");
      mark_vector(map, o->outputs(), C, C, w + " outputs");
      mark_vector(map, o->constants(), C, C, w + " constants");
    }
  }

  if (const fb::Calibration* cal = m->calibration()) {
    using K = fb::Calibration;
    // Read by the runtime: the storage bits of attention Q/K and of the box branch's hidden
    // activations (so the table's structure is read too); the rest is provenance.
    mark_table(map, cal, "calibration", S,
               {{K::VT_METHOD, 4, I, "method"},
                {K::VT_FRAMES, 4, I, "frames"},
                {K::VT_DATA_HASH, 8, I, "data_hash"},
                {K::VT_INT16_TENSORS, 4, I, "int16_tensors"},
                {K::VT_SMOOTHING, 1, V, "smoothing"},
                {K::VT_QK_BITS, 4, C, "qk_bits"},
                {K::VT_REG_HIDDEN_BITS, 4, C, "reg_hidden_bits"},
                {K::VT_TOKEN_WEIGHT_BITS, 4, C, "token_weight_bits"},
                {K::VT_SMOOTHING_ALPHA, 8, I, "smoothing_alpha"}});
    mark_string(map, cal->method(), I, I, "calibration.method");
    if (const auto* names = cal->int16_tensors()) {
      mark_vector(map, names, I, I, "calibration.int16_tensors");
      for (const auto* s : *names) mark_string(map, s, I, I, "calibration.int16_tensors[]");
    }
  }
  return map;
}

// The number of distinct tensor data vectors of a (verified) model.
size_t distinct_tensor_data(const uint8_t* buf) {
  std::set<const void*> seen;
  for (const fb::Tensor* t : *fb::GetModel(buf)->tensors())
    if (t->data()) seen.insert(t->data());
  return seen.size();
}

// ---- tests ----------------------------------------------------------------------------------

TEST(ModelLoader, RealModelLoads) {
  REQUIRE_CASE();
  MappedFile f;
  std::string err;
  ASSERT_TRUE(f.open(the_case().model_path, &err)) << err;
  Model m;
  ASSERT_TRUE(m.load(f.data(), f.size(), &err)) << err;
  EXPECT_EQ(m.config().frames, 2);
  EXPECT_EQ(m.cameras(), 6);
  EXPECT_GT(m.arena_size(), 0u);
  EXPECT_EQ(Session::required_arena_bytes(m, 2) - Session::required_arena_bytes(m, 1),
            round_up(m.scratch_per_worker(), 64));
  // A copy at another 64-byte aligned address loads the same.
  GuardedBuffer g(the_case().bytes.size());
  const uint8_t* p = g.place(the_case().bytes.data(), the_case().bytes.size());
  Model m2;
  ASSERT_TRUE(m2.load(p, the_case().bytes.size(), &err)) << err;
  EXPECT_EQ(m2.arena_size(), m.arena_size());
  // And decodes the frame.
  const Outcome o = decode(p, the_case().bytes.size());
  EXPECT_TRUE(o.error.empty()) << o.error;
}

TEST(ModelLoader, MissingFile) {
  MappedFile f;
  std::string err;
  EXPECT_FALSE(f.open("/nonexistent/model.vdet", &err));
  EXPECT_NE(err.find("cannot open"), std::string::npos) << err;
  Model m;
  EXPECT_FALSE(m.load(nullptr, 0, &err));
  EXPECT_NE(err.find("no model data"), std::string::npos) << err;
}

// The end of the last byte any object of the file claims: what follows is alignment padding
// (the converter pads the file to a multiple of 64 bytes), and cutting it off changes nothing.
size_t used_end(const ByteMap& map) {
  size_t e = map.size();
  while (e > 0 && map.role(e - 1) == Role::kUnmapped) --e;
  return e;
}

// Every length near the start and the end, and a strided sample in between: refused, with
// "file too small" below 8 bytes and "corrupt model file" above, unless only trailing padding
// was cut (then the model is whole and loads).
TEST(ModelLoader, TruncatedFilesAreRefused) {
  REQUIRE_CASE();
  const std::vector<uint8_t>& b = the_case().bytes;
  const size_t n = b.size();
  const size_t whole = used_end(map_model(b.data(), n));
  std::set<size_t> lengths;
  for (size_t l = 0; l < std::min<size_t>(n, 2048); ++l) lengths.insert(l);
  for (size_t l = n > 2048 ? n - 2048 : 0; l < n; ++l) lengths.insert(l);
  for (size_t l = 0; l < n; l += 61) lengths.insert(l);
  GuardedBuffer g(n);
  int failures = 0;
  long refused = 0;
  for (size_t l : lengths) {
    describe("the first %zu bytes of the model", l);
    const uint8_t* p = g.place(b.data(), l);
    Model m;
    std::string err;
    const bool ok = m.load(p, l, &err);
    if (l >= whole) {
      if (!ok && ++failures <= 10)
        ADD_FAILURE() << "cutting " << n - l << " bytes of trailing padding: " << err;
      continue;
    }
    ++refused;
    const char* want = l < 8 ? "file too small" : "corrupt model file";
    if (ok || !one_line(err) || err.find(want) == std::string::npos) {
      if (++failures <= 10)
        ADD_FAILURE() << "truncated to " << l << " of " << n << " bytes: "
                      << (ok ? "loaded" : err) << " (expected \"" << want << "\")";
    }
  }
  describe("%s", "nothing");
  EXPECT_EQ(failures, 0) << "of " << lengths.size() << " lengths";
  EXPECT_GT(refused, 4000);
  std::printf("  %ld truncations refused; the last %zu bytes are padding\n", refused, n - whole);
}

TEST(ModelLoader, WrongFileIdentifier) {
  REQUIRE_CASE();
  std::vector<uint8_t> b = the_case().bytes;
  GuardedBuffer g(b.size());
  for (const char* id : {"VDEU", "vdet", "\0\0\0\0", "TFL3"}) {
    std::memcpy(b.data() + 4, id, 4);
    Model m;
    std::string err;
    EXPECT_FALSE(m.load(g.place(b.data(), b.size()), b.size(), &err)) << id;
    EXPECT_NE(err.find("file identifier"), std::string::npos) << err;
  }
  // A text file, and zeros.
  const std::string text(4096, 'x');
  Model m;
  std::string err;
  EXPECT_FALSE(m.load(g.place(reinterpret_cast<const uint8_t*>(text.data()), text.size()),
                      text.size(), &err));
  EXPECT_NE(err.find("not a vedet model"), std::string::npos) << err;
  const std::vector<uint8_t> zeros(4096, 0);
  EXPECT_FALSE(m.load(g.place(zeros.data(), zeros.size()), zeros.size(), &err));
  EXPECT_NE(err.find("not a vedet model"), std::string::npos) << err;
}

// The byte offset of the root table's schema_version field.
size_t schema_version_offset(const std::vector<uint8_t>& b) {
  const fb::Model* m = fb::GetModel(b.data());
  const auto fo = as_table(m)->GetOptionalFieldOffset(fb::Model::VT_SCHEMA_VERSION);
  if (!fo) return 0;
  return static_cast<size_t>(reinterpret_cast<const uint8_t*>(m) + fo - b.data());
}

// The attention's key tile is part of the definition of every output: a file that asks for
// another tile than the runtime computes is refused, whatever the value.
TEST(ModelLoader, OtherAttentionKeyTilesAreRefused) {
  REQUIRE_CASE();
  std::vector<uint8_t> b = the_case().bytes;
  const fb::Model* fm = fb::GetModel(b.data());
  ASSERT_EQ(fm->attention_key_tile(), 256);
  const auto fo = as_table(fm)->GetOptionalFieldOffset(fb::Model::VT_ATTENTION_KEY_TILE);
  ASSERT_NE(fo, 0) << "the model stores no attention_key_tile";
  const size_t at = static_cast<size_t>(reinterpret_cast<const uint8_t*>(fm) + fo - b.data());
  GuardedBuffer g(b.size());
  for (int32_t bad : {0, 1, 128, 255, 257, 512, -256, INT32_MAX}) {
    std::memcpy(b.data() + at, &bad, 4);
    Model m;
    std::string err;
    EXPECT_FALSE(m.load(g.place(b.data(), b.size()), b.size(), &err)) << bad;
    EXPECT_NE(err.find("key tiles of " + std::to_string(bad)), std::string::npos) << err;
    EXPECT_TRUE(one_line(err));
  }
}

TEST(ModelLoader, SchemaVersionFromTheFutureIsRefused) {
  REQUIRE_CASE();
  std::vector<uint8_t> b = the_case().bytes;
  const size_t at = schema_version_offset(b);
  ASSERT_NE(at, 0u) << "the model stores no schema_version";
  uint32_t v;
  std::memcpy(&v, b.data() + at, 4);
  ASSERT_EQ(v, kSchemaVersion);
  GuardedBuffer g(b.size());
  for (uint32_t bad : {kSchemaVersion + 1, kSchemaVersion + 100, 0xffffffffu, 0u}) {
    std::memcpy(b.data() + at, &bad, 4);
    Model m;
    std::string err;
    EXPECT_FALSE(m.load(g.place(b.data(), b.size()), b.size(), &err)) << bad;
    EXPECT_NE(err.find("schema version"), std::string::npos) << err;
    EXPECT_NE(err.find(std::to_string(bad)), std::string::npos) << err;
    EXPECT_TRUE(one_line(err));
  }
  // Restored, it loads again.
  std::memcpy(b.data() + at, &v, 4);
  Model m;
  std::string err;
  EXPECT_TRUE(m.load(g.place(b.data(), b.size()), b.size(), &err)) << err;
}

// The operator list, patched in place: each change is refused with one line saying what.
TEST(ModelLoader, OperatorListIsVerified) {
  REQUIRE_CASE();
  const std::vector<uint8_t>& orig = the_case().bytes;
  const fb::Model* m0 = fb::GetModel(orig.data());
  ASSERT_NE(m0->operators(), nullptr);
  const auto* ops = m0->operators();
  auto at = [&](const void* p) {
    return static_cast<size_t>(static_cast<const uint8_t*>(p) - orig.data());
  };
  // Operator 0 writes the features; the first operator with inputs reads what earlier ones wrote.
  const fb::Operator* first = ops->Get(0);
  ASSERT_GT(first->outputs()->size(), 0u);
  flatbuffers::uoffset_t reader = 0;
  while (reader < ops->size() && ops->Get(reader)->inputs()->size() == 0) ++reader;
  ASSERT_LT(reader, ops->size());
  const fb::Operator* r = ops->Get(reader);
  const int32_t nbuf = static_cast<int32_t>(m0->memory()->buffers()->size());
  const int32_t last_buffer = nbuf - 1;  // "order": written by the decode only
  struct Patch {
    const char* what;
    size_t offset;
    int32_t value;
    const char* expect;
  };
  const std::vector<Patch> patches = {
      {"input index out of range", at(r->inputs()->data()), nbuf, "out of range"},
      {"negative output index", at(first->outputs()->data()), -1, "out of range"},
      {"read before written", at(r->inputs()->data()), last_buffer, "before any operator writes it"},
      {"use outside the lifetime", at(first->outputs()->data()), last_buffer,
       "outside its lifetime"},
  };
  GuardedBuffer g(orig.size());
  for (const Patch& p : patches) {
    std::vector<uint8_t> b = orig;
    std::memcpy(b.data() + p.offset, &p.value, 4);
    Model m;
    std::string err;
    EXPECT_FALSE(m.load(g.place(b.data(), b.size()), b.size(), &err)) << p.what;
    EXPECT_NE(err.find(p.expect), std::string::npos) << p.what << ": " << err;
    EXPECT_NE(err.find("operator"), std::string::npos) << p.what << ": " << err;
    EXPECT_TRUE(one_line(err)) << p.what;
  }
  // A valid graph that is not the decoder's schedule: layer 0's operator "x0" renamed.
  {
    std::vector<uint8_t> b = orig;
    const fb::Operator* o = nullptr;
    for (const fb::Operator* x : *ops)
      if (x->name()->str() == "x0") o = x;
    ASSERT_NE(o, nullptr);
    b[at(o->name()->data())] = 'y';
    Model m;
    std::string err;
    EXPECT_FALSE(m.load(g.place(b.data(), b.size()), b.size(), &err));
    EXPECT_NE(err.find("is not the decoder's operator x0"), std::string::npos) << err;
    EXPECT_TRUE(one_line(err));
  }
  // Unpatched, it loads.
  Model m;
  std::string err;
  EXPECT_TRUE(m.load(g.place(orig.data(), orig.size()), orig.size(), &err)) << err;
}

// The operators' constants (indices into the tensors), patched in place: an index out of
// range, an index naming another tensor, a list one too short, and a tensor no operator reads.
TEST(ModelLoader, OperatorConstantsAreVerified) {
  REQUIRE_CASE();
  const std::vector<uint8_t>& orig = the_case().bytes;
  const fb::Model* m0 = fb::GetModel(orig.data());
  auto at = [&](const void* p) {
    return static_cast<size_t>(static_cast<const uint8_t*>(p) - orig.data());
  };
  const auto* ts = m0->tensors();
  int32_t query_points = -1;
  for (flatbuffers::uoffset_t i = 0; i < ts->size(); ++i)
    if (ts->Get(i)->name()->str() == "query_points") query_points = static_cast<int32_t>(i);
  ASSERT_GE(query_points, 0);
  // Operator 0 quantises the features: it reads valid_cells and (a smoothed model) token_smooth.
  const fb::Operator* first = m0->operators()->Get(0);
  ASSERT_EQ(first->constants()->size(), 2u);
  ASSERT_EQ(ts->Get(first->constants()->Get(0))->name()->str(), "valid_cells");
  ASSERT_EQ(ts->Get(first->constants()->Get(1))->name()->str(), "token_smooth");
  const size_t list = at(first->constants()->data());
  const size_t length = list - 4;  // a flatbuffers vector's element count precedes its data
  const int32_t ntensors = static_cast<int32_t>(ts->size());
  struct Patch {
    const char* what;
    std::vector<std::pair<size_t, int32_t>> values;
    const char* expect;
  };
  const size_t smoothing = [&] {
    const auto* cal = reinterpret_cast<const flatbuffers::Table*>(m0->calibration());
    const auto fo = cal->GetOptionalFieldOffset(fb::Calibration::VT_SMOOTHING);
    return fo ? at(m0->calibration()) + fo : size_t(0);
  }();
  ASSERT_NE(smoothing, 0u);
  const std::vector<Patch> patches = {
      {"constant index out of range", {{list, ntensors}}, "constant index"},
      {"negative constant index", {{list, -1}}, "out of range"},
      {"an index naming another tensor", {{list, query_points}},
       "constant 0 is tensor query_points, the decoder's schedule reads valid_cells there"},
      {"a list one too short", {{length, 1}}, "lists 1 constants, the decoder's schedule 2"},
  };
  GuardedBuffer g(orig.size());
  for (const Patch& p : patches) {
    std::vector<uint8_t> b = orig;
    for (const auto& [off, v] : p.values) std::memcpy(b.data() + off, &v, 4);
    Model m;
    std::string err;
    EXPECT_FALSE(m.load(g.place(b.data(), b.size()), b.size(), &err)) << p.what;
    EXPECT_NE(err.find(p.expect), std::string::npos) << p.what << ": " << err;
    EXPECT_NE(err.find("operator"), std::string::npos) << p.what << ": " << err;
    EXPECT_TRUE(one_line(err)) << p.what;
  }
  // Smoothing off and operator 0's list shortened to match: token_smooth is read by nobody.
  {
    std::vector<uint8_t> b = orig;
    b[smoothing] = 0;
    const int32_t one = 1;
    std::memcpy(b.data() + length, &one, 4);
    Model m;
    std::string err;
    EXPECT_FALSE(m.load(g.place(b.data(), b.size()), b.size(), &err));
    EXPECT_NE(err.find("tensor token_smooth is read by no operator"), std::string::npos) << err;
    EXPECT_TRUE(one_line(err));
  }
  Model m;
  std::string err;
  EXPECT_TRUE(m.load(g.place(orig.data(), orig.size()), orig.size(), &err)) << err;
}

// A file of an older layout says to convert again, in one line.
TEST(ModelLoader, SchemaVersionFromThePastSaysToReconvert) {
  REQUIRE_CASE();
  std::vector<uint8_t> b = the_case().bytes;
  const size_t at = schema_version_offset(b);
  ASSERT_NE(at, 0u) << "the model stores no schema_version";
  GuardedBuffer g(b.size());
  ASSERT_GT(kOldestSchemaVersion, 1u);
  for (uint32_t old = 1; old < kOldestSchemaVersion; ++old) {
    std::memcpy(b.data() + at, &old, 4);
    Model m;
    std::string err;
    EXPECT_FALSE(m.load(g.place(b.data(), b.size()), b.size(), &err)) << old;
    EXPECT_NE(err.find("schema version " + std::to_string(old)), std::string::npos) << err;
    EXPECT_NE(err.find("older vedet-convert"), std::string::npos) << err;
    EXPECT_NE(err.find("convert the checkpoint again"), std::string::npos) << err;
    EXPECT_TRUE(one_line(err));
  }
}

TEST(ModelLoader, MisalignedBufferIsRefused) {
  REQUIRE_CASE();
  const std::vector<uint8_t>& b = the_case().bytes;
  std::unique_ptr<uint8_t, decltype(&std::free)> mem(
      static_cast<uint8_t*>(std::aligned_alloc(64, round_up(b.size() + 64, 64))), &std::free);
  ASSERT_TRUE(mem);
  for (size_t shift : {1, 4, 8, 16, 32, 63}) {
    std::memcpy(mem.get() + shift, b.data(), b.size());
    Model m;
    std::string err;
    EXPECT_FALSE(m.load(mem.get() + shift, b.size(), &err)) << shift;
    EXPECT_NE(err.find("aligned"), std::string::npos) << err;
  }
  std::memcpy(mem.get(), b.data(), b.size());
  Model m;
  std::string err;
  EXPECT_TRUE(m.load(mem.get(), b.size(), &err)) << err;
}

// One well-formed change of a value the loader checks, with the message it must give.
class SemanticCorruption {
 public:
  SemanticCorruption() : b_(the_case().bytes), g_(b_.size()) {}

  const fb::Model* model() const { return fb::GetModel(b_.data()); }
  const fb::Tensor* tensor(const std::string& name) const {
    for (const fb::Tensor* t : *model()->tensors())
      if (t->name() && t->name()->str() == name) return t;
    return nullptr;
  }
  // Offset in the file of something inside it.
  size_t at(const void* p) const {
    return static_cast<size_t>(static_cast<const uint8_t*>(p) - b_.data());
  }
  // Offset of a table's scalar field (0 when it is absent, i.e. has its default value).
  size_t field(const void* table, flatbuffers::voffset_t slot) const {
    const auto fo = as_table(table)->GetOptionalFieldOffset(slot);
    return fo ? at(table) + fo : 0;
  }
  template <class T>
  T get(size_t off) const {
    T v;
    std::memcpy(&v, b_.data() + off, sizeof v);
    return v;
  }
  // Loads the file with the value at `off` replaced; expects a failure whose message contains
  // `want`, then restores the value.
  template <class T>
  void expect_refused(size_t off, T value, const std::string& want, const char* what) {
    ASSERT_NE(off, 0u) << what << ": field not stored";
    std::vector<uint8_t> saved(b_.begin() + off, b_.begin() + off + sizeof(T));
    std::memcpy(b_.data() + off, &value, sizeof value);
    Model m;
    std::string err;
    EXPECT_FALSE(m.load(g_.place(b_.data(), b_.size()), b_.size(), &err)) << what;
    EXPECT_NE(err.find(want), std::string::npos) << what << ": \"" << err << "\"";
    EXPECT_TRUE(one_line(err)) << what;
    std::memcpy(b_.data() + off, saved.data(), saved.size());
  }

 private:
  std::vector<uint8_t> b_;
  GuardedBuffer g_;
};

TEST(ModelLoader, CheckedValuesAreRefusedWithTheirReason) {
  REQUIRE_CASE();
  SemanticCorruption c;
  const fb::Model* m = c.model();
  {
    const fb::Camera* cam = m->rig()->cameras()->Get(2);
    const size_t t = c.at(cam->cam2lidar()->Data() + 3);
    c.expect_refused(t, c.get<double>(t) + 0.25, "rig: hash mismatch", "camera 2's x offset");
    const size_t k = c.at(cam->intrinsic()->Data());
    c.expect_refused(k, c.get<double>(k) * 1.001, "rig: hash mismatch", "camera 2's fx");
    const size_t h = c.field(m->rig(), fb::Rig::VT_HASH);
    c.expect_refused(h, c.get<uint64_t>(h) ^ 1, "rig: hash mismatch", "the rig's hash");
    const size_t fh = c.field(m->rig(), fb::Rig::VT_FEAT_H);
    c.expect_refused(fh, c.get<int32_t>(fh) + 1, "model rig:", "feat_h");
  }
  {
    const fb::ModelConfig* cfg = m->config();
    c.expect_refused(c.field(cfg, fb::ModelConfig::VT_NUM_HEADS), int32_t(3), "num_heads",
                     "3 heads for 32 channels");
    c.expect_refused(c.field(cfg, fb::ModelConfig::VT_FRAMES), int32_t(3), "frames",
                     "3 frames");
    c.expect_refused(c.field(cfg, fb::ModelConfig::VT_EMBED_DIMS), int32_t(1) << 20,
                     "model configuration", "embed_dims 2^20");
    c.expect_refused(c.field(cfg, fb::ModelConfig::VT_NUM_QUERY), int32_t(1) << 30,
                     "model configuration", "num_query 2^30");
    c.expect_refused(c.field(cfg, fb::ModelConfig::VT_FFN_DIMS), cfg->ffn_dims() * 2,
                     "buffer ffn_hidden does not match", "twice the FFN width");
    // A longer list of hidden layers (its length field patched: the Verifier accepts the bytes
    // that follow as entries) is refused before the schedule names their constants.
    ASSERT_TRUE(cfg->reg_hidden_dims());
    const size_t reg_len = c.at(cfg->reg_hidden_dims()->Data()) - 4;
    c.expect_refused(reg_len, uint32_t(17), "more than 16 hidden layers",
                     "17 box-branch hidden layers");
  }
  {
    const fb::Tensor* v = c.tensor("valid_cells");
    ASSERT_TRUE(v);
    const size_t first = c.at(v->data()->Data());
    c.expect_refused(first + 4, c.get<int32_t>(first), "valid_cells",
                     "a repeated valid cell");
    c.expect_refused(first, int32_t(-1), "valid_cells", "a negative valid cell");
    const fb::Tensor* q = c.tensor("query_points");
    ASSERT_TRUE(q);
    c.expect_refused(c.at(q->shape()->Data()), int64_t(q->shape()->Get(0) + 1),
                     "tensor query_points has shape", "query_points with a row too many");
    c.expect_refused(c.at(q->shape()->Data()), int64_t(1) << 40, "tensor query_points has shape",
                     "query_points declaring 2^40 rows");
    c.expect_refused(c.at(q->data()->Data()) + 8, std::numeric_limits<float>::quiet_NaN(),
                     "query_points: non-finite", "a NaN query point");
    const fb::Tensor* bias = c.tensor("l0.ffn1.b");
    ASSERT_TRUE(bias);
    c.expect_refused(c.at(bias->data()->Data()) + 4, int32_t(1) << 30, "bias out of range",
                     "an FFN bias of 2^30");
    ASSERT_EQ(bias->dtype(), fb::DType::Int32);
    c.expect_refused(c.field(bias, fb::Tensor::VT_DTYPE), fb::DType::Float32,
                     "is float32, expected int32", "a bias stored as float32");
    // Weight ranges the SIMD kernels' exact int32 partial sums rely on.
    const fb::Tensor* w8 = c.tensor("pe.l1.w");
    ASSERT_TRUE(w8);
    ASSERT_EQ(w8->dtype(), fb::DType::Int8);
    c.expect_refused(c.at(w8->data()->Data()) + 5, int8_t(-128), "int8 weight -128",
                     "an int8 weight of -128");
    const fb::Tensor* w16 = c.tensor("l0.ffn1.w");
    ASSERT_TRUE(w16);
    ASSERT_EQ(w16->dtype(), fb::DType::Int16) << "the fixture converts with --int16 query-weights";
    c.expect_refused(c.at(w16->data()->Data()) + 6, int16_t(2048), "outside [-2047, 2047]",
                     "an int16 weight of 2048");
    c.expect_refused(c.at(w16->data()->Data()) + 6, int16_t(-2048), "outside [-2047, 2047]",
                     "an int16 weight of -2048");
    const size_t name = c.at(c.tensor("query_pos")->name()->Data());
    c.expect_refused(name, 'Q', "lacks tensor query_pos", "query_pos renamed");
  }
  {
    const fb::MemoryPlan* plan = m->memory();
    const size_t arena = c.field(plan, fb::MemoryPlan::VT_ARENA_SIZE);
    c.expect_refused(arena, c.get<uint64_t>(arena) / 2, "memory plan:", "half the arena");
    // Absurd sizes are refused by arithmetic against the configuration (nothing is allocated
    // by load(); Session::init allocates only the verified plan's arena).
    c.expect_refused(arena, uint64_t(100) << 30, "memory plan: an arena of 107374182400 bytes, but its buffers end at", "a 100 GiB arena");
    c.expect_refused(arena, c.get<uint64_t>(arena) + 64, "but its buffers end at",
                     "64 bytes more arena than the buffers reach");
    c.expect_refused(arena, ~uint64_t(0), "memory plan:", "an arena of 2^64 - 1 bytes");
    const size_t scratch = c.field(plan, fb::MemoryPlan::VT_SCRATCH_SIZE);
    c.expect_refused(scratch, c.get<uint64_t>(scratch) + 64, "scratch size",
                     "64 more bytes of scratch");
    const fb::ArenaBuffer* q = plan->buffers()->Get(kBufQ);
    const fb::ArenaBuffer* k = plan->buffers()->Get(kBufKSelf);
    c.expect_refused(c.field(q, fb::ArenaBuffer::VT_OFFSET), k->offset(), "overlap",
                     "q placed on k_self");
    c.expect_refused(c.field(q, fb::ArenaBuffer::VT_OFFSET), q->offset() + 1, "alignment",
                     "q misaligned");
    c.expect_refused(c.field(q, fb::ArenaBuffer::VT_SIZE), q->size() + 64, "buffer q",
                     "q larger than the decoder's");
    c.expect_refused(c.field(q, fb::ArenaBuffer::VT_SIZE), uint64_t(1) << 40, "buffer q",
                     "a 1 TiB buffer");
    c.expect_refused(c.field(q, fb::ArenaBuffer::VT_OFFSET), uint64_t(1) << 62,
                     "past the end of the arena", "q at offset 2^62");
  }
  {
    const fb::Calibration* cal = m->calibration();
    ASSERT_EQ(cal->reg_hidden_bits(), 16) << "the fixture converts with the default box-hidden";
    const size_t rb = c.field(cal, fb::Calibration::VT_REG_HIDDEN_BITS);
    c.expect_refused(rb, int32_t(12), "box-branch hidden activation bits must be 8 or 16",
                     "reg_hidden_bits 12");
    c.expect_refused(rb, int32_t(8), "buffer reg_a does not match", "reg_hidden_bits 8");
    ASSERT_EQ(cal->token_weight_bits(), 16) << "the fixture converts with --int16 token-weights";
    const size_t tb = c.field(cal, fb::Calibration::VT_TOKEN_WEIGHT_BITS);
    c.expect_refused(tb, int32_t(12), "token weight bits must be 8 or 16", "token_weight_bits 12");
    c.expect_refused(tb, int32_t(8), "lacks tensor l0.cross.k.w", "token_weight_bits 8");
    ASSERT_TRUE(cal->smoothing()) << "the fixture converts with --smooth";
    const fb::Tensor* sm = c.tensor("token_smooth");
    ASSERT_TRUE(sm);
    c.expect_refused(c.at(sm->data()->Data()) + 4 * 3, 0.0f, "token_smooth: factor outside",
                     "a smoothing factor of 0");
    c.expect_refused(c.at(sm->data()->Data()) + 4 * 5, std::numeric_limits<float>::quiet_NaN(),
                     "token_smooth: factor outside", "a NaN smoothing factor");
    const size_t qb = c.field(cal, fb::Calibration::VT_QK_BITS);
    c.expect_refused(qb, int32_t(9), "attention query/key bits must be 8 or 13", "qk_bits 9");
  }
  {
    for (const fb::Activation* a : *m->activations())
      if (a->name()->str() == "features") {
        const size_t s = c.field(a, fb::Activation::VT_SCALE);
        c.expect_refused(s, 0.0, "invalid scale", "features scale 0");
        c.expect_refused(s, std::numeric_limits<double>::infinity(), "invalid scale",
                         "features scale inf");
      }
  }
}

// The activations that live in the arena (the operators' stages): buffer and shape patched.
TEST(ModelLoader, ActivationInstancesAreVerified) {
  REQUIRE_CASE();
  SemanticCorruption c;
  const fb::Model* m = c.model();
  const fb::Activation* q = nullptr;  // layer 1's self-attention query, in buffer q
  const fb::Activation* inner = nullptr;  // calibrated, but only inside a kernel
  for (const fb::Activation* a : *m->activations()) {
    if (a->name()->str() == "l1.self.q") q = a;
    if (a->name()->str() == "pe.pre0") inner = a;  // the PE MLP's first pre-activation
  }
  ASSERT_TRUE(q && inner);
  EXPECT_EQ(q->buffer(), kBufQ);
  ASSERT_TRUE(q->shape());
  ASSERT_EQ(q->shape()->size(), 2u);
  EXPECT_EQ(q->shape()->Get(0), m->config()->num_query());
  EXPECT_EQ(q->shape()->Get(1), m->config()->embed_dims());
  EXPECT_EQ(inner->buffer(), -1);
  EXPECT_EQ(inner->shape(), nullptr);
  const size_t b = c.field(q, fb::Activation::VT_BUFFER);
  c.expect_refused(b, int32_t(kBufKSelf), "activation l1.self.q is not the one operator self.q writes",
                   "l1.self.q in buffer k_self");
  c.expect_refused(b, int32_t(kNumBuffers), "buffer index", "a buffer index out of range");
  c.expect_refused(b, int32_t(-2), "buffer index", "a buffer index of -2");
  c.expect_refused(c.at(q->shape()->Data()), int64_t(q->shape()->Get(0) + 1),
                   "is not the one operator self.q writes", "a row too many");
  const size_t dt = c.field(q, fb::Activation::VT_DTYPE);
  if (q->dtype() == fb::DType::Int8)
    c.expect_refused(dt, fb::DType::Int16, "is not the one operator", "int16 instead of int8");
  else
    c.expect_refused(dt, fb::DType::Int8, "is not the one operator", "int8 instead of int16");
}

// Corrupted bytes: every byte of the first 4 KiB, a strided sample of the whole file, and every
// byte of the flatbuffer's structure wherever it is (root offset, identifier, vtables, offsets
// to vtables and sub-objects, vector and string lengths) and of the values compared exactly.
// Each is flipped and overwritten; load() must never crash and, when it fails, say why in one
// line. Changes to structure or exactly-checked values must be refused or leave a model that
// decodes the frame exactly as before; changes elsewhere (tensor payload, values checked by
// range only, parts nobody reads) may load.
TEST(ModelLoader, CorruptedBytesAreRefusedOrHarmless) {
  REQUIRE_CASE();
  const std::vector<uint8_t>& orig = the_case().bytes;
  const size_t n = orig.size();
  GuardedBuffer g(n);
  uint8_t* p = g.place(orig.data(), n);
  const ByteMap map = map_model(p, n);
  const Outcome baseline = decode(p, n);
  ASSERT_TRUE(baseline.error.empty()) << baseline.error;

  std::vector<size_t> positions;
  for (size_t i = 0; i < n; ++i)
    if (i < 4096 || i % 53 == 0 || must_fail_or_be_equivalent(map.role(i))) positions.push_back(i);

  struct Count {
    long tried = 0, refused = 0, loaded = 0;
  };
  Count by_role[7];
  long equivalent = 0, problems = 0;
  // Problems grouped by what the byte is, with the first example of each.
  std::map<std::string, std::pair<long, std::string>> by_owner;
  auto problem = [&](size_t i, uint8_t from, uint8_t to, const std::string& what) {
    ++problems;
    char head[64];
    std::snprintf(head, sizeof head, "byte %zu 0x%02x -> 0x%02x: ", i, from, to);
    auto& e = by_owner[std::string(role_name(map.role(i))) + ": " + map.owner(i)];
    if (e.first++ == 0) e.second = head + what;
  };
  // VEDET_INT8_VERBOSE=1: list the changes of structure that load.
  const bool verbose = std::getenv("VEDET_INT8_VERBOSE") != nullptr;
  const size_t distinct_data = distinct_tensor_data(p);
  std::set<std::string> aliased;
  std::set<std::string> messages;
  size_t longest = 0;
  std::string longest_example;
  for (size_t i : positions) {
    const uint8_t o = p[i];
    std::set<uint8_t> values;
    for (uint8_t v : {uint8_t(o ^ 0x01), uint8_t(o ^ 0x10), uint8_t(o ^ 0x40), uint8_t(o ^ 0x80),
                      uint8_t(o ^ 0xff), uint8_t(0x00)})
      if (v != o) values.insert(v);
    const Role role = map.role(i);
    Count& cnt = by_role[static_cast<int>(role)];
    for (uint8_t v : values) {
      describe("byte %zu changed from 0x%02x to 0x%02x", i, o, v);
      p[i] = v;
      Model m;
      std::string err;
      const bool ok = m.load(p, n, &err);
      ++cnt.tried;
      if (!ok) {
        ++cnt.refused;
        if (const auto r = one_line(err); !r) problem(i, o, v, r.message());
        messages.insert(err.substr(0, 40));
        if (err.size() > longest) {
          longest = err.size();
          longest_example = map.owner(i) + ": " + err.substr(0, 120) + "...";
        }
      } else {
        ++cnt.loaded;
        // A model that loads has a sane arena.
        const uint64_t need = Session::required_arena_bytes(m, 2);
        if (need < m.arena_size() || need > (uint64_t(1) << 41))
          problem(i, o, v, "loads with required_arena_bytes " + std::to_string(need));
        if (must_fail_or_be_equivalent(role)) {
          const Outcome out = decode(p, n);
          if (same(out, baseline)) {
            ++equivalent;
            if (verbose)
              std::printf("  loads, decodes as the original: byte %zu 0x%02x -> 0x%02x (%s: %s)\n",
                          i, o, v, role_name(role), map.owner(i).c_str());
          }
          else if (distinct_tensor_data(p) < distinct_data)
            aliased.insert(map.owner(i));
          else
            problem(i, o, v,
                    !out.error.empty() ? "the model loads, but the frame fails: " + out.error
                    : out.config != baseline.config
                        ? "the model loads with another configuration: " + out.config +
                              "instead of " + baseline.config
                        : "the model loads and decodes the frame differently (" +
                              std::to_string(out.dets.size()) + " detections, the original " +
                              std::to_string(baseline.dets.size()) + ")");
        }
      }
      p[i] = o;
    }
  }
  describe("%s", "nothing");
  for (const auto& [owner, e] : by_owner)
    ADD_FAILURE() << e.first << " change(s) of " << owner << ", e.g. " << e.second;
  EXPECT_EQ(problems, 0);
  long tried = 0;
  for (int r = 0; r < 7; ++r) {
    tried += by_role[r].tried;
    if (by_role[r].tried)
      std::printf("  %-15s %7ld changes: %7ld refused, %6ld loaded\n",
                  role_name(static_cast<Role>(r)), by_role[r].tried, by_role[r].refused,
                  by_role[r].loaded);
  }
  std::printf("  %ld changes at %zu positions of %zu bytes; %ld changes of structure that load "
              "decode exactly as the original; %zu distinct message beginnings\n",
              tried, positions.size(), n, equivalent, messages.size());
  // A tensor's data offset moved onto another tensor's data of the same size and alignment
  // gives a well-formed file: like a change of payload, only a checksum could tell.
  for (const std::string& a : aliased)
    std::printf("  note: loads with the data of another tensor: %s\n", a.c_str());
  if (longest > 1000)
    std::printf("  note: the longest message has %zu characters (%s)\n", longest,
                longest_example.c_str());
  // Header bytes never load.
  EXPECT_EQ(by_role[static_cast<int>(Role::kHeader)].loaded, 0);
}

// ---- session --------------------------------------------------------------------------------

struct Loaded {
  std::unique_ptr<GuardedBuffer> buf;
  Model model;
  Motion motion;
};

std::unique_ptr<Loaded> load_real() {
  auto l = std::make_unique<Loaded>();
  const std::vector<uint8_t>& b = the_case().bytes;
  l->buf.reset(new GuardedBuffer(b.size()));
  const uint8_t* p = l->buf->place(b.data(), b.size());
  std::string err;
  if (!l->model.load(p, b.size(), &err)) {
    ADD_FAILURE() << err;
    return nullptr;
  }
  l->motion = load_case_motion(l->model);
  return l;
}

struct AlignedMem {
  explicit AlignedMem(size_t n) : p(static_cast<uint8_t*>(std::aligned_alloc(64, round_up(n + 64, 64)))) {}
  ~AlignedMem() { std::free(p); }
  AlignedMem(const AlignedMem&) = delete;
  AlignedMem& operator=(const AlignedMem&) = delete;
  uint8_t* p;
};

TEST(SessionInit, ArenaOneByteTooSmall) {
  REQUIRE_CASE();
  auto l = load_real();
  ASSERT_TRUE(l);
  for (int threads : {1, 2}) {
    const uint64_t need = Session::required_arena_bytes(l->model, threads);
    AlignedMem arena(need);
    Session s;
    std::string err;
    EXPECT_FALSE(s.init(l->model, SessionOptions{threads, arena.p, need - 1}, &err));
    EXPECT_NE(err.find("arena too small"), std::string::npos) << err;
    EXPECT_NE(err.find(std::to_string(need)), std::string::npos) << err;
    Session ok;
    EXPECT_TRUE(ok.init(l->model, SessionOptions{threads, arena.p, need}, &err)) << err;
  }
}

TEST(SessionInit, MisalignedArena) {
  REQUIRE_CASE();
  auto l = load_real();
  ASSERT_TRUE(l);
  const uint64_t need = Session::required_arena_bytes(l->model, 1);
  AlignedMem arena(need + 64);
  for (size_t shift : {1, 8, 32}) {
    Session s;
    std::string err;
    EXPECT_FALSE(s.init(l->model, SessionOptions{1, arena.p + shift, need + 64 - shift}, &err));
    EXPECT_NE(err.find("aligned"), std::string::npos) << err;
  }
}

class SessionRun : public ::testing::Test {
 protected:
  void SetUp() override {
    REQUIRE_CASE();
    l_ = load_real();
    ASSERT_TRUE(l_);
    std::string err;
    ASSERT_TRUE(s_.init(l_->model, SessionOptions{2, nullptr, 0}, &err)) << err;
    features_ = the_case().features.data;
    prev_ = the_case().prev_features.data;
    out_.resize(static_cast<size_t>(l_->model.config().max_num));
  }
  const char* run() {
    FrameInput in;
    in.features = features_.data();
    in.prev_features = prev_.data();
    in.past_cam2lidar = l_->motion.past_cam2lidar.data();
    in.past_cameras = static_cast<int>(l_->motion.past_cam2lidar.size());
    in.mean_dt = l_->motion.mean_dt();
    int n = -1;
    const char* e = s_.run(in, out_.data(), static_cast<int>(out_.size()), &n);
    count_ = n;
    return e;
  }
  // Index of channel c of camera cam at the model's last unpadded cell.
  size_t at(int cam, int c) const {
    const DecoderDims& d = l_->model.dims();
    return (static_cast<size_t>(cam) * d.C + c) * d.cells + l_->model.valid_cells()[d.valid_cells - 1];
  }
  std::unique_ptr<Loaded> l_;
  Session s_;
  std::vector<float> features_, prev_;
  std::vector<Detection> out_;
  int count_ = 0;
};

TEST_F(SessionRun, ValidFrame) {
  const char* e = run();
  EXPECT_EQ(e, nullptr) << e;
  EXPECT_GE(count_, 0);
  EXPECT_LE(count_, l_->model.config().max_num);
}

TEST_F(SessionRun, NaNInFeatures) {
  features_[at(3, 5)] = std::numeric_limits<float>::quiet_NaN();
  const char* e = run();
  ASSERT_NE(e, nullptr);
  EXPECT_EQ(std::string(e).rfind("features:", 0), 0u) << e;
  // The session stays usable.
  features_ = the_case().features.data;
  EXPECT_EQ(run(), nullptr);
}

TEST_F(SessionRun, InfInPrevFeatures) {
  prev_[at(5, l_->model.dims().C - 1)] = std::numeric_limits<float>::infinity();
  const char* e = run();
  ASSERT_NE(e, nullptr);
  EXPECT_EQ(std::string(e).rfind("prev-features:", 0), 0u) << e;
  prev_[at(0, 0)] = -std::numeric_limits<float>::infinity();
  e = run();
  ASSERT_NE(e, nullptr);
  EXPECT_EQ(std::string(e).rfind("prev-features:", 0), 0u) << e;
}

TEST_F(SessionRun, MissingPastFrame) {
  prev_.clear();
  FrameInput in;
  in.features = features_.data();
  int n = 0;
  const char* e = s_.run(in, out_.data(), static_cast<int>(out_.size()), &n);
  ASSERT_NE(e, nullptr);
}


// A session whose arena cannot fit what the process may hold is refused by arithmetic, before
// any allocation, with one line that says how much the arena needs and what limits it (here a
// data-size limit far below the arena; the check runs in a child so the limit stays there).
TEST(ModelLoader, ArenaAboveTheMemoryLimitIsRefusedBeforeAllocating) {
  REQUIRE_CASE();
  MappedFile f;
  std::string err;
  ASSERT_TRUE(f.open(the_case().model_path, &err)) << err;
  Model m;
  ASSERT_TRUE(m.load(f.data(), f.size(), &err)) << err;
  const uint64_t need = Session::required_arena_bytes(m, 2);
  int fds[2];
  ASSERT_EQ(::pipe(fds), 0);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::close(fds[0]);
    std::string message;
    message.reserve(4096);  // before the limit
    struct rlimit lim = {need / 2, need / 2};
    ::setrlimit(RLIMIT_DATA, &lim);
    Session s;
    const bool ok = s.init(m, SessionOptions{2, nullptr, 0}, &message);
    const std::string out = ok ? std::string("initialised") : message;
    if (::write(fds[1], out.data(), out.size()) < 0) _exit(3);
    _exit(ok ? 1 : 0);
  }
  ::close(fds[1]);
  std::string got;
  char buf[512];
  for (ssize_t r; (r = ::read(fds[0], buf, sizeof buf)) > 0;) got.append(buf, size_t(r));
  ::close(fds[0]);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status)) << got;
  std::printf("[measured] %s\n", got.c_str());
  EXPECT_EQ(WEXITSTATUS(status), 0) << got;
  EXPECT_EQ(got.rfind("the arena needs ", 0), 0u) << got;
  EXPECT_NE(got.find("2 thread(s)"), std::string::npos) << got;
  EXPECT_NE(got.find("more than the data-size limit (ulimit -d) of"), std::string::npos) << got;
  EXPECT_EQ(got.find('\n'), std::string::npos) << got;
}

}  // namespace
}  // namespace vedet::int8
