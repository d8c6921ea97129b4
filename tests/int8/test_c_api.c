/* The C API from C: load, describe, create a session on a caller arena, run a frame, and the
 * error paths. The frame: zero features for both frames, every past camera at the identity
 * pose; the detections must equal a second run (deterministic) and respect the capacity. */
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
  CHECK(vedet_model_load_file("/nonexistent/model.vdet", &model, err, sizeof err) == VEDET_ERROR_MODEL);
  CHECK(model == NULL && strstr(err, "/nonexistent/model.vdet") != NULL);
  CHECK(vedet_model_load_file(path, &model, err, sizeof err) == VEDET_OK);
  if (!model) return 1;
  vedet_model_info info;
  CHECK(vedet_model_get_info(model, &info) == VEDET_OK);
  CHECK(info.cameras > 0 && info.channels > 0 && info.frames == 2 && info.max_detections > 0);
  CHECK(vedet_model_class_name(model, 0) != NULL);
  CHECK(vedet_model_class_name(model, info.num_classes) == NULL);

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
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, a, info.max_detections - 1, &na, err, sizeof err) == VEDET_ERROR_ARGUMENT);
  CHECK(vedet_session_run(session, feat, NULL, past, 0.5, a, info.max_detections, &na, err, sizeof err) == VEDET_ERROR_ARGUMENT);
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, a, info.max_detections, &na, err, sizeof err) == VEDET_OK);
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, b, info.max_detections, &nb, err, sizeof err) == VEDET_OK);
  CHECK(na >= 0 && na <= info.max_detections && na == nb);
  CHECK(memcmp(a, b, sizeof(vedet_detection) * (size_t)(na > 0 ? na : 0)) == 0);
  for (int i = 1; i < na; ++i) CHECK(a[i - 1].score >= a[i].score);
  feat[n / 2] = NAN;
  CHECK(vedet_session_run(session, feat, feat, past, 0.5, a, info.max_detections, &na, err, sizeof err) == VEDET_ERROR_INPUT);
  CHECK(strstr(err, "features") != NULL);

  vedet_session_free(session);
  vedet_model_free(model);
  free(arena);
  free(feat);
  free(past);
  free(a);
  free(b);
  if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
  else printf("C API: %d detections, all checks passed\n", nb);
  return failures ? 1 : 0;
}
