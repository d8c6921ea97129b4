// Random weights for an image graph's operators (the unit tests of the float and int8 image
// networks): the host library's random_model::random_image_weights.
#pragma once
#include "vedet/host/random_weights.h"

namespace vedet {
namespace test {

using random_model::random_image_weights;

}  // namespace test
}  // namespace vedet
