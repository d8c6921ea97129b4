// Post-training quantisation of the image backbone and neck: per-tensor ranges observed on the
// float path over calibration images, then the integer parameters of every operator
// (runtime/src/int8/image_net_int8.h; the scheme: quant/README.md, "Image backbone and neck").
#pragma once
#include <vector>

#include "int8/image_net_int8.h"
#include "vedet/float/image_net.h"
#include "vedet/quant/calibration.h"

namespace vedet {

// The smallest and largest value of every graph tensor over everything observed, and (with
// histograms) a histogram of each for the calibration methods other than minmax.
class ImageRangeObserver : public fp::ImageObserver {
 public:
  explicit ImageRangeObserver(size_t tensors, bool histograms = false);
  void observe(int tensor, const float* data, int64_t pixels, int c, int ld) override;
  const std::vector<double>& lo() const { return lo_; }
  const std::vector<double>& hi() const { return hi_; }
  // The clipping threshold of tensor t by `method` (minmax: max(|lo|, |hi|)).
  double threshold(int t, quant::calib::Method method, double percent) const;

 private:
  std::vector<double> lo_, hi_;
  std::vector<bool> seen_;
  std::vector<quant::calib::MinMaxObserver> minmax_;
  std::vector<quant::calib::Histogram> hist_;  // empty without histograms
  std::vector<float> row_;
};

// Throws vedet::Error when a tensor was never observed or a scale cannot be represented.
// method: how each tensor's range is clipped (the converter's --calib-method; the input's range
// is always exact). Tensors that share parameters (a concatenation and its parts, a pool's
// input and output) take the largest threshold of the group.
int8::ImageNetQuant quantize_image_net(const ImageGraph& g, const BackboneConfig& backbone,
                                       const fp::ImageNetWeights& weights,
                                       const ImageRangeObserver& ranges,
                                       quant::calib::Method method = quant::calib::Method::kMinMax,
                                       double percent = 99.99);

}  // namespace vedet
