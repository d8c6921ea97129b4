// libFuzzer target: the frame manifest reader (vedet-run --manifest, vedet-eval --manifest).
#include "fuzz_file.h"
#include "vedet/host/manifest.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return vedet::fuzz::read_or_refuse(data, size, [](const std::string& path) { vedet::load_manifest(path); });
}
