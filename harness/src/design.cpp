#include "design.hpp"

#include <nlohmann/json.hpp>

#include "sha256.hpp"

namespace spoh {
namespace {
using json = nlohmann::json;

const json &at(const json &j, const std::string &key, const std::string &where) {
    if (!j.is_object()) {
        throw HarnessError((where.empty() ? std::string("the top level") : where.substr(0, where.size() - 1)) +
                           " must be an object");
    }
    if (!j.contains(key)) {
        throw HarnessError("missing key " + where + key);
    }
    return j.at(key);
}

double num(const json &j, const std::string &key, const std::string &where) {
    const json &v = at(j, key, where);
    if (!v.is_number()) throw HarnessError(where + key + " must be a number");
    return v.get<double>();
}

bool flag(const json &j, const std::string &key, const std::string &where) {
    const json &v = at(j, key, where);
    if (!v.is_boolean()) throw HarnessError(where + key + " must be true or false");
    return v.get<bool>();
}

// Several numbers of one section, each into its field.
void read_nums(const json &section, const std::string &where, std::initializer_list<std::pair<const char *, double *>> fields) {
    for (const auto &[key, field] : fields) *field = num(section, key, where);
}

// An integer-valued number in [lo, hi] (a node's rows, the Q formats).
int integer(const json &j, const std::string &key, const std::string &where, int lo, int hi) {
    const double v = num(j, key, where);
    if (!(v >= lo && v <= hi) || v != static_cast<double>(static_cast<int>(v))) {
        throw HarnessError(where + key + " must be an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    }
    return static_cast<int>(v);
}

// A matrix given as a list of rows; rows/cols < 0 mean "any".
Mat matrix(const json &j, const std::string &key, const std::string &where, int rows, int cols) {
    const json &v = at(j, key, where);
    const std::string name = where + key;
    if (!v.is_array() || v.empty()) throw HarnessError(name + " must be a list of rows");
    const int r = static_cast<int>(v.size());
    if (!v[0].is_array() || v[0].empty()) throw HarnessError(name + " must be a list of rows");
    const int c = static_cast<int>(v[0].size());
    if ((rows >= 0 && r != rows) || (cols >= 0 && c != cols)) {
        throw HarnessError(name + " is " + std::to_string(r) + "x" + std::to_string(c) +
                           ", expected " + (rows >= 0 ? std::to_string(rows) : "n") + "x" +
                           (cols >= 0 ? std::to_string(cols) : "m"));
    }
    Mat m(r, c);
    for (int i = 0; i < r; ++i) {
        if (!v[i].is_array() || static_cast<int>(v[i].size()) != c) {
            throw HarnessError(name + " row " + std::to_string(i) + " has the wrong length");
        }
        for (int k = 0; k < c; ++k) {
            if (!v[i][k].is_number()) throw HarnessError(name + " has a non-number entry");
            m(i, k) = v[i][k].get<double>();
        }
    }
    return m;
}
}  // namespace

Design parse_design(const std::string &path);

std::vector<int> Design::nodes_of(Channel ch) const {
    std::vector<int> out;
    for (size_t i = 0; i < nodes.size(); ++i) {
        if (nodes[i].channel == ch) out.push_back(static_cast<int>(i));
    }
    return out;
}

Design load_design(const std::string &path) {
    // Every message names the file: "design.json PATH: what is wrong".
    try {
        return parse_design(path);
    } catch (const HarnessError &e) {
        throw HarnessError("design.json " + path + ": " + e.what());
    }
}

Design parse_design(const std::string &path) {
    const std::string text = read_file(path);
    json j;
    try {
        j = json::parse(text);
    } catch (const json::exception &e) {  // syntax errors and numbers out of double range
        throw HarnessError("not valid JSON (" + std::string(e.what()) + ")");
    }
    Design d;
    d.sha256 = sha256_hex(text);
    const json &name = at(j, "name", "");
    if (!name.is_string()) throw HarnessError("name must be a string");
    d.name = name.get<std::string>();

    const json &p = at(j, "plant", "");
    d.epsilon = num(p, "epsilon", "plant.");
    if (!(d.epsilon > 0)) throw HarnessError("plant.epsilon must be > 0");
    d.A11 = matrix(p, "A11", "plant.", -1, -1);
    const int nx = static_cast<int>(d.A11.rows());
    if (d.A11.cols() != nx) throw HarnessError("plant.A11 must be square");
    d.A22 = matrix(p, "A22", "plant.", -1, -1);
    const int nz = static_cast<int>(d.A22.rows());
    if (d.A22.cols() != nz) throw HarnessError("plant.A22 must be square");
    d.A12 = matrix(p, "A12", "plant.", nx, nz);
    d.A21 = matrix(p, "A21", "plant.", nz, nx);
    d.B1 = matrix(p, "B1", "plant.", nx, -1);
    const int nu = static_cast<int>(d.B1.cols());
    d.B2 = matrix(p, "B2", "plant.", nz, nu);
    d.C1s = matrix(p, "C1s", "plant.", -1, nx);
    const int nys = static_cast<int>(d.C1s.rows());
    d.C2s = matrix(p, "C2s", "plant.", -1, nx);
    const int nyf = static_cast<int>(d.C2s.rows());
    d.C2f = matrix(p, "C2f", "plant.", nyf, nz);

    const json &g = at(j, "gains", "");
    d.L1s = matrix(g, "L1s", "gains.", nx, nys);
    d.L1f = matrix(g, "L1f", "gains.", nx, nyf);
    d.L2s = matrix(g, "L2s", "gains.", nz, nys);
    d.L2f = matrix(g, "L2f", "gains.", nz, nyf);

    const json &nodes = at(j, "nodes", "");
    if (!nodes.is_array() || nodes.empty()) throw HarnessError("nodes must be a non-empty list");
    std::vector<int> covered[3] = {std::vector<int>(nys, 0), std::vector<int>(nyf, 0), std::vector<int>(nu, 0)};
    int last_channel = 0;
    for (size_t i = 0; i < nodes.size(); ++i) {
        const std::string w = "nodes[" + std::to_string(i) + "].";
        NodeSpec n;
        const json &nm = at(nodes[i], "name", w);
        const json &ch = at(nodes[i], "channel", w);
        if (!nm.is_string() || !ch.is_string()) throw HarnessError(w + "name/channel must be strings");
        n.name = nm.get<std::string>();
        const std::string c = ch.get<std::string>();
        if (c == "slow") n.channel = kSlow;
        else if (c == "fast") n.channel = kFast;
        else if (c == "input") n.channel = kInput;
        else throw HarnessError(w + "channel is '" + c + "', expected slow, fast or input");
        if (n.channel < last_channel) throw HarnessError("nodes must list all slow, then fast, then input nodes");
        last_channel = n.channel;
        n.first = integer(nodes[i], "first", w, 0, 255);
        n.count = integer(nodes[i], "count", w, 1, 255);
        const int size = n.channel == kSlow ? nys : n.channel == kFast ? nyf : nu;
        if (n.count < 1 || n.first < 0 || n.first + n.count > size) {
            throw HarnessError(w + "rows [first, first+count) outside the channel's " + std::to_string(size) + " rows");
        }
        for (int r = n.first; r < n.first + n.count; ++r) covered[n.channel][r]++;
        d.nodes.push_back(n);
    }
    for (int c = 0; c < 3; ++c) {
        for (int v : covered[c]) {
            if (v != 1) throw HarnessError("the nodes must cover every row of every channel exactly once");
        }
    }

    read_nums(at(j, "timing", ""), "timing.",
              {{"tau_mati_s", &d.tau_mati_s}, {"tau_miati_s", &d.tau_miati_s}, {"tau_mati_f", &d.tau_mati_f},
               {"tau_miati_f", &d.tau_miati_f}, {"tau_mati_u", &d.tau_mati_u}});
    if (!(0 < d.tau_miati_s && d.tau_miati_s <= d.tau_mati_s && 0 < d.tau_miati_f && d.tau_miati_f <= d.tau_mati_f)) {
        throw HarnessError("timing needs 0 < tau_miati <= tau_mati for slow and fast");
    }
    const json &pr = at(j, "protocol", "");
    for (const char *ch : {"slow", "fast"}) {
        const json &k = at(at(pr, ch, "protocol."), "kind", std::string("protocol.") + ch + ".");
        if (!k.is_string()) throw HarnessError(std::string("protocol.") + ch + ".kind must be a string");
        const std::string kind = k.get<std::string>();
        if (kind != "single" && kind != "round_robin" && kind != "tod") {
            throw HarnessError(std::string("protocol.") + ch + ".kind is '" + kind + "', expected single, round_robin or tod");
        }
        (std::string(ch) == "slow" ? d.protocol_slow : d.protocol_fast) = kind;
    }
    const std::initializer_list<std::pair<const char *, double *>> diss = {
        {"gamma_v1", &d.gamma_v1}, {"gamma_v2", &d.gamma_v2}, {"gamma_udot", &d.gamma_udot}, {"k", &d.diss_k}, {"rate", &d.diss_rate}};
    read_nums(at(j, "diss", ""), "diss.", diss);
    for (const auto &[key, field] : diss) {
        if (!(*field >= 0)) throw HarnessError(std::string("diss.") + key + " must be >= 0 (a bound of eqn: DISS)");
    }
    d.eps_certified = flag(j, "eps_certified", "");
    d.diss_certified = flag(at(j, "diss", ""), "certified", "diss.");
    d.diss_assumes_v2_zero = flag(at(j, "diss", ""), "assumes_v2_zero", "diss.");
    const json &fx = at(j, "fixed", "");
    d.q_sig = integer(fx, "q_sig", "fixed.", 0, 31);
    d.q_coef = integer(fx, "q_coef", "fixed.", 0, 31);
    return d;
}

}  // namespace spoh
