// libFuzzer target: the model configuration JSON reader.
#include "fuzz_file.h"
#include "vedet/host/inputs.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return vedet::fuzz::read_or_refuse(data, size,
                                     [](const std::string& path) { vedet::load_config(path); });
}
