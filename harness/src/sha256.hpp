// SHA-256 (FIPS 180-4) of a byte string, as lowercase hex; used to check
// that design.json is the file the compiled configuration was generated from.
#pragma once
#include <cstddef>
#include <string>

namespace spoh {
std::string sha256_hex(const std::string &data);
// The bytes of a regular file of at most max_bytes bytes (HarnessError otherwise).
std::string read_file(const std::string &path, size_t max_bytes = size_t{64} << 20);
}  // namespace spoh
