#include "checkpoint_error.h"

#include <cstdio>

namespace vedet::checkpoint {
namespace {

void append_escaped(std::string& out, unsigned char c) {
  if (c == '\n') {
    out += "\\n";
  } else if (c == '\r') {
    out += "\\r";
  } else if (c == '\t') {
    out += "\\t";
  } else if (c < 0x20 || c >= 0x7f) {
    char hex[8];
    std::snprintf(hex, sizeof hex, "\\x%02x", c);
    out += hex;
  } else {
    out += static_cast<char>(c);
  }
}

}  // namespace

std::string quoted(const std::string& text) {
  constexpr size_t kMaxShown = 80;  // keys in messages are for recognising, not for copying
  std::string out = "'";
  for (size_t i = 0; i < text.size() && i < kMaxShown; ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c == '\'' || c == '\\') out += '\\';
    append_escaped(out, c);
  }
  if (text.size() > kMaxShown) out += "...";
  out += "'";
  return out;
}

std::string one_line(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    // Library messages may echo raw file bytes (nlohmann's "last read: ..."); escape all
    // but printable ASCII so the message is one clean line.
    append_escaped(out, static_cast<unsigned char>(c));
  }
  return out;
}

bool mul_fits(int64_t a, int64_t b, int64_t* result) {
  return !__builtin_mul_overflow(a, b, result);
}

bool add_fits(int64_t a, int64_t b, int64_t* result) {
  return !__builtin_add_overflow(a, b, result);
}

}  // namespace vedet::checkpoint
