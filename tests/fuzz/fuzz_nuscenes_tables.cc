// libFuzzer target: a nuScenes dataroot's tables as vedet-nuscenes reads them, and the
// preparation of every scene (rig, sweeps, past frames) from what they accept. The input is the
// six tables separated by 0xff bytes, in the order scene, sample, sample_data,
// calibrated_sensor, ego_pose, sensor (missing ones are empty files). Every refusal must be one
// line naming one of the table files.
#include <sys/stat.h>
#include <unistd.h>

#include <cstring>
#include <fstream>

#include "fuzz_file.h"
#include "vedet/host/nuscenes.h"

namespace {

const char* const kTables[] = {"scene", "sample", "sample_data", "calibrated_sensor", "ego_pose", "sensor"};

const std::string& root() {
  static const std::string r = [] {
    char tmpl[] = "/tmp/vedet-fuzz-nusc-XXXXXX";
    if (!mkdtemp(tmpl)) std::abort();
    const std::string d = std::string(tmpl) + "/v";
    if (mkdir(d.c_str(), 0700) != 0) std::abort();
    return std::string(tmpl);
  }();
  return r;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  size_t at = 0;
  for (const char* t : kTables) {
    const void* sep = at < size ? std::memchr(data + at, 0xff, size - at) : nullptr;
    const size_t end = sep ? static_cast<size_t>(static_cast<const uint8_t*>(sep) - data) : size;
    std::ofstream(root() + "/v/" + t + ".json", std::ios::binary | std::ios::trunc)
        .write(reinterpret_cast<const char*>(data + std::min(at, size)),
               static_cast<std::streamsize>(end > at ? end - at : 0));
    at = end + 1;
  }
  try {
    const vedet::nuscenes::Tables t = vedet::nuscenes::load_tables(root(), "v");
    vedet::nuscenes::PrepareOptions o;
    o.input_h = 64;
    o.input_w = 160;
    o.write_features = true;
    (void)vedet::nuscenes::prepare(t, o);
  } catch (const vedet::Error& e) {
    const std::string m = e.what();
    if (m.rfind(root() + "/v/", 0) != 0 || m.find('\n') != std::string::npos) {
      std::fprintf(stderr, "refusal does not name a table in one line: \"%s\"\n", m.c_str());
      std::abort();
    }
  }
  return 0;
}
