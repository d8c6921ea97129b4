// Access to the fixtures make_fixtures.py writes with torch, and to their manifest.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace vedet::test {

// OUT_DIR/<name>
std::string fixture_path(const std::string& name);

// manifest.json; an empty object when it is missing (the ManifestIsPresent test says so).
const nlohmann::json& manifest();

// Names of the manifest's "readable" or "refusals" fixtures, sorted.
std::vector<std::string> fixture_names(const char* section);

std::vector<uint8_t> read_file(const std::string& path);
void write_file(const std::string& path, const std::vector<uint8_t>& bytes);

// A fixture name as a gtest name: letters, digits and '_' only.
std::string test_name(const std::string& fixture);

}  // namespace vedet::test
