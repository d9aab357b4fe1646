// SHA-256 (FIPS 180-4) of a byte string, as lowercase hex; used to check
// that design.json is the file the compiled configuration was generated from.
#pragma once
#include <string>

namespace spoh {
std::string sha256_hex(const std::string &data);
std::string read_file(const std::string &path);
}  // namespace spoh
