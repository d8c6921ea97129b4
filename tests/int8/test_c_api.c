/* The C API from C: the version, load, describe (the rig too), create a session on a caller
 * arena, run a frame, and the error paths. The frame: zero features for both frames, every past
 * camera at the identity pose; the detections must equal a second run (deterministic); a smaller
 * capacity gets the best ones and the count found. The past extrinsics from an ego motion equal
 * the motion times each camera's extrinsic, multiplied out here. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vedet/c/vedet_c.h"

static int failures = 0;
#define CHECK(cond)                                                 \
  do {                                                              \
    if (!(cond)) {                                                  \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
      ++failures;                                                   \
    }                                                               \
  } while (0)

int main(void) {
  const char* path = getenv("VEDET_INT8_MODEL");
  char err[256];
  vedet_model* model = NULL;
  if (!path) {
    fprintf(stderr, "VEDET_INT8_MODEL is not set\n");
    return 2;
  }
  CHECK(strncmp(vedet_version(), "0.1.0 (git ", 11) == 0);
  CHECK(vedet_model_load_file("/nonexistent/model.vdet", &model, err, sizeof err) == VEDET_ERROR_MODEL);
  CHECK(model == NULL && strstr(err, "/nonexistent/model.vdet") != NULL);
  CHECK(vedet_model_load_file(path, &model, err, sizeof err) == VEDET_OK);
  if (!model) return 1;
  vedet_model_info info;
  CHECK(vedet_model_get_info(model, &info) == VEDET_OK);
  CHECK(info.cameras > 0 && info.channels > 0 && info.frames == 2 && info.max_detections > 0);
  CHECK(vedet_model_class_name(model, 0) != NULL);
  CHECK(vedet_model_class_name(model, info.num_classes) == NULL);

  /* The rig, and the past extrinsics from an ego motion. */
  double* rig = calloc((size_t)info.cameras * 16, sizeof(double));
  double* moved = calloc((size_t)info.cameras * 16, sizeof(double));
  const char* name = NULL;
  double k[9];
  for (int c = 0; c < info.cameras; ++c) {
    CHECK(vedet_model_camera(model, c, &name, rig + 16 * c, k) == VEDET_OK);
    CHECK(name != NULL && name[0] != '\0');
    CHECK(k[8] == 1.0 && k[0] > 0 && k[4] > 0);
    const double* e = rig + 16 * c;
    CHECK(e[12] == 0 && e[13] == 0 && e[14] == 0 && e[15] == 1);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        double dot = 0;
        for (int r = 0; r < 3; ++r) dot += e[r * 4 + i] * e[r * 4 + j];
        CHECK(fabs(dot - (i == j ? 1.0 : 0.0)) < 1e-9);
      }
  }
  CHECK(vedet_model_camera(model, info.cameras, NULL, NULL, NULL) == VEDET_ERROR_ARGUMENT);
  CHECK(vedet_model_camera(model, -1, NULL, NULL, NULL) == VEDET_ERROR_ARGUMENT);
  const double yaw = 0.1;
  const double t[16] = {cos(yaw), -sin(yaw), 0, -2.5, sin(yaw), cos(yaw), 0, 0.3, 0, 0, 1, 0.02, 0, 0, 0, 1};
  CHECK(vedet_past_cam2lidar_from_ego_motion(model, t, moved) == VEDET_OK);
  double worst = 0;
  for (int c = 0; c < info.cameras; ++c)
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) {
        double v = 0;
        for (int r = 0; r < 4; ++r) v += t[i * 4 + r] * rig[16 * c + r * 4 + j];
        const double d = fabs(v - moved[16 * c + i * 4 + j]);
        if (d > worst) worst = d;
      }
  CHECK(worst < 1e-12);
  CHECK(vedet_past_cam2lidar_from_ego_motion(model, NULL, moved) == VEDET_ERROR_ARGUMENT);

  const size_t need = vedet_session_arena_bytes(model, 1);
  CHECK(need == info.arena_bytes_1thread && need > 0);
  vedet_session* session = NULL;
  void* arena = aligned_alloc(64, (need + 63) / 64 * 64);
  CHECK(vedet_session_create(model, 1, arena, need - 1, &session, err, sizeof err) == VEDET_ERROR_ARENA);
  CHECK(session == NULL && strstr(err, "arena too small") != NULL);
  CHECK(vedet_session_create(model, 1, arena, need, &session, err, sizeof err) == VEDET_OK);
  if (!session) return 1;

  const size_t n = (size_t)info.cameras * info.channels * info.feat_h * info.feat_w;
  float* feat = calloc(n, sizeof(float));
  double* past = calloc((size_t)info.cameras * 16, sizeof(double));
  for (int c = 0; c < info.cameras; ++c)
    for (int i = 0; i < 4; ++i) past[c * 16 + i * 5] = 1.0;
  vedet_detection* a = calloc((size_t)info.max_detections, sizeof(vedet_detection));
  vedet_detection* b = calloc((size_t)info.max_detections, sizeof(vedet_detection));
  int na = -1, nb = -1;
  CHECK(vedet_session_run(session, feat, NULL, past, 0.5, a, info.max_detections, &na, err, sizeof err) == VEDET_ERROR_ARGUMENT);
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, NULL, 1, &na, err, sizeof err) == VEDET_ERROR_ARGUMENT);
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, a, -1, &na, err, sizeof err) == VEDET_ERROR_ARGUMENT);
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, a, info.max_detections, &na, err, sizeof err) == VEDET_OK);
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, b, info.max_detections, &nb, err, sizeof err) == VEDET_OK);
  CHECK(na >= 0 && na <= info.max_detections && na == nb);
  CHECK(memcmp(a, b, sizeof(vedet_detection) * (size_t)(na > 0 ? na : 0)) == 0);
  for (int i = 1; i < na; ++i) CHECK(a[i - 1].score >= a[i].score);
  /* A smaller buffer: the best ones, and the count found; a NULL buffer of capacity 0: the count. */
  int nc = -1;
  vedet_detection* c3 = calloc(3, sizeof(vedet_detection));
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, c3, 3, &nc, err, sizeof err) == VEDET_OK);
  CHECK(nc == na && memcmp(c3, a, sizeof(vedet_detection) * (size_t)(na < 3 ? na : 3)) == 0);
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, NULL, 0, &nc, err, sizeof err) == VEDET_OK);
  CHECK(nc == na);
  CHECK(na > 3);  /* the frame must have more detections than the small buffer holds */
  free(c3);
  feat[n / 2] = NAN;
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, a, info.max_detections, &na, err, sizeof err) == VEDET_ERROR_INPUT);
  CHECK(strstr(err, "features") != NULL);

  /* A model without an image network refuses images and streams. */
  unsigned char pixel[3] = {0, 0, 0};
  const unsigned char* none[64];
  for (int c = 0; c < 64; ++c) none[c] = pixel;
  CHECK(vedet_session_run_images(session, none, NULL, 1, 1, 0, past, 0.5, a, info.max_detections, &na, err,
                                 sizeof err) == VEDET_ERROR_ARGUMENT);
  CHECK(strstr(err, "no image network") != NULL);
  CHECK(info.images == 0);

  /* The model with an image network (VEDET_INT8_IMAGES_MODEL: single frame): images at the input
   * size, through vedet_session_run_images and through a stream (a single-frame stream is the
   * same frame), equal; a stream's arena and a NULL image refused. */
  const char* images_path = getenv("VEDET_INT8_IMAGES_MODEL");
  CHECK(images_path != NULL);
  vedet_model* im = NULL;
  if (images_path && vedet_model_load_file(images_path, &im, err, sizeof err) == VEDET_OK) {
    vedet_model_info ii;
    CHECK(vedet_model_get_info(im, &ii) == VEDET_OK);
    CHECK(ii.images == 1 && ii.input_h > 0 && ii.input_w > 0 && ii.original_h >= ii.input_h);
    const size_t bytes = (size_t)ii.input_h * ii.input_w * 3;
    unsigned char* pix = malloc(bytes);
    for (size_t i = 0; i < bytes; ++i) pix[i] = (unsigned char)((i * 13 + i / 7) % 256);
    const unsigned char* cams[64];
    for (int c = 0; c < ii.cameras; ++c) cams[c] = pix;
    vedet_session* s1 = NULL;
    vedet_session* s2 = NULL;
    CHECK(vedet_session_create(im, 1, NULL, 0, &s1, err, sizeof err) == VEDET_OK);
    CHECK(vedet_session_arena_bytes_stream(im, 1) >= vedet_session_arena_bytes(im, 1));
    CHECK(vedet_session_create_stream(im, 1, NULL, 0, &s2, err, sizeof err) == VEDET_OK);
    vedet_detection* x = calloc((size_t)ii.max_detections, sizeof(vedet_detection));
    vedet_detection* y = calloc((size_t)ii.max_detections, sizeof(vedet_detection));
    int nx = -1, ny = -2;
    CHECK(vedet_session_run_images(s1, cams, NULL, ii.input_h, ii.input_w, 0, NULL, 0, x, ii.max_detections,
                                   &nx, err, sizeof err) == VEDET_OK);
    for (int frame = 0; frame < 2; ++frame) {
      CHECK(vedet_session_run_stream(s2, cams, ii.input_h, ii.input_w, 0, 0.1 * frame, NULL, y,
                                     ii.max_detections, &ny, err, sizeof err) == VEDET_OK);
      CHECK(nx == ny && nx > 0 && memcmp(x, y, sizeof(vedet_detection) * (size_t)nx) == 0);
    }
    vedet_session_start_scene(s2);
    cams[1] = NULL;
    CHECK(vedet_session_run_stream(s2, cams, ii.input_h, ii.input_w, 0, 0.0, NULL, y, ii.max_detections,
                                   &ny, err, sizeof err) == VEDET_ERROR_INPUT);
    CHECK(strstr(err, "missing camera image") != NULL);
    CHECK(vedet_session_run_images(s1, cams, NULL, ii.input_h + 1, ii.input_w, 0, NULL, 0, x,
                                   ii.max_detections, &nx, err, sizeof err) == VEDET_ERROR_INPUT);
    vedet_session_free(s1);
    vedet_session_free(s2);
    vedet_model_free(im);
    free(pix);
    free(x);
    free(y);
  }

  vedet_session_free(session);
  vedet_model_free(model);
  free(arena);
  free(feat);
  free(past);
  free(rig);
  free(moved);
  free(a);
  free(b);
  if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
  else printf("C API: %d detections, all checks passed\n", nb);
  return failures ? 1 : 0;
}
