// libFuzzer target: vedet-eval's readers of ground truth and predictions ({"frames": [...]} or
// one frame's detections) as vedet-eval calls them (evaluate_files), and the metric on what they
// accept. The first byte picks all frames (even) or --frame f0 (odd); the rest is the ground
// truth, then, after a 0xff byte, the predictions (without one, the same file is both).
#include <cstring>

#include "fuzz_file.h"
#include "vedet/host/eval.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const bool one_frame = data[0] & 1;
  const uint8_t* body = data + 1;
  const size_t n = size - 1;
  const void* sep = n ? std::memchr(body, 0xff, n) : nullptr;
  const size_t gt_n = sep ? static_cast<size_t>(static_cast<const uint8_t*>(sep) - body) : n;
  vedet::fuzz::MemFile gt(body, gt_n);
  vedet::fuzz::MemFile pred(sep ? body + gt_n + 1 : body, sep ? n - gt_n - 1 : n);
  try {
    (void)vedet::eval::evaluate_files(gt.path(), pred.path(), one_frame ? "f0" : "");
  } catch (const vedet::Error& e) {
    const std::string m = e.what();
    if (m.rfind(gt.path() + ": ", 0) != 0 && m.rfind(pred.path() + ": ", 0) != 0) {
      std::fprintf(stderr, "refusal names neither file: \"%s\"\n", m.c_str());
      std::abort();
    }
    if (m.find('\n') != std::string::npos) {
      std::fprintf(stderr, "refusal is not one line: \"%s\"\n", m.c_str());
      std::abort();
    }
  }
  return 0;
}
