// Model::load: the untrusted-file checks and the preparation of every operator's parameters.
#include "vedet/int8/model.h"
#include "vedet/stage_names.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "../kernels/attention.h"
#include "../kernels/elementwise.h"
#include "../kernels/gemm.h"
#include "image_net_int8.h"
#include "vedet/error.h"
#include "vedet/image_graph.h"
#include "vedet/plan.h"
#include "vedet/schema/vedet_generated.h"

namespace vedet {
namespace int8 {

namespace {

size_t dtype_size(fb::DType t) {
  switch (t) {
    case fb::DType::Int8:
    case fb::DType::UInt8:
      return 1;
    case fb::DType::Int16:
      return 2;
    case fb::DType::Int32:
    case fb::DType::Float32:
      return 4;
    case fb::DType::Int64:
      return 8;
  }
  return 0;
}

const char* dtype_name(fb::DType t) {
  switch (t) {
    case fb::DType::Int8: return "int8";
    case fb::DType::UInt8: return "uint8";
    case fb::DType::Int16: return "int16";
    case fb::DType::Int32: return "int32";
    case fb::DType::Float32: return "float32";
    case fb::DType::Int64: return "int64";
  }
  return "unknown";
}

// At most 6 dimensions are printed: the shape comes from an untrusted file.
std::string shape_text(const std::vector<int64_t>& s) {
  std::string r = "[";
  for (size_t i = 0; i < s.size() && i < 6; ++i) r += (i ? ", " : "") + std::to_string(s[i]);
  if (s.size() > 6) r += ", ... (" + std::to_string(s.size()) + " dimensions)";
  return r + "]";
}

constexpr int64_t kMaxDim = int64_t(1) << 24;   // any single dimension
constexpr size_t kMaxHiddenLayers = 16;         // of the PE MLP and of the box branch
constexpr int32_t kMaxBias = int32_t(1) << 30;  // |bias| bound the GEMMs are proven for

}  // namespace

uint64_t rig_hash_values(const int64_t (&sizes)[8], const std::vector<double>& cameras) {
  uint64_t h = fnv1a(kFnvOffset, sizes, sizeof sizes);
  return fnv1a(h, cameras.data(), cameras.size() * sizeof(double));
}

uint64_t rig_hash(const Rig& rig, const ImageLayout& l) {
  const int64_t sizes[8] = {rig.original_h, rig.original_w, l.input_h, l.input_w,
                            l.pad_h,        l.pad_w,        l.feat_h,  l.feat_w};
  std::vector<double> cams;
  for (const RigCamera& c : rig.cameras) {
    for (const auto& r : intrinsics_as_used(c.intrinsic, l)) cams.insert(cams.end(), r.begin(), r.end());
    for (const auto& r : c.cam2lidar) cams.insert(cams.end(), r.begin(), r.end());
  }
  return rig_hash_values(sizes, cams);
}

Model::Model() = default;
Model::~Model() = default;

bool Model::fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  root_ = nullptr;
  return false;
}

double Model::stage_unsmooth(const std::string& name, size_t i) const {
  if (!token_smooth_ ||
      (name != stage::kFeatures && name != stage::kKeyPosCur && name != stage::kKeyPosPast))
    return 1.0;
  return token_smooth_[i % static_cast<size_t>(dims_.C)];
}

const ActQuant* Model::activation(const std::string& name) const {
  auto it = activations_.find(name);
  return it == activations_.end() ? nullptr : &it->second;
}

namespace {

// The Verifier checks a vector's length prefix for 4-byte alignment only; a corrupt file can
// shift a vector of 8-byte scalars off its alignment, and reading it is undefined behaviour.
template <class T>
bool aligned_vector(const flatbuffers::Vector<T>* v) {
  return v == nullptr || reinterpret_cast<uintptr_t>(v->Data()) % alignof(T) == 0;
}

// Every vector of 8-byte scalars in the schema (vedet.fbs: [double] and [long]).
bool wide_vectors_aligned(const fb::Model* m) {
  if (const fb::ModelConfig* c = m->config())
    if (!aligned_vector(c->pc_range()) || !aligned_vector(c->post_center_range())) return false;
  if (const fb::Rig* r = m->rig())
    if (r->cameras())
      for (const fb::Camera* cam : *r->cameras())
        if (cam && (!aligned_vector(cam->intrinsic()) || !aligned_vector(cam->cam2lidar())))
          return false;
  if (m->tensors())
    for (const fb::Tensor* t : *m->tensors())
      if (t && !aligned_vector(t->shape())) return false;
  if (m->activations())
    for (const fb::Activation* a : *m->activations())
      if (a && !aligned_vector(a->shape())) return false;
  return true;
}

}  // namespace

bool Model::load(const void* data, size_t size, std::string* error) {
  root_ = nullptr;
  if (!data) return fail(error, "no model data");
  if (reinterpret_cast<uintptr_t>(data) % 64 != 0)
    return fail(error, "model bytes must start at a 64-byte aligned address (map the file, or "
                       "copy it into an aligned buffer)");
  if (size < 8) return fail(error, "file too small to be a model (" + std::to_string(size) + " bytes)");
  if (size >= (size_t(1) << 31)) return fail(error, "file larger than 2 GiB is not a model");
  const uint8_t* bytes = static_cast<const uint8_t*>(data);
  if (!flatbuffers::BufferHasIdentifier(bytes, fb::ModelIdentifier()))
    return fail(error, "not a vedet model (file identifier is not \"VDET\")");
  flatbuffers::Verifier verifier(bytes, size);
  if (!fb::VerifyModelBuffer(verifier))
    return fail(error, "corrupt model file (flatbuffers verification failed)");
  const fb::Model* m = fb::GetModel(bytes);
  if (!wide_vectors_aligned(m))
    return fail(error, "corrupt model file (a vector of 8-byte values is misaligned)");
  if (m->schema_version() > 0 && m->schema_version() < kOldestSchemaVersion)
    return fail(error, "model schema version " + std::to_string(m->schema_version()) +
                           " was written by an older vedet-convert (this runtime reads versions " +
                           std::to_string(kOldestSchemaVersion) + " to " +
                           std::to_string(kSchemaVersion) +
                           "); convert the checkpoint again with this version");
  if (m->schema_version() == 0 || m->schema_version() > kSchemaVersion)
    return fail(error, "model schema version " + std::to_string(m->schema_version()) +
                           " is not supported (this runtime reads versions " +
                           std::to_string(kOldestSchemaVersion) + " to " +
                           std::to_string(kSchemaVersion) + "); convert it again or update");
  if (m->attention_key_tile() != kernels::kAttentionKeyTile)
    return fail(error, "model defines attention over key tiles of " +
                           std::to_string(m->attention_key_tile()) +
                           " keys; this runtime computes tiles of " +
                           std::to_string(kernels::kAttentionKeyTile) + " only");
  root_ = m;

  // ---- configuration ----
  const fb::ModelConfig* c = m->config();
  if (!c) return fail(error, "model has no configuration");
  ModelConfig cfg;
  if (c->name()) cfg.name = c->name()->str();
  cfg.embed_dims = c->embed_dims();
  cfg.num_layers = c->num_layers();
  cfg.num_heads = c->num_heads();
  cfg.ffn_dims = c->ffn_dims();
  cfg.num_query = c->num_query();
  if (c->classes())
    for (const auto* s : *c->classes()) cfg.classes.push_back(s ? s->str() : std::string());
  cfg.fourier_bands = c->fourier_bands();
  cfg.max_frequency = c->max_frequency();
  if (c->pe_hidden_dims()) cfg.pe_hidden_dims.assign(c->pe_hidden_dims()->begin(), c->pe_hidden_dims()->end());
  if (c->reg_hidden_dims()) cfg.reg_hidden_dims.assign(c->reg_hidden_dims()->begin(), c->reg_hidden_dims()->end());
  if (!c->pc_range() || c->pc_range()->size() != 6 || !c->post_center_range() ||
      c->post_center_range()->size() != 6)
    return fail(error, "model configuration: pc_range and post_center_range need 6 values");
  for (int i = 0; i < 6; ++i) {
    cfg.pc_range[i] = c->pc_range()->Get(i);
    cfg.post_center_range[i] = c->post_center_range()->Get(i);
  }
  cfg.max_num = c->max_num();
  cfg.frames = c->frames();
  cfg.time_range = c->time_range();
  cfg.feature_stride = c->feature_stride();
  cfg.box_yaw = static_cast<BoxYaw>(c->box_yaw());
  if (const auto* r = c->past_sweep_range()) {
    if (r->size() != 2) return fail(error, "model configuration: past_sweep_range needs 2 values");
    cfg.past_sweep_range = {r->Get(0), r->Get(1)};
  }
  if (const fb::Backbone* bb = c->backbone()) {
    BackboneConfig& b = cfg.backbone;
    if (bb->kind() < 0 || bb->kind() > static_cast<int>(BackboneKind::kResNet))
      return fail(error, "model configuration: unknown backbone kind " + std::to_string(bb->kind()));
    b.kind = static_cast<BackboneKind>(bb->kind());
    if (bb->spec()) b.spec = bb->spec()->str();
    if (bb->widths()) {
      if (bb->widths()->size() > 16) return fail(error, "model configuration: too many backbone widths");
      b.widths.assign(bb->widths()->begin(), bb->widths()->end());
    }
    b.depth = bb->depth();
    b.caffe_style = bb->caffe_style();
    b.rgb = bb->rgb();
    if (!bb->mean() || bb->mean()->size() != 3 || !bb->std() || bb->std()->size() != 3)
      return fail(error, "model configuration: the backbone needs 3 mean and 3 std values");
    for (int i = 0; i < 3; ++i) {
      b.mean[i] = bb->mean()->Get(i);
      b.std[i] = bb->std()->Get(i);
    }
    if (b.kind != BackboneKind::kNone)
      if (std::string e = backbone_config_error(b); !e.empty())
        return fail(error, "model configuration: backbone: " + e);
  }
  // The schedule names every hidden layer's constants in every decoder layer: bound the lists
  // before anything builds it.
  if (cfg.pe_hidden_dims.size() > kMaxHiddenLayers || cfg.reg_hidden_dims.size() > kMaxHiddenLayers)
    return fail(error, "model configuration: more than " + std::to_string(kMaxHiddenLayers) +
                           " hidden layers in pe_hidden_dims or reg_hidden_dims");
  if (std::string e = validate_config(cfg); !e.empty()) return fail(error, "model configuration: " + e);
  if (cfg.embed_dims > 2048 || cfg.ffn_dims > 16384 || cfg.num_query > 65536 ||
      cfg.num_layers > 64 || cfg.fourier_bands > 1024 || cfg.max_frequency >= 64 ||
      cfg.num_classes() > 1024 || cfg.max_num > cfg.num_query * cfg.num_classes())
    return fail(error, "model configuration: dimensions beyond what this runtime supports");
  for (int h : cfg.pe_hidden_dims)
    if (h > 16384) return fail(error, "model configuration: pe_hidden_dims too large");
  for (int h : cfg.reg_hidden_dims)
    if (h > 16384) return fail(error, "model configuration: reg_hidden_dims too large");
  cfg_ = cfg;

  // ---- rig ----
  const fb::Rig* r = m->rig();
  if (!r || !r->cameras() || r->cameras()->size() == 0 || r->cameras()->size() > 64)
    return fail(error, "model has no rig (or an impossible number of cameras)");
  ImageLayout l;
  l.input_h = r->input_h();
  l.input_w = r->input_w();
  l.pad_h = r->pad_h();
  l.pad_w = r->pad_w();
  l.feat_h = r->feat_h();
  l.feat_w = r->feat_w();
  if (l.feat_h <= 0 || l.feat_w <= 0 || l.feat_h > 4096 || l.feat_w > 4096 ||
      int64_t(l.pad_h) != int64_t(l.feat_h) * cfg.feature_stride ||
      int64_t(l.pad_w) != int64_t(l.feat_w) * cfg.feature_stride ||
      l.input_h <= 0 || l.input_w <= 0 || l.input_h > l.pad_h || l.input_w > l.pad_w)
    return fail(error, "model rig: image and feature sizes are inconsistent");
  Rig rig;
  rig.original_h = r->original_h();
  rig.original_w = r->original_w();
  original_h_ = rig.original_h;
  original_w_ = rig.original_w;
  if (rig.original_h > 0 && rig.original_w > 0 && rig.original_h <= 65536 &&
      rig.original_w <= 65536) {
    // The resize and crop the converter's rig implied (image_layout's rule, from the sizes).
    rig.input_h = l.input_h;
    rig.input_w = l.input_w;
    const ImageLayout d = image_layout(rig, cfg.feature_stride);
    if (d.resized_h >= l.input_h && d.resized_w >= l.input_w) {
      l.scale = d.scale;
      l.scale_x = d.scale_x;
      l.scale_y = d.scale_y;
      l.resized_h = d.resized_h;
      l.resized_w = d.resized_w;
      l.crop_top = d.crop_top;
      l.crop_left = d.crop_left;
    }
  }
  layout_ = l;
  cam2lidar_.clear();
  intrinsics_used_.clear();
  camera_names_.clear();
  for (const fb::Camera* cam : *r->cameras()) {
    if (!cam || !cam->intrinsic() || cam->intrinsic()->size() != 9 || !cam->cam2lidar() ||
        cam->cam2lidar()->size() != 16)
      return fail(error, "model rig: a camera lacks its 3x3 intrinsics or 4x4 extrinsics");
    Mat4 e{};
    for (int i = 0; i < 16; ++i) e[i / 4][i % 4] = cam->cam2lidar()->Get(i);
    cam2lidar_.push_back(e);
    Mat3 k{};
    for (int i = 0; i < 9; ++i) k[i / 3][i % 3] = cam->intrinsic()->Get(i);
    intrinsics_used_.push_back(k);
    camera_names_.push_back(cam->name() ? cam->name()->str() : std::string());
  }
  rig_name_ = r->name() ? r->name()->str() : std::string();
  {
    // The hash covers the intrinsics as used, which is what the file stores.
    const int64_t sizes[8] = {rig.original_h, rig.original_w, l.input_h, l.input_w,
                              l.pad_h,        l.pad_w,        l.feat_h,  l.feat_w};
    std::vector<double> cams;
    for (const fb::Camera* cam : *r->cameras()) {
      cams.insert(cams.end(), cam->intrinsic()->begin(), cam->intrinsic()->end());
      cams.insert(cams.end(), cam->cam2lidar()->begin(), cam->cam2lidar()->end());
    }
    const uint64_t h = rig_hash_values(sizes, cams);
    if (h != r->hash())
      return fail(error, "model rig: hash mismatch (the rig tables were changed after conversion)");
    rig_hash_ = h;
  }

  // ---- tensors ----
  tensor_index_.clear();
  if (!m->tensors()) return fail(error, "model has no tensors");
  for (flatbuffers::uoffset_t i = 0; i < m->tensors()->size(); ++i) {
    const fb::Tensor* t = m->tensors()->Get(i);
    if (!t || !t->name()) return fail(error, "tensor " + std::to_string(i) + " has no name");
    if (!tensor_index_.emplace(t->name()->str(), static_cast<int>(i)).second)
      return fail(error, "tensor " + printable(t->name()->str()) + " appears twice");
  }

  // ---- valid cells and dimensions ----
  {
    auto it = tensor_index_.find(constant::kValidCells);
    if (it == tensor_index_.end()) return fail(error, "model lacks tensor valid_cells");
    const fb::Tensor* t = m->tensors()->Get(it->second);
    if (!t->data() || !t->shape() || t->shape()->size() != 1 || t->dtype() != fb::DType::Int32 ||
        t->data()->size() != static_cast<size_t>(t->shape()->Get(0)) * 4 ||
        t->shape()->Get(0) < 1 || t->shape()->Get(0) > int64_t(l.feat_h) * l.feat_w)
      return fail(error, "tensor valid_cells has a wrong shape or size");
    valid_cells_ = reinterpret_cast<const int32_t*>(t->data()->data());
    const int n = static_cast<int>(t->shape()->Get(0));
    for (int i = 0; i < n; ++i)
      if (valid_cells_[i] < 0 || valid_cells_[i] >= l.feat_h * l.feat_w ||
          (i > 0 && valid_cells_[i] <= valid_cells_[i - 1]))
        return fail(error, "tensor valid_cells: cell indices must increase inside the feature map");
    const int qk_bits = m->calibration() ? m->calibration()->qk_bits() : 8;
    if (qk_bits != 8 && qk_bits != 13)
      return fail(error, "model: attention query/key bits must be 8 or 13, got " + std::to_string(qk_bits));
    if (qk_bits == 13 && cfg_.head_dim() > kernels::kAttentionMaxHeadDim16)
      return fail(error, "model: 13-bit attention needs a head dimension <= 128");
    const int reg_bits = m->calibration() ? m->calibration()->reg_hidden_bits() : 8;
    if (reg_bits != 8 && reg_bits != 16)
      return fail(error, "model: box-branch hidden activation bits must be 8 or 16, got " +
                             std::to_string(reg_bits));
    const int tw_bits = m->calibration() ? m->calibration()->token_weight_bits() : 8;
    if (tw_bits != 8 && tw_bits != 16)
      return fail(error, "model: cross-attention token weight bits must be 8 or 16, got " +
                             std::to_string(tw_bits));
    dims_ = decoder_dims(cfg_, static_cast<int>(r->cameras()->size()), l, n, qk_bits, reg_bits,
                         tw_bits);
    dims_.smoothing = m->calibration() && m->calibration()->smoothing();
    if (int64_t(dims_.tokens()) * dims_.C > (int64_t(1) << 31))
      return fail(error, "model: too many tokens for this runtime");
  }

  // ---- activations ----
  activations_.clear();
  if (m->activations())
    for (const fb::Activation* a : *m->activations()) {
      if (!a || !a->name()) return fail(error, "an activation entry has no name");
      if (!(a->scale() > 0) || !std::isfinite(a->scale()) || a->zero_point() < -32768 ||
          a->zero_point() > 32767)
        return fail(error, "activation " + printable(a->name()->str()) +
                               " has an invalid scale or zero point");
      // A second entry of one name would silently replace the first one's scale.
      if (!activations_.emplace(a->name()->str(), ActQuant{a->scale(), a->zero_point()}).second)
        return fail(error, "activation " + printable(a->name()->str()) + " is listed twice");
    }

  // ---- memory plan ----
  const fb::MemoryPlan* plan = m->memory();
  if (!plan || !plan->buffers()) return fail(error, "model has no memory plan");
  const std::vector<BufferSpec> want = decoder_buffers(dims_);
  if (plan->buffers()->size() != want.size())
    return fail(error, "memory plan lists " + std::to_string(plan->buffers()->size()) +
                           " buffers, the decoder has " + std::to_string(want.size()));
  std::vector<BufferRequest> req;
  std::vector<uint64_t> offs;
  for (size_t i = 0; i < want.size(); ++i) {
    const fb::ArenaBuffer* b = plan->buffers()->Get(static_cast<flatbuffers::uoffset_t>(i));
    if (!b || !b->name() || b->name()->str() != want[i].name || b->size() != want[i].size ||
        b->alignment() != want[i].alignment || b->first_op() != want[i].first_op ||
        b->last_op() != want[i].last_op)
      return fail(error, std::string("memory plan: buffer ") + want[i].name +
                             " does not match the decoder's schedule");
    req.push_back({b->size(), b->alignment(), b->first_op(), b->last_op()});
    offs.push_back(b->offset());
    offsets_[i] = b->offset();
  }
  if (plan->arena_size() > (uint64_t(1) << 40)) return fail(error, "memory plan: arena too large");
  if (const char* e = verify_arena_plan(req.data(), offs.data(), req.size(), plan->arena_size()))
    return fail(error, std::string("memory plan: ") + e);
  // An arena larger than its buffers reach would only make a session allocate more.
  if (const uint64_t end = arena_plan_extent(req.data(), offs.data(), req.size());
      plan->arena_size() != end)
    return fail(error, "memory plan: an arena of " + std::to_string(plan->arena_size()) +
                           " bytes, but its buffers end at " + std::to_string(end));
  if (plan->scratch_size() != worker_scratch_bytes(dims_))
    return fail(error, "memory plan: per-worker scratch size does not match the decoder");
  arena_size_ = plan->arena_size();
  lower_bound_ = plan->lower_bound();
  scratch_size_ = plan->scratch_size();
  if (!load_image_network(m, error)) return false;
  if (!verify_operators(m, req, error)) return false;

  if (const fb::Calibration* cal = m->calibration()) {
    calib_method_ = cal->method() ? cal->method()->str() : std::string();
    calib_frames_ = cal->frames();
  }
  return prepare(error);
}

// ---- operator preparation ----------------------------------------------------------------

struct Model::TensorRef {
  TensorRef(const Model* m, std::string* e) : model(m), error(e) {}
  const Model* model;
  std::string* error;
  bool ok = true;
  // The operator being prepared: its constants (indices into the file's tensors, verified by
  // verify_operators) are bound in order, each group by its kind's suffix order.
  const flatbuffers::Vector<int32_t>* list = nullptr;
  flatbuffers::uoffset_t next = 0;
  std::string who;  // "operator 7 (self.q)"
  std::string name;  // of the constant get() bound last

