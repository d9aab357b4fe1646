// Shared types of the harness: errors, Eigen aliases, time conversion.
#pragma once

#include <Eigen/Dense>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace spoh {

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;

// Every bad input the harness detects (files, arguments, messages) is
// reported as one of these; main() prints its message on one line of stderr
// and exits with status 2.
class HarnessError : public std::runtime_error {
  public:
    explicit HarnessError(const std::string &what) : std::runtime_error(what) {}
};

// The simulated clock counts integer microseconds, the unit of the firmware's
// timestamps, so that every instant the network produces is exactly
// representable for spo_receive / spo_advance.
inline double us_to_s(int64_t us) { return static_cast<double>(us) * 1e-6; }
inline int64_t s_to_us(double s) { return static_cast<int64_t>(s * 1e6 + (s >= 0 ? 0.5 : -0.5)); }

// A live role lost a peer (it stopped publishing, or its datagrams stopped
// arriving). main() prints one line and exits with status 3, so a script can
// tell it from bad input (2).
class PeerLost : public std::runtime_error {
  public:
    explicit PeerLost(const std::string &what) : std::runtime_error(what) {}
};

enum Channel : int { kSlow = 0, kFast = 1, kInput = 2 };

}  // namespace spoh
