#include "scenario.hpp"

#include <cmath>
#include <cstdio>
#include <set>
#include <toml++/toml.h>

namespace spoh {

bool is_slug(const std::string &s) {
    return !s.empty() && s.size() <= 64 && s.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_-") == std::string::npos;
}

namespace {

[[noreturn]] void fail(const std::string &path, const std::string &msg) {
    throw HarnessError("scenario " + path + ": " + msg);
}

std::string fmt(double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", v);
    return buf;
}

const std::string kMaxTime = fmt(kMaxTimeS);

void check_keys(const toml::table &t, const std::set<std::string> &allowed, const std::string &path,
                const std::string &where) {
    for (const auto &kv : t) {
        const std::string k(kv.first.str());
        if (!allowed.count(k)) fail(path, "unknown key '" + where + k + "'");
    }
}

double get_num(const toml::table &t, const std::string &key, const std::string &path, const std::string &where,
               std::optional<double> dflt = std::nullopt) {
    const toml::node *n = t.get(key);
    if (!n) {
        if (dflt) return *dflt;
        fail(path, "missing '" + where + key + "'");
    }
    auto v = n->value<double>();
    if (!v) fail(path, "'" + where + key + "' must be a number");
    if (!std::isfinite(*v)) fail(path, "'" + where + key + "' must be a finite number, got " + fmt(*v));
    return *v;
}

// A time in seconds the simulated clock holds exactly (kMaxTimeS).
double get_time(const toml::table &t, const std::string &key, const std::string &path, const std::string &where,
                std::optional<double> dflt = std::nullopt) {
    const double v = get_num(t, key, path, where, dflt);
    if (std::fabs(v) > kMaxTimeS) fail(path, "'" + where + key + "' = " + fmt(v) + " s is beyond the " + kMaxTime + " s a run may last");
    return v;
}

// A probability, in [0, 1) (1 would lose or duplicate every packet).
double get_probability(const toml::table &t, const std::string &key, const std::string &path, const std::string &where,
                       double dflt) {
    const double v = get_num(t, key, path, where, dflt);
    if (!(v >= 0 && v < 1)) fail(path, "'" + where + key + "' must be in [0, 1), got " + fmt(v));
    return v;
}

bool get_bool(const toml::table &t, const std::string &key, const std::string &path, const std::string &where, bool dflt) {
    const toml::node *b = t.get(key);
    if (!b) return dflt;
    auto v = b->value<bool>();
    if (!v) fail(path, "'" + where + key + "' must be true or false");
    return *v;
}

uint64_t get_seed(const toml::table &t, const std::string &path, const std::string &where, uint64_t dflt) {
    if (!t.get("seed")) return dflt;
    const double seed = get_num(t, "seed", path, where);
    if (!(seed >= 0 && seed <= kMaxSeed) || seed != std::floor(seed)) {
        fail(path, "'" + where + "seed' must be an integer in [0, 2^53]");
    }
    return static_cast<uint64_t>(seed);
}

// A sub-table that may be absent; present with another type is an error, not ignored.
const toml::table *get_table(const toml::table &t, const std::string &key, const std::string &path, const std::string &where) {
    const toml::node *n = t.get(key);
    if (!n) return nullptr;
    if (const toml::table *tt = n->as_table()) return tt;
    fail(path, "'" + where + key + "' must be a table");
}

std::string get_str(const toml::table &t, const std::string &key, const std::string &path,
                    const std::string &where, std::optional<std::string> dflt = std::nullopt) {
    const toml::node *n = t.get(key);
    if (!n) {
        if (dflt) return *dflt;
        fail(path, "missing '" + where + key + "'");
    }
    if (auto v = n->value<std::string>()) return *v;
    fail(path, "'" + where + key + "' must be a string");
}

std::vector<double> get_vec(const toml::table &t, const std::string &key, const std::string &path, const std::string &where) {
    const toml::node *n = t.get(key);
    if (!n) return {};
    const toml::array *a = n->as_array();
    if (!a) fail(path, "'" + where + key + "' must be a list of numbers");
    std::vector<double> out;
    for (const auto &e : *a) {
        auto v = e.value<double>();
        if (!v) fail(path, "'" + where + key + "' must be a list of numbers");
        if (!std::isfinite(*v)) fail(path, "'" + where + key + "' must hold finite numbers");
        out.push_back(*v);
    }
    return out;
}

std::vector<std::vector<double>> get_matrix(const toml::table &t, const std::string &key, const std::string &path,
                                            const std::string &where) {
    const toml::array *a = t.get(key) ? t.get(key)->as_array() : nullptr;
    if (!a || a->empty()) fail(path, "'" + where + key + "' must be a non-empty list of rows (lists of numbers)");
    std::vector<std::vector<double>> out;
    for (size_t i = 0; i < a->size(); ++i) {
        const toml::array *row = (*a)[i].as_array();
        if (!row || row->empty()) fail(path, "'" + where + key + "' must be a non-empty list of rows (lists of numbers)");
        std::vector<double> r;
        for (const auto &e : *row) {
            auto v = e.value<double>();
            if (!v || !std::isfinite(*v)) fail(path, "'" + where + key + "[" + std::to_string(i) + "]' must hold finite numbers");
            r.push_back(*v);
        }
        if (!out.empty() && r.size() != out[0].size()) fail(path, "'" + where + key + "' has rows of different lengths");
        out.push_back(r);
    }
    return out;
}

InputProfile parse_input(const toml::table &t, const std::string &path, const std::string &w) {
    InputProfile p;
    const std::string kind = get_str(t, "kind", path, w);
    if (kind == "constant") {
        check_keys(t, {"kind", "value"}, path, w);
        p.kind = InputProfile::kConstant;
        p.value_ = get_num(t, "value", path, w);
    } else if (kind == "ramp") {
        check_keys(t, {"kind", "a", "b"}, path, w);
        p.kind = InputProfile::kRamp;
        p.a = get_num(t, "a", path, w);
        p.b = get_num(t, "b", path, w, 0.0);
    } else if (kind == "sinusoid") {
        check_keys(t, {"kind", "amplitude", "omega", "phase", "offset"}, path, w);
        p.kind = InputProfile::kSinusoid;
        p.amplitude = get_num(t, "amplitude", path, w);
        p.omega = get_num(t, "omega", path, w);
        p.phase = get_num(t, "phase", path, w, 0.0);
        p.offset = get_num(t, "offset", path, w, 0.0);
    } else if (kind == "rate_limited_step") {
        check_keys(t, {"kind", "initial", "final", "t_step", "rate"}, path, w);
        p.kind = InputProfile::kRateLimitedStep;
        p.initial = get_num(t, "initial", path, w, 0.0);
        p.final_ = get_num(t, "final", path, w);
        p.t_step = get_time(t, "t_step", path, w, 0.0);
        p.rate = get_num(t, "rate", path, w);
        if (!(p.rate > 0)) fail(path, "'" + w + "rate' must be > 0");
        if (p.t_step < 0) fail(path, "'" + w + "t_step' must be >= 0");
    } else if (kind == "triangle") {
        check_keys(t, {"kind", "amplitude", "period", "offset"}, path, w);
        p.kind = InputProfile::kTriangle;
        p.amplitude = get_num(t, "amplitude", path, w);
        p.period = get_time(t, "period", path, w);
        p.offset = get_num(t, "offset", path, w, 0.0);
        // Each ramp is a segment the plant steps to exactly: at least 2 us long.
        if (!(p.period >= 4e-6)) fail(path, "'" + w + "period' must be >= 4e-06 s");
    } else {
        fail(path, "'" + w + "kind' is '" + kind + "', expected constant, ramp, sinusoid, rate_limited_step or triangle");
    }
    return p;
}

NoiseModel parse_noise(const toml::table &t, const std::string &path, const std::string &w) {
    NoiseModel m;
    const std::string kind = get_str(t, "kind", path, w);
    if (kind == "none") {
        check_keys(t, {"kind"}, path, w);
    } else if (kind == "sinusoid") {
        check_keys(t, {"kind", "amplitude", "omega", "phase"}, path, w);
        m.kind = NoiseModel::kSinusoid;
        m.amplitude = get_num(t, "amplitude", path, w);
        m.omega = get_num(t, "omega", path, w);
        m.phase = get_num(t, "phase", path, w, 0.0);
    } else if (kind == "uniform") {
        check_keys(t, {"kind", "bound"}, path, w);
        m.kind = NoiseModel::kUniform;
        m.bound = get_num(t, "bound", path, w);
        if (m.bound < 0) fail(path, "'" + w + "bound' must be >= 0");
    } else if (kind == "gaussian") {
        check_keys(t, {"kind", "sigma", "clip"}, path, w);
        m.kind = NoiseModel::kGaussian;
        m.sigma = get_num(t, "sigma", path, w);
        m.clip = get_num(t, "clip", path, w, 3.0 * m.sigma);
        if (m.sigma < 0 || m.clip < 0) fail(path, "'" + w + "sigma' and 'clip' must be >= 0");
    } else {
        fail(path, "'" + w + "kind' is '" + kind + "', expected none, sinusoid, uniform or gaussian");
    }
    return m;
}

// A table, or a list of tables (one per row / input).
template <class T, class F>
std::vector<T> parse_list(const toml::node *n, const std::string &path, const std::string &w, F f) {
    std::vector<T> out;
    if (const toml::table *t = n->as_table()) {
        out.push_back(f(*t, path, w + "."));
    } else if (const toml::array *a = n->as_array()) {
        int i = 0;
        for (const auto &e : *a) {
            const toml::table *et = e.as_table();
            if (!et) fail(path, "'" + w + "' must be a table or a list of tables");
            out.push_back(f(*et, path, w + "[" + std::to_string(i++) + "]."));
        }
        if (out.empty()) fail(path, "'" + w + "' is an empty list");
    } else {
        fail(path, "'" + w + "' must be a table or a list of tables");
    }
    return out;
}

std::vector<double> get_intervals(const toml::table &t, const std::string &key, const std::string &path, const std::string &w) {
    std::vector<double> v = get_vec(t, key, path, w);
    if (t.get(key) && v.empty()) fail(path, "'" + w + key + "' is an empty list");
    for (size_t i = 0; i < v.size(); ++i) {
        if (!(v[i] > 0) || v[i] > kMaxTimeS) fail(path, "'" + w + key + "[" + std::to_string(i) + "]' = " + fmt(v[i]) + " s must be > 0");
    }
    return v;
}

void parse_network(const toml::table &t, NetworkSpec &n, const std::string &path, const std::string &w) {
    check_keys(t, {"timing", "slow_period_s", "fast_period_s", "slow_intervals_s", "fast_intervals_s", "slow_protocol",
                   "fast_protocol", "loss", "duplicate", "delay_s", "jitter_s", "duplicate_gap_s", "initial_sync",
                   "tau_mati_s", "tau_miati_s", "tau_mati_f", "tau_miati_f", "beyond_certificate", "max_packet_rate"},
               path, w);
    n.timing = get_str(t, "timing", path, w, n.timing);
    if (n.timing != "periodic" && n.timing != "uniform" && n.timing != "worst_case" && n.timing != "schedule") {
        fail(path, "'" + w + "timing' is '" + n.timing + "', expected periodic, uniform, worst_case or schedule");
    }
    if (t.get("slow_period_s")) n.slow_period_s = get_time(t, "slow_period_s", path, w);
    if (t.get("fast_period_s")) n.fast_period_s = get_time(t, "fast_period_s", path, w);
    if (t.get("slow_intervals_s")) n.slow_intervals_s = get_intervals(t, "slow_intervals_s", path, w);
    if (t.get("fast_intervals_s")) n.fast_intervals_s = get_intervals(t, "fast_intervals_s", path, w);
    for (const char *k : {"slow_protocol", "fast_protocol"}) {
        if (!t.get(k)) continue;
        const std::string v = get_str(t, k, path, w);
        ProtocolKind kind;
        try {
            kind = protocol_kind_from_name(v, "'" + w + k + "'");
        } catch (const HarnessError &e) {
            fail(path, e.what());
        }
        (std::string(k) == "slow_protocol" ? n.slow_protocol : n.fast_protocol) = kind;
    }
    n.loss = get_probability(t, "loss", path, w, n.loss);
    n.duplicate = get_probability(t, "duplicate", path, w, n.duplicate);
    n.delay_s = get_time(t, "delay_s", path, w, n.delay_s);
    n.jitter_s = get_time(t, "jitter_s", path, w, n.jitter_s);
    n.duplicate_gap_s = get_time(t, "duplicate_gap_s", path, w, n.duplicate_gap_s);
    n.initial_sync = get_bool(t, "initial_sync", path, w, n.initial_sync);
    n.beyond_certificate = get_bool(t, "beyond_certificate", path, w, n.beyond_certificate);
    if (t.get("tau_mati_s")) n.tau_mati_s = get_time(t, "tau_mati_s", path, w);
    if (t.get("tau_miati_s")) n.tau_miati_s = get_time(t, "tau_miati_s", path, w);
    if (t.get("tau_mati_f")) n.tau_mati_f = get_time(t, "tau_mati_f", path, w);
    if (t.get("tau_miati_f")) n.tau_miati_f = get_time(t, "tau_miati_f", path, w);
    if (n.delay_s < 0 || n.jitter_s < 0 || n.duplicate_gap_s <= 0) {
        fail(path, "'" + w + "delay_s' and 'jitter_s' must be >= 0, 'duplicate_gap_s' > 0");
    }
    n.max_packet_rate = get_num(t, "max_packet_rate", path, w, n.max_packet_rate);
    if (!(n.max_packet_rate > 0)) fail(path, "'" + w + "max_packet_rate' must be > 0 (packets per simulated second)");
}

void parse_initial(const toml::table &t, CaseSpec &c, const std::string &path, const std::string &w) {
    check_keys(t, {"x_p", "z_p"}, path, w);
    if (t.get("x_p")) c.x_p0 = get_vec(t, "x_p", path, w);
    if (t.get("z_p")) c.z_p0 = get_vec(t, "z_p", path, w);
}

void parse_record(const toml::table &t, RecordSpec &r, const std::string &path, const std::string &w) {
    check_keys(t, {"mode", "window_s"}, path, w);
    r.mode = get_str(t, "mode", path, w, r.mode);
    if (r.mode != "full" && r.mode != "decimated" && r.mode != "summary") {
        fail(path, "'" + w + "mode' is '" + r.mode + "', expected full, decimated or summary");
    }
    r.window_s = get_time(t, "window_s", path, w, r.window_s);
}

// The settings a case shares with the scenario's top level (where they are
// the defaults of every case).
void parse_settings(const toml::table &t, CaseSpec &c, const std::string &path, const std::string &w) {
    if (t.get("duration_s")) c.duration_s = get_time(t, "duration_s", path, w);
    if (t.get("record_dt_s")) c.record_dt_s = get_num(t, "record_dt_s", path, w);
    c.seed = get_seed(t, path, w, c.seed);
    if (t.get("feedback")) c.feedback = get_matrix(t, "feedback", path, w);
    c.recover_on_divergence = get_bool(t, "recover_on_divergence", path, w, c.recover_on_divergence);
    if (const toml::table *init = get_table(t, "initial", path, w)) parse_initial(*init, c, path, w + "initial.");
    if (const toml::table *n = get_table(t, "network", path, w)) parse_network(*n, c.network, path, w + "network.");
    if (const toml::table *r = get_table(t, "record", path, w)) parse_record(*r, c.record, path, w + "record.");
    if (const toml::node *n = t.get("u")) c.u = parse_list<InputProfile>(n, path, w + "u", parse_input);
    if (const toml::node *n = t.get("v1")) c.v1 = parse_list<NoiseModel>(n, path, w + "v1", parse_noise);
    if (const toml::node *n = t.get("v2")) c.v2 = parse_list<NoiseModel>(n, path, w + "v2", parse_noise);
}

// What only the combination of a case's settings decides.
void check_case(const CaseSpec &c, const std::string &path, const std::string &w) {
    if (!(c.duration_s > 0)) fail(path, "'" + w + "duration_s' must be in (0, " + kMaxTime + "] s");
    if (!(c.record_dt_s >= 1e-4) || c.record_dt_s > c.duration_s || s_to_us(c.record_dt_s) > kMaxTickSpanUs) {
        fail(path, "'" + w + "record_dt_s' must be in [1e-4, duration_s] and at most 2147.483647 s (the observer is advanced at "
                   "least at every record; the firmware's wrap-safe time differences span 2^31 - 1 us)");
    }
    const NetworkSpec &n = c.network;
    if ((n.slow_period_s || n.fast_period_s) && n.timing != "periodic") {
        fail(path, "'" + w + "network': slow_period_s / fast_period_s apply only to timing = \"periodic\", this case's timing is \"" +
                       n.timing + "\"");
    }
    const bool lists = !n.slow_intervals_s.empty() || !n.fast_intervals_s.empty();
    if (lists && n.timing != "schedule") {
        fail(path, "'" + w + "network': slow_intervals_s / fast_intervals_s apply only to timing = \"schedule\", this case's timing is \"" +
                       n.timing + "\"");
    }
    if (n.timing == "schedule" && (n.slow_intervals_s.empty() || n.fast_intervals_s.empty())) {
        fail(path, "'" + w + "network': timing = \"schedule\" needs slow_intervals_s and fast_intervals_s (lists of intervals, s, used cyclically)");
    }
    if (c.record.mode == "decimated" && !(c.record.window_s >= c.record_dt_s)) {
        fail(path, "'" + w + "record.window_s' must be >= record_dt_s (a window holds at least one record)");
    }
}

}  // namespace

Scenario load_scenario(const std::string &path) {
    toml::table root;
    try {
        root = toml::parse_file(path);
    } catch (const toml::parse_error &e) {
        fail(path, std::string("not valid TOML: ") + std::string(e.description()));
    }
    // "baseline" (a case slug) is for the analysis side: the demo plots every
    // other case's difference from it.
    check_keys(root, {"name", "title", "design", "duration_s", "record_dt_s", "seed", "initial", "network", "record",
                      "feedback", "recover_on_divergence", "defaults", "cases", "baseline"},
               path, "");
    Scenario s;
    s.path = path;
    s.name = get_str(root, "name", path, "");
    if (!is_slug(s.name)) fail(path, "'name' is '" + s.name + "': it names the results folder, so it must be 1 to 64 of a-z, 0-9, _ and -");
    s.title = get_str(root, "title", path, "", s.name);
    s.design = get_str(root, "design", path, "");
    CaseSpec base;
    base.duration_s = get_time(root, "duration_s", path, "");
    base.u = {InputProfile{}};
    base.v1 = {NoiseModel{}};
    base.v2 = {NoiseModel{}};
    // The top level holds no u, v1, v2 (check_keys refused them): those are [defaults].
    parse_settings(root, base, path, "");
    if (const toml::table *d = get_table(root, "defaults", path, "")) {
        check_keys(*d, {"u", "v1", "v2"}, path, "defaults.");
        if (const toml::node *n = d->get("u")) base.u = parse_list<InputProfile>(n, path, "defaults.u", parse_input);
        if (const toml::node *n = d->get("v1")) base.v1 = parse_list<NoiseModel>(n, path, "defaults.v1", parse_noise);
        if (const toml::node *n = d->get("v2")) base.v2 = parse_list<NoiseModel>(n, path, "defaults.v2", parse_noise);
    }
    if (!(base.duration_s > 0)) fail(path, "'duration_s' must be in (0, " + kMaxTime + "] s");
    if (!(base.record_dt_s >= 1e-4) || base.record_dt_s > base.duration_s) fail(path, "'record_dt_s' must be in [1e-4, duration_s]");
    const toml::array *cases = root["cases"].as_array();
    if (!cases || cases->empty()) fail(path, "needs at least one [[cases]] table");
    std::set<std::string> slugs;
    int i = 0;
    for (const auto &e : *cases) {
        const std::string w = "cases[" + std::to_string(i++) + "].";
        const toml::table *t = e.as_table();
        if (!t) fail(path, "'cases' must be an array of tables");
        check_keys(*t, {"name", "slug", "u", "v1", "v2", "network", "duration_s", "record_dt_s", "seed", "initial", "record", "feedback",
                        "recover_on_divergence"},
                   path, w);
        CaseSpec c = base;
        c.name = get_str(*t, "name", path, w);
        c.slug = get_str(*t, "slug", path, w);
        if (!is_slug(c.slug)) fail(path, "'" + w + "slug' must be non-empty and use only a-z, 0-9, _ and - (at most 64)");
        if (!slugs.insert(c.slug).second) fail(path, "two cases have the slug '" + c.slug + "'");
        parse_settings(*t, c, path, w);
        check_case(c, path, w);
        s.cases.push_back(c);
    }
    if (root.get("baseline")) {
        const std::string b = get_str(root, "baseline", path, "");
        if (!slugs.count(b)) fail(path, "'baseline' is '" + b + "', which is not the slug of a case");
    }
    return s;
}

}  // namespace spoh
