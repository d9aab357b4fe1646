// The setup that run and live share: the checked design, a case's
// overrides, the run's identity, the up-front check of every case.
#include <fstream>

#include "commands.hpp"
#include "fw_binding.hpp"

namespace spoh {

namespace {

// A case with the command line's overrides applied.
CaseSpec resolve(const CaseSpec &c, const Options &o) {
    CaseSpec r = c;
    if (o.seed) r.seed = *o.seed;
    if (o.duration) r.duration_s = *o.duration;
    if (o.max_packet_rate) r.network.max_packet_rate = *o.max_packet_rate;
    if (o.summary) r.record.mode = "summary";
    if (o.record) r.record.mode = *o.record;
    if (o.window) r.record.window_s = *o.window;
    return r;
}

class NullLink : public PlantLink {
  public:
    void header(const spo_lcm::spo_run_header_t &) override {}
    void packet(const spo_lcm::spo_packet_t &) override {}
    void truth(const spo_lcm::spo_truth_t &) override {}
};

}  // namespace

Design load_checked_design(const Options &o) {
    const std::string path = o.design.value_or(default_design_json());
    Design d = load_design(path);
    const FwInfo fw = firmware_info();
    if (d.sha256 != fw.design_sha256) {
        throw HarnessError(path + " (sha256 " + d.sha256.substr(0, 12) + "...) is not the design.json this binary's configuration was generated from (" +
                           fw.design_sha256.substr(0, 12) + "...); rebuild with make -C harness all");
    }
    if (d.n_x() != fw.n_x || d.n_z() != fw.n_z || d.n_ys() != fw.n_ys || d.n_yf() != fw.n_yf ||
        d.n_u() != fw.n_u || d.nodes.size() != fw.nodes.size()) {
        throw HarnessError(path + " and the compiled configuration disagree on dimensions or nodes");
    }
    for (size_t i = 0; i < d.nodes.size(); ++i) {
        if (d.nodes[i].channel != fw.nodes[i].channel || d.nodes[i].first != fw.nodes[i].first ||
            d.nodes[i].count != fw.nodes[i].count) {
            throw HarnessError(path + ": node " + std::to_string(i) + " differs from the compiled configuration");
        }
    }
    return d;
}

RunInfo make_info(const Scenario &s, const CaseSpec &c, const Design &d, const Options &o, const std::string &mode) {
    RunInfo info;
    info.scenario = s.name;
    info.case_name = c.name;
    info.slug = c.slug;
    info.scenario_file = s.path;
    info.design_name = d.name;
    info.design_sha256 = d.sha256;
    info.build = firmware_info().build;
    info.mode = mode;
    info.record_mode = c.record.mode;
    info.seed = c.seed;
    info.duration_us = s_to_us(c.duration_s);
    info.record_us = s_to_us(c.record_dt_s);
    info.t0_tick = o.t0_us.value_or(0u);
    return info;
}

const CaseSpec &find_case(const Scenario &s, const std::string &slug) {
    for (const auto &c : s.cases) {
        if (c.slug == slug) return c;
    }
    std::string all;
    for (const auto &c : s.cases) all += " " + c.slug;
    throw HarnessError("scenario " + s.name + " has no case '" + slug + "' (cases:" + all + ")");
}

std::vector<CaseSpec> validate_cases(const Scenario &s, const std::vector<const CaseSpec *> &cases, const Design &d,
                                     const Options &o, const std::string &mode) {
    std::vector<CaseSpec> out;
    for (const CaseSpec *c : cases) {
        try {
            CaseSpec r = resolve(*c, o);
            if (r.record.mode == "decimated" && !(r.record.window_s >= r.record_dt_s)) {
                throw HarnessError("the record window (" + fmt_num(r.record.window_s) + " s) must be >= record_dt_s (" +
                                   fmt_num(r.record_dt_s) + " s)");
            }
            const RunInfo info = make_info(s, r, d, o, mode);
            NullLink probe;
            PlantRole plant(d, r, info, probe);
            out.push_back(std::move(r));
        } catch (const HarnessError &e) {
            throw HarnessError("scenario " + s.path + ": case '" + c->slug + "': " + e.what());
        }
    }
    return out;
}

void write_json(const std::string &path, const nlohmann::ordered_json &j) {
    std::ofstream out(path);
    out << j.dump(2) << "\n";
    if (!out) throw HarnessError("cannot write " + path);
}

std::string unwritten_line(const MonitorCore &m) {
    return std::to_string(m.incomplete()) + " records not written: " + m.unwritten_causes();
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace spoh
