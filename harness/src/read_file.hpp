// Reading an input file the harness was named: bounded, never blocking.
#pragma once
#include <cstddef>
#include <string>

namespace spoh {
// The bytes of a regular file of at most max_bytes bytes (HarnessError otherwise).
std::string read_file(const std::string &path, size_t max_bytes = size_t{64} << 20);
}  // namespace spoh
