/* A C program using an installed vedet-rt through its C API (libvedet.so): loads an int8 model,
 * runs one frame from raw float32 features or raw 8-bit camera images, prints the detections
 * one per line.
 *
 *   detect MODEL FEATURES.f32 [PREV_FEATURES.f32 PAST_CAM2LIDAR.txt MEAN_DT]
 *   detect MODEL --images HEIGHT WIDTH CAMERA.bgr... [--prev PREV.bgr... CUR_FROM_PAST.txt DT]
 *
 * (--prev: a 2-frame model's past frame, same size, with the ego motion between the frames:
 * CUR_FROM_PAST 16 numbers (row-major 4x4, the past lidar frame -> the current one), DT the
 * seconds between them; the past cameras' extrinsics come from the library.)
 *
 * FEATURES: [cameras, C, H, W] float32, native byte order, no header. PAST_CAM2LIDAR: cameras x
 * 16 numbers (row-major 4x4), whitespace-separated. CAMERA.bgr: HEIGHT x WIDTH x 3 bytes (B, G,
 * R), one file per camera in rig order. Output per detection:
 * "label score x y z w l h yaw vx vy" with 9 significant digits. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vedet/c/vedet_c.h"

/* Exactly count items of size bytes from path (no more, no fewer) into a new buffer; NULL and
 * one line naming the file otherwise. */
static void* read_exact(const char* path, size_t count, size_t size, const char* what) {
  FILE* f = fopen(path, "rb");
  if (!f) {
    fprintf(stderr, "detect: %s: cannot open\n", path);
    return NULL;
  }
  void* v = malloc(count * size);
  const size_t got = v ? fread(v, size, count, f) : 0;
  const int extra = fgetc(f) != EOF;
  fclose(f);
  if (got != count || extra) {
    fprintf(stderr, "detect: %s: expected exactly %zu %s\n", path, count, what);
    free(v);
    return NULL;
  }
  return v;
}

static float* read_floats(const char* path, size_t n) {
  return read_exact(path, n, sizeof(float), "float32 values");
}

static unsigned char* read_bytes(const char* path, size_t n) {
  return read_exact(path, n, 1, "bytes");
}

static void print_detections(const vedet_model* model, const vedet_detection* det, int count) {
  for (int i = 0; i < count; ++i) {
    const vedet_detection* d = &det[i];
    printf("%s %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n",
           vedet_model_class_name(model, d->label), d->score, d->center[0], d->center[1],
           d->center[2], d->size[0], d->size[1], d->size[2], d->yaw, d->velocity[0],
           d->velocity[1]);
  }
}

/* Exactly n whitespace-separated numbers from path; 0 and one line naming the file otherwise. */
static int read_numbers(const char* path, double* v, int n) {
  FILE* f = fopen(path, "r");
  if (!f) {
    fprintf(stderr, "detect: %s: cannot open\n", path);
    return 0;
  }
  int i = 0;
  while (i < n && fscanf(f, "%lf", &v[i]) == 1) ++i;
  double extra;
  const int more = fscanf(f, "%lf", &extra) == 1;
  fclose(f);
  if (i != n || more) {
    fprintf(stderr, "detect: %s: expected exactly %d numbers\n", path, n);
    return 0;
  }
  return 1;
}

/* detect MODEL --images H W CAMERA.bgr... [--prev PREV.bgr... CUR_FROM_PAST.txt DT]: the
 * session's arena from the library. */
