// Loads a configuration and a rig through the installed library and prints the feature map.
#include <cstdio>

#include "vedet/host/inputs.h"

int main(int argc, char** argv) {
  if (argc != 3) return 2;
  try {
    const vedet::ModelConfig cfg = vedet::load_config(argv[1]);
    const vedet::Rig rig = vedet::load_rig(argv[2]);
    const vedet::ImageLayout l = vedet::image_layout(rig, cfg.feature_stride);
    std::printf("%s: %zu cameras, %dx%d features\n", cfg.name.c_str(), rig.cameras.size(), l.feat_h,
                l.feat_w);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 1;
  }
  return 0;
}
