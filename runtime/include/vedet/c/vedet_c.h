/* vedet-rt C API: load an int8 model (.vdet), run frames from one arena, get detections.
 *
 * Every function returns VEDET_OK (0) or a negative error code; functions that can fail on
 * input also write a one-line, NUL-terminated reason into err (err_size bytes, may be NULL).
 * A model's bytes are used in place and must outlive the model and its sessions.
 * vedet_session_run allocates nothing and takes no lock (worker threads that went idle for
 * longer than a frame are woken through a condition variable).
 *
 * Threads: a vedet_model is read-only once loaded; sessions of one model may run on different
 * threads at the same time. Calls on one vedet_session must not overlap. vedet_model_free must
 * come after every session of the model is freed.
 */
#ifndef VEDET_C_H_
#define VEDET_C_H_

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

enum {
  VEDET_OK = 0,
  VEDET_ERROR_ARGUMENT = -1, /* a NULL pointer, a bad size or count */
  VEDET_ERROR_MODEL = -2,    /* the model file is unreadable, corrupt or unsupported */
  VEDET_ERROR_ARENA = -3,    /* the arena is too small, misaligned or cannot be allocated */
  VEDET_ERROR_INPUT = -4     /* features or motion rejected (non-finite, out of range) */
};

typedef struct vedet_model vedet_model;
typedef struct vedet_session vedet_session;

typedef struct {
  int label;          /* class index: vedet_model_class_name */
  float score;
  int query;
  float center[3];    /* box bottom centre, lidar frame, metres */
  float size[3];      /* w, l, h */
  float yaw;          /* radians */
  float velocity[2];  /* m/s */
} vedet_detection;

typedef struct {
  int cameras;        /* features: [cameras, channels, feat_h, feat_w] float32 */
  int channels;
  int feat_h, feat_w;
  int frames;         /* 2: the past frame's features and extrinsics are needed too */
  int num_classes;
  int max_detections; /* capacity vedet_session_run needs */
  size_t arena_bytes_1thread;
  int images;         /* 1: the model has an image network (vedet_session_run_images) */
  int input_h, input_w;        /* the network input size (camera images after resize and crop) */
  int original_h, original_w;  /* the rig's camera image size (0 when the rig has none) */
} vedet_model_info;

/* The version of the library: "0.1.0 (git 0123456789ab)" (static storage). */
const char* vedet_version(void);

/* data: the model bytes, 64-byte aligned (vedet_model_load_file maps the file). */
int vedet_model_load(const void* data, size_t size, vedet_model** model, char* err, size_t err_size);
int vedet_model_load_file(const char* path, vedet_model** model, char* err, size_t err_size);
void vedet_model_free(vedet_model* model);
int vedet_model_get_info(const vedet_model* model, vedet_model_info* info);
const char* vedet_model_class_name(const vedet_model* model, int label); /* NULL if out of range */

/* The rig the model was converted for, camera by camera (camera in [0, info.cameras)): its name
 * (static storage of the model; may be NULL), cam2lidar (16 doubles, row-major 4x4: camera ->
 * lidar frame) and the intrinsics of the network input (9 doubles, row-major, after the
 * test-time resize and crop). Any output pointer may be NULL. */
int vedet_model_camera(const vedet_model* model, int camera, const char** name, double* cam2lidar,
                       double* intrinsic);

/* For 2-frame models: the past cameras' extrinsics in the current lidar frame from the ego
 * motion between the frames, cur_from_past (16 doubles, row-major 4x4: the past lidar frame ->
 * the current one). Writes cameras x 16 doubles to past_cam2lidar (each camera's cam2lidar
 * moved by cur_from_past), ready for vedet_session_run. */
int vedet_past_cam2lidar_from_ego_motion(const vedet_model* model, const double* cur_from_past,
                                         double* past_cam2lidar);

/* Bytes of the arena a session with `threads` worker threads needs (threads <= 0: all cores). */
size_t vedet_session_arena_bytes(const vedet_model* model, int threads);

