/* A C program using an installed vedet-rt through its C API (libvedet.so): loads an int8 model,
 * runs one frame from raw float32 inputs, prints the detections one per line.
 *
 *   detect MODEL FEATURES.f32 [PREV_FEATURES.f32 PAST_CAM2LIDAR.txt MEAN_DT]
 *
 * FEATURES: [cameras, C, H, W] float32, native byte order, no header. PAST_CAM2LIDAR: cameras x
 * 16 numbers (row-major 4x4), whitespace-separated. Output per detection:
 * "label score x y z w l h yaw vx vy" with 9 significant digits. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vedet/c/vedet_c.h"

static float* read_floats(const char* path, size_t n) {
  FILE* f = fopen(path, "rb");
  if (!f) {
    fprintf(stderr, "detect: %s: cannot open\n", path);
    return NULL;
  }
  float* v = malloc(n * sizeof(float));
  const size_t got = v ? fread(v, sizeof(float), n, f) : 0;
  const int extra = fgetc(f) != EOF;
  fclose(f);
  if (got != n || extra) {
    fprintf(stderr, "detect: %s: expected exactly %zu float32 values\n", path, n);
    free(v);
    return NULL;
  }
  return v;
}

int main(int argc, char** argv) {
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
  for (int i = 0; i < count; ++i) {
    const vedet_detection* d = &det[i];
    printf("%s %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n",
           vedet_model_class_name(model, d->label), d->score, d->center[0], d->center[1],
           d->center[2], d->size[0], d->size[1], d->size[2], d->yaw, d->velocity[0],
           d->velocity[1]);
  }
  vedet_session_free(session);
  vedet_model_free(model);
  free(det);
  free(arena);
  free(feat);
  free(prev);
  free(past);
  return 0;
}
