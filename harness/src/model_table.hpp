// The design compiled into a binary, as the plain tables of its generated
// spo_model.h (host_design/outputs/modelgen.py). design_model.cpp, the one
// translation unit built per design, fills it from that header; design.cpp,
// built once for every design, makes the Design of it. This header includes
// nothing heavy, so that a new design's harness binary compiles in a fraction
// of a second beside the objects it shares with every other design.
#pragma once

#include <cstddef>

namespace spoh {

struct ModelMatrix {
    const double *data;  // row-major
    int rows, cols;
};

struct ModelNode {
    const char *name;
    int channel, first, count;
};

struct ModelTable {
    const char *name;
    const char *json_sha256;  // of the design.json the header was generated with
    const char *design_json;  // where that design.json was at build time
    const char *protocol_slow, *protocol_fast;
    double epsilon;
    ModelMatrix A11, A12, A21, A22, B1, B2, C1s, C2s, C2f;
    ModelMatrix L1s, L1f, L2s, L2f;
    ModelMatrix Hx, Hys, Hus, Hv2;
    const ModelNode *nodes;
    std::size_t n_nodes;
    double tau_mati_s, tau_miati_s, tau_mati_f, tau_miati_f, tau_mati_u;
    double gamma_v1, gamma_v2, gamma_udot, diss_k, diss_rate;
    bool eps_certified, diss_certified, diss_assumes_v2_zero, needs_miati;
    int q_sig, q_coef;
};

// The tables of the design this binary was built for.
const ModelTable &compiled_model();

}  // namespace spoh