  void begin(const flatbuffers::Vector<int32_t>* constants, size_t index, const OpSpec& spec) {
    list = constants;
    next = 0;
    who = "operator " + std::to_string(index) + " (" + spec.name + ")";
  }
  // Every listed constant bound: the schedule's list and this preparation agree.
  void end() {
    if (ok && list && next != list->size())
      bad(who + ": " + std::to_string(list->size()) + " constants listed, " + std::to_string(next) +
          " bound");
  }
  const fb::Tensor* peek() const {
    if (!list || next >= list->size()) return nullptr;
    return model->root_->tensors()->Get(static_cast<flatbuffers::uoffset_t>(list->Get(next)));
  }

  // The operator's next constant, with dtype `dt` and shape `shape` (data of exactly that
  // size; int8 weights "packed" in the canonical layout). Records the first failure.
  // packed: 0 plain, 8 int8 canonical weight packing, 16 int16 weight packing. Packed weights
  // are range-checked: the SIMD kernels' exact int32 partial sums rely on |w| <= 127 (int8)
  // and |w| <= kWeight16Max (int16).
  const void* get(fb::DType dt, const std::vector<int64_t>& shape, int packed = 0) {
    if (!ok) return nullptr;
    const fb::Tensor* t = peek();
    if (!t) return bad(who + ": fewer constants listed than it reads");
    ++next;
    name = t->name()->str();
    if (t->dtype() != dt)
      return bad("tensor " + name + " is " + dtype_name(t->dtype()) + ", expected " + dtype_name(dt));
    std::vector<int64_t> s;
    if (t->shape()) s.assign(t->shape()->begin(), t->shape()->end());
    if (s != shape)
      return bad("tensor " + name + " has shape " + shape_text(s) + ", expected " + shape_text(shape));
    uint64_t bytes = dtype_size(dt);
    for (int64_t d : shape) {
      if (d < 0 || d > kMaxDim) return bad("tensor " + name + " has an impossible shape");
      bytes *= static_cast<uint64_t>(d);
    }
    if (packed == 8) bytes = kernels::packed_weight_bytes(int(shape[0]), int(shape[1]));
    if (packed == 16)
      bytes = sizeof(int16_t) * kernels::packed_weight16_elems(int(shape[0]), int(shape[1]));
    if (!t->data() || t->data()->size() != bytes)
      return bad("tensor " + name + " holds " + std::to_string(t->data() ? t->data()->size() : 0) +
                 " bytes, expected " + std::to_string(bytes));
    if (reinterpret_cast<uintptr_t>(t->data()->data()) % 64 != 0)
      return bad("tensor " + name + " data is not 64-byte aligned");
    const void* data = t->data()->data();
    if (packed == 8) {
      const int8_t* w = static_cast<const int8_t*>(data);
      for (uint64_t i = 0; i < bytes; ++i)
        if (w[i] < quant::kWeightMin) return bad("tensor " + name + ": int8 weight -128 (the range is [-127, 127])");
    }
    if (packed == 16) {
      const int16_t* w = static_cast<const int16_t*>(data);
      for (uint64_t i = 0; i < bytes / 2; ++i)
        if (w[i] < -kernels::kWeight16Max || w[i] > kernels::kWeight16Max)
          return bad("tensor " + name + ": int16 weight outside [-2047, 2047]");
    }
    return data;
  }
  // The stored type of the next constant (Int8 when there is none: get() then reports it).
  fb::DType next_dtype() const {
    const fb::Tensor* t = peek();
    return t ? t->dtype() : fb::DType::Int8;
  }
  std::nullptr_t bad(const std::string& what) {
    if (ok) *error = what;
    ok = false;
    return nullptr;
  }

