// Error type of the host-side libraries (converter, float path, I/O). The int8 runtime core
// reports errors through Status instead and never throws.
#pragma once
#include <stdexcept>
#include <string>

namespace vedet {

// One line naming the file (when there is one) and what is wrong with it.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
  Error(const std::string& file, const std::string& what)
      : std::runtime_error(file.empty() ? what : file + ": " + what) {}
};

}  // namespace vedet
