// Everything the float path needs for one frame, loaded from the user's files, and the dumps.
#pragma once
#include <memory>
#include <string>

#include "vedet/float/decoder.h"
#include "vedet/host/inputs.h"

namespace vedet {

struct FloatJobFiles {
  std::string checkpoint, config, rig, features, prev_features, motion;
};

struct FloatJob {
  ModelConfig cfg;
  Rig rig;
  std::unique_ptr<fp::FloatDecoder> decoder;
  NpyArray features, prev_features;
  Motion motion;
  fp::FrameInput input() const;
};

// Loads and checks every file (each failure names its file). threads 0 = all cores.
FloatJob load_float_job(const FloatJobFiles& files, const fp::FloatOptions& options);

// Writes the dump tensors of interfaces.md into dir (created if missing).
void write_dumps(const std::string& dir, const ModelConfig& cfg, int tokens,
                 const fp::FrameOutput& out);
// The files write_dumps writes into its directory.
const std::vector<std::string>& dump_file_names();

}  // namespace vedet
