// Runs the int8 decoder of a Model on one frame at a time, from one arena.
//
// The arena holds every activation buffer at the offsets of the model's memory plan plus one
// scratch block per worker thread: required_arena_bytes(model, threads) bytes, 64-byte aligned,
// supplied by the caller or allocated once by init(). A model with an image network also keeps
// one camera's backbone activations and its resized image there (where the decoder's buffers
// other than the features are, when they fit: the backbone runs before the decoder). run() then
// allocates nothing, throws nothing and computes in integers from the quantised features (or
// the 8-bit pixels) to the int32 head outputs; floating point is used only to quantise float
// features (and the past cameras' poses) on entry and to decode detections on exit.
//
// Threads: a loaded Model is never written after load(), so any number of Sessions of one Model
// may run on different threads at the same time, each with its own arena and worker threads.
// One Session runs one frame at a time: calls on the same Session must not overlap.
// (tests/int8/test_concurrent_sessions.cc, also under ThreadSanitizer.)
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

#include "vedet/detection.h"
#include "vedet/int8/model.h"
#include "vedet/rig.h"

namespace vedet {
class ThreadPool;

namespace int8 {

struct SessionOptions {
  int threads = 1;             // worker threads including the caller (<= 0: all cores)
  void* arena = nullptr;       // caller's arena, 64-byte aligned; nullptr: allocated by init()
  size_t arena_bytes = 0;      // its size: at least required_arena_bytes(model, threads)
  // int8 kernels: "auto" (nullptr or empty: the best this CPU runs) or a backend name
  // (int8_backends()); a backend the CPU lacks is refused by init(), never run.
  const char* backend = nullptr;
  // Streams (run_stream): also keep the feature tokens of the frames a later frame pairs with
  // (2-frame models with an image network: the arena grows by a ring of
  // past_sweep_index(27+, range) + 2 frames of tokens).
  bool stream = false;
};

// The int8 backends of this build, best first, and whether this CPU runs each.
struct BackendInfo {
  const char* name;
  bool runs_here;
};
int int8_backend_count();
BackendInfo int8_backend(int i);

// One frame's camera images (a model with an image network, Model::image_network()): one per
// camera in rig order, 8-bit, 3 interleaved channels in B, G, R order (as OpenCV decodes files;
// the model's channel_order decides what the network reads), either at the rig's original size
// (then resized and cropped as the released test pipeline does: PIL's bicubic resize, bottom
// crop) or already at the network input size.
struct CameraImages {
  const uint8_t* const* bgr = nullptr;  // [cameras]
  int height = 0, width = 0;
  int64_t row_stride = 0;               // bytes between rows; 0: 3 * width
};

struct FrameInput {
  // The frame: features, or (a model with an image network) camera images; one of the two.
  const float* features = nullptr;       // [cameras, C, H, W] float32
  const float* prev_features = nullptr;  // 2-frame models: the past frame, same shape
  CameraImages images, prev_images;      // instead of features / prev_features
  const Mat4* past_cam2lidar = nullptr;  // 2-frame models: one per camera, current lidar frame
  int past_cameras = 0;
  double mean_dt = 0;                    // 2-frame models: mean of t_cur - t_past, seconds
};

// A stream: every camera frame of a scene in order, each with its time and the lidar frame's
// pose. The session runs the backbone once per frame and keeps the frames' feature tokens; the
// past frame of each is picked as the released test pipeline picks its camera sweep
// (LoadMultiViewImageFromMultiSweepsFiles, test mode, sweep_range [lo, hi] = the configuration's
// past_sweep_range): with n earlier frames in the scene, sweep k = past_sweep_index(n, lo, hi),
// i.e. the frame k + 1 frames back, its cameras placed in the current lidar frame by the two
// poses and dt = the difference of the timestamps; the scene's first frame pairs with itself,
// (lo + hi) / 2 x 0.083 s earlier (pad_empty_sweeps).
struct StreamFrame {
  CameraImages images;
  double timestamp = 0;               // seconds, increasing within a scene
  const Mat4* lidar2global = nullptr;  // the lidar frame's pose (world from lidar); 2-frame models
};

// lo + int((min(hi, n) - lo) / 2), at most n - 1 (and at least 0); -1 when n = 0.
int past_sweep_index(int earlier_frames, int lo, int hi);

// What a dump sees after each layer (only when run() is given a sink: then the heads run on
// every layer, not just the last).
struct LayerDump {
  int layer = 0;
  const int16_t* layer_out = nullptr;  // o_l, [M x C]
  ActQuant layer_out_quant;
  const float* cls = nullptr;         // [M x classes] logits
  const float* box = nullptr;         // [M x 10] corrected box codes
};

// Every intermediate activation as it is produced, for per-stage drift analysis: `stage` is
// the activation's name without the layer prefix ("features", "key_pos_past", or per layer
// "self.q", "cross.k" (head-major), "res1" (int16), "x1" (int16), ...); layer is -1 for the
// frame's inputs. Its quantisation is Model::activation("l<layer>.<stage>") (or "<stage>").
struct StageTensor {
  int layer = -1;
  const char* stage = nullptr;
  const void* data = nullptr;
  int bits = 8;  // 8: int8_t, 16: int16_t
  size_t count = 0;
};

struct DumpSink {
  void* ctx = nullptr;
  void (*on_layer)(void* ctx, const LayerDump& dump) = nullptr;
  void (*on_stage)(void* ctx, const StageTensor& t) = nullptr;  // optional
};

class Session {
 public:
  Session();
  ~Session();
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;

  static uint64_t required_arena_bytes(const Model& model, int threads, bool stream = false);

  // False with *error set when the options do not fit the model (arena too small or
  // misaligned). The model must outlive the session.
  bool init(const Model& model, const SessionOptions& options, std::string* error);

  // Decodes one frame into out[0 .. *count) (capacity >= config().max_num). Returns nullptr on
  // success, else a static message (bad input: missing or non-finite features, images of the
  // wrong count or size or for a model without an image network, missing past frame, a past
  // camera outside the encodable range). No heap, no exceptions.
  const char* run(const FrameInput& in, Detection* out, int capacity, int* count,
                  const DumpSink* sink = nullptr);

  // One frame of a stream (see StreamFrame; the session must be initialised with stream set):
  // the backbone on its images, the past frame from the ring. Same results and errors as run().
  // A frame refused before its backbone ran (missing pose, a timestamp not after the last) is
  // not kept.
  const char* run_stream(const StreamFrame& frame, Detection* out, int capacity, int* count,
                         const DumpSink* sink = nullptr);
  // The next run_stream begins a scene (no earlier frames).
  void start_scene();

  int threads() const;
  const char* backend() const;  // the kernels' backend name
  // After run(): the past frame's positional encoding [tokens_per_frame x C] (2-frame models).
  const int8_t* key_pos_past() const;
  // After run() / run_stream(): wall time of the image network (resize, backbone, neck, tokens)
  // in that frame, both frames' for a 2-frame run() from images; 0 for features.
  double last_image_network_ms() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace int8
}  // namespace vedet
