// libFuzzer target: the camera rig JSON reader, and the image layout computed from what it
// accepts (the test-time resize and crop rule).
#include "fuzz_file.h"
#include "vedet/geometry.h"
#include "vedet/host/inputs.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return vedet::fuzz::read_or_refuse(data, size, [](const std::string& path) {
    const vedet::Rig rig = vedet::load_rig(path);
    (void)vedet::image_layout(rig, 16);
  });
}
