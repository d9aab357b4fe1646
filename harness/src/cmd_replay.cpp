// `check-log` and `replay`: an LCM log decoded and checked, or its packets
// replayed through a fresh firmware observer.
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <optional>

#include "commands.hpp"
#include "fw_binding.hpp"
#include "lcm_io.hpp"
#include "outdir.hpp"

namespace spoh {

int cmd_check_log(const Options &o) {
    const std::string &path = o.file;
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
int cmd_replay(const Options &o) {
    const std::string &path = o.file;
    const double tol = o.tolerance;
    const Design d = load_checked_design(o);
    LogReader log(path);
    Bus bus("memq://");
    std::optional<StagedFile> out;
    if (o.log_out) {
        // Committing the replay renames it over --log-out: were that the log
        // being read, the recording would be lost for its replay.
        std::error_code ec;
        if (std::filesystem::equivalent(path, *o.log_out, ec)) {
            throw HarnessError("--log-out " + *o.log_out + " is the log being replayed; name another file");
        }
        out.emplace(*o.log_out);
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
                    if (h.t0_us < 0 || h.t0_us > std::numeric_limits<uint32_t>::max()) {
                        throw HarnessError("run header t0_us " + std::to_string(h.t0_us) + " is not a 32-bit tick");
                    }
                    const uint32_t t0 = o.t0_us.value_or(static_cast<uint32_t>(h.t0_us));
                    observer.emplace(d, bus, false, true, t0);
                }
            } else if (ch == kChEstimate) {
                auto e = decode<spo_lcm::spo_estimate_t>(ev.data.data(), len, ch);
                logged[e.utime] = e;
                continue;
            } else if (ch != kChPacket && ch != kChTruth) {
                continue;
            } else if (!observer) {
                if (!o.allow_headerless) {
                    throw HarnessError(ch + " before the log's run header (SPO_RUN phase 0): without it the log's design cannot be "
                                            "checked (--allow-headerless replays it anyway)");
                }
                observer.emplace(d, bus, false, true, o.t0_us.value_or(0u));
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

}  // namespace spoh
