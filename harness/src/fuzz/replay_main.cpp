// The fuzz target without libFuzzer (make -C harness fuzz-replay, in make
// test): every file of the seed corpus, then a fixed number of seeded
// mutations of each (bit flips, byte changes, cuts, splices), through
// LLVMFuzzerTestOneInput, under ASan+UBSan. Prints what it ran; a crash,
// sanitizer report or abort() fails it. SPO_FUZZ_MUTATIONS overrides the
// mutations per seed (default 200).
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

namespace {

uint64_t mix(uint64_t &s) {  // splitmix64
    uint64_t z = (s += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

std::vector<uint8_t> mutate(const std::vector<uint8_t> &in, const std::vector<uint8_t> &other, uint64_t &s) {
    std::vector<uint8_t> v = in;
    const int edits = 1 + static_cast<int>(mix(s) % 4);
    for (int e = 0; e < edits; ++e) {
        const uint64_t r = mix(s);
        if (v.empty()) v.push_back(static_cast<uint8_t>(r));
        const size_t at = static_cast<size_t>(r >> 8) % v.size();
        switch (r % 5) {
            case 0: v[at] ^= static_cast<uint8_t>(1u << ((r >> 40) % 8)); break;
            case 1: v[at] = static_cast<uint8_t>(r >> 32); break;
            case 2: v.resize(at); break;
            case 3: v.insert(v.begin() + static_cast<std::ptrdiff_t>(at), static_cast<uint8_t>(r >> 24)); break;
            default: {  // splice a piece of another seed
                if (other.empty()) break;
                const size_t from = static_cast<size_t>(r >> 16) % other.size();
                const size_t n = std::min<size_t>(other.size() - from, 1 + (r >> 48) % 64);
                v.insert(v.begin() + static_cast<std::ptrdiff_t>(at), other.begin() + static_cast<std::ptrdiff_t>(from),
                         other.begin() + static_cast<std::ptrdiff_t>(from + n));
            }
        }
    }
    return v;
}

}  // namespace

int main(int argc, char **argv) {
    std::vector<std::filesystem::path> files;
    for (int i = 1; i < argc; ++i) {
        const std::filesystem::path p(argv[i]);
        if (std::filesystem::is_directory(p)) {
            for (const auto &e : std::filesystem::directory_iterator(p)) {
                if (e.is_regular_file()) files.push_back(e.path());
            }
        } else {
            files.push_back(p);
        }
    }
    std::sort(files.begin(), files.end());
    if (files.empty()) {
        std::fprintf(stderr, "fuzz-replay: no seed files\n");
        return 2;
    }
    std::vector<std::vector<uint8_t>> seeds;
    for (const auto &f : files) {
        std::ifstream in(f, std::ios::binary);
        seeds.emplace_back(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
    const char *env = std::getenv("SPO_FUZZ_MUTATIONS");
    const long mutations = env ? std::atol(env) : 200;
    uint64_t s = 0x5eed;
    long runs = 0;
    for (size_t k = 0; k < seeds.size(); ++k) {
        LLVMFuzzerTestOneInput(seeds[k].data(), seeds[k].size());
        ++runs;
        for (long m = 0; m < mutations; ++m) {
            const std::vector<uint8_t> v = mutate(seeds[k], seeds[(k + 1 + static_cast<size_t>(m)) % seeds.size()], s);
            LLVMFuzzerTestOneInput(v.data(), v.size());
            ++runs;
        }
    }
    std::printf("fuzz-replay: %zu seeds, %ld inputs, no crash\n", seeds.size(), runs);
    return 0;
}
