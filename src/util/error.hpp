#pragma once
#include <stdexcept>
#include <string>

namespace sparsecast {

// Every expected failure (bad input, missing device, I/O error) is an Error with a one-line,
// user-facing message. The command-line front end prints it and exits non-zero.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

}  // namespace sparsecast
