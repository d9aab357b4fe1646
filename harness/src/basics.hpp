// The harness's shared types that need no linear algebra: errors, time
// conversion and limits, channels. Included by the translation units that are
// compiled once per design or firmware build, which then parse no Eigen.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>

namespace spoh {

// Every bad input the harness detects (files, arguments, messages) is
// reported as one of these; main() prints its message on one line of stderr
// and exits with status 2.
class HarnessError : public std::runtime_error {
  public:
    explicit HarnessError(const std::string &what) : std::runtime_error(what) {}
};

// The simulated clock counts integer microseconds in 64 bits, the unit of the
// firmware's timestamps, so that every instant the network produces is
// exactly representable for spo_receive / spo_advance. The firmware itself
// sees the target's wrapping 32-bit tick: (t0_us + t) mod 2^32 (FwClock).
// Division, not a multiplication by 1e-6: correctly rounded (0.2 s prints as 0.2).
inline double us_to_s(int64_t us) { return static_cast<double>(us) / 1e6; }
inline int64_t s_to_us(double s) { return static_cast<int64_t>(s * 1e6 + (s >= 0 ? 0.5 : -0.5)); }

// Largest time a scenario may name, seconds: 1e9 s keeps every instant an
// exact integer of microseconds in a double (2^53 us is 9.0e9 s) and far
// from the int64 limit.
constexpr double kMaxTimeS = 1e9;

// Largest seed (scenario and --seed): 2^53, below which every integer is
// exact in a double (what toml++ and strtod hand over).
constexpr double kMaxSeed = 9007199254740992.0;

// The firmware's time differences are wrap-safe only below 2^31 us
// (spo_tdiff): the observer node must be advanced at least this often, and a
// packet stamped further from the observer's time cannot be represented.
constexpr int64_t kMaxTickSpanUs = (int64_t{1} << 31) - 1;

// The firmware's 32-bit microsecond tick at simulated time t_us for a target
// whose timer read t0 at the start of the run.
inline uint32_t fw_tick(uint32_t t0, int64_t t_us) {
    return static_cast<uint32_t>(static_cast<uint64_t>(t0) + static_cast<uint64_t>(t_us));
}

// A live role lost a peer (it stopped publishing, or its datagrams stopped
// arriving). main() prints one line and exits with status 3, so a script can
// tell it from bad input (2).
class PeerLost : public std::runtime_error {
  public:
    explicit PeerLost(const std::string &what) : std::runtime_error(what) {}
};

enum Channel : int { kSlow = 0, kFast = 1, kInput = 2 };

// Names used for scenario and case folders: results always stay under the
// chosen output directory.
bool is_slug(const std::string &s);

}  // namespace spoh
