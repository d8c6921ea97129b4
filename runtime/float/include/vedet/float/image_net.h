// The float (fp32) image backbone and neck: camera images in, the decoder's features out.
// Executes an ImageGraph (vedet/image_graph.h) one camera at a time, channels-last, from one
// buffer planned at construction (tensors whose lifetimes do not overlap share bytes; the
// parts of a concatenation are written in place into it). Convolutions are GEMMs on the float
// kernels (im2col in tiles of output pixels); threads split output pixels, so the result does
// not depend on the thread count.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "vedet/float/decoder.h"
#include "vedet/image_graph.h"

namespace vedet {
namespace fp {

// The weights of a graph's ops, by op index, with every BatchNorm folded into its convolution.
struct ImageNetWeights {
  // kConv: [cout, cin, k, k] as stored by PyTorch; kGate: the fc, [c, c].
  std::vector<std::vector<float>> weight;
  std::vector<std::vector<float>> bias;  // [cout]; every kConv and kGate has one after folding
};

// One camera image at the network input size (after the resize and crop of the rig): 8-bit,
// 3 interleaved channels in B, G, R order (as OpenCV reads files), rows contiguous.
struct CameraImage {
  const uint8_t* bgr = nullptr;
  int height = 0, width = 0;
  int64_t row_stride = 0;  // bytes between rows (>= 3 * width)
};

// Sees every tensor of the graph after it is computed, one camera at a time (calibration):
// `data` holds pixels x c values, channels-last with row stride ld.
class ImageObserver {
 public:
  virtual ~ImageObserver() = default;
  virtual void observe(int tensor, const float* data, int64_t pixels, int c, int ld) = 0;
};

class FloatImageNet {
 public:
  // input_h, input_w: the unpadded network input of the rig; the graph's input is the padded
  // size. Throws vedet::Error if the weights do not fit the graph.
  FloatImageNet(const BackboneConfig& backbone, ImageGraph graph, ImageNetWeights weights,
                int input_h, int input_w, const FloatOptions& options = {});
  ~FloatImageNet();
  FloatImageNet(const FloatImageNet&) = delete;
  FloatImageNet& operator=(const FloatImageNet&) = delete;

  const ImageGraph& graph() const;
  int threads() const;
  uint64_t arena_bytes() const;  // the planned activation buffer, one camera

  // images: one per camera; features: [cameras, C, H, W] (the decoder's layout). Throws
  // vedet::Error if an image is not input_h x input_w.
  void run(const std::vector<CameraImage>& images, float* features,
           ImageObserver* observer = nullptr);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fp
}  // namespace vedet
