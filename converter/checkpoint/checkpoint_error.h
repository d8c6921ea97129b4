// Internal error type and message helpers shared by the checkpoint readers.
#pragma once
#include <cstdint>
#include <new>
#include <stdexcept>
#include <string>

#include "vedet/error.h"

namespace vedet::checkpoint {

// What is wrong with a checkpoint, without the file name: the public readers catch it and
// rethrow vedet::Error("<path>: <problem>"), so inner code never needs to know the path.
class FormatError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Text taken from the file (keys, names), quoted and made safe for a one-line message:
// control and non-ASCII bytes are escaped and long text is cut.
std::string quoted(const std::string& text);

// The message with every byte but printable ASCII escaped, so it stays on one clean line.
std::string one_line(const std::string& text);

// a * b and a + b for non-negative sizes; false when the result would not fit in int64.
bool mul_fits(int64_t a, int64_t b, int64_t* result);
bool add_fits(int64_t a, int64_t b, int64_t* result);

// Runs a reader and turns everything it refuses into vedet::Error("<path>: <problem>").
template <typename Read>
auto with_path(const std::string& path, Read&& read) -> decltype(read()) {
  try {
    return read();
  } catch (const FormatError& e) {
    throw Error(path, one_line(e.what()));
  } catch (const std::bad_alloc&) {
    throw Error(path, "out of memory while reading the checkpoint");
  } catch (const std::length_error&) {
    throw Error(path, "out of memory while reading the checkpoint");
  }
}

}  // namespace vedet::checkpoint
