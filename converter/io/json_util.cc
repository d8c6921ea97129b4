// The JSON parser and serializer, instantiated once for every reader and writer (json_util.h).
#include "json_util.h"

#include <fstream>
#include <sstream>

namespace vedet {
namespace json_util {

bool parse_text(const std::string& text, json* out, std::string* error) {
  try {
    *out = json::parse(text);
    return true;
  } catch (const json::exception& e) {
    std::string detail = e.what();
    if (detail.size() > 200) detail = detail.substr(0, 200) + "...";
    if (error) *error = detail;
    return false;
  }
}

json parse_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw Error(path, "cannot open file");
  std::stringstream ss;
  ss << f.rdbuf();
  json j;
  if (!parse_text(ss.str(), &j, nullptr)) throw Error(path, "not valid JSON");
  if (!j.is_object()) throw Error(path, "expected a JSON object at the top level");
  return j;
}

std::string dump(const nlohmann::ordered_json& j, int indent) { return j.dump(indent); }

}  // namespace json_util
}  // namespace vedet
