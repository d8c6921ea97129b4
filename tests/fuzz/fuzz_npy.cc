// libFuzzer target: the .npy reader (features, past features) as vedet-run and vedet-convert
// call it.
#include "fuzz_file.h"
#include "vedet/host/inputs.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return vedet::fuzz::read_or_refuse(data, size, [](const std::string& path) {
    const vedet::NpyArray a = vedet::load_npy(path);
    // Every reader that accepts a file also holds all it declared.
    size_t n = 1;
    for (int64_t d : a.shape) n *= static_cast<size_t>(d);
    if (n != a.data.size()) std::abort();
  });
}
