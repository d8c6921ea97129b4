// Error type of the host-side libraries (converter, float path, I/O). The int8 runtime core
// reports errors through Status instead and never throws.
#pragma once
#include <stdexcept>
#include <string>

namespace vedet {

// Text taken from a file, for an error message: printable ASCII kept, every other byte as \xNN
// (so a message stays one line whatever the file holds), at most `max` bytes of it.
inline std::string printable(const std::string& s, size_t max = 64) {
  static const char hex[] = "0123456789abcdef";
  std::string out;
  for (size_t i = 0; i < s.size() && i < max; ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c >= 0x20 && c < 0x7f && c != '\\') {
      out += static_cast<char>(c);
    } else {
      out += "\\x";
      out += hex[c >> 4];
      out += hex[c & 15];
    }
  }
  if (s.size() > max) out += "...";
  return out;
}

// One line naming the file (when there is one) and what is wrong with it.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
  Error(const std::string& file, const std::string& what)
      : std::runtime_error(file.empty() ? what : file + ": " + what) {}
};

}  // namespace vedet
