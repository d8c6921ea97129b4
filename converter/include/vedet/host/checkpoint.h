// Checkpoint readers: torch.save zip archives (.pth, read without Python) and .safetensors.
#pragma once
#include <string>

#include "vedet/error.h"
#include "vedet/host/tensor_map.h"

namespace vedet {

// Reads every tensor of the checkpoint's state dict. For a torch.save file holding an mmcv
// checkpoint dict, that is the "state_dict" entry ("meta", "optimizer" and anything else are
// skipped); a file holding a bare state dict (an OrderedDict of tensors) is accepted too.
// Keys keep their full names (e.g. "pts_bbox_head.query_points").
// The format is chosen by content (zip magic vs safetensors header), not by file extension.
// Throws vedet::Error("<path>: <problem>") on anything it cannot read.
TensorMap read_checkpoint(const std::string& path);

TensorMap read_torch_zip(const std::string& path);
TensorMap read_safetensors(const std::string& path);

}  // namespace vedet
