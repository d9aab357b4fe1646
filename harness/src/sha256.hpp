// SHA-256 of a byte string, as lowercase hex (libcrypto); used to check that
// design.json is the file the compiled configuration was generated from.
#pragma once
#include <string>

namespace spoh {
std::string sha256_hex(const std::string &data);
}  // namespace spoh