  // Weights, then bias: int16 weights are allowed where the input is int16 (the query side).
  template <class Op>
  void weights_and_bias(int n, int k, int input_bits, Op* op) {
    if (input_bits == 16 && next_dtype() == fb::DType::Int16) {
      op->weight_bits = 16;
      op->w16 = static_cast<const int16_t*>(get(fb::DType::Int16, {n, k}, 16));
    } else {
      op->w = static_cast<const int8_t*>(get(fb::DType::Int8, {n, k}, 8));
    }
    op->bias = static_cast<const int32_t*>(get(fb::DType::Int32, {n}));
    check_bias(op->bias, n);
  }

  // .w .b .m .out. qk13: the output feeds 13-bit attention (clamped to +-4095).
  void linear(int n, int k, bool relu_allowed, LinearOp* op, int input_bits = 8,
              int output_bits = 8, bool qk13 = false) {
    op->n = n;
    op->k = k;
    op->input_bits = input_bits;
    op->output_bits = output_bits;
    weights_and_bias(n, k, input_bits, op);
    const int32_t* m = static_cast<const int32_t*>(get(fb::DType::Int32, {n, 2}));
    const std::string m_name = name;
    op->mult.resize(n);
    for (int o = 0; o < n && ok; ++o)
      if (!quant::QuantMultiplier::from_parts(m[2 * o], m[2 * o + 1], &op->mult[o]))
        bad("tensor " + m_name + ": invalid requantisation multiplier at channel " + std::to_string(o));
    const int32_t* out = static_cast<const int32_t*>(get(fb::DType::Int32, {3}));
    if (!ok) return;
    op->zero_point = out[0];
    op->out_min = out[1];
    op->out_max = out[2];
    check_out(out, output_bits, relu_allowed);
    if (qk13) require_qk13(op->out_min, op->out_max);
  }

