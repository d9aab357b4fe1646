// Scenario files (harness/scenarios/*.toml): the run settings shared by all
// cases, and one case per curve of a figure (or per run of a batch). Every
// setting of the scenario is a default that a case may override. See
// docs/harness.md.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "design.hpp"
#include "signals.hpp"

namespace spoh {

struct NetworkSpec {
    std::string timing = "periodic";  // periodic | uniform | worst_case | schedule
    std::optional<double> slow_period_s, fast_period_s;  // periodic mode; default: the MATIs
    // schedule mode: transmission intervals per channel, used cyclically.
    std::vector<double> slow_intervals_s, fast_intervals_s;
    std::optional<ProtocolKind> slow_protocol, fast_protocol;  // default: design.json
    double loss = 0;        // probability a transmission is lost
    double duplicate = 0;   // probability a delivered packet arrives twice
    double delay_s = 0;     // constant transmission-to-arrival delay
    double jitter_s = 0;    // extra delay, uniform on [0, jitter_s]
    double duplicate_gap_s = 0.0001;  // the copy arrives this much after the original
    bool initial_sync = true;  // every node delivers a packet at t = 0
    // Timing bounds of this network, when tighter than the design's
    // (0 < miati <= mati <= the design's certified MATI, unless
    // beyond_certificate allows MATIs above it).
    std::optional<double> tau_mati_s, tau_miati_s, tau_mati_f, tau_miati_f;
    bool beyond_certificate = false;
    // A network whose timing could produce more packets per simulated second
    // is refused (a typo such as tau_mati_f = 2e-6 would flood the run).
    double max_packet_rate = 20000.0;
};

// What a run writes: every message and record (full), one row per window
// of window_s (decimated), or only its figures (summary).
struct RecordSpec {
    std::string mode = "full";  // full | decimated | summary
    double window_s = 60.0;
};

struct CaseSpec {
    std::string name;  // legend text
    std::string slug;  // run folder name
    std::vector<InputProfile> u;   // one per input, or one for all
    std::vector<NoiseModel> v1;    // one per slow row, or one for all
    std::vector<NoiseModel> v2;    // one per fast row, or one for all
    NetworkSpec network;
    double duration_s = 20;
    double record_dt_s = 0.005;
    uint64_t seed = 1;
    std::vector<double> x_p0, z_p0;  // default: zeros
    // State feedback K, n_u rows of n_x + n_z: u_s = u(t) - K (x_p, z_p)
    // (empty: open loop).
    std::vector<std::vector<double>> feedback;
    RecordSpec record;
    // spo_recover at a recording instant where the estimate has diverged
    // (the firmware's flag or a non-finite estimate); docs/harness.md.
    bool recover_on_divergence = false;
};

struct Scenario {
    std::string path;
    std::string name;
    std::string title;
    std::string design;  // design name the scenario is written for
    std::vector<CaseSpec> cases;
};

Scenario load_scenario(const std::string &path);

// Broadcast "one for all" lists to n entries; throws if the count is wrong.
template <class T>
std::vector<T> expand(const std::vector<T> &v, int n, const std::string &what) {
    if (static_cast<int>(v.size()) == n) return v;
    if (v.size() == 1) return std::vector<T>(static_cast<size_t>(n), v[0]);
    throw HarnessError(what + " has " + std::to_string(v.size()) +
                       " entries, the design has " + std::to_string(n));
}

}  // namespace spoh
