// spo-harness: runs the firmware observer against the simulated plant and
// network. Built once per (design, firmware build); see docs/harness.md.
//
//   run       deterministic run(s) of a scenario, one folder per case
//   live      one role of a live run over UDP multicast
//   check-log decode and check every message of an LCM log
//   info      the compiled design and build, as JSON
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "design.hpp"
#include "fw_binding.hpp"
#include "lcm_io.hpp"
#include "roles.hpp"
#include "scenario.hpp"

#ifndef SPO_HARNESS_DESIGN_JSON
#define SPO_HARNESS_DESIGN_JSON "design.json"
#endif

namespace fs = std::filesystem;
using namespace spoh;

namespace {

const char *kUsage =
    "usage: spo-harness run --scenario FILE [--case SLUG]... [--out DIR] [--design FILE] [--seed N] [--duration S] [--drain arrival|record]\n"
    "       spo-harness live --role plant|observer|monitor --scenario FILE --case SLUG [--url URL] [--speed X] [--out DIR] [--design FILE] [--duration S] [--seed N] [--peer-timeout S]\n"
    "       spo-harness check-log FILE\n"
    "       spo-harness replay FILE [--tolerance X] [--design FILE]\n"
    "       spo-harness info\n";

struct Args {
    std::string cmd;
    std::map<std::string, std::vector<std::string>> opts;
    std::vector<std::string> positional;

