// libFuzzer target: the motion JSON reader (past-frame extrinsics, dt) against a fixed rig.
#include "fuzz_file.h"
#include "vedet/host/inputs.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const vedet::Rig rig = vedet::load_rig(VEDET_FUZZ_RIG);
  return vedet::fuzz::read_or_refuse(data, size,
                                     [](const std::string& path) { vedet::load_motion(path, rig); });
}
