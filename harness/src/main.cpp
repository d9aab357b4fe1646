// spo-harness: runs the firmware observer against the simulated plant and
// network. Built once per (design, firmware build); see docs/harness.md.
//
//   run       deterministic run(s) of a scenario: one folder per case, or
//             one JSON line per case (--summary)
//   live      one role of a live run over UDP multicast
//   check-log decode and check every message of an LCM log
//   replay    re-run the firmware on a log's packets and compare
//   info      the compiled design and build, as JSON
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "design.hpp"
#include "fw_binding.hpp"
#include "lcm_io.hpp"
#include "outdir.hpp"
#include "records.hpp"
#include "roles.hpp"
#include "scenario.hpp"

namespace fs = std::filesystem;
using namespace spoh;

namespace {

// ------------------------------------------------------------ the options

enum class Kind { kText, kNumber, kInteger, kChoice, kFlag };
enum Use : char { kOptional = 'o', kRequired = 'r', kRepeated = '*' };

struct OptionSpec {
    const char *name;
    const char *metavar;  // usage text; for kChoice the choices, '|'-separated
    Kind kind;
    double lo, hi;        // kNumber / kInteger: the accepted range
    bool lo_open;         // kNumber: lo itself excluded
    std::map<std::string, Use> commands;
};

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kMaxSeed = 9007199254740992.0;  // 2^53: every integer below is exact in a double

// One table for parsing, validation and the usage text.
const std::vector<OptionSpec> &options() {
    static const std::vector<OptionSpec> t = {
        {"--role", "plant|observer|monitor", Kind::kChoice, 0, 0, false, {{"live", kRequired}}},
        {"--scenario", "FILE", Kind::kText, 0, 0, false, {{"run", kRequired}, {"live", kRequired}}},
        {"--case", "SLUG", Kind::kText, 0, 0, false, {{"run", kRepeated}, {"live", kRequired}}},
        {"--out", "DIR", Kind::kText, 0, 0, false, {{"run", kOptional}, {"live", kOptional}}},
        {"--design", "FILE", Kind::kText, 0, 0, false, {{"run", kOptional}, {"live", kOptional}, {"replay", kOptional}}},
        {"--seed", "N", Kind::kInteger, 0, kMaxSeed, false, {{"run", kOptional}, {"live", kOptional}}},
        {"--duration", "S", Kind::kNumber, 0, kMaxTimeS, true, {{"run", kOptional}, {"live", kOptional}}},
        {"--t0-us", "N", Kind::kInteger, 0, 4294967295.0, false, {{"run", kOptional}, {"live", kOptional}, {"replay", kOptional}}},
        {"--max-packet-rate", "N", Kind::kNumber, 0, kInf, true, {{"run", kOptional}, {"live", kOptional}}},
        {"--drain", "arrival|record", Kind::kChoice, 0, 0, false, {{"run", kOptional}}},
        {"--record", "full|decimated|summary", Kind::kChoice, 0, 0, false, {{"run", kOptional}}},
        {"--window", "S", Kind::kNumber, 0, kMaxTimeS, true, {{"run", kOptional}}},
        {"--summary", nullptr, Kind::kFlag, 0, 0, false, {{"run", kOptional}}},
        {"--url", "URL", Kind::kText, 0, 0, false, {{"live", kOptional}}},
        {"--speed", "X", Kind::kNumber, 0, kInf, true, {{"live", kOptional}}},
        {"--peer-timeout", "S", Kind::kNumber, 0, kInf, false, {{"live", kOptional}}},
        {"--tolerance", "X", Kind::kNumber, 0, kInf, false, {{"replay", kOptional}}},
        {"--allow-headerless", nullptr, Kind::kFlag, 0, 0, false, {{"replay", kOptional}}},
        {"--log-out", "FILE", Kind::kText, 0, 0, false, {{"replay", kOptional}}},
    };
    return t;
}

struct CommandSpec {
    const char *name;
    const char *positional;  // nullptr: none
};
const std::vector<CommandSpec> kCommands = {
    {"run", nullptr}, {"live", nullptr}, {"check-log", "FILE"}, {"replay", "FILE"}, {"info", nullptr}};

std::string usage() {
    std::string u;
    for (const auto &c : kCommands) {
        u += (u.empty() ? "usage: spo-harness " : "       spo-harness ") + std::string(c.name);
        if (c.positional) u += std::string(" ") + c.positional;
        for (const auto &o : options()) {
            auto it = o.commands.find(c.name);
            if (it == o.commands.end()) continue;
            std::string item = std::string(o.name) + (o.metavar ? std::string(" ") + o.metavar : "");
            if (it->second == kRepeated) item += "]...";
            u += it->second == kRequired ? " " + item : " [" + item + (it->second == kRepeated ? "" : "]");
        }
        u += "\n";
    }
    return u;
}

std::string fmt_num(double v) {
    char buf[32];
    // Whole numbers in full (a 32-bit tick limit reads 4294967295, not 4.29497e+09).
    if (v == std::floor(v) && std::fabs(v) < 1e15) std::snprintf(buf, sizeof buf, "%.0f", v);
    else std::snprintf(buf, sizeof buf, "%g", v);
    return buf;
}

std::string choices_text(const char *metavar) {
    std::vector<std::string> c;
    std::string s(metavar);
    for (size_t i = 0, j; i <= s.size(); i = j + 1) {
        j = std::min(s.find('|', i), s.size());
        c.push_back(s.substr(i, j - i));
    }
    std::string out;
    for (size_t i = 0; i < c.size(); ++i) out += (i == 0 ? "" : i + 1 == c.size() ? " or " : ", ") + c[i];
    return out;
}

struct Args {
    std::string cmd;
    std::map<std::string, std::vector<std::string>> opts;
    std::vector<std::string> positional;