    std::string get(const std::string &k, const std::string &dflt = "") const {
        auto it = opts.find(k);
        return it == opts.end() ? dflt : it->second.back();
    }
    bool has(const std::string &k) const { return opts.count(k) != 0; }
};

Args parse_args(int argc, char **argv) {
    if (argc < 2) throw HarnessError(std::string("missing command\n") + kUsage);
    Args a;
    a.cmd = argv[1];
    static const std::vector<std::string> known = {"--scenario", "--case", "--out", "--design", "--seed",
                                                   "--duration", "--role", "--url", "--speed", "--tolerance", "--drain", "--peer-timeout"};
    for (int i = 2; i < argc; ++i) {
        const std::string k = argv[i];
        if (k.rfind("--", 0) == 0) {
            if (std::find(known.begin(), known.end(), k) == known.end()) throw HarnessError("unknown option " + k);
            if (i + 1 >= argc) throw HarnessError("option " + k + " needs a value");
            a.opts[k].push_back(argv[++i]);
        } else {
            a.positional.push_back(k);
        }
    }
    return a;
}

double parse_double(const std::string &s, const std::string &what) {
    char *end = nullptr;
    const double v = std::strtod(s.c_str(), &end);
    if (s.empty() || *end != '\0' || !std::isfinite(v)) throw HarnessError(what + " must be a number, got '" + s + "'");
    return v;
}

Design load_checked_design(const Args &a) {
    const std::string path = a.get("--design", SPO_HARNESS_DESIGN_JSON);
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

RunInfo make_info(const Scenario &s, const CaseSpec &c, const Design &d, const Args &a, const std::string &mode) {
    RunInfo info;
    info.scenario = s.name;
    info.case_name = c.name;
    info.scenario_file = s.path;
    info.design_name = d.name;
    info.design_sha256 = d.sha256;
    info.build = firmware_info().build;
    info.mode = mode;
    info.seed = s.seed;
    if (a.has("--seed")) {
        const double v = parse_double(a.get("--seed"), "--seed");
        if (!(v >= 0 && v <= 9007199254740992.0) || v != std::floor(v)) throw HarnessError("--seed must be an integer in [0, 2^53]");
        info.seed = static_cast<uint64_t>(v);
    }
    double dur = c.duration_s.value_or(s.duration_s);
    if (a.has("--duration")) dur = parse_double(a.get("--duration"), "--duration");
    if (!(dur > 0) || dur > 4000) throw HarnessError("the run length must be in (0, 4000] s");
    info.duration_us = s_to_us(dur);
    info.record_us = s_to_us(s.record_dt_s);
    return info;
}

void write_run_json(const fs::path &dir, const Scenario &s, const CaseSpec &c, const RunInfo &info,
                    const RunCounts &k, const MonitorRole &m, double wall_s) {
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
    j["seed"] = info.seed;
    j["duration_s"] = us_to_s(info.duration_us);
    j["record_dt_s"] = us_to_s(info.record_us);
    j["sent"] = {{"slow", k.sent[0]}, {"fast", k.sent[1]}, {"input", k.sent[2]}};
    j["delivered"] = {{"slow", k.delivered[0]}, {"fast", k.delivered[1]}, {"input", k.delivered[2]}};
    j["lost"] = k.lost;
    j["duplicated"] = k.duplicated;
    j["rows"] = m.rows();
    j["incomplete_records"] = m.incomplete();
    j["unpaired_records"] = m.unpaired();
    j["wall_s"] = wall_s;
    std::ofstream out(dir / "run.json");
    out << j.dump(2) << "\n";
    if (!out) throw HarnessError("cannot write " + (dir / "run.json").string());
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

// Every case is checked (run length, signals against the design, timing,
// protocols, initial state: what building its plant role checks) before the
// first one runs, so a bad case cannot leave half a scenario's folders behind.
void validate_cases(const Scenario &s, const std::vector<const CaseSpec *> &cases, const Design &d, const Args &a,
                    const std::string &mode) {
    for (const CaseSpec *c : cases) {
        try {
            const RunInfo info = make_info(s, *c, d, a, mode);
            Bus probe("memq://");
            PlantRole plant(d, s, *c, info, probe, false, 0.0);
        } catch (const HarnessError &e) {
            throw HarnessError("scenario " + s.path + ": case '" + c->slug + "': " + e.what());
        }
    }
}

fs::path make_dir(const fs::path &p) {
    std::error_code ec;
    fs::create_directories(p, ec);
    if (ec) throw HarnessError("cannot create " + p.string() + ": " + ec.message());
    return p;
}

int cmd_run(const Args &a) {
    if (!a.has("--scenario")) throw HarnessError("run needs --scenario FILE");
    const Design d = load_checked_design(a);
    const Scenario s = load_scenario(a.get("--scenario"));
    if (s.design != d.name) {
        throw HarnessError("scenario " + s.name + " is written for design '" + s.design + "', this binary runs '" + d.name + "'");
    }
    std::vector<const CaseSpec *> cases;
    if (a.has("--case")) {
        for (const auto &slug : a.opts.at("--case")) cases.push_back(&find_case(s, slug));
    } else {
        for (const auto &c : s.cases) cases.push_back(&c);
    }
    const fs::path out = a.get("--out", "build/runs/" + s.name);
    const std::string drain = a.get("--drain", "arrival");
    if (drain != "arrival" && drain != "record") throw HarnessError("--drain must be arrival or record");
    validate_cases(s, cases, d, a, "deterministic");
    for (const CaseSpec *c : cases) {
        const auto wall0 = std::chrono::steady_clock::now();
        const RunInfo info = make_info(s, *c, d, a, "deterministic");
        const fs::path dir = make_dir(out / c->slug);
        Bus bus("memq://");
        bus.open_log((dir / "run.lcmlog").string(), true);
        ObserverRole observer(d, bus, false, drain == "arrival");
        MonitorRole monitor(d, bus, (dir / "trace.csv").string(), false);
        PlantRole plant(d, s, *c, info, bus, true, 0.0);
        plant.run();
        bus.drain();
        bus.close_log();
        if (observer.rejected_messages() != 0) throw HarnessError("observer rejected messages in a deterministic run");
        const RunCounts &counts = plant.counts();
        const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
        write_run_json(dir, s, *c, info, counts, monitor, wall);
        std::printf("%s/%s: %.1f s simulated in %.2f s wall, sent slow %d fast %d input %d -> %s\n", s.name.c_str(),
                    c->slug.c_str(), us_to_s(info.duration_us), wall, counts.sent[0], counts.sent[1], counts.sent[2],
                    dir.string().c_str());
        if (monitor.incomplete() > 0) {
            std::printf("%s/%s: %lld records not written: the firmware had not applied every published packet (queue overflows)\n",
                        s.name.c_str(), c->slug.c_str(), static_cast<long long>(monitor.incomplete()));
        }
    }
    return 0;
}

int cmd_live(const Args &a) {
    const std::string role = a.get("--role");
    if (role != "plant" && role != "observer" && role != "monitor") throw HarnessError("live needs --role plant, observer or monitor");
    if (!a.has("--scenario") || !a.has("--case")) throw HarnessError("live needs --scenario FILE and --case SLUG");
    const Design d = load_checked_design(a);
    const Scenario s = load_scenario(a.get("--scenario"));
    const CaseSpec &c = find_case(s, a.get("--case"));
    if (s.design != d.name) {
        throw HarnessError("scenario " + s.name + " is written for design '" + s.design + "', this binary runs '" + d.name + "'");
    }
    validate_cases(s, {&c}, d, a, "live");
    const RunInfo info = make_info(s, c, d, a, "live");
    const std::string url = a.get("--url", "udpm://239.255.76.67:7667?ttl=0");
    if (url.rfind("udpm://", 0) == 0 && !ttl_is_zero(url)) {
        throw HarnessError("live URL " + url + " must carry ?ttl=0, so that no datagram leaves this machine");
    }
    const double speed = a.has("--speed") ? parse_double(a.get("--speed"), "--speed") : 1.0;
    if (!(speed > 0)) throw HarnessError("--speed must be > 0");
    // Silence of a peer that makes this role give up: by default 2 s, or
    // ten recording periods of wall time when that is longer.
    const double peer_timeout = a.has("--peer-timeout") ? parse_double(a.get("--peer-timeout"), "--peer-timeout")
                                                        : std::max(2.0, 10.0 * us_to_s(info.record_us) / speed);
    if (peer_timeout < 0) throw HarnessError("--peer-timeout must be >= 0 (0: never give up)");
    Bus bus(url);
    if (role == "plant") {
        PlantRole plant(d, s, c, info, bus, false, speed, peer_timeout);
        plant.run();
        const RunCounts &k = plant.counts();
        std::printf("plant: done, sent slow %d fast %d input %d\n", k.sent[0], k.sent[1], k.sent[2]);
        return 0;
    }
    // Observer and monitor stop at the end-of-run header, when a peer falls
    // silent (PeerWatch), or at the latest after the run length in wall time
    // plus a grace period.
    const double limit_s = us_to_s(info.duration_us) / speed + 10.0;
    const auto t0 = std::chrono::steady_clock::now();
    auto expired = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > limit_s; };
    const PeerWatch watch(bus, peer_timeout);
    const std::vector<std::string> from_plant = {kChPacket, kChTruth, kChRun};
    const char *kAborted = "the plant aborted the run (SPO_RUN phase 2: it lost a peer)";
    char late[96];
    std::snprintf(late, sizeof late, "no end of the run (SPO_RUN phase 1) within %.1f s of wall time", limit_s);
    if (role == "observer") {
        ObserverRole observer(d, bus, true);
        while (!observer.done() && !expired()) {
            bus.handle_timeout(100);
            if (!observer.done()) watch.check(from_plant, "plant");
        }
        if (observer.aborted()) throw PeerLost(kAborted);
        if (!observer.done()) throw PeerLost(late);
        std::printf("observer: done, rejected %d messages\n", observer.rejected_messages());
        return 0;
    }
    const fs::path dir = make_dir(a.get("--out", "build/live/" + s.name + "/" + c.slug));
    bus.open_log((dir / "run.lcmlog").string(), false);
    MonitorRole monitor(d, bus, (dir / "trace.csv").string(), true);
    auto report = [&] {
        nlohmann::ordered_json j;
        j["records"] = monitor.rows();
        j["incomplete_records"] = monitor.incomplete();
        j["unpaired_records"] = monitor.unpaired();
        j["completed"] = monitor.done() && !monitor.aborted();
        std::ofstream((dir / "monitor.json").string()) << j.dump(2) << "\n";
        std::printf("monitor: %lld records, %lld not written (a published packet did not reach the observer), %lld unpaired -> %s\n",
                    static_cast<long long>(monitor.rows()), static_cast<long long>(monitor.incomplete()),
                    static_cast<long long>(monitor.unpaired()), dir.string().c_str());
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
    if (a.positional.size() != 1) throw HarnessError("check-log needs one FILE");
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
// against another.
int cmd_replay(const Args &a) {
    if (a.positional.size() != 1) throw HarnessError("replay needs one FILE");
    const std::string path = a.positional[0];
    const double tol = a.has("--tolerance") ? parse_double(a.get("--tolerance"), "--tolerance") : 0.0;
    if (!(tol >= 0)) throw HarnessError("--tolerance must be >= 0");
    const Design d = load_checked_design(a);
    LogReader log(path);
    Bus bus("memq://");
    ObserverRole observer(d, bus, false);
    std::map<int64_t, spo_lcm::spo_estimate_t> replayed, logged;
    bus.subscribe(kChEstimate, [&replayed](const std::string &ch, const void *data, size_t len, int64_t) {
        auto e = decode<spo_lcm::spo_estimate_t>(data, len, ch);
        replayed[e.utime] = e;
    });
    long n = 0;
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
            } else if (ch == kChEstimate) {
                auto e = decode<spo_lcm::spo_estimate_t>(ev.data.data(), len, ch);
                logged[e.utime] = e;
                continue;
            } else if (ch != kChPacket && ch != kChTruth) {
                continue;
            }
        } catch (const HarnessError &e) {
            throw HarnessError(path + ": event " + std::to_string(log.count() - 1) + ": " + e.what());
        }
        // Packets and truths go to the observer as they are: it refuses and
        // counts corrupt ones exactly as it did live.
        bus.publish_raw(ch, ev.timestamp, ev.data);
        bus.drain();
        ++n;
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
    std::printf("replay: %ld estimates compared, max |estimate - logged| = %.3e (%s build), rejected %d\n", compared, worst,
                firmware_info().build.c_str(), observer.rejected_messages());
    return worst <= tol ? 0 : 1;
}

int cmd_info() {
    const FwInfo f = firmware_info();
    nlohmann::ordered_json j;
    j["design"] = f.design_name;
    j["design_sha256"] = f.design_sha256;
    j["build"] = f.build;
    j["design_json"] = SPO_HARNESS_DESIGN_JSON;
    j["n_x"] = f.n_x;
    j["n_z"] = f.n_z;
    j["n_ys"] = f.n_ys;
    j["n_yf"] = f.n_yf;
    j["n_u"] = f.n_u;
    j["n_nodes"] = f.nodes.size();
    j["max_step_us"] = f.max_step_us;
    j["q_sig"] = f.q_sig;
    j["q_coef"] = f.q_coef;
    std::printf("%s\n", j.dump(2).c_str());
    return 0;
}

}  // namespace

// Options and positional arguments each command takes; anything else is an
// error rather than silently ignored (a misplaced --tolerance, a stray file).
void check_usage(const Args &a) {
    static const std::map<std::string, std::pair<std::vector<std::string>, size_t>> usage = {
        {"run", {{"--scenario", "--case", "--out", "--design", "--seed", "--duration", "--drain"}, 0}},
        {"live", {{"--role", "--scenario", "--case", "--url", "--speed", "--out", "--design", "--duration", "--seed", "--peer-timeout"}, 0}},
        {"check-log", {{}, 1}},
        {"replay", {{"--tolerance", "--design"}, 1}},
        {"info", {{}, 0}},
    };
    auto it = usage.find(a.cmd);
    if (it == usage.end()) return;  // main() reports the unknown command
    const auto &[options, n_positional] = it->second;
    for (const auto &kv : a.opts) {
        if (std::find(options.begin(), options.end(), kv.first) == options.end()) {
            throw HarnessError(a.cmd + " takes no option " + kv.first);
        }
    }
    if (a.positional.size() > n_positional) throw HarnessError(a.cmd + ": unexpected argument '" + a.positional[n_positional] + "'");
}

int main(int argc, char **argv) {
    try {
        const Args a = parse_args(argc, argv);
        check_usage(a);
        if (a.cmd == "run") return cmd_run(a);
        if (a.cmd == "live") return cmd_live(a);
        if (a.cmd == "check-log") return cmd_check_log(a);
        if (a.cmd == "replay") return cmd_replay(a);
        if (a.cmd == "info") return cmd_info();
        if (a.cmd == "-h" || a.cmd == "--help") {
            std::fputs(kUsage, stdout);
            return 0;
        }
        throw HarnessError("unknown command '" + a.cmd + "'");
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
