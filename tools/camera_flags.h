// The tools' camera-image flags: --FLAG IMG... (rig order) or --FLAG-dir DIR (DIR/<camera
// name>.png, .jpg or .jpeg), e.g. --images / --images-dir, --prev-images / --prev-images-dir.
#pragma once
#include <string>
#include <vector>

#include "camera_picture.h"
#include "cli.h"

namespace vedet {
namespace cli {

// The image files the flag (or its -dir form) names, in the order of names.
inline std::vector<std::string> camera_flag_files(const Args& a, const std::string& flag,
                                                  const std::vector<std::string>& names) {
  const std::string dir_flag = flag + "-dir";
  return a.has(dir_flag) ? camera_files_in(a.get(dir_flag), names) : a.all(flag);
}

// What messages call those images: the directory, or --FLAG.
inline std::string camera_flag_name(const Args& a, const std::string& flag) {
  const std::string dir_flag = flag + "-dir";
  return a.has(dir_flag) ? a.get(dir_flag) : "--" + flag;
}

}  // namespace cli
}  // namespace vedet