  // .w .b .m [.m_past] .out: K = W X + W P with separate scales.
  void dual(int n, int k, bool with_past, DualLinearOp* op, int op_output_bits) {
    op->n = n;
    op->k = k;
    op->output_bits = op_output_bits;
    op->w = static_cast<const int8_t*>(get(fb::DType::Int8, {n, k}, 8));
    op->bias = static_cast<const int32_t*>(get(fb::DType::Int32, {n}));
    check_bias(op->bias, n);
    dual_mult(n, &op->mult);
    if (with_past) dual_mult(n, &op->mult_past);
    const int32_t* out = static_cast<const int32_t*>(get(fb::DType::Int32, {3}));
    if (!ok) return;
    op->zero_point = out[0];
    op->out_min = out[1];
    op->out_max = out[2];
    check_out(out, op_output_bits, false);
    if (op_output_bits == 16) require_qk13(op->out_min, op->out_max);
  }
  // Output zero point and clamp (the constant bound last): inside the output type; clamps
  // other than the type's range are a fused ReLU (out_min = zero point) or the symmetric
  // 13-bit clamp of attention queries and keys.
  void check_out(const int32_t* out, int bits, bool relu_allowed) {
    const int32_t lo = bits == 16 ? -32768 : -128, hi = bits == 16 ? 32767 : 127;
    const bool full = out[1] == lo && out[2] == hi;
    const bool relu = relu_allowed && out[1] == std::max(out[0], lo) && out[2] == hi;
    const bool qk13 = bits == 16 && out[0] == 0 && out[1] == -kernels::kAttentionQk16Max &&
                      out[2] == kernels::kAttentionQk16Max;
    if (out[0] < lo || out[0] > hi || !(full || relu || qk13))
      bad("tensor " + name + ": invalid output zero point or clamp");
  }
  // Attention operands of 13-bit attention must be clamped to +-4095 by their producer.
  void require_qk13(int32_t out_min, int32_t out_max) {
    if (ok && (out_min < -kernels::kAttentionQk16Max || out_max > kernels::kAttentionQk16Max))
      bad("tensor " + name + ": 13-bit attention operands must be clamped to +-4095");
  }
  void dual_mult(int n, std::vector<quant::DualMultiplier>* v) {
    const int32_t* m = static_cast<const int32_t*>(get(fb::DType::Int32, {n, 3}));
    if (!ok) return;
    v->resize(n);
    for (int o = 0; o < n && ok; ++o) {
      if (!quant::DualMultiplier::is_valid(m[3 * o], m[3 * o + 1], m[3 * o + 2])) {
        bad("tensor " + name + ": invalid dual multiplier at channel " + std::to_string(o));
        return;
      }
      (*v)[o] = quant::DualMultiplier{m[3 * o], m[3 * o + 1], m[3 * o + 2]};
    }
  }

  // .w .b .scale: the accumulator leaves the integer domain.
  void acc(int n, int k, int input_bits, AccLinearOp* op) {
    op->n = n;
    op->k = k;
    op->input_bits = input_bits;
    weights_and_bias(n, k, input_bits, op);
    op->scale = static_cast<const float*>(get(fb::DType::Float32, {n}));
    if (!ok) return;
    for (int o = 0; o < n; ++o)
      if (!std::isfinite(op->scale[o])) {
        bad("tensor " + name + ": non-finite output scale");
        return;
      }
  }

  void check_bias(const int32_t* b, int n) {
    if (!ok) return;
    for (int o = 0; o < n; ++o)
      if (b[o] <= -kMaxBias || b[o] >= kMaxBias) {
        bad("tensor " + name + ": bias out of range at channel " + std::to_string(o));
        return;
      }
  }

