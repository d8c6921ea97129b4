#include "fixtures.h"

#include <cctype>
#include <fstream>
#include <iterator>
#include <stdexcept>

namespace vedet::test {

std::string fixture_path(const std::string& name) { return std::string(VEDET_CHECKPOINT_FIXTURES) + "/" + name; }

const nlohmann::json& manifest() {
  static const nlohmann::json parsed = [] {
    std::ifstream file(fixture_path("manifest.json"));
    if (!file) return nlohmann::json::object();
    return nlohmann::json::parse(file, nullptr, /*allow_exceptions=*/false);
  }();
  return parsed;
}

std::vector<std::string> fixture_names(const char* section) {
  std::vector<std::string> names;
  const nlohmann::json& m = manifest();
  if (m.is_object() && m.contains(section)) {
    for (const auto& item : m[section].items()) names.push_back(item.key());
  }
  return names;
}

std::vector<uint8_t> read_file(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw std::runtime_error("cannot open " + path);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(file), std::istreambuf_iterator<char>());
}

void write_file(const std::string& path, const std::vector<uint8_t>& bytes) {
  std::ofstream file(path, std::ios::binary | std::ios::trunc);
  file.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  if (!file) throw std::runtime_error("cannot write " + path);
}

std::string test_name(const std::string& fixture) {
  std::string name;
  for (char c : fixture) name += std::isalnum(static_cast<unsigned char>(c)) ? c : '_';
  return name;
}

}  // namespace vedet::test
