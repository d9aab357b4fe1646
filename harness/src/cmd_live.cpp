// `live`: one role of a live run over LCM (UDP multicast), paced to the
// wall clock.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>

#include "commands.hpp"
#include "lcm_io.hpp"
#include "outdir.hpp"
#include "records.hpp"

namespace fs = std::filesystem;

namespace spoh {

namespace {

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

}  // namespace

int cmd_live(const Options &o) {
    const std::string &role = o.role;
    const Design d = load_checked_design(o);
    const Scenario s = load_scenario(o.scenario);
    const CaseSpec &c0 = find_case(s, o.cases.front());
    if (s.design != d.name) {
        throw HarnessError("scenario " + s.name + " is written for design '" + s.design + "', this binary runs '" + d.name + "'");
    }
    const CaseSpec c = validate_cases(s, {&c0}, d, o, "live").front();
    const RunInfo info = make_info(s, c, d, o, "live");
    const std::string &url = o.url;
    if (url.rfind("udpm://", 0) == 0 && !ttl_is_zero(url)) {
        throw HarnessError("live URL " + url + " must carry ?ttl=0, so that no datagram leaves this machine");
    }
    const double speed = o.speed;
    // Silence of a peer that makes this role give up: by default 2 s, or
    // ten recording periods of wall time when that is longer.
    const double peer_timeout = o.peer_timeout.value_or(std::max(2.0, 10.0 * us_to_s(info.record_us) / speed));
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
    const fs::path dest = o.out.value_or("build/live/" + s.name + "/" + c.slug);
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

}  // namespace spoh