  // .g .b .eps .p; out_bits: 8 or 16 (the output zero point's range).
  void layernorm(int c, int input_bits, int out_bits, quant::LayerNormParams* p) {
    const int32_t* g = static_cast<const int32_t*>(get(fb::DType::Int32, {c}));
    const int32_t* b = static_cast<const int32_t*>(get(fb::DType::Int32, {c}));
    const int64_t* e = static_cast<const int64_t*>(get(fb::DType::Int64, {1}));
    const int32_t* q = static_cast<const int32_t*>(get(fb::DType::Int32, {3}));
    if (!ok) return;
    const std::string stem = name.substr(0, name.size() - std::strlen(constant::kLayerNormParams));
    if (q[0] != input_bits || q[1] < 0 || q[1] > quant::kLayerNormMaxGammaShift || e[0] < 0 ||
        e[0] > (int64_t(1) << 61) || q[2] < (out_bits == 8 ? -128 : -32768) ||
        q[2] > (out_bits == 8 ? 127 : 32767)) {
      bad("tensor " + name + ": invalid LayerNorm parameters");
      return;
    }
    for (int i = 0; i < c; ++i)
      if (g[i] < -(1 << 30) || g[i] > (1 << 30) || b[i] < -(1 << 30) || b[i] > (1 << 30)) {
        bad("tensor " + stem + ": LayerNorm gamma or beta out of range");
        return;
      }
    p->channels = c;
    p->input_bits = input_bits;
    p->eps_term = e[0];
    p->gamma_shift = q[1];
    p->out_zero_point = q[2];
    p->gamma = g;
    p->beta = b;
  }

  // keys: the longest row; base / (keys * prob_one) must stay representable (>= 2^-32).
  void softmax(int64_t keys, SoftmaxOp* s) {
    const int32_t* v = static_cast<const int32_t*>(get(fb::DType::Int32, {6}));
    if (!ok) return;
    quant::QuantMultiplier to_exp2, base;
    if (!quant::QuantMultiplier::from_parts(v[0], v[1], &to_exp2) || to_exp2.is_zero() ||
        v[2] < 1 || v[2] > 32767 || !quant::QuantMultiplier::from_parts(v[3], v[4], &base) ||
        (!base.is_zero() && base.right_shift() < 2) || v[5] < -32768 || v[5] > 32767) {
      bad("tensor " + name + ": invalid softmax parameters");
      return;
    }
    // prepare_softmax's range 1 <= to_exp2 < 2^30: n in [2, 31].
    if (to_exp2.right_shift() < 2 || to_exp2.right_shift() > 31) {
      bad("tensor " + name + ": softmax score scale out of range");
      return;
    }
    if (!base.is_zero() &&
        std::ldexp(quant::multiplier_to_double(base), 32) < static_cast<double>(keys) * v[2]) {
      bad("tensor " + name + ": output scale too coarse for " + std::to_string(keys) + " keys");
      return;
    }
    s->softmax.to_exp2 = to_exp2;
    s->softmax.prob_one = v[2];
    s->out_base = base;
    s->out_zero_point = v[5];
  }

