// Post-training quantisation of the image backbone and neck: per-tensor ranges observed on the
// float path over calibration images, then the integer parameters of every operator
// (runtime/src/int8/image_net_int8.h; the scheme: quant/README.md, "Image backbone and neck").
#pragma once
#include <vector>

#include "int8/image_net_int8.h"
#include "vedet/float/image_net.h"

namespace vedet {

// The smallest and largest value of every graph tensor over everything observed.
class ImageRangeObserver : public fp::ImageObserver {
 public:
  explicit ImageRangeObserver(size_t tensors) : lo_(tensors, 0.0), hi_(tensors, 0.0), seen_(tensors, false) {}
  void observe(int tensor, const float* data, int64_t pixels, int c, int ld) override;
  const std::vector<double>& lo() const { return lo_; }
  const std::vector<double>& hi() const { return hi_; }

 private:
  std::vector<double> lo_, hi_;
  std::vector<bool> seen_;
};

// Throws vedet::Error when a tensor was never observed or a scale cannot be represented.
int8::ImageNetQuant quantize_image_net(const ImageGraph& g, const BackboneConfig& backbone,
                                       const fp::ImageNetWeights& weights,
                                       const ImageRangeObserver& ranges);

}  // namespace vedet