static int detect_images(int argc, char** argv) {
  char err[256];
  vedet_model* model = NULL;
  if (vedet_model_load_file(argv[1], &model, err, sizeof err) != VEDET_OK) {
    fprintf(stderr, "detect: %s\n", err);
    return 1;
  }
  vedet_model_info info;
  vedet_model_get_info(model, &info);
  const int h = atoi(argv[3]), w = atoi(argv[4]);
  const int cams = info.cameras;
  const int two = info.frames == 2;
  const int want_argc = 5 + cams + (two ? 1 + cams + 2 : 0);
  if (!info.images || cams > 64 || argc != want_argc || h <= 0 || w <= 0 ||
      (two && strcmp(argv[5 + cams], "--prev") != 0)) {
    fprintf(stderr, "detect: --images needs a model with an image network and %d camera files%s\n",
            cams, two ? ", then --prev, the past frame's files, CUR_FROM_PAST.txt and DT" : "");
    return 2;
  }
  const unsigned char* images[64];
  const unsigned char* prev_images[64];
  double cur_from_past[16], past[64 * 16];
  double dt = 0;
  for (int c = 0; c < cams; ++c)
    if (!(images[c] = read_bytes(argv[5 + c], (size_t)h * w * 3))) return 1;
  if (two) {
    for (int c = 0; c < cams; ++c)
      if (!(prev_images[c] = read_bytes(argv[6 + cams + c], (size_t)h * w * 3))) return 1;
    if (!read_numbers(argv[6 + 2 * cams], cur_from_past, 16)) return 1;
    dt = strtod(argv[7 + 2 * cams], NULL);
    if (vedet_past_cam2lidar_from_ego_motion(model, cur_from_past, past) != VEDET_OK) {
      fprintf(stderr, "detect: %s: not a usable ego motion\n", argv[6 + 2 * cams]);
      return 1;
    }
  }
  vedet_session* session = NULL;
  if (vedet_session_create(model, 1, NULL, 0, &session, err, sizeof err) != VEDET_OK) {
    fprintf(stderr, "detect: %s\n", err);
    return 1;
  }
  vedet_detection* det = calloc((size_t)info.max_detections, sizeof(vedet_detection));
  int count = 0;
  if (vedet_session_run_images(session, images, two ? prev_images : NULL, h, w, 0, two ? past : NULL,
                               dt, det, info.max_detections, &count, err, sizeof err) != VEDET_OK) {
    fprintf(stderr, "detect: %s\n", err);
    return 1;
  }
  print_detections(model, det, count);
  vedet_session_free(session);
  vedet_model_free(model);
  free(det);
  for (int c = 0; c < cams; ++c) {
    free((void*)images[c]);
    if (two) free((void*)prev_images[c]);
  }
  return 0;
}

int main(int argc, char** argv) {
  if (argc >= 5 && strcmp(argv[2], "--images") == 0) return detect_images(argc, argv);
  if (argc != 3 && argc != 6) {
    fprintf(stderr, "usage: detect MODEL FEATURES.f32 [PREV.f32 PAST_CAM2LIDAR.txt MEAN_DT]\n");
    return 2;
  }
  char err[256];
  vedet_model* model = NULL;
  if (vedet_model_load_file(argv[1], &model, err, sizeof err) != VEDET_OK) {
    fprintf(stderr, "detect: %s\n", err);
    return 1;
  }
  vedet_model_info info;
  vedet_model_get_info(model, &info);
  if ((info.frames == 2) != (argc == 6)) {
    fprintf(stderr, "detect: the model takes %d frame(s)\n", info.frames);
    return 2;
  }
  const size_t n = (size_t)info.cameras * info.channels * info.feat_h * info.feat_w;
  float* feat = read_floats(argv[2], n);
  float* prev = NULL;
  double* past = NULL;
  double mean_dt = 0;
  if (!feat) return 1;
  if (argc == 6) {
    prev = read_floats(argv[3], n);
    past = malloc((size_t)info.cameras * 16 * sizeof(double));
    FILE* f = fopen(argv[4], "r");
    if (!prev || !past || !f) {
      fprintf(stderr, "detect: cannot read the past frame's inputs\n");
      return 1;
    }
    for (int i = 0; i < info.cameras * 16; ++i)
      if (fscanf(f, "%lf", &past[i]) != 1) {
        fprintf(stderr, "detect: %s: expected %d numbers\n", argv[4], info.cameras * 16);
        return 1;
      }
    fclose(f);
    mean_dt = strtod(argv[5], NULL);
  }
  /* The arena on the caller's side, one worker thread. */
  const size_t bytes = vedet_session_arena_bytes(model, 1);
  void* arena = aligned_alloc(64, (bytes + 63) / 64 * 64);
  vedet_session* session = NULL;
  if (vedet_session_create(model, 1, arena, bytes, &session, err, sizeof err) != VEDET_OK) {
    fprintf(stderr, "detect: %s\n", err);
    return 1;
  }
  vedet_detection* det = calloc((size_t)info.max_detections, sizeof(vedet_detection));
  int count = 0;
  if (vedet_session_run(session, feat, prev, past, mean_dt, det, info.max_detections, &count, err,
                        sizeof err) != VEDET_OK) {
    fprintf(stderr, "detect: %s\n", err);
    return 1;
  }
  print_detections(model, det, count);
  vedet_session_free(session);
  vedet_model_free(model);
  free(det);
  free(arena);
  free(feat);
  free(prev);
  free(past);
  return 0;
}