  void add(AddOp* a) {
    const int32_t* v = static_cast<const int32_t*>(get(fb::DType::Int32, {6}));
    if (!ok) return;
    if (!quant::DualMultiplier::is_valid(v[0], v[1], v[2]) || v[3] < -32768 || v[3] > 32767 ||
        v[4] < -32768 || v[4] > 32767 || v[5] < -32768 || v[5] > 32767) {
      bad("tensor " + name + ": invalid add parameters");
      return;
    }
    a->mult = quant::DualMultiplier{v[0], v[1], v[2]};
    a->a_zero_point = v[3];
    a->b_zero_point = v[4];
    a->out_zero_point = v[5];
  }
};

static_assert(static_cast<int>(fb::OpKind::QuantizeFeatures) == static_cast<int>(OpKind::kQuantizeFeatures) &&
                  static_cast<int>(fb::OpKind::PastEncoding) == static_cast<int>(OpKind::kPastEncoding) &&
                  static_cast<int>(fb::OpKind::LayerZeroConstants) == static_cast<int>(OpKind::kLayerZeroConstants) &&
                  static_cast<int>(fb::OpKind::AddQueryPos) == static_cast<int>(OpKind::kAddQueryPos) &&
                  static_cast<int>(fb::OpKind::Linear) == static_cast<int>(OpKind::kLinear) &&
                  static_cast<int>(fb::OpKind::SelfAttention) == static_cast<int>(OpKind::kSelfAttention) &&
                  static_cast<int>(fb::OpKind::TokenProjection) == static_cast<int>(OpKind::kTokenProjection) &&
                  static_cast<int>(fb::OpKind::CrossAttention) == static_cast<int>(OpKind::kCrossAttention) &&
                  static_cast<int>(fb::OpKind::AddNorm) == static_cast<int>(OpKind::kAddNorm) &&
                  static_cast<int>(fb::OpKind::Heads) == static_cast<int>(OpKind::kHeads) &&
                  static_cast<int>(fb::OpKind::Decode) == static_cast<int>(OpKind::kDecode) &&
                  static_cast<int>(fb::OpKind::MAX) == static_cast<int>(OpKind::kDecode),
              "the file's operator kinds are the runtime's");

// The operator list: first as a graph on its own (indices in range, every buffer written by an
// earlier operator before it is read, every use inside the buffer's lifetime in the plan), then
// equal to the decoder's schedule for this configuration (the only graph this runtime runs).
bool Model::verify_operators(const fb::Model* m, const std::vector<BufferRequest>& plan,
                             std::string* error) {
  const auto* ops = m->operators();
  if (!ops || ops->size() == 0) return fail(error, "model has no operator list");
  if (ops->size() > 65536) return fail(error, "operator list too long");
  const int nbuf = static_cast<int>(plan.size());
  std::vector<bool> written(plan.size(), false);
  for (flatbuffers::uoffset_t i = 0; i < ops->size(); ++i) {
    const fb::Operator* o = ops->Get(i);
    const int at = static_cast<int>(i);
    const std::string who = "operator " + std::to_string(i) + " (" +
                            (o && o->name() ? printable(o->name()->str()) : std::string("?")) + ")";
    if (!o || !o->name() || !o->inputs() || !o->outputs() || !o->constants())
      return fail(error, who + ": missing name, inputs, outputs or constants");
    for (int32_t c : *o->constants())
      if (c < 0 || c >= static_cast<int64_t>(m->tensors()->size()))
        return fail(error, who + ": constant index " + std::to_string(c) + " out of range (" +
                               std::to_string(m->tensors()->size()) + " tensors)");
    if (static_cast<int>(o->kind()) > static_cast<int>(fb::OpKind::MAX))
      return fail(error, who + ": unknown kind " + std::to_string(static_cast<int>(o->kind())));
    if (o->layer() < -1 || o->layer() >= dims_.L)
      return fail(error, who + ": layer " + std::to_string(o->layer()) + " out of range");
    for (int pass = 0; pass < 2; ++pass) {
      const auto* list = pass == 0 ? o->inputs() : o->outputs();
      for (int32_t b : *list) {
        if (b < 0 || b >= nbuf)
          return fail(error, who + ": buffer index " + std::to_string(b) + " out of range (" +
                                 std::to_string(nbuf) + " buffers)");
        if (pass == 0 && !written[b])
          return fail(error, who + " reads buffer " + std::to_string(b) +
                                 " before any operator writes it");
        if (at < plan[b].first_op || at > plan[b].last_op)
          return fail(error, who + " uses buffer " + std::to_string(b) +
                                 " outside its lifetime in the memory plan");
      }
    }
    for (int32_t b : *o->outputs()) written[b] = true;
  }
  std::vector<OpSpec> want = decoder_schedule(dims_);
  if (ops->size() != want.size())
    return fail(error, "the operator list has " + std::to_string(ops->size()) +
                           " operators, the decoder's schedule " + std::to_string(want.size()));
  for (size_t i = 0; i < want.size(); ++i) {
    const fb::Operator* o = ops->Get(static_cast<flatbuffers::uoffset_t>(i));
    const OpSpec& w = want[i];
    bool same = static_cast<int>(o->kind()) == static_cast<int>(w.kind) &&
                o->name()->str() == w.name && o->layer() == w.layer &&
                o->dumps_only() == w.dumps_only && o->inputs()->size() == w.reads.size() &&
                o->outputs()->size() == w.writes.size();
    for (size_t j = 0; same && j < w.reads.size(); ++j)
      same = o->inputs()->Get(static_cast<flatbuffers::uoffset_t>(j)) == w.reads[j];
    for (size_t j = 0; same && j < w.writes.size(); ++j)
      same = o->outputs()->Get(static_cast<flatbuffers::uoffset_t>(j)) == w.writes[j];
    if (!same)
      return fail(error, "operator " + std::to_string(i) + " (" + printable(o->name()->str()) +
                             ") is not the decoder's operator " + w.name + " of layer " +
                             std::to_string(w.layer) + " for this configuration");
  }
  // Constants: each operator's indices name the tensors its schedule entry reads, in order;
  // every tensor of the file is read by some operator.
  const auto* ts = m->tensors();
  std::vector<bool> read(ts->size(), false);
  for (int at : image_constants_) read[static_cast<size_t>(at)] = true;
  for (size_t i = 0; i < want.size(); ++i) {
    const auto* c = ops->Get(static_cast<flatbuffers::uoffset_t>(i))->constants();
    const OpSpec& w = want[i];
    const std::string who = "operator " + std::to_string(i) + " (" + w.name + ")";
    for (size_t j = 0; j < c->size() && j < w.constants.size(); ++j) {
      const int32_t at = c->Get(static_cast<flatbuffers::uoffset_t>(j));
      const std::string have = ts->Get(static_cast<flatbuffers::uoffset_t>(at))->name()->str();
      if (have != w.constants[j]) {
        if (!tensor_index_.count(w.constants[j]))
          return fail(error, "model lacks tensor " + w.constants[j] + " (read by " + who + ")");
        return fail(error, who + ": constant " + std::to_string(j) + " is tensor " +
                               printable(have) + ", the decoder's schedule reads " +
                               w.constants[j] + " there");
      }
      read[at] = true;
    }
    if (c->size() != w.constants.size()) {
      if (c->size() < w.constants.size() && !tensor_index_.count(w.constants[c->size()]))
        return fail(error, "model lacks tensor " + w.constants[c->size()] + " (read by " + who + ")");
      return fail(error, who + " lists " + std::to_string(c->size()) +
                             " constants, the decoder's schedule " +
                             std::to_string(w.constants.size()));
    }
  }
  for (flatbuffers::uoffset_t i = 0; i < ts->size(); ++i)
    if (!read[i])
      return fail(error, "tensor " + printable(ts->Get(i)->name()->str()) +
                             " is read by no operator");
  // Activations in the arena: every stage of the schedule has its entry, in the stage's buffer
  // with its type and shape; no other entry claims a buffer.
  std::unordered_map<std::string, const fb::Activation*> entries;
  size_t claiming = 0;
  if (m->activations())
    for (const fb::Activation* a : *m->activations()) {
      entries.emplace(a->name()->str(), a);
      if (a->buffer() < -1 || a->buffer() >= nbuf)
        return fail(error, "activation " + printable(a->name()->str()) + ": buffer index " +
                               std::to_string(a->buffer()) + " out of range");
      claiming += a->buffer() >= 0;
    }
  size_t stages = 0;
  const std::vector<BufferSpec> buffers = decoder_buffers(dims_);
  for (const OpSpec& w : want)
    for (const StageSpec& st : w.stages) {
      ++stages;
      const std::string name = w.layer < 0 ? std::string(st.name) : layer_tensor(w.layer, st.name);
      const auto it = entries.find(name);
      if (it == entries.end())
        return fail(error, "model lacks the quantisation of activation " + name);
      const fb::Activation* a = it->second;
      const bool shape_ok =
          a->shape() && a->shape()->size() == st.shape.size() &&
          std::equal(st.shape.begin(), st.shape.end(), a->shape()->begin());
      if (a->buffer() != st.buffer || a->dtype() != (st.bits == 8 ? fb::DType::Int8 : fb::DType::Int16) ||
          !shape_ok)
        return fail(error, "activation " + name + " is not the one operator " + w.name +
                               " writes (buffer " + buffers[st.buffer].name + ", " +
                               (st.bits == 8 ? "int8 " : "int16 ") + shape_text(st.shape) + ")");
    }
  if (claiming != stages)
    return fail(error, "activations: " + std::to_string(claiming) +
                           " entries claim an arena buffer, the operator list has " +
                           std::to_string(stages) + " stages");
  schedule_ = std::move(want);
  return true;
}

// ---- the image network (schema version 4) ------------------------------------------------

bool Model::load_image_network(const fb::Model* m, std::string* error) {
  image_.reset();
  image_constants_.clear();
  const fb::ImageNetwork* net = m->image_network();
  if (!net) return true;  // the model starts from features
  const BackboneConfig& bb = cfg_.backbone;
  if (bb.kind == BackboneKind::kNone)
    return fail(error, "image network: the configuration has no backbone section");
  std::unique_ptr<ImageNetworkModel> img(new ImageNetworkModel);
  if (std::string e = build_image_graph(bb, cfg_.embed_dims, layout_.pad_h, layout_.pad_w, &img->graph);
      !e.empty())
    return fail(error, "image network: " + e);
  const ImageGraph& g = img->graph;
  if (g.tensors[g.output].h != layout_.feat_h || g.tensors[g.output].w != layout_.feat_w ||
      g.tensors[g.output].c != cfg_.embed_dims)
    return fail(error, "image network: its output is not the decoder's feature map");
  // Activations: one per graph tensor, in order, with the graph's names.
  const auto* acts = net->activations();
  if (!acts || acts->size() != g.tensors.size())
    return fail(error, "image network: " + std::to_string(acts ? acts->size() : 0) +
                           " activations, the graph has " + std::to_string(g.tensors.size()) + " tensors");
  ImageNetParams& p = img->params;
  p.tensors.resize(g.tensors.size());
  img->float_min.resize(g.tensors.size());
  img->float_max.resize(g.tensors.size());
  for (flatbuffers::uoffset_t t = 0; t < acts->size(); ++t) {
    const fb::ImageActivation* a = acts->Get(t);
    if (!a || !a->name() || a->name()->str() != g.tensors[t].name)
      return fail(error, "image network: activation " + std::to_string(t) + " is not the graph's tensor " +
                             g.tensors[t].name);
    p.tensors[t].scale = a->scale();
    p.tensors[t].zero_point = a->zero_point();
    img->float_min[t] = a->float_min();
    img->float_max[t] = a->float_max();
  }
  p.rgb = bb.rgb;
  // Operators: one per graph op, in order, with its kind and output name; constants bound by
  // the names image_op_constants gives, with their dtypes and shapes.
  const auto* ops = net->operators();
  if (!ops || ops->size() != g.ops.size())
    return fail(error, "image network: " + std::to_string(ops ? ops->size() : 0) +
                           " operators, the graph has " + std::to_string(g.ops.size()));
  const auto* ts = m->tensors();
  TensorRef t{this, error};
  p.ops.resize(g.ops.size());
  img->multipliers.resize(g.ops.size());
  for (flatbuffers::uoffset_t i = 0; i < ops->size(); ++i) {
    const fb::ImageOperator* o = ops->Get(i);
    const ImageOp& op = g.ops[i];
    const ImageTensor& x = g.tensors[op.inputs[0]];
    const ImageTensor& y = g.tensors[op.output];
    const std::string who = "image operator " + std::to_string(i) + " (" + y.name + ")";
    if (!o || !o->name() || o->name()->str() != y.name || o->kind() != static_cast<int>(op.kind) ||
        !o->constants())
      return fail(error, who + ": the file's operator is not the graph's " +
                             image_op_kind_name(op.kind) + " " + y.name);
    const std::vector<std::string> want = image_op_constants(g, i);
    if (o->constants()->size() != want.size())
      return fail(error, who + " lists " + std::to_string(o->constants()->size()) + " constants, its kind reads " +
                             std::to_string(want.size()));
    for (size_t j = 0; j < want.size(); ++j) {
      const int32_t at = o->constants()->Get(static_cast<flatbuffers::uoffset_t>(j));
      if (at < 0 || at >= static_cast<int64_t>(ts->size()))
        return fail(error, who + ": constant index " + std::to_string(at) + " out of range");
      if (ts->Get(static_cast<flatbuffers::uoffset_t>(at))->name()->str() != want[j])
        return fail(error, who + ": constant " + std::to_string(j) + " is not tensor " + want[j]);
      image_constants_.push_back(at);
    }
    t.list = o->constants();
    t.next = 0;
    t.who = who;
    ImageOpParams& v = p.ops[i];
    auto mults = [&](int n) {
      const int32_t* mm = static_cast<const int32_t*>(t.get(fb::DType::Int32, {n, 2}));
      if (!t.ok) return;
      std::vector<quant::QuantMultiplier>& out = img->multipliers[i];
      out.resize(n);
      for (int c = 0; c < n && t.ok; ++c)
        if (!quant::QuantMultiplier::from_parts(mm[2 * c], mm[2 * c + 1], &out[c]))
          t.bad("tensor " + t.name + ": invalid requantisation multiplier at channel " + std::to_string(c));
      v.multiplier = out.data();
    };
    auto one_mult = [&](int32_t mult, int32_t shift, quant::QuantMultiplier* out) {
      if (!quant::QuantMultiplier::from_parts(mult, shift, out))
        t.bad("tensor " + t.name + ": invalid requantisation multiplier");
    };
    switch (op.kind) {
      case ImageOpKind::kConv:
      case ImageOpKind::kGate: {
        const int n = y.c, k = op.kind == ImageOpKind::kConv ? op.kernel * op.kernel * x.c : x.c;
        v.packed = static_cast<const int8_t*>(t.get(fb::DType::Int8, {n, k}, 8));
        v.bias = static_cast<const int32_t*>(t.get(fb::DType::Int32, {n}));
        t.check_bias(v.bias, n);
        mults(n);
        if (op.kind == ImageOpKind::kGate) {
          const int32_t* gp = static_cast<const int32_t*>(t.get(fb::DType::Int32, {5}));
          if (!t.ok) break;
          one_mult(gp[0], gp[1], &v.mean_multiplier);
          v.mean_zero_point = gp[2];
          one_mult(gp[3], gp[4], &v.out_multiplier);
        }
        break;
      }
      case ImageOpKind::kAdd:
      case ImageOpKind::kUpsampleAdd: {
        const int32_t* dp = static_cast<const int32_t*>(t.get(fb::DType::Int32, {3}));
        if (!t.ok) break;
        if (!quant::DualMultiplier::is_valid(dp[0], dp[1], dp[2]))
          t.bad("tensor " + t.name + ": invalid dual multiplier");
        v.dual = quant::DualMultiplier{dp[0], dp[1], dp[2]};
        break;
      }
      case ImageOpKind::kMaxPool:
      case ImageOpKind::kConcat: break;
    }
    t.end();
    if (!t.ok) return false;
  }
  // The input table and the step into the decoder's feature tokens.
  auto whole = [&](int32_t at, const char* name, fb::DType dt, const std::vector<int64_t>& shape) -> const void* {
    if (at < 0 || at >= static_cast<int64_t>(ts->size()) || ts->Get(static_cast<flatbuffers::uoffset_t>(at))->name()->str() != name) {
      t.bad(std::string("image network: tensor ") + name + " is not where the network says");
      return nullptr;
    }
    image_constants_.push_back(at);
    const fb::Tensor* tt = ts->Get(static_cast<flatbuffers::uoffset_t>(at));
    std::vector<int64_t> s;
    if (tt->shape()) s.assign(tt->shape()->begin(), tt->shape()->end());
    uint64_t bytes = dtype_size(dt);
    for (int64_t d : shape) bytes *= static_cast<uint64_t>(d);
    if (tt->dtype() != dt || s != shape || !tt->data() || tt->data()->size() != bytes ||
        reinterpret_cast<uintptr_t>(tt->data()->data()) % 64 != 0) {
      t.bad(std::string("tensor ") + name + ": expected " + dtype_name(dt) + " " + shape_text(shape));
      return nullptr;
    }
    return tt->data()->data();
  };
  p.input_table = static_cast<const int8_t*>(whole(net->input_table(), kImageInputTable, fb::DType::Int8, {3, 256}));
  const int32_t* tf = static_cast<const int32_t*>(
      whole(net->to_features(), kImageToFeatures, fb::DType::Int32, {cfg_.embed_dims, 2}));
  if (!t.ok) return false;
  img->to_features.resize(cfg_.embed_dims);
  for (int c = 0; c < cfg_.embed_dims; ++c)
    if (!quant::QuantMultiplier::from_parts(tf[2 * c], tf[2 * c + 1], &img->to_features[c]))
      return fail(error, std::string("tensor ") + kImageToFeatures + ": invalid multiplier at channel " +
                             std::to_string(c));
  if (std::string e = image_net_params_error(g, p); !e.empty()) return fail(error, "image network: " + e);
  img->memory = ImageNetRunner::memory(g);
  if (!img->memory.error.empty()) return fail(error, "image network: " + img->memory.error);
  if (net->arena_size() != img->memory.arena_bytes || net->scratch_size() != img->memory.scratch_per_worker)
    return fail(error, "image network: its arena (" + std::to_string(net->arena_size()) + " + " +
                           std::to_string(net->scratch_size()) + " bytes per worker) is not this runtime's plan (" +
                           std::to_string(img->memory.arena_bytes) + " + " +
                           std::to_string(img->memory.scratch_per_worker) + ")");
  img->calib_images = net->calib_images();
  image_ = std::move(img);
  return true;
}

bool Model::prepare(std::string* error) {
  TensorRef t{this, error};
  const DecoderDims& d = dims_;
  const int C = d.C, M = d.M;
  auto act = [&](const std::string& name, ActQuant* q) {
    auto it = activations_.find(name);
    if (it == activations_.end()) {
      t.bad("model lacks the quantisation of activation " + name);
      return;
    }
    *q = it->second;
  };
  act(stage::kFeatures, &features_);
  act(stage::kKeyPosCur, &key_pos_cur_q_);
  act(stage::kQueryPos, &query_pos_q_);
  if (d.frames == 2) act(stage::kKeyPosPast, &key_pos_past_q_);
  token_smooth_ = nullptr;
  pe_ = PastEncodingOps();
  layers_.assign(d.L, LayerOps());
  const int qk_out = d.qk_bits == 8 ? 8 : 16;  // storage bits of attention queries and keys
  const bool qk13 = qk_out == 16;

  // Each operator binds the constants it lists, in the order of its kind's groups.
  const auto* ops = root_->operators();
  for (size_t i = 0; i < schedule_.size() && t.ok; ++i) {
    const OpSpec& sp = schedule_[i];
    t.begin(ops->Get(static_cast<flatbuffers::uoffset_t>(i))->constants(), i, sp);
    LayerOps* o = sp.layer >= 0 ? &layers_[sp.layer] : nullptr;
    switch (sp.kind) {
      case OpKind::kQuantizeFeatures:
        t.get(fb::DType::Int32, {d.valid_cells});  // valid_cells_, checked with the layout
        // Token-side smoothing: positive finite factors that keep every channel's entry scale
        // in the range the quantiser handles.
        if (d.smoothing) {
          token_smooth_ = static_cast<const float*>(t.get(fb::DType::Float32, {C}));
          if (t.ok)
            for (int c = 0; c < C; ++c)
              if (!(token_smooth_[c] >= 1e-4f && token_smooth_[c] <= 1e4f)) {
                t.bad("tensor " + t.name + ": factor outside [1e-4, 1e4] at channel " +
                      std::to_string(c));
                break;
              }
        }
        break;
      case OpKind::kPastEncoding: {
        const int h0 = d.pe_hidden[0];
        pe_.freq = static_cast<const int64_t*>(t.get(fb::DType::Int64, {d.bands}));
        if (t.ok)
          for (int b = 0; b < d.bands; ++b)
            if (pe_.freq[b] <= 0 || pe_.freq[b] >= (int64_t(64) << kernels::kFourierFreqFracBits))
              t.bad("tensor " + t.name + ": frequency out of range");
        pe_.sin_table =
            static_cast<const int8_t*>(t.get(fb::DType::Int8, {kernels::kSinTableSize}));
        pe_.dirs = static_cast<const int32_t*>(
            t.get(fb::DType::Int32, {d.cameras, d.valid_cells, 3}));
        if (t.ok)
          for (int64_t j = 0; j < int64_t(d.cameras) * d.valid_cells * 3; ++j)
            if (pe_.dirs[j] < -(1 << 30) || pe_.dirs[j] > (1 << 30)) {
              t.bad("tensor " + t.name + ": a direction is not a unit vector in Q.30");
              break;
            }
        pe_.w1_camera =
            static_cast<const int8_t*>(t.get(fb::DType::Int8, {h0, d.camera_fourier()}, 8));
        t.linear(h0, d.ray_fourier(), false, &pe_.l0);
        const size_t nh = d.pe_hidden.size();
        pe_.gelu.resize(nh);
        for (size_t j = 0; j < nh; ++j)
          if (const void* lut = t.get(fb::DType::Int8, {256}))
            std::memcpy(pe_.gelu[j].table, lut, 256);
        pe_.rest.resize(nh);
        for (size_t j = 1; j <= nh; ++j)
          t.linear(j < nh ? d.pe_hidden[j] : C, d.pe_hidden[j - 1], false, &pe_.rest[j - 1]);
        break;
      }
      case OpKind::kLayerZeroConstants:
        o->x0_const = static_cast<const int16_t*>(t.get(fb::DType::Int16, {C}));
        o->cross_q_const = t.get(qk13 ? fb::DType::Int16 : fb::DType::Int8, {M, C});
        if (o->cross_q_const && qk13) {
          const int16_t* v = static_cast<const int16_t*>(o->cross_q_const);
          for (int64_t j = 0; j < int64_t(M) * C; ++j)
            if (v[j] < -kernels::kAttentionQk16Max || v[j] > kernels::kAttentionQk16Max) {
              t.bad("tensor " + t.name + ": value outside the 13-bit range");
              break;
            }
        }
        query_pos_ = static_cast<const int16_t*>(t.get(fb::DType::Int16, {M, C}));
        break;
      case OpKind::kAddQueryPos:
        query_pos_ = static_cast<const int16_t*>(t.get(fb::DType::Int16, {M, C}));
        t.add(sp.param == LayerParam::kSelfQin ? &o->self_qin : &o->cross_qin);
        break;
      case OpKind::kLinear:
        switch (sp.param) {
          case LayerParam::kSelfQ: t.linear(C, C, false, &o->self_q, 16, qk_out, qk13); break;
          case LayerParam::kSelfK: t.linear(C, C, false, &o->self_k, 16, qk_out, qk13); break;
          case LayerParam::kSelfV: t.linear(C, C, false, &o->self_v, 16); break;
          case LayerParam::kSelfOut: t.linear(C, C, false, &o->self_out, 16, 16); break;
          case LayerParam::kCrossQ: t.linear(C, C, false, &o->cross_q, 16, qk_out, qk13); break;
          case LayerParam::kCrossOut: t.linear(C, C, false, &o->cross_out, 16, 16); break;
          case LayerParam::kFfn1: t.linear(d.ffn, C, true, &o->ffn1, 16, 16); break;
          case LayerParam::kFfn2: t.linear(C, d.ffn, false, &o->ffn2, 16, 16); break;
          default: t.bad(t.who + ": not a linear of a layer"); break;
        }
        break;
      case OpKind::kSelfAttention:
        t.softmax(M, &o->self_softmax);
        break;
      case OpKind::kTokenProjection:
        key_pos_cur_ =
            static_cast<const int8_t*>(t.get(fb::DType::Int8, {d.tokens_per_frame(), C}));
        if (d.token_weight_bits == 16) {
          // The token rows are widened to int16 for these GEMMs (input_bits 16); their weights
          // must then be the int16 ones.
          o->cross_k.output_bits = qk_out;
          for (int f = 0; f < d.frames && t.ok; ++f) {
            t.linear(C, 2 * C, false, &o->cross_k.cat[f], 16, qk_out, qk13);
            if (t.ok && o->cross_k.cat[f].weight_bits != 16)
              t.bad(t.who +
                    ": int16 weights expected (token_weight_bits 16)");
          }
          t.linear(C, C, false, &o->cross_v, 16);
          if (t.ok && o->cross_v.weight_bits != 16)
            t.bad(t.who +
                  ": int16 weights expected (token_weight_bits 16)");
        } else {
          t.dual(C, C, d.frames == 2, &o->cross_k, qk_out);
          t.linear(C, C, false, &o->cross_v);
        }
        break;
      case OpKind::kCrossAttention:
        t.softmax(d.tokens(), &o->cross_softmax);
        break;
      case OpKind::kAddNorm:
        if (sp.param == LayerParam::kAdd0) {
          t.add(&o->add0);
          t.layernorm(C, 16, 16, &o->norm0);
        } else if (sp.param == LayerParam::kAdd1) {
          t.add(&o->add1);
          t.layernorm(C, 16, 16, &o->norm1);
        } else {
          t.add(&o->add2);
          t.layernorm(C, 16, 16, &o->norm2);
        }
        break;
      case OpKind::kHeads: {
        t.layernorm(C, 16, 16, &o->post_norm);
        t.acc(d.classes, C, 16, &o->cls);
        int in = C;
        const int rb = d.reg_hidden_bits;
        o->reg_hidden.resize(d.reg_hidden.size());
        for (size_t j = 0; j < d.reg_hidden.size(); ++j) {
          t.linear(d.reg_hidden[j], in, true, &o->reg_hidden[j], j == 0 ? 16 : rb, rb);
          in = d.reg_hidden[j];
        }
        t.acc(ModelConfig::kCodeSize, in, d.reg_hidden.empty() ? 16 : rb, &o->reg_out);
        query_points_ = static_cast<const float*>(t.get(fb::DType::Float32, {M, 3}));
        if (t.ok)
          for (int j = 0; j < 3 * M; ++j)
            if (!std::isfinite(query_points_[j])) {
              t.bad("tensor " + t.name + ": non-finite value");
              break;
            }
        act(layer_tensor(sp.layer, stage::kLayerOut), &o->layer_out);
        break;
      }
      case OpKind::kDecode:
        break;
    }
    t.end();
  }
  if (!t.ok) {
    root_ = nullptr;
    return false;
  }
  return true;
}

// ---- MappedFile ---------------------------------------------------------------------------

MappedFile::~MappedFile() {
  if (data_) munmap(data_, size_);
}

bool MappedFile::open(const std::string& path, std::string* error) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    *error = "cannot open: " + std::string(std::strerror(errno));
    return false;
  }
  struct stat st;
  if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    *error = "not a regular file";
    return false;
  }
  size_ = static_cast<size_t>(st.st_size);
  if (size_ == 0) {
    ::close(fd);
    *error = "empty file";
    return false;
  }
  void* p = mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (p == MAP_FAILED) {
    size_ = 0;
    *error = "cannot map: " + std::string(std::strerror(errno));
    return false;
  }
  data_ = p;
  return true;
}

}  // namespace int8
}  // namespace vedet
