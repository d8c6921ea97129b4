// libFuzzer target: a camera image as vedet-run --picture reads it (PNG or JPEG through
// OpenCV's decoder, then the size checks and the resize and crop to the network's input).
#include "../../tools/camera_picture.h"
#include "fuzz_file.h"
#include "vedet/geometry.h"
#include "vedet/host/inputs.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const vedet::PictureCameras cams = [] {
    const vedet::Rig rig = vedet::load_rig(VEDET_FUZZ_RIG);
    vedet::PictureCameras c;
    c.layout = vedet::image_layout(rig, 16);
    c.original_h = rig.original_h;
    c.original_w = rig.original_w;
    const vedet::RigCamera& cam = rig.cameras.front();  // one camera: one image per input
    c.cameras.push_back({cam.name, vedet::intrinsics_as_used(cam.intrinsic, c.layout), cam.cam2lidar});
    return c;
  }();
  return vedet::fuzz::read_or_refuse(data, size, [](const std::string& path) {
    vedet::load_camera_images(cams, {path});
  });
}
