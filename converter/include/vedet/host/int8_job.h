// Everything the int8 path needs for one frame, loaded from the user's files: the model file
// (mapped and verified), a session, the features and the motion; and the run with its dumps.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "vedet/float/decoder.h"
#include "vedet/host/inputs.h"
#include "vedet/int8/model.h"
#include "vedet/int8/session.h"

namespace vedet {

struct Int8JobFiles {
  std::string model, features, prev_features, motion;
};

struct Int8Job {
  Int8JobFiles files;
  std::unique_ptr<int8::MappedFile> file;
  std::unique_ptr<int8::Model> model;
  std::unique_ptr<int8::Session> session;
  Rig rig;  // the model's rig (cameras with their extrinsics), for the motion file
  NpyArray features, prev_features;
  Motion motion;
  // Or the frame as camera images (a model with an image network): per camera, BGR at the
  // network input size, rows of 3 x input width bytes.
  std::vector<std::vector<uint8_t>> images, prev_images;
};

// Loads and checks every file (each failure names its file). threads 0 = all cores; backend:
// the int8 kernels ("auto": the best this CPU runs; a backend it lacks is refused).
Int8Job load_int8_job(const Int8JobFiles& files, int threads, const std::string& backend = "auto");

// The frame as camera images instead of features (named `images_name`, `prev_images_name` in
// messages): checks the model has an image network and the counts and sizes; a 2-frame model
// needs the past frame's images and the motion.
void set_int8_images(Int8Job& job, std::vector<std::vector<uint8_t>> images,
                     std::vector<std::vector<uint8_t>> prev_images, const std::string& images_name,
                     const std::string& prev_images_name, const std::string& motion_name);

// The same in two steps, for sequences: the model and session once, then each frame's inputs.
// load_int8_frame takes the motion from `motion` when given (named `motion_name` in messages),
// else from the file; `features`/`prev_features` arrays already loaded may be passed to skip
// reading (their paths still name them in messages).
// stream: the session keeps the ring of a stream (int8::Session::run_stream).
Int8Job load_int8_model(const std::string& model, int threads, const std::string& backend = "auto",
                        bool stream = false);
void load_int8_frame(Int8Job& job, const std::string& features, const std::string& prev_features,
                     const std::string& motion_name, const Motion* motion = nullptr,
                     const NpyArray* features_array = nullptr,
                     const NpyArray* prev_features_array = nullptr);

// Runs one frame; with dumps, fills every dump tensor of docs/formats.md (dequantised; the
// key_pos rows of padded cells, which the int8 path never computes, are 0). Throws
// vedet::Error naming the features file on bad input.
// on_stage (optional): also called with every intermediate activation (int8::DumpSink).
void run_int8_job(Int8Job& job, bool dumps, fp::FrameOutput& out,
                  void (*on_stage)(void* ctx, const int8::StageTensor& t) = nullptr,
                  void* stage_ctx = nullptr);

}  // namespace vedet