    std::string get(const std::string &k, const std::string &dflt = "") const {
        auto it = opts.find(k);
        return it == opts.end() ? dflt : it->second.back();
    }
    bool has(const std::string &k) const { return opts.count(k) != 0; }
    double num(const std::string &k) const { return std::strtod(get(k).c_str(), nullptr); }
};

void validate(const OptionSpec &o, const std::string &v) {
    const std::string name = o.name;
    if (o.kind == Kind::kChoice) {
        const std::string bar = std::string("|") + o.metavar + "|";
        if (v.empty() || v.find('|') != std::string::npos || bar.find("|" + v + "|") == std::string::npos) {
            throw HarnessError(name + " must be " + choices_text(o.metavar));
        }
        return;
    }
    if (o.kind != Kind::kNumber && o.kind != Kind::kInteger) return;
    char *end = nullptr;
    const double x = std::strtod(v.c_str(), &end);
    if (v.empty() || *end != '\0' || !std::isfinite(x)) throw HarnessError(name + " must be a number, got '" + v + "'");
    if (o.kind == Kind::kInteger) {
        if (!(x >= o.lo && x <= o.hi) || x != std::floor(x)) {
            throw HarnessError(name + " must be an integer in [" + (o.hi == kMaxSeed ? "0, 2^53" : fmt_num(o.lo) + ", " + fmt_num(o.hi)) + "]");
        }
        return;
    }
    const bool ok = (o.lo_open ? x > o.lo : x >= o.lo) && x <= o.hi;
    if (!ok) {
        const std::string lo = (o.lo_open ? "> " : ">= ") + fmt_num(o.lo);
        throw HarnessError(name + " must be " + (o.hi == kInf ? lo : "in " + std::string(o.lo_open ? "(" : "[") + fmt_num(o.lo) + ", " + fmt_num(o.hi) + "]") +
                           ", got " + v);
    }
}

Args parse_args(int argc, char **argv) {
    if (argc < 2) throw HarnessError("missing command\n" + usage());
    Args a;
    a.cmd = argv[1];
    if (a.cmd == "-h" || a.cmd == "--help") return a;
    const auto cmd = std::find_if(kCommands.begin(), kCommands.end(), [&](const CommandSpec &c) { return a.cmd == c.name; });
    if (cmd == kCommands.end()) throw HarnessError("unknown command '" + a.cmd + "'");
    for (int i = 2; i < argc; ++i) {
        const std::string k = argv[i];
        if (k.rfind("--", 0) != 0) {
            a.positional.push_back(k);
            continue;
        }
        const auto o = std::find_if(options().begin(), options().end(), [&](const OptionSpec &s) { return k == s.name; });
        if (o == options().end()) throw HarnessError("unknown option " + k);
        // An option the command does not take is an error rather than silently ignored.
        if (!o->commands.count(a.cmd)) throw HarnessError(a.cmd + " takes no option " + k);
        if (o->kind == Kind::kFlag) {
            a.opts[k].push_back("1");
            continue;
        }
        if (i + 1 >= argc) throw HarnessError("option " + k + " needs a value");
        const std::string v = argv[++i];
        validate(*o, v);
        a.opts[k].push_back(v);
    }
    const size_t n_pos = cmd->positional ? 1 : 0;
    if (a.positional.size() > n_pos) throw HarnessError(a.cmd + ": unexpected argument '" + a.positional[n_pos] + "'");
    if (a.positional.size() < n_pos) throw HarnessError(a.cmd + " needs one " + cmd->positional);
    for (const auto &o : options()) {
        auto it = o.commands.find(a.cmd);
        if (it == o.commands.end()) continue;
        if (it->second == kRequired && !a.has(o.name)) {
            throw HarnessError(a.cmd + " needs " + o.name + (o.metavar ? std::string(" ") + o.metavar : ""));
        }
        if (it->second != kRepeated && a.has(o.name) && a.opts.at(o.name).size() > 1) {
            throw HarnessError(std::string("option ") + o.name + " given more than once");
        }
    }
    return a;
}

// ------------------------------------------------------------ a run's setup

Design load_checked_design(const Args &a) {
    const std::string path = a.get("--design", default_design_json());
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

// A case with the command line's overrides applied.
CaseSpec resolve(const CaseSpec &c, const Args &a) {
    CaseSpec r = c;
    if (a.has("--seed")) r.seed = static_cast<uint64_t>(a.num("--seed"));
    if (a.has("--duration")) r.duration_s = a.num("--duration");
    if (a.has("--max-packet-rate")) r.network.max_packet_rate = a.num("--max-packet-rate");
    if (a.has("--summary")) r.record.mode = "summary";
    if (a.has("--record")) r.record.mode = a.get("--record");
    if (a.has("--window")) r.record.window_s = a.num("--window");
    return r;
}

RunInfo make_info(const Scenario &s, const CaseSpec &c, const Design &d, const Args &a, const std::string &mode) {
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
    info.t0_tick = a.has("--t0-us") ? static_cast<uint32_t>(a.num("--t0-us")) : 0u;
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

// True if a udpm:// URL sets ttl=0 (LCM's options: ?key=value&key=value).
bool ttl_is_zero(const std::string &url) {
    const auto q = url.find('?');
    if (q == std::string::npos) return false;
    size_t i = q + 1;
    while (i <= url.size()) {
        const size_t end = std::min(url.find('&', i), url.size());
        if (url.compare(i, end - i, "ttl=0") == 0) return true;
        i = end + 1;
    }
    return false;
}

class NullLink : public PlantLink {
  public:
    void header(const spo_lcm::spo_run_header_t &) override {}
    void packet(const spo_lcm::spo_packet_t &) override {}
    void truth(const spo_lcm::spo_truth_t &) override {}
};

// Every case is checked (run length, signals against the design, timing,
// protocols, packet rate, initial state, record settings: what building its
// roles checks) before the first one runs, so a bad case cannot leave half a
// scenario's results behind.
std::vector<CaseSpec> validate_cases(const Scenario &s, const std::vector<const CaseSpec *> &cases, const Design &d,
                                     const Args &a, const std::string &mode) {
    std::vector<CaseSpec> out;
    for (const CaseSpec *c : cases) {
        try {
            CaseSpec r = resolve(*c, a);
            if (r.record.mode == "decimated" && !(r.record.window_s >= r.record_dt_s)) {
                throw HarnessError("the record window (" + fmt_num(r.record.window_s) + " s) must be >= record_dt_s (" +
                                   fmt_num(r.record_dt_s) + " s)");
            }
            const RunInfo info = make_info(s, r, d, a, mode);
            NullLink probe;
            PlantRole plant(d, r, info, probe);
            out.push_back(std::move(r));
        } catch (const HarnessError &e) {
            throw HarnessError("scenario " + s.path + ": case '" + c->slug + "': " + e.what());
        }
    }
    return out;
}

// Peak resident memory of this process so far, KiB (Linux VmHWM; -1 where
// /proc is not there): what a long run's memory bound is checked against.
long long peak_rss_kib() {
    std::ifstream f("/proc/self/status");
    std::string line;
    while (std::getline(f, line)) {
        if (line.rfind("VmHWM:", 0) == 0) return std::atoll(line.c_str() + 6);
    }
    return -1;
}

nlohmann::ordered_json run_json(const Scenario &s, const CaseSpec &c, const RunInfo &info, const RunCounts &k,
                                const MonitorCore &m, int64_t unpaired, double wall_s, const nlohmann::ordered_json &figures) {
    nlohmann::ordered_json j;
    j["scenario"] = s.name;
    j["title"] = s.title;
    j["scenario_file"] = s.path;
    j["case"] = c.name;
    j["slug"] = c.slug;
    j["design"] = info.design_name;
    j["design_sha256"] = info.design_sha256;
    j["build"] = info.build;
    j["mode"] = info.mode;
    j["record_mode"] = info.record_mode;
    j["seed"] = info.seed;
    j["t0_us"] = info.t0_tick;
    j["duration_s"] = us_to_s(info.duration_us);
    j["record_dt_s"] = us_to_s(info.record_us);
    j["sent"] = per_channel(k.sent);
    j["delivered"] = per_channel(k.delivered);
    j["lost"] = k.lost;
    j["duplicated"] = k.duplicated;
    j["rows"] = m.rows();
    j["incomplete_records"] = m.incomplete();
    j["unpaired_records"] = unpaired;
    j["unwritten_records"] = figures["unwritten"];
    j["status"] = figures["status"];
    j["wall_s"] = wall_s;
    j["peak_rss_kib"] = peak_rss_kib();
    j["figures"] = figures;
    return j;
}

void write_json(const std::string &path, const nlohmann::ordered_json &j) {
    std::ofstream out(path);
    out << j.dump(2) << "\n";
    if (!out) throw HarnessError("cannot write " + path);
}

// "N records not written: a because ..., b because ..." (the true causes, each counted).
std::string unwritten_line(const MonitorCore &m) {
    return std::to_string(m.incomplete()) + " records not written: " + m.unwritten_causes();
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// CPU time of this process, s: what a run costs one core, however loaded the machine.
double cpu_seconds() {
    timespec ts{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// One case of `run`. Returns false if the run failed (RunFigures::failed, or
// an error during a summary batch).
bool run_case(const Scenario &s, const CaseSpec &c, const Design &d, const Args &a, const fs::path &out) {
    const auto wall0 = std::chrono::steady_clock::now();
    const double cpu0 = cpu_seconds();
    const RunInfo info = make_info(s, c, d, a, "deterministic");
    const std::string &mode = c.record.mode;
    const Coverage cov = coverage(d, c);
    RunFigures figures(info);
    if (mode == "summary") {
        // The same plant, network, firmware and monitor, called directly: no
        // encoding, no files; the figures as one JSON line.
        nlohmann::ordered_json j;
        bool failed = true;
        try {
            ObserverCore obs(d, info.t0_tick, a.get("--drain", "arrival") == "arrival");
            obs.recover_on_divergence(c.recover_on_divergence);
            MonitorCore mon(d, {&figures});
            DirectLink link(obs, mon);
            PlantRole plant(d, c, info, link);
            plant.run();
            mon.finish();
            j = figures.json(c, plant.counts(), mon, 0, cov);
            failed = figures.failed(mon);
        } catch (const HarnessError &e) {
            // A batch goes on: the case's line says what went wrong.
            j["scenario"] = s.name;
            j["case"] = c.slug;
            j["seed"] = c.seed;
            j["build"] = info.build;
            j["status"] = std::string("error: ") + e.what();
        }
        j["wall_s"] = seconds_since(wall0);
        j["cpu_s"] = cpu_seconds() - cpu0;
        std::printf("%s\n", j.dump().c_str());
        return !failed;
    }
    StagedDir dir(out / c.slug);
    RunCounts counts;
    int64_t unpaired = 0;
    std::optional<MonitorCore> mon_holder;
    std::string extra;
    if (mode == "full") {
        Bus bus("memq://");
        bus.open_log(dir.file("run.lcmlog"), true);
        ObserverRole observer(d, bus, false, a.get("--drain", "arrival") == "arrival", info.t0_tick);
        observer.recover_on_divergence(c.recover_on_divergence);
        TraceWriter trace(d, dir.file("trace.csv"));
        ErrorPublisher errors(bus);
        MonitorCore &mon = mon_holder.emplace(d, std::vector<RecordSink *>{&trace, &errors, &figures});
        MonitorRole monitor(d, bus, mon, false);
        BusPlantLink link(bus, true);
        PlantRole plant(d, c, info, link);
        plant.run();
        bus.drain();
        mon.finish();
        bus.close_log();
        counts = plant.counts();
        unpaired = monitor.unpaired();
    } else {
        ObserverCore obs(d, info.t0_tick, a.get("--drain", "arrival") == "arrival");
        obs.recover_on_divergence(c.recover_on_divergence);
        WindowWriter windows(d, info, c.record.window_s, dir.file("windows.csv"));
        MonitorCore &mon = mon_holder.emplace(d, std::vector<RecordSink *>{&windows, &figures});
        DirectLink link(obs, mon);
        PlantRole plant(d, c, info, link);
        plant.run();
        mon.finish();
        counts = plant.counts();
        extra = ", " + std::to_string(windows.windows()) + " windows";
    }
    const MonitorCore &mon = *mon_holder;
    const nlohmann::ordered_json fig = figures.json(c, counts, mon, unpaired, cov);
    const double wall = seconds_since(wall0);
    write_json(dir.file("run.json"), run_json(s, c, info, counts, mon, unpaired, wall, fig));
    dir.commit();
    std::printf("%s/%s: %.1f s simulated in %.2f s wall, sent slow %lld fast %lld input %lld%s -> %s\n", s.name.c_str(),
                c.slug.c_str(), us_to_s(info.duration_us), wall, static_cast<long long>(counts.sent[0]),
                static_cast<long long>(counts.sent[1]), static_cast<long long>(counts.sent[2]), extra.c_str(),
                dir.dest().string().c_str());
    if (mon.incomplete() > 0) std::printf("%s/%s: %s\n", s.name.c_str(), c.slug.c_str(), unwritten_line(mon).c_str());
    const std::string status = fig["status"];
    const bool failed = figures.failed(mon);
    if (failed) std::printf("%s/%s: run failed: %s\n", s.name.c_str(), c.slug.c_str(), status.c_str());
    return !failed;
}

int cmd_run(const Args &a) {
    const Design d = load_checked_design(a);
    const Scenario s = load_scenario(a.get("--scenario"));
    if (s.design != d.name) {
        throw HarnessError("scenario " + s.name + " is written for design '" + s.design + "', this binary runs '" + d.name + "'");
    }
    std::vector<const CaseSpec *> selected;
    if (a.has("--case")) {
        for (const auto &slug : a.opts.at("--case")) selected.push_back(&find_case(s, slug));
    } else {
        for (const auto &c : s.cases) selected.push_back(&c);
    }
    // Results stay under the output folder: scenario names and slugs are slugs.
    const fs::path out = a.get("--out", "build/runs/" + s.name);
    if (out.empty()) throw HarnessError("--out must name a folder");
    const std::vector<CaseSpec> cases = validate_cases(s, selected, d, a, "deterministic");
    bool ok = true;
    for (const CaseSpec &c : cases) ok = run_case(s, c, d, a, out) && ok;
    std::fflush(stdout);
    return ok ? 0 : 1;
}

int cmd_live(const Args &a) {
    const std::string role = a.get("--role");
    const Design d = load_checked_design(a);
    const Scenario s = load_scenario(a.get("--scenario"));
    const CaseSpec &c0 = find_case(s, a.get("--case"));
    if (s.design != d.name) {
        throw HarnessError("scenario " + s.name + " is written for design '" + s.design + "', this binary runs '" + d.name + "'");
    }
    const CaseSpec c = validate_cases(s, {&c0}, d, a, "live").front();
    const RunInfo info = make_info(s, c, d, a, "live");
    const std::string url = a.get("--url", "udpm://239.255.76.67:7667?ttl=0");
    if (url.rfind("udpm://", 0) == 0 && !ttl_is_zero(url)) {
        throw HarnessError("live URL " + url + " must carry ?ttl=0, so that no datagram leaves this machine");
    }
    const double speed = a.has("--speed") ? a.num("--speed") : 1.0;
    // Silence of a peer that makes this role give up: by default 2 s, or
    // ten recording periods of wall time when that is longer.
    const double peer_timeout = a.has("--peer-timeout") ? a.num("--peer-timeout") : std::max(2.0, 10.0 * us_to_s(info.record_us) / speed);
    Bus bus(url);
    if (role == "plant") {
        LivePlantLink link(bus, speed, peer_timeout);
        PlantRole plant(d, c, info, link);
        link.set_plant(&plant);
        plant.run();
        const RunCounts &k = plant.counts();
        std::printf("plant: done, sent slow %lld fast %lld input %lld\n", static_cast<long long>(k.sent[0]),
                    static_cast<long long>(k.sent[1]), static_cast<long long>(k.sent[2]));
        return 0;
    }
    // Observer and monitor stop at the end-of-run header, when a peer falls
    // silent (PeerWatch), or at the latest after the run length in wall time
    // plus a grace period.
    const double limit_s = us_to_s(info.duration_us) / speed + 10.0;
    const auto t0 = std::chrono::steady_clock::now();
    auto expired = [&] { return seconds_since(t0) > limit_s; };
    const PeerWatch watch(bus, peer_timeout);
    const std::vector<std::string> from_plant = {kChPacket, kChTruth, kChRun};
    const char *kAborted = "the plant aborted the run (SPO_RUN phase 2: it lost a peer)";
    char late[96];
    std::snprintf(late, sizeof late, "no end of the run (SPO_RUN phase 1) within %.1f s of wall time", limit_s);
    if (role == "observer") {
        ObserverRole observer(d, bus, true, true, info.t0_tick);
        observer.recover_on_divergence(c.recover_on_divergence);
        while (!observer.done() && !expired()) {
            bus.handle_timeout(100);
            if (!observer.done()) watch.check(from_plant, "plant");
        }
        if (observer.aborted()) throw PeerLost(kAborted);
        if (!observer.done()) throw PeerLost(late);
        std::printf("observer: done, rejected %d messages\n", observer.rejected_messages());
        return 0;
    }
    const fs::path dest = a.get("--out", "build/live/" + s.name + "/" + c.slug);
    StagedDir dir(dest);
    bus.open_log(dir.file("run.lcmlog"), false);
    TraceWriter trace(d, dir.file("trace.csv"));
    ErrorPublisher errors(bus);
    MonitorCore core(d, {&trace, &errors});
    MonitorRole monitor(d, bus, core, true);
    // What was written is kept, also when a peer is lost.
    auto report = [&] {
        core.finish();
        bus.close_log();
        nlohmann::ordered_json j;
        j["records"] = core.rows();
        j["incomplete_records"] = core.incomplete();
        nlohmann::ordered_json un = nlohmann::ordered_json::object();
        for (int i = 0; i < static_cast<int>(Unwritten::kCount); ++i) un[unwritten_key(static_cast<Unwritten>(i))] = core.unwritten()[i];
        j["unwritten_records"] = un;
        j["unpaired_records"] = monitor.unpaired();
        j["completed"] = monitor.done() && !monitor.aborted();
        write_json(dir.file("monitor.json"), j);
        dir.commit();
        std::printf("monitor: %lld records, %lld not written, %lld unpaired -> %s\n", static_cast<long long>(core.rows()),
                    static_cast<long long>(core.incomplete()), static_cast<long long>(monitor.unpaired()), dest.string().c_str());
        if (core.incomplete() > 0) std::printf("monitor: %s\n", unwritten_line(core).c_str());
    };
    try {
        while (!monitor.done() && !expired()) {
            bus.handle_timeout(100);
            if (monitor.done()) break;
            watch.check(from_plant, "plant");
            watch.check({kChEstimate}, "observer");
        }
    } catch (const PeerLost &) {
        report();
        throw;
    }
    // Let the last estimates arrive.
    for (int i = 0; i < 5; ++i) bus.handle_timeout(50);
    report();
    if (monitor.aborted()) throw PeerLost(kAborted);
    if (!monitor.done()) throw PeerLost(late);
    return 0;
}

int cmd_check_log(const Args &a) {
    const std::string path = a.positional[0];
    LogReader log(path);
    std::map<std::string, long> counts;
    long n = 0;
    LogReader::Event ev;
    while (log.next(ev)) {
        const std::string &ch = ev.channel;
        const void *data = ev.data.data();
        const size_t len = ev.data.size();
        try {
            if (ch == kChPacket) decode<spo_lcm::spo_packet_t>(data, len, ch);
            else if (ch == kChTruth) decode<spo_lcm::spo_truth_t>(data, len, ch);
            else if (ch == kChEstimate) decode<spo_lcm::spo_estimate_t>(data, len, ch);
            else if (ch == kChError) decode<spo_lcm::spo_error_t>(data, len, ch);
            else if (ch == kChRun) decode<spo_lcm::spo_run_header_t>(data, len, ch);
            else throw HarnessError("unknown channel " + ch);
        } catch (const HarnessError &e) {
            throw HarnessError(path + ": event " + std::to_string(n) + ": " + e.what());
        }
        counts[ch]++;
        ++n;
    }
    if (n == 0) throw HarnessError(path + " holds no LCM event");
    for (const auto &kv : counts) std::printf("%s %ld\n", kv.first.c_str(), kv.second);
    return 0;
}

// Feed the packets and recording instants of a log to a fresh firmware
// observer, exactly as the observer role does, and compare its estimates with
// the logged ones: a log recorded with one firmware (or build) replayed
// against another. The log's run header names its design (checked) and the
// firmware's start tick; a log without one is refused unless
// --allow-headerless says to replay it unchecked. --log-out FILE writes the
// replay as a log of its own: the input's run header, packets and truths and
// the replayed SPO_ESTIMATE messages (what the firmware did with them).
int cmd_replay(const Args &a) {
    const std::string path = a.positional[0];
    const double tol = a.has("--tolerance") ? a.num("--tolerance") : 0.0;
    const Design d = load_checked_design(a);
    LogReader log(path);
    Bus bus("memq://");
    std::optional<StagedFile> out;
    if (a.has("--log-out")) {
        out.emplace(a.get("--log-out", ""));
        bus.open_log(out->path(), true);
    }
    std::optional<ObserverRole> observer;
    std::map<int64_t, spo_lcm::spo_estimate_t> replayed, logged;
    bus.subscribe(kChEstimate, [&replayed](const std::string &ch, const void *data, size_t len, int64_t) {
        auto e = decode<spo_lcm::spo_estimate_t>(data, len, ch);
        replayed[e.utime] = e;
    });
    LogReader::Event ev;
    while (log.next(ev)) {
        const std::string &ch = ev.channel;
        const size_t len = ev.data.size();
        try {
            if (ch == kChRun) {
                const auto h = decode<spo_lcm::spo_run_header_t>(ev.data.data(), len, ch);
                if (h.phase == 0 && h.design_sha256 != d.sha256) {
                    throw HarnessError("the log was recorded with design " + h.design_sha256.substr(0, 12) + "..., this binary runs " + d.sha256.substr(0, 12) + "...");
                }
                if (h.phase == 0 && !observer) {
                    if (h.t0_us < 0 || h.t0_us > 4294967295LL) throw HarnessError("run header t0_us " + std::to_string(h.t0_us) + " is not a 32-bit tick");
                    const uint32_t t0 = a.has("--t0-us") ? static_cast<uint32_t>(a.num("--t0-us")) : static_cast<uint32_t>(h.t0_us);
                    observer.emplace(d, bus, false, true, t0);
                }
            } else if (ch == kChEstimate) {
                auto e = decode<spo_lcm::spo_estimate_t>(ev.data.data(), len, ch);
                logged[e.utime] = e;
                continue;
            } else if (ch != kChPacket && ch != kChTruth) {
                continue;
            } else if (!observer) {
                if (!a.has("--allow-headerless")) {
                    throw HarnessError(ch + " before the log's run header (SPO_RUN phase 0): without it the log's design cannot be "
                                            "checked (--allow-headerless replays it anyway)");
                }
                observer.emplace(d, bus, false, true, a.has("--t0-us") ? static_cast<uint32_t>(a.num("--t0-us")) : 0u);
            }
        } catch (const HarnessError &e) {
            throw HarnessError(path + ": event " + std::to_string(log.count() - 1) + ": " + e.what());
        }
        // Packets and truths go to the observer as they are: it refuses and
        // counts corrupt ones exactly as it did live.
        bus.publish_raw(ch, ev.timestamp, ev.data);
        bus.drain();
    }
    if (log.count() == 0) throw HarnessError(path + " holds no LCM event");
    if (logged.empty()) throw HarnessError(path + " holds no SPO_ESTIMATE to compare with");
    double worst = 0;
    long compared = 0;
    for (const auto &kv : logged) {
        auto it = replayed.find(kv.first);
        if (it == replayed.end()) throw HarnessError(path + ": no replayed estimate at utime " + std::to_string(kv.first));
        const auto &x = kv.second;
        const auto &y = it->second;
        if (x.x_o.size() != y.x_o.size() || x.z_o.size() != y.z_o.size()) throw HarnessError(path + ": logged estimates have other dimensions");
        for (size_t i = 0; i < x.x_o.size(); ++i) worst = std::max(worst, std::fabs(x.x_o[i] - y.x_o[i]));
        for (size_t i = 0; i < x.z_o.size(); ++i) worst = std::max(worst, std::fabs(x.z_o[i] - y.z_o[i]));
        ++compared;
    }
    if (out) {
        bus.close_log();
        out->commit();
    }
    std::printf("replay: %ld estimates compared, max |estimate - logged| = %.3e (%s build), rejected %d\n", compared, worst,
                firmware_info().build.c_str(), observer ? observer->rejected_messages() : 0);
    return worst <= tol ? 0 : 1;
}

int cmd_info() {
    const FwInfo f = firmware_info();
    nlohmann::ordered_json j;
    j["design"] = f.design_name;
    j["design_sha256"] = f.design_sha256;
    j["build"] = f.build;
    j["design_json"] = default_design_json();
    j["n_x"] = f.n_x;
    j["n_z"] = f.n_z;
    j["n_ys"] = f.n_ys;
    j["n_yf"] = f.n_yf;
    j["n_u"] = f.n_u;
    j["n_nodes"] = f.nodes.size();
    j["max_step_us"] = f.max_step_us;
    j["q_sig"] = f.q_sig;
    j["q_coef"] = f.q_coef;
    j["flow"] = f.flow;
    j["mati_us"] = {f.mati_us[0], f.mati_us[1], f.mati_us[2]};
    // packets beyond these are refused, estimates beyond them flagged (plant units)
    j["ranges"] = {{"x", f.range_x}, {"z", f.range_z}, {"y_s", f.range_ys}, {"y_f", f.range_yf}, {"u", f.range_u}};
    std::printf("%s\n", j.dump(2).c_str());
    return 0;
}

}  // namespace

int main(int argc, char **argv) {
    try {
        const Args a = parse_args(argc, argv);
        if (a.cmd == "run") return cmd_run(a);
        if (a.cmd == "live") return cmd_live(a);
        if (a.cmd == "check-log") return cmd_check_log(a);
        if (a.cmd == "replay") return cmd_replay(a);
        if (a.cmd == "info") return cmd_info();
        std::fputs(usage().c_str(), stdout);  // -h, --help
        return 0;
    } catch (const PeerLost &e) {
        std::fprintf(stderr, "spo-harness: error: %s\n", e.what());
        return 3;
    } catch (const HarnessError &e) {
        std::string msg = e.what();
        const auto nl = msg.find('\n');
        std::fprintf(stderr, "spo-harness: error: %s\n", msg.substr(0, nl).c_str());
        return 2;
    } catch (const std::exception &e) {
        std::fprintf(stderr, "spo-harness: internal error: %s\n", e.what());
        return 1;
    }
}
