#include "sha256.hpp"

#include <openssl/evp.h>

#include <array>

#include "common.hpp"

namespace spoh {

std::string sha256_hex(const std::string &data) {
    std::array<unsigned char, EVP_MAX_MD_SIZE> md{};
    unsigned int len = 0;
    if (EVP_Digest(data.data(), data.size(), md.data(), &len, EVP_sha256(), nullptr) != 1 || len != 32) {
        throw HarnessError("libcrypto: SHA-256 failed");
    }
    static constexpr char kDigits[] = "0123456789abcdef";
    std::string hex;
    hex.reserve(2 * len);
    for (unsigned int i = 0; i < len; ++i) {
        hex += kDigits[md[i] >> 4];
        hex += kDigits[md[i] & 0xf];
    }
    return hex;
}

}  // namespace spoh
