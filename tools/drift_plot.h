// SQNR-per-layer chart of a drift result (OpenCV PNG).
#pragma once
#include <string>

#include "vedet/host/drift.h"

namespace vedet {

// One line per per-layer output tensor (layer_out, head_cls, head_box) and the threshold as a
// dashed line (threshold_db <= 0: none). Throws vedet::Error naming the file on failure.
void write_sqnr_png(const std::string& path, const DriftResult& r, double threshold_db);

}  // namespace vedet
