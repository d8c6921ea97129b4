// Small helpers that turn nlohmann::json access into one-line, file-named errors.
#pragma once
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "vedet/error.h"

namespace vedet {
namespace json_util {

using nlohmann::json;

// The parser and the serializer are instantiated once, in json_util.cc, not in every reader
// and writer (they are most of a JSON reader's compile time).

// The file's top-level JSON object; one line naming the file otherwise.
json parse_file(const std::string& path);
// text as JSON: false (and the parser's message in *error, at most 200 characters) when invalid.
bool parse_text(const std::string& text, json* out, std::string* error);
// j.dump(indent).
std::string dump(const nlohmann::ordered_json& j, int indent = -1);

inline const json& member(const std::string& path, const json& j, const char* key) {
  auto it = j.find(key);
  if (it == j.end()) throw Error(path, std::string("missing key '") + key + "'");
  return *it;
}

inline double number(const std::string& path, const json& j, const std::string& what) {
  if (!j.is_number()) throw Error(path, "'" + what + "' must be a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) throw Error(path, "'" + what + "' must be finite");
  return v;
}

inline int integer(const std::string& path, const json& j, const std::string& what) {
  if (!j.is_number_integer() && !(j.is_number() && j.get<double>() == std::floor(j.get<double>())))
    throw Error(path, "'" + what + "' must be an integer");
  const double v = j.get<double>();
  if (v < -2147483647.0 || v > 2147483647.0) throw Error(path, "'" + what + "' is out of range");
  return static_cast<int>(v);
}

inline std::vector<double> numbers(const std::string& path, const json& j, const std::string& what,
                                   size_t n) {
  if (!j.is_array() || (n && j.size() != n))
    throw Error(path, "'" + what + "' must be an array of " + std::to_string(n) + " numbers");
  std::vector<double> out;
  for (size_t i = 0; i < j.size(); ++i)
    out.push_back(number(path, j[i], what + "[" + std::to_string(i) + "]"));
  return out;
}

template <size_t R, size_t C>
std::array<std::array<double, C>, R> matrix(const std::string& path, const json& j,
                                            const std::string& what) {
  if (!j.is_array() || j.size() != R)
    throw Error(path, "'" + what + "' must be a " + std::to_string(R) + "x" + std::to_string(C) +
                          " matrix");
  std::array<std::array<double, C>, R> m{};
  for (size_t r = 0; r < R; ++r) {
    const std::vector<double> row = numbers(path, j[r], what + "[" + std::to_string(r) + "]", C);
    for (size_t c = 0; c < C; ++c) m[r][c] = row[c];
  }
  return m;
}

}  // namespace json_util
}  // namespace vedet