/* arena: NULL to allocate it once here, or the caller's (64-byte aligned, arena_bytes long). */
int vedet_session_create(const vedet_model* model, int threads, void* arena, size_t arena_bytes,
                         vedet_session** session, char* err, size_t err_size);
/* The same with the int8 kernels' backend chosen: NULL or "auto" for the best this CPU runs, or
 * one of vedet_backend_name(i). A backend this build lacks or this CPU cannot execute is refused
 * (VEDET_ERROR_ARGUMENT, the reason in err), never run. */
int vedet_session_create_backend(const vedet_model* model, int threads, const char* backend,
                                 void* arena, size_t arena_bytes, vedet_session** session,
                                 char* err, size_t err_size);
void vedet_session_free(vedet_session* session);
/* The backend a session runs ("scalar", "avx2", "avxvnni", "avx512vnni", "neon", "dotprod", "i8mm"). */
const char* vedet_session_backend(const vedet_session* session);
/* The int8 backends of this build, best first (i in [0, count)); available: this CPU runs it. */
int vedet_backend_count(void);
const char* vedet_backend_name(int i, int* available);

/* One frame. features: [cameras, C, H, W] float32. Two-frame models also take prev_features
 * (same shape), past_cam2lidar (cameras x 16 doubles, row-major 4x4: each past camera in the
 * current lidar frame) and mean_dt (seconds); single-frame models take NULL, NULL, 0.
 * Detections, in descending score, go to out: the first min(found, capacity) of them, and *count
 * is the number found (at most max_detections). A capacity below that is not an error: a
 * caller that wants every detection passes max_detections (vedet_model_info), one that wants
 * the best k passes k. out may be NULL when capacity is 0. */
int vedet_session_run(vedet_session* session, const float* features, const float* prev_features,
                      const double* past_cam2lidar, double mean_dt, vedet_detection* out,
                      int capacity, int* count, char* err, size_t err_size);

/* One frame as camera images (a model with an image network: info.images = 1): images holds
 * one pointer per camera in rig order, each 8-bit B, G, R interleaved, height x width either
 * the rig's original size (then resized and cropped as the released test pipeline does: PIL's
 * bicubic resize, bottom crop) or the network input size, rows row_stride bytes apart (0: 3 *
 * width). prev_images: the past frame's, same size (2-frame models; NULL otherwise); the rest
 * as vedet_session_run. Integer-only from the pixels to the head accumulators. */
int vedet_session_run_images(vedet_session* session, const unsigned char* const* images,
                             const unsigned char* const* prev_images, int height, int width,
                             size_t row_stride, const double* past_cam2lidar, double mean_dt,
                             vedet_detection* out, int capacity, int* count, char* err,
                             size_t err_size);

/* Streams: a session fed every camera frame of a scene in order (a 2-frame model with an image
 * network keeps the feature tokens of the frames it pairs later frames with, in its arena; the
 * past frame of each is picked as the released test pipeline picks its camera sweep: see
 * docs/inference.md). vedet_session_arena_bytes_stream: the arena such a session needs. */
size_t vedet_session_arena_bytes_stream(const vedet_model* model, int threads);
int vedet_session_create_stream(const vedet_model* model, int threads, void* arena,
                                size_t arena_bytes, vedet_session** session, char* err,
                                size_t err_size);
/* One frame of the stream: its camera images as vedet_session_run_images takes them, its
 * timestamp (seconds, increasing within a scene) and lidar2global (16 doubles, row-major 4x4:
 * the lidar frame's pose in the world; ignored by single-frame models). */
int vedet_session_run_stream(vedet_session* session, const unsigned char* const* images, int height,
                             int width, size_t row_stride, double timestamp,
                             const double* lidar2global, vedet_detection* out, int capacity,
                             int* count, char* err, size_t err_size);
/* The next vedet_session_run_stream begins a scene (no earlier frames). */
void vedet_session_start_scene(vedet_session* session);

#ifdef __cplusplus
}
#endif

#endif /* VEDET_C_H_ */
