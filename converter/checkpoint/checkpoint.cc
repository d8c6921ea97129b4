// read_checkpoint: picks the reader by the file's first bytes, not by its extension.
#include "vedet/host/checkpoint.h"

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "checkpoint_error.h"

namespace vedet {
namespace checkpoint {
namespace {

enum class Format { TorchZip, Safetensors };

Format detect_format(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw FormatError("is a directory, not a checkpoint file");
  std::ifstream file(path, std::ios::binary);
  if (!file) throw FormatError(std::string("cannot open: ") + std::strerror(errno));
  unsigned char head[16] = {};
  file.read(reinterpret_cast<char*>(head), sizeof head);
  const auto n = static_cast<size_t>(file.gcount());

  if (n == 0) throw FormatError("empty file");
  // A zip's first local file header, or the end record of an archive with no entries.
  if (n >= 4 && head[0] == 'P' && head[1] == 'K' && ((head[2] == 3 && head[3] == 4) || (head[2] == 5 && head[3] == 6))) {
    return Format::TorchZip;
  }
  // torch.save before 1.6 (or _use_new_zipfile_serialization=False): a pickle starting with
  // PROTO 2 and the LONG1 magic number 0x1950a86a20f9469cfc6c.
  if (n >= 4 && head[0] == 0x80 && head[1] == 0x02 && head[2] == 0x8a && head[3] == 0x0a) {
    throw FormatError("legacy (pre-zip) torch.save format is not supported; re-save it with a current torch.save");
  }
  // safetensors: an 8-byte header length, then the JSON header's opening brace.
  if (n >= 9 && head[8] == '{') return Format::Safetensors;
  throw FormatError("not a torch.save zip archive or a safetensors file");
}

}  // namespace
}  // namespace checkpoint

TensorMap read_checkpoint(const std::string& path) {
  const checkpoint::Format format =
      checkpoint::with_path(path, [&] { return checkpoint::detect_format(path); });
  return format == checkpoint::Format::TorchZip ? read_torch_zip(path) : read_safetensors(path);
}

}  // namespace vedet
