#include "model_writer.h"

#include <cstdio>
#include <map>

#include "vedet/error.h"
#include "vedet/host/output_file.h"
#include "int8/image_net_int8.h"
#include "vedet/int8/model.h"
#include "vedet/quant/softmax.h"

namespace vedet {

void ModelWriter::add_tensor(const std::string& name, fb::DType dtype, std::vector<int64_t> shape,
                             std::vector<uint8_t> bytes) {
  tensors_.push_back({name, dtype, std::move(shape), std::move(bytes)});
}

uint64_t ModelWriter::write(const std::string& path, const Meta& m) {
  std::map<std::string, int32_t> index;
  for (const Pending& p : tensors_)
    if (!index.emplace(p.name, static_cast<int32_t>(index.size())).second)
      throw Error("converter: tensor " + p.name + " written twice");
  // Every operator's constants by index; every tensor read by some operator.
  std::vector<std::vector<int32_t>> constants;
  std::vector<bool> read(tensors_.size(), false);
  for (const int8::OpSpec& o : m.operators) {
    constants.emplace_back();
    for (const std::string& c : o.constants) {
      auto it = index.find(c);
      if (it == index.end())
        throw Error("converter: operator " + std::string(o.name) + " reads tensor " + c +
                    ", which was not written");
      constants.back().push_back(it->second);
      read[it->second] = true;
    }
  }
  std::vector<std::vector<int32_t>> image_constants;
  auto index_of = [&](const std::string& c) {
    auto it = index.find(c);
    if (it == index.end()) throw Error("converter: the image network reads tensor " + c + ", which was not written");
    read[it->second] = true;
    return it->second;
  };
  int32_t input_table = -1, to_features = -1;
  if (m.image.present) {
    for (const ImageOperator& o : m.image.operators) {
      image_constants.emplace_back();
      for (const std::string& c : o.constants) image_constants.back().push_back(index_of(c));
    }
    input_table = index_of(int8::kImageInputTable);
    to_features = index_of(int8::kImageToFeatures);
  }
  for (size_t i = 0; i < tensors_.size(); ++i)
    if (!read[i]) throw Error("converter: tensor " + tensors_[i].name + " is read by no operator");

  flatbuffers::FlatBufferBuilder b(1 << 20);
  std::vector<flatbuffers::Offset<fb::Tensor>> tensors;
  for (const Pending& p : tensors_) {
    b.ForceVectorAlignment(p.bytes.size(), sizeof(uint8_t), 64);
    const auto data = b.CreateVector(p.bytes);
    const auto shape = b.CreateVector(p.shape);
    const auto name = b.CreateString(p.name);
    tensors.push_back(fb::CreateTensor(b, name, p.dtype, shape, 0, data));
  }
  const auto tensor_vec = b.CreateVector(tensors);

  const ModelConfig& c = m.cfg;
  std::vector<flatbuffers::Offset<flatbuffers::String>> classes;
  for (const std::string& s : c.classes) classes.push_back(b.CreateString(s));
  flatbuffers::Offset<fb::Backbone> backbone = 0;
  if (c.backbone.kind != BackboneKind::kNone) {
    const BackboneConfig& bb = c.backbone;
    backbone = fb::CreateBackbone(
        b, static_cast<int8_t>(bb.kind), b.CreateString(bb.spec), b.CreateVector(bb.widths), bb.depth,
        bb.caffe_style, b.CreateVector(std::vector<double>(bb.mean.begin(), bb.mean.end())),
        b.CreateVector(std::vector<double>(bb.std.begin(), bb.std.end())), bb.rgb);
  }
  const auto cfg = fb::CreateModelConfig(
      b, b.CreateString(c.name), c.embed_dims, c.num_layers, c.num_heads, c.ffn_dims, c.num_query,
      b.CreateVector(classes), c.fourier_bands, c.max_frequency, b.CreateVector(c.pe_hidden_dims),
      b.CreateVector(c.reg_hidden_dims),
      b.CreateVector(std::vector<double>(c.pc_range.begin(), c.pc_range.end())),
      b.CreateVector(std::vector<double>(c.post_center_range.begin(), c.post_center_range.end())),
      c.max_num, c.frames, c.time_range, c.feature_stride, static_cast<int8_t>(c.box_yaw), backbone,
      b.CreateVector(std::vector<int>(c.past_sweep_range.begin(), c.past_sweep_range.end())));

  std::vector<flatbuffers::Offset<fb::Camera>> cams;
  for (const RigCamera& cam : m.rig.cameras) {
    const Mat3 k = intrinsics_as_used(cam.intrinsic, m.layout);
    std::vector<double> kv, ev;
    for (const auto& r : k) kv.insert(kv.end(), r.begin(), r.end());
    for (const auto& r : cam.cam2lidar) ev.insert(ev.end(), r.begin(), r.end());
    cams.push_back(fb::CreateCamera(b, b.CreateString(cam.name), b.CreateVector(kv),
                                    b.CreateVector(ev)));
  }
  const ImageLayout& l = m.layout;
  const uint64_t rig_hash = int8::rig_hash(m.rig, l);
  const auto rig = fb::CreateRig(b, b.CreateString(m.rig.name), m.rig.original_h,
                                 m.rig.original_w, l.input_h, l.input_w, l.pad_h, l.pad_w,
                                 l.feat_h, l.feat_w, b.CreateVector(cams), rig_hash);

  std::vector<flatbuffers::Offset<fb::ArenaBuffer>> bufs;
  for (size_t i = 0; i < m.buffers.size(); ++i) {
    const int8::BufferSpec& s = m.buffers[i];
    bufs.push_back(fb::CreateArenaBuffer(b, b.CreateString(s.name), m.offsets[i], s.size,
                                         s.alignment, s.first_op, s.last_op));
  }
  const auto plan = fb::CreateMemoryPlan(b, b.CreateVector(bufs), m.arena_size, m.lower_bound,
                                         m.scratch_size);

  std::vector<flatbuffers::Offset<flatbuffers::String>> i16;
  for (const std::string& s : m.int16_tensors) i16.push_back(b.CreateString(s));
  const auto calib = fb::CreateCalibration(b, b.CreateString(m.calib_method), m.calib_frames,
                                           m.calib_hash, b.CreateVector(i16), m.smoothing,
                                           m.qk_bits, m.reg_hidden_bits, m.token_weight_bits,
                                           m.smoothing_alpha);

  // The activations that live in the arena: every stage instance of the operator list.
  std::map<std::string, const int8::StageSpec*> stages;
  for (const int8::OpSpec& o : m.operators)
    for (const int8::StageSpec& st : o.stages)
      stages[o.layer < 0 ? std::string(st.name) : int8::layer_tensor(o.layer, st.name)] = &st;
  std::vector<flatbuffers::Offset<fb::Activation>> acts;
  size_t placed = 0;
  for (const ActivationSummary& a : m.activations) {
    const auto it = stages.find(a.name);
    const int8::StageSpec* st = it == stages.end() ? nullptr : it->second;
    if (st && (st->bits == 8) != (a.bits == 8))
      throw Error("converter: activation " + a.name + " is calibrated at " +
                  std::to_string(a.bits) + " bits, its stage holds " + std::to_string(st->bits));
    placed += st != nullptr;
    acts.push_back(fb::CreateActivation(
        b, b.CreateString(a.name), a.bits == 8 ? fb::DType::Int8 : fb::DType::Int16, a.scale,
        a.zero_point, a.saturation, a.min, a.max, st ? st->buffer : -1,
        st ? b.CreateVector(st->shape) : 0));
  }
  if (placed != stages.size())
    throw Error("converter: " + std::to_string(stages.size() - placed) +
                " stages of the operator list have no calibrated activation");
  const auto acts_vec = b.CreateVector(acts);

  std::vector<flatbuffers::Offset<fb::Operator>> ops;
  for (size_t i = 0; i < m.operators.size(); ++i) {
    const int8::OpSpec& o = m.operators[i];
    std::vector<int32_t> in(o.reads.begin(), o.reads.end()), out(o.writes.begin(), o.writes.end());
    ops.push_back(fb::CreateOperator(b, static_cast<fb::OpKind>(o.kind), b.CreateString(o.name),
                                     o.layer, b.CreateVector(in), b.CreateVector(out),
                                     o.dumps_only, b.CreateVector(constants[i])));
  }
  const auto ops_vec = b.CreateVector(ops);

  flatbuffers::Offset<fb::ImageNetwork> image = 0;
  if (m.image.present) {
    std::vector<flatbuffers::Offset<fb::ImageActivation>> ia;
    for (const ActivationSummary& a : m.image.activations)
      ia.push_back(fb::CreateImageActivation(b, b.CreateString(a.name), a.scale, a.zero_point, a.min, a.max));
    std::vector<flatbuffers::Offset<fb::ImageOperator>> io;
    for (size_t i = 0; i < m.image.operators.size(); ++i) {
      const ImageOperator& o = m.image.operators[i];
      io.push_back(fb::CreateImageOperator(b, static_cast<uint8_t>(o.kind), b.CreateString(o.name),
                                           b.CreateVector(image_constants[i])));
    }
    image = fb::CreateImageNetwork(b, b.CreateVector(ia), b.CreateVector(io), input_table, to_features,
                                   m.image.arena_size, m.image.scratch_size, m.image.calib_images,
                                   b.CreateString(m.image.calib_method));
  }
  const auto model = fb::CreateModel(b, int8::kSchemaVersion, b.CreateString("vedet-convert"),
                                     cfg, rig, tensor_vec, plan, calib, acts_vec, ops_vec, image,
                                     quant::kSoftmaxKeyTile);
  fb::FinishModelBuffer(b, model);

  const size_t n = b.GetSize();
  write_file_atomic(path, b.GetBufferPointer(), n);
  return n;
}

}  // namespace vedet
