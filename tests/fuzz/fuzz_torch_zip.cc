// libFuzzer target: the torch.save checkpoint reader (zip archive, pickle machine, storages).
#include "fuzz_file.h"
#include "vedet/host/checkpoint.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return vedet::fuzz::read_or_refuse(data, size,
                                     [](const std::string& path) { vedet::read_torch_zip(path); });
}
