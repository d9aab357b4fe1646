// Built once for every design: the Design of the tables compiled into the
// binary (model_table.hpp; design_model.cpp is the per-design part).
#include "design.hpp"

#include "model_table.hpp"
#include "read_file.hpp"
#include "sha256.hpp"

namespace spoh {
namespace {

Mat matrix(const ModelMatrix &m) {
    Mat out(m.rows, m.cols);
    for (int i = 0; i < m.rows; ++i) {
        for (int k = 0; k < m.cols; ++k) out(i, k) = m.data[i * m.cols + k];
    }
    return out;
}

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
    const ModelTable &t = compiled_model();
    Design d;
    d.name = t.name;
    d.sha256 = t.json_sha256;
    d.epsilon = t.epsilon;
    d.A11 = matrix(t.A11);
    d.A12 = matrix(t.A12);
    d.A21 = matrix(t.A21);
    d.A22 = matrix(t.A22);
    d.B1 = matrix(t.B1);
    d.B2 = matrix(t.B2);
    d.C1s = matrix(t.C1s);
    d.C2s = matrix(t.C2s);
    d.C2f = matrix(t.C2f);
    d.L1s = matrix(t.L1s);
    d.L1f = matrix(t.L1f);
    d.L2s = matrix(t.L2s);
    d.L2f = matrix(t.L2f);
    d.Hx = matrix(t.Hx);
    d.Hys = matrix(t.Hys);
    d.Hus = matrix(t.Hus);
    d.Hv2 = matrix(t.Hv2);
    for (std::size_t i = 0; i < t.n_nodes; ++i) {
        const ModelNode &n = t.nodes[i];
        d.nodes.push_back({n.name, static_cast<Channel>(n.channel), n.first, n.count});
    }
    d.tau_mati_s = t.tau_mati_s;
    d.tau_miati_s = t.tau_miati_s;
    d.tau_mati_f = t.tau_mati_f;
    d.tau_miati_f = t.tau_miati_f;
    d.tau_mati_u = t.tau_mati_u;
    d.protocol_slow = protocol_kind_from_name(t.protocol_slow, "protocol.slow.kind");
    d.protocol_fast = protocol_kind_from_name(t.protocol_fast, "protocol.fast.kind");
    d.gamma_v1 = t.gamma_v1;
    d.gamma_v2 = t.gamma_v2;
    d.gamma_udot = t.gamma_udot;
    d.diss_k = t.diss_k;
    d.diss_rate = t.diss_rate;
    d.eps_certified = t.eps_certified;
    d.diss_certified = t.diss_certified;
    d.diss_assumes_v2_zero = t.diss_assumes_v2_zero;
    d.needs_miati = t.needs_miati;
    d.q_sig = t.q_sig;
    d.q_coef = t.q_coef;
    return d;
}

const char *default_design_json() { return compiled_model().design_json; }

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
