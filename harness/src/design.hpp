// The design the harness is built for: the true plant, the gains, the node
// layout, the timing, the protocols and the DISS constants, in double
// precision. The harness is built once per design, and these values are
// compiled in from the header host_design generates with the design
// (<design>/harness/spo_model.h), so no design.json is parsed here; the
// design.json a run names (--design) is only checked to be the one this
// binary was built from (its SHA-256). The harness simulates the plant from
// these values, independently of the compiled (float or Q) configuration
// that the firmware uses.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "common.hpp"

namespace spoh {

// The protocols of `Assumption UGES protocol` (docs/design.md): the one list
// of their names in C++.
enum class ProtocolKind : int { kSingle = 0, kRoundRobin = 1, kTod = 2 };
inline constexpr std::array<const char *, 3> kProtocolKindNames = {"single", "round_robin", "tod"};

const char *protocol_kind_name(ProtocolKind p);
// The protocol called `name`; HarnessError "<what> is '<name>', expected
// single, round_robin or tod" for any other.
ProtocolKind protocol_kind_from_name(const std::string &name, const std::string &what);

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
    // H-bar = Hx delta_x + Hys (e_ys + v1hat) + Hv2 v2hat + Hus e_us ("Change of
    // coordinates"), as computed by host_design (design.json `coords`).
    Mat Hx, Hys, Hus, Hv2;
    std::vector<NodeSpec> nodes;  // firmware node order
    double tau_mati_s = 0, tau_miati_s = 0, tau_mati_f = 0, tau_miati_f = 0, tau_mati_u = 0;
    ProtocolKind protocol_slow = ProtocolKind::kSingle, protocol_fast = ProtocolKind::kSingle;
    double gamma_v1 = 0, gamma_v2 = 0, gamma_udot = 0, diss_k = 0, diss_rate = 0;
    // The certificate: eps_certified (eps <= eps*) and diss.certified; the
    // bound of eqn: DISS may assume v2 = 0 (diss.assumes_v2_zero).
    bool eps_certified = false, diss_certified = false, diss_assumes_v2_zero = false;
    // Whether the certificate also needs intervals of at least the MIATIs (the
    // direct certificate holds for every interval up to the MATI; docs/theory.md A12).
    bool needs_miati = false;
    int q_sig = 0, q_coef = 0;

    int n_x() const { return static_cast<int>(A11.rows()); }
    int n_z() const { return static_cast<int>(A22.rows()); }
    int n_ys() const { return static_cast<int>(C1s.rows()); }
    int n_yf() const { return static_cast<int>(C2s.rows()); }
    int n_u() const { return static_cast<int>(B1.cols()); }
    std::vector<int> nodes_of(Channel ch) const;
};

// The design compiled into this binary (sha256: the design.json it was
// generated with).
Design compiled_design();

// Where that design.json was when the binary was built: the default of
// --design. Set per design at build time (SPO_HARNESS_DESIGN_JSON, in
// design_model.cpp and nowhere else), so that every other object of the
// harness is built once for every design.
const char *default_design_json();

// The compiled design, with sha256 set to that of the file at `path` (the
// caller compares it with the compiled configuration's). Throws HarnessError
// "design.json PATH: ..." when the file cannot be read.
Design load_design(const std::string &path);

}  // namespace spoh
