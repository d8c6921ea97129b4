// The detections drawn on the camera images (OpenCV): the 3D boxes projected into every
// camera, the cameras in a 2 x 3 mosaic, and the bird's-eye view of the same boxes beside it.
#pragma once
#include <string>
#include <vector>

#include "bev_picture.h"
#include "vedet/config.h"
#include "vedet/rig.h"

namespace vedet {

struct PictureCamera {
  std::string name;
  Mat3 intrinsics{};  // as used: of the network input image (after resize and crop)
  Mat4 cam2lidar{};   // camera coordinates -> lidar frame
};

struct PictureCameras {
  std::vector<PictureCamera> cameras;  // in the order of the features (and of the images)
  int original_h = 0, original_w = 0;  // the camera images before the test-time resize / crop
  // input_h/w, and the resize and crop from the original size (scale, resized_h/w,
  // crop_top/left); resized_h/w 0: unknown, only input-size images are accepted.
  ImageLayout layout;
};

// Reads one image per camera (rig order) and brings it to the network input size: an image
// at the original size gets the test-time resize and crop, one at the input size is taken
// as it is. Throws vedet::Error naming the file (or --FLAG for a wrong count).
std::vector<cv::Mat> load_camera_images(const PictureCameras& cams,
                                        const std::vector<std::string>& files,
                                        const std::string& flag = "camera-images");

// The images' pixels, rows packed (3 x width bytes each), one vector per image.
std::vector<std::vector<uint8_t>> packed_pixels(const std::vector<cv::Mat>& images);

// --images-dir: DIR/<camera name>.png, .jpg or .jpeg for every camera, in the order given.
// Throws vedet::Error naming the directory and the camera without an image.
std::vector<std::string> camera_files_in(const std::string& dir, const std::vector<std::string>& names);

// A rig's cameras as the image readers and the pictures take them (rig order; intrinsics of
// the network input image), for the feature stride of the model.
PictureCameras rig_cameras(const Rig& rig, int feature_stride);
// The names of cams' cameras, in order.
std::vector<std::string> camera_names(const PictureCameras& cams);

// Projects the boxes of every layer (score >= min_score; ground truth always) into each
// camera image, arranges the cameras as a driver sees them (front row left to right, back
// row left to right) when the six nuScenes camera names are there, otherwise in rig order,
// puts the bird's-eye view beside them and writes the PNG. images: as load_camera_images
// returns them. Throws vedet::Error naming the file on failure.
void write_camera_picture_png(const std::string& path, const ModelConfig& cfg,
                              const PictureCameras& cams, const std::vector<cv::Mat>& images,
                              const std::vector<BevLayer>& layers, float min_score);

}  // namespace vedet
