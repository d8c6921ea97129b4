// libFuzzer target: vedet-eval's readers of predictions and ground truth ({"frames": [...]} or
// one frame's detections) as vedet-eval calls them (evaluate_files: the same file as both, all
// frames or the first byte's choice of one frame id), and the metric on what they accept.
#include "fuzz_file.h"
#include "vedet/host/eval.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const bool one_frame = data[0] & 1;  // the first byte picks --frame f0 or all frames
  return vedet::fuzz::read_or_refuse(data + 1, size - 1, [&](const std::string& path) {
    (void)vedet::eval::evaluate_files(path, path, one_frame ? "f0" : "");
  });
}
