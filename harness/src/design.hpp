// design.json, as written by host_design: the true plant, the gains, the
// node layout, the timing and the DISS constants. The harness simulates the
// plant from these double-precision values, independently of the compiled
// (float or Q) configuration that the firmware uses.
#pragma once

#include <string>
#include <vector>

#include "common.hpp"

namespace spoh {

struct NodeSpec {
    std::string name;
    Channel channel;
    int first;
    int count;
};

struct Design {
    std::string name;
    std::string sha256;  // of the design.json bytes
    double epsilon = 0;
    Mat A11, A12, A21, A22, B1, B2, C1s, C2s, C2f;  // eqn: plant, unscaled
    Mat L1s, L1f, L2s, L2f;                          // eqn: observer, unscaled
    std::vector<NodeSpec> nodes;                     // firmware node order
    double tau_mati_s = 0, tau_miati_s = 0, tau_mati_f = 0, tau_miati_f = 0, tau_mati_u = 0;
    std::string protocol_slow, protocol_fast;  // "single" | "round_robin" | "tod"
    double gamma_v1 = 0, gamma_v2 = 0, gamma_udot = 0, diss_k = 0, diss_rate = 0;
    // The certificate: eps_certified (eps <= eps*) and diss.certified; the
    // bound of eqn: DISS may assume v2 = 0 (diss.assumes_v2_zero).
    bool eps_certified = false, diss_certified = false, diss_assumes_v2_zero = false;
    int q_sig = 0, q_coef = 0;

    int n_x() const { return static_cast<int>(A11.rows()); }
    int n_z() const { return static_cast<int>(A22.rows()); }
    int n_ys() const { return static_cast<int>(C1s.rows()); }
    int n_yf() const { return static_cast<int>(C2s.rows()); }
    int n_u() const { return static_cast<int>(B1.cols()); }
    std::vector<int> nodes_of(Channel ch) const;
};

// Throws HarnessError naming the key and the expected shape on any problem.
Design load_design(const std::string &path);

}  // namespace spoh
