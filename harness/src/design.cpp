// Built once per design: spo_model.h is the design's generated model
// (host_design/outputs/modelgen.py), found on the include path of this design, and
// the path of its design.json is given on the command line.
#include "design.hpp"

#include "read_file.hpp"
#include "sha256.hpp"
#include "spo_model.h"

#ifndef SPO_HARNESS_DESIGN_JSON
#define SPO_HARNESS_DESIGN_JSON "design.json"
#endif

namespace spoh {
namespace {

Mat matrix(const double *data, int rows, int cols) {
    Mat m(rows, cols);
    for (int i = 0; i < rows; ++i) {
        for (int k = 0; k < cols; ++k) m(i, k) = data[i * cols + k];
    }
    return m;
}

#define SPO_MODEL_MATRIX(name) matrix(spo_model_##name, SPO_MODEL_##name##_ROWS, SPO_MODEL_##name##_COLS)

}  // namespace

const char *protocol_kind_name(ProtocolKind p) { return kProtocolKindNames.at(static_cast<size_t>(p)); }

ProtocolKind protocol_kind_from_name(const std::string &name, const std::string &what) {
    for (size_t i = 0; i < kProtocolKindNames.size(); ++i) {
        if (name == kProtocolKindNames[i]) return static_cast<ProtocolKind>(i);
    }
    std::string expected;
    for (size_t i = 0; i < kProtocolKindNames.size(); ++i) {
        expected += (i == 0 ? "" : i + 1 == kProtocolKindNames.size() ? " or " : ", ") + std::string(kProtocolKindNames[i]);
    }
    throw HarnessError(what + " is '" + name + "', expected " + expected);
}

std::vector<int> Design::nodes_of(Channel ch) const {
    std::vector<int> out;
    for (size_t i = 0; i < nodes.size(); ++i) {
        if (nodes[i].channel == ch) out.push_back(static_cast<int>(i));
    }
    return out;
}

Design compiled_design() {
    Design d;
    d.name = SPO_MODEL_NAME;
    d.sha256 = SPO_MODEL_JSON_SHA256;
    d.epsilon = spo_model_epsilon;
    d.A11 = SPO_MODEL_MATRIX(A11);
    d.A12 = SPO_MODEL_MATRIX(A12);
    d.A21 = SPO_MODEL_MATRIX(A21);
    d.A22 = SPO_MODEL_MATRIX(A22);
    d.B1 = SPO_MODEL_MATRIX(B1);
    d.B2 = SPO_MODEL_MATRIX(B2);
    d.C1s = SPO_MODEL_MATRIX(C1s);
    d.C2s = SPO_MODEL_MATRIX(C2s);
    d.C2f = SPO_MODEL_MATRIX(C2f);
    d.L1s = SPO_MODEL_MATRIX(L1s);
    d.L1f = SPO_MODEL_MATRIX(L1f);
    d.L2s = SPO_MODEL_MATRIX(L2s);
    d.L2f = SPO_MODEL_MATRIX(L2f);
    d.Hx = SPO_MODEL_MATRIX(Hx);
    d.Hys = SPO_MODEL_MATRIX(Hys);
    d.Hus = SPO_MODEL_MATRIX(Hus);
    d.Hv2 = SPO_MODEL_MATRIX(Hv2);
    for (const spo_model_node_t &n : spo_model_nodes) {
        d.nodes.push_back({n.name, static_cast<Channel>(n.channel), n.first, n.count});
    }
    d.tau_mati_s = spo_model_tau_mati_s;
    d.tau_miati_s = spo_model_tau_miati_s;
    d.tau_mati_f = spo_model_tau_mati_f;
    d.tau_miati_f = spo_model_tau_miati_f;
    d.tau_mati_u = spo_model_tau_mati_u;
    d.protocol_slow = protocol_kind_from_name(SPO_MODEL_PROTOCOL_SLOW, "protocol.slow.kind");
    d.protocol_fast = protocol_kind_from_name(SPO_MODEL_PROTOCOL_FAST, "protocol.fast.kind");
    d.gamma_v1 = spo_model_gamma_v1;
    d.gamma_v2 = spo_model_gamma_v2;
    d.gamma_udot = spo_model_gamma_udot;
    d.diss_k = spo_model_diss_k;
    d.diss_rate = spo_model_diss_rate;
    d.eps_certified = spo_model_eps_certified != 0;
    d.diss_certified = spo_model_diss_certified != 0;
    d.diss_assumes_v2_zero = spo_model_diss_assumes_v2_zero != 0;
    d.needs_miati = spo_model_certificate_needs_miati != 0;
    d.q_sig = spo_model_q_sig;
    d.q_coef = spo_model_q_coef;
    return d;
}

const char *default_design_json() { return SPO_HARNESS_DESIGN_JSON; }

Design load_design(const std::string &path) {
    Design d = compiled_design();
    try {
        d.sha256 = sha256_hex(read_file(path));
    } catch (const HarnessError &e) {
        throw HarnessError("design.json " + path + ": " + e.what());
    }
    return d;
}

}  // namespace spoh
