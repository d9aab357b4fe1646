// Built once per design: spo_model.h is the design's generated model, found on
// the include path of this design, and the path of its design.json is given on
// the command line (SPO_HARNESS_DESIGN_JSON).
#include "model_table.hpp"

#include "spo_model.h"

#ifndef SPO_HARNESS_DESIGN_JSON
#define SPO_HARNESS_DESIGN_JSON "design.json"
#endif

namespace spoh {
namespace {

#define SPO_MODEL_MATRIX(name) \
    ModelMatrix { spo_model_##name, SPO_MODEL_##name##_ROWS, SPO_MODEL_##name##_COLS }

// spo_model_node_t and ModelNode have the same fields in the same order.
ModelNode node(const spo_model_node_t &n) { return {n.name, n.channel, n.first, n.count}; }

}  // namespace

const ModelTable &compiled_model() {
    static ModelNode nodes[SPO_MODEL_N_NODES];
    static const ModelTable t = [] {
        for (std::size_t i = 0; i < SPO_MODEL_N_NODES; ++i) nodes[i] = node(spo_model_nodes[i]);
        return ModelTable{
            SPO_MODEL_NAME, SPO_MODEL_JSON_SHA256, SPO_HARNESS_DESIGN_JSON,
            SPO_MODEL_PROTOCOL_SLOW, SPO_MODEL_PROTOCOL_FAST, spo_model_epsilon,
            SPO_MODEL_MATRIX(A11), SPO_MODEL_MATRIX(A12), SPO_MODEL_MATRIX(A21),
            SPO_MODEL_MATRIX(A22), SPO_MODEL_MATRIX(B1), SPO_MODEL_MATRIX(B2),
            SPO_MODEL_MATRIX(C1s), SPO_MODEL_MATRIX(C2s), SPO_MODEL_MATRIX(C2f),
            SPO_MODEL_MATRIX(L1s), SPO_MODEL_MATRIX(L1f), SPO_MODEL_MATRIX(L2s),
            SPO_MODEL_MATRIX(L2f), SPO_MODEL_MATRIX(Hx), SPO_MODEL_MATRIX(Hys),
            SPO_MODEL_MATRIX(Hus), SPO_MODEL_MATRIX(Hv2),
            nodes, SPO_MODEL_N_NODES,
            spo_model_tau_mati_s, spo_model_tau_miati_s, spo_model_tau_mati_f,
            spo_model_tau_miati_f, spo_model_tau_mati_u,
            spo_model_gamma_v1, spo_model_gamma_v2, spo_model_gamma_udot,
            spo_model_diss_k, spo_model_diss_rate,
            spo_model_eps_certified != 0, spo_model_diss_certified != 0,
            spo_model_diss_assumes_v2_zero != 0, spo_model_certificate_needs_miati != 0,
            spo_model_q_sig, spo_model_q_coef,
        };
    }();
    return t;
}

}  // namespace spoh
