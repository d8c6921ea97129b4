// Everything the float path needs for one frame, loaded from the user's files, and the dumps.
#pragma once
#include <memory>
#include <string>

#include "vedet/float/decoder.h"
#include "vedet/float/image_net.h"
#include "vedet/host/inputs.h"
#include "vedet/host/tensor_map.h"

namespace vedet {

struct FloatJobFiles {
  std::string checkpoint, config, rig, features, prev_features, motion;
  // The frame comes as camera images: the checkpoint's backbone and neck (the configuration's
  // "backbone" section) make the features; `features` and `prev_features` are then unused.
  bool images = false;
};

struct FloatJob {
  ModelConfig cfg;
  std::string config_path;
  Rig rig;
  std::unique_ptr<fp::FloatDecoder> decoder;
  std::unique_ptr<fp::FloatImageNet> image_net;  // only when loaded with files.images
  NpyArray features, prev_features;
  Motion motion;
  fp::FrameInput input() const;
};

// The image network of a configuration's backbone section for a rig, with its weights from
// the checkpoint's img_backbone.* / img_neck.* keys (throws vedet::Error naming the file: no
// backbone section, a rig whose padded input does not give the decoder's feature map, a
// missing key or a wrong shape).
struct ImageNetParts {
  ImageGraph graph;
  fp::ImageNetWeights weights;
};
ImageNetParts image_net_parts(const TensorMap& tensors, const ModelConfig& cfg, const Rig& rig,
                              const std::string& config_path, const std::string& rig_path,
                              const std::string& checkpoint_path);

// Loads and checks every file (each failure names its file). threads 0 = all cores.
FloatJob load_float_job(const FloatJobFiles& files, const fp::FloatOptions& options);

// The same in two steps, for sequences (files.features, prev_features and motion unused by the
// first): see load_int8_frame.
FloatJob load_float_model(const FloatJobFiles& files, const fp::FloatOptions& options);
void load_float_frame(FloatJob& job, const std::string& features, const std::string& prev_features,
                      const std::string& motion_name, const Motion* motion = nullptr,
                      const NpyArray* features_array = nullptr,
                      const NpyArray* prev_features_array = nullptr);

// The features of one frame, [cameras, C, H, W], from its camera images (rig order, at the
// network input size) through the image network (pass them to load_float_frame). Throws
// vedet::Error for a wrong count or size.
NpyArray float_features_from_images(FloatJob& job, const std::vector<fp::CameraImage>& images);

// Writes the dump tensors (docs/formats.md, "Dumps") into dir (created if missing).
void write_dumps(const std::string& dir, const ModelConfig& cfg, int tokens,
                 const fp::FrameOutput& out);
// The files write_dumps writes into its directory.
const std::vector<std::string>& dump_file_names();

}  // namespace vedet
