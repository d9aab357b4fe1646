// `run`: deterministic run(s) of a scenario, one folder per case (full or
// decimated records) or one JSON line per case (summary).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <optional>

#include "commands.hpp"
#include "fw_binding.hpp"
#include "lcm_io.hpp"
#include "outdir.hpp"
#include "records.hpp"

namespace fs = std::filesystem;

namespace spoh {

namespace {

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

// CPU time of this process, s: what a run costs one core, however loaded the machine.
double cpu_seconds() {
    timespec ts{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// One case of `run`. Returns false if the run failed (RunFigures::failed, or
// an error during a summary batch).
bool run_case(const Scenario &s, const CaseSpec &c, const Design &d, const Options &o, const fs::path &out) {
    const auto wall0 = std::chrono::steady_clock::now();
    const double cpu0 = cpu_seconds();
    const RunInfo info = make_info(s, c, d, o, "deterministic");
    const std::string &mode = c.record.mode;
    const Coverage cov = coverage(d, c);
    RunFigures figures(info);
    if (mode == "summary") {
        // The same plant, network, firmware and monitor, called directly: no
        // encoding, no files; the figures as one JSON line.
        nlohmann::ordered_json j;
        bool failed = true;
        try {
            ObserverCore obs(d, info.t0_tick, o.drain == "arrival");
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
        ObserverRole observer(d, bus, false, o.drain == "arrival", info.t0_tick);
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
        ObserverCore obs(d, info.t0_tick, o.drain == "arrival");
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

}  // namespace

int cmd_run(const Options &o) {
    const Design d = load_checked_design(o);
    const Scenario s = load_scenario(o.scenario);
    if (s.design != d.name) {
        throw HarnessError("scenario " + s.name + " is written for design '" + s.design + "', this binary runs '" + d.name + "'");
    }
    std::vector<const CaseSpec *> selected;
    if (!o.cases.empty()) {
        for (const auto &slug : o.cases) selected.push_back(&find_case(s, slug));
    } else {
        for (const auto &c : s.cases) selected.push_back(&c);
    }
    // Results stay under the output folder: scenario names and slugs are slugs.
    const fs::path out = o.out.value_or("build/runs/" + s.name);
    if (out.empty()) throw HarnessError("--out must name a folder");
    const std::vector<CaseSpec> cases = validate_cases(s, selected, d, o, "deterministic");
    bool ok = true;
    for (const CaseSpec &c : cases) ok = run_case(s, c, d, o, out) && ok;
    std::fflush(stdout);
    return ok ? 0 : 1;
}

}  // namespace spoh
