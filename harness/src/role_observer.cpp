// The observer role: the firmware observer node and what it does with each
// datagram (the fuzz target's entry point, observe_datagram).
#include <algorithm>

#include "roles.hpp"

namespace spoh {

// ------------------------------------------------------------- observer core

ObserverCore::ObserverCore(const Design &d, uint32_t t0_tick, bool drain_on_arrival)
    : fw_(firmware_info()), t0_(t0_tick), obs_(t0_tick), drain_on_arrival_(drain_on_arrival) {
    applied_seq_.assign(d.nodes.size(), -1);
    received_seq_.assign(d.nodes.size(), -1);
    fate_.assign(d.nodes.size(), kFateNone);
    queued_.resize(d.nodes.size());
    applied_count_.assign(d.nodes.size(), 0);
    const FwDiag g = obs_.diag();
    fw_accepted_ = g.accepted;
    fw_stale_ = g.rejected_stale;
}

void ObserverCore::refuse(const std::string &why, int node, int32_t seq) {
    ++rejected_;
    if (node >= 0 && static_cast<size_t>(node) < fate_.size()) {
        received_seq_[static_cast<size_t>(node)] = seq;
        fate_[static_cast<size_t>(node)] = kFateRefused;
    }
    // One line per refused message, at most 20, so a flood cannot fill the terminal.
    if (reject_reports_ < kMaxRejectReports) {
        std::fprintf(stderr, "spo-harness observer: rejected: %s\n", why.c_str());
        ++reject_reports_;
    }
}

// The firmware's 32-bit clock tells instants apart only within 2^31 us of
// its own time (wrap-safe differences).
void ObserverCore::check_tick_span(int64_t t_us, const char *what) const {
    if (t_us < 0) throw HarnessError(std::string(what) + " " + std::to_string(t_us) + " is before the start of the run");
    if (t_us - fw_t_us_ > kMaxTickSpanUs || fw_t_us_ - t_us > kMaxTickSpanUs) {
        throw HarnessError(std::string(what) + " " + std::to_string(t_us) + " us is more than 2^31 - 1 us from the observer's time " +
                           std::to_string(fw_t_us_) + " us: the firmware's wrapping 32-bit clock cannot tell it apart");
    }
}

void ObserverCore::packet(const spo_lcm::spo_packet_t &p) {
    if (p.node < 0 || p.node > 255) throw HarnessError("SPO_PACKET node " + std::to_string(p.node) + " outside 0..255");
    if (p.num_values > 255) throw HarnessError("SPO_PACKET carries " + std::to_string(p.num_values) + " values (at most 255)");
    check_tick_span(p.arrival_utime, "SPO_PACKET arrival_utime");
    if (fw_.build == "q" && !all_finite(p.values)) throw HarnessError("SPO_PACKET carries a non-finite value (fixed-point build)");
    // Node index, block length, NaN (float build) and stale timestamps are
    // the firmware's to reject: its counters show them in SPO_ESTIMATE.
    const int st = obs_.receive(p.node, fw_tick(t0_, p.arrival_utime), p.values);
    const Fate fate = fate_of_receive(st);
    // Queued: whether it takes effect is the firmware's to say (settle()).
    if (fate == kFatePending) queued_.at(static_cast<size_t>(p.node)).push_back({p.arrival_utime, p.seq});
    if (static_cast<size_t>(p.node) < fate_.size()) {
        received_seq_[static_cast<size_t>(p.node)] = p.seq;
        fate_[static_cast<size_t>(p.node)] = fate;
    }
    // Packets are applied at their own stamps either way; draining at once
    // only keeps the firmware queue (SPO_QUEUE_LEN) from overflowing when
    // many packets arrive between two recording instants.
    if (drain_on_arrival_) advance_to(p.arrival_utime);
}

void ObserverCore::offer(const spo_lcm::spo_packet_t &p) {
    try {
        packet(p);
    } catch (const HarnessError &e) {
        refuse(e.what(), p.node, p.seq);
    }
}

void ObserverCore::advance_to(int64_t t_us) {
    obs_.advance(fw_tick(t0_, t_us));
    if (t_us < fw_t_us_) return;  // refused by the firmware (it cannot flow backwards): nothing changed
    fw_t_us_ = t_us;
    settle();
}

// What the advance did to the queued packets, from the firmware's own
// report: spo_advance consumes every queued packet stamped up to its
// instant; of a node's consumed packets, taken in stamp order (stable, as
// the firmware takes them), the last `count` increments of spo_node_applied
// took effect and the ones before were stale. The last applied one must
// carry the stamp spo_node_applied reports, and the totals must match the
// firmware's accepted and rejected_stale counters: otherwise the harness
// would record packets the firmware did not apply, and the run stops.
void ObserverCore::settle() {
    const std::vector<FwApplied> app = obs_.applied();
    const FwDiag g = obs_.diag();
    uint32_t applied_total = 0, stale_total = 0;
    for (size_t j = 0; j < queued_.size(); ++j) {
        std::vector<Queued> &q = queued_[j];
        const uint32_t n_applied = app[j].count - applied_count_[j];  // mod 2^32
        applied_count_[j] = app[j].count;
        auto done = std::stable_partition(q.begin(), q.end(), [this](const Queued &p) { return p.t_us <= fw_t_us_; });
        const size_t consumed = static_cast<size_t>(done - q.begin());
        if (n_applied > consumed) {
            throw HarnessError("internal error: the firmware applied " + std::to_string(n_applied) + " packets of node " +
                               std::to_string(j) + ", the harness handed it " + std::to_string(consumed) + " that were due");
        }
        std::stable_sort(q.begin(), done, [](const Queued &a, const Queued &b) { return a.t_us < b.t_us; });
        const size_t first_applied = consumed - n_applied;
        if (n_applied > 0) {
            const Queued &last = q[consumed - 1];
            if (fw_tick(t0_, last.t_us) != app[j].t_us) {
                throw HarnessError("internal error: the firmware's last applied packet of node " + std::to_string(j) +
                                   " is stamped " + std::to_string(app[j].t_us) + ", the harness expected " +
                                   std::to_string(fw_tick(t0_, last.t_us)));
            }
            applied_seq_[j] = last.seq;
        }
        // The last packet received from the node, if it was queued and is now
        // consumed (a duplicate shares its seq: the later stamp decides).
        if (fate_[j] == kFatePending) {
            for (size_t k = 0; k < consumed; ++k) {
                if (q[k].seq == received_seq_[j]) fate_[j] = k >= first_applied ? kFateApplied : kFateStale;
            }
        }
        applied_total += n_applied;
        stale_total += static_cast<uint32_t>(first_applied);
        q.erase(q.begin(), done);
    }
    // The firmware's counters saturate at 2^32 - 1 instead of wrapping: checked until then.
    const bool saturated = g.accepted == UINT32_MAX || g.rejected_stale == UINT32_MAX;
    if (!saturated && (g.accepted - fw_accepted_ != applied_total || g.rejected_stale - fw_stale_ != stale_total)) {
        throw HarnessError("internal error: the firmware applied " + std::to_string(g.accepted - fw_accepted_) + " and rejected " +
                           std::to_string(g.rejected_stale - fw_stale_) + " stale packets, the harness accounts for " +
                           std::to_string(applied_total) + " and " + std::to_string(stale_total));
    }
    fw_accepted_ = g.accepted;
    fw_stale_ = g.rejected_stale;
}

const spo_lcm::spo_estimate_t &ObserverCore::estimate(int64_t t_us) {
    check_tick_span(t_us, "SPO_TRUTH utime");
    // Only the recording instant is used: the observer never sees the plant state.
    advance_to(t_us);
    spo_lcm::spo_estimate_t &e = est_;
    e.utime = t_us;
    obs_.fill_estimate(e);
    // The firmware's flag (non-finite or beyond range) or the harness's own
    // check (not finite): the estimate restarts from the configuration's
    // initial one, and the record shows the recovered estimate.
    if (recover_ && (obs_.diag().diverged || !all_finite(e.x_o) || !all_finite(e.z_o))) {
        const int st = obs_.recover();
        if (st != 0) throw HarnessError("firmware: spo_recover failed (status " + std::to_string(st) + ")");
        obs_.fill_estimate(e);
    }
    e.rejected_messages = rejected_;
    e.n_nodes = static_cast<int16_t>(applied_seq_.size());
    e.applied_seq = applied_seq_;
    e.received_seq = received_seq_;
    e.fate = fate_;
    // A non-finite estimate stays meaningless until the observer is
    // re-initialised: the flag is sticky.
    diverged_ = diverged_ || !all_finite(e.x_o) || !all_finite(e.z_o);
    e.diverged = diverged_ ? 1 : 0;
    return e;
}

// ------------------------------------------------------------- observer role

ObserverRole::ObserverRole(const Design &d, Bus &bus, bool exit_on_end, bool drain_on_arrival, uint32_t t0_tick)
    : bus_(bus), fw_(firmware_info()), core_(std::make_unique<ObserverCore>(d, t0_tick, drain_on_arrival)) {
    auto datagram = [this](const std::string &ch, const void *data, size_t len, int64_t) {
        if (const spo_lcm::spo_estimate_t *e = observe_datagram(*core_, ch, data, len)) bus_.publish(kChEstimate, *e);
    };
    bus_.subscribe(kChPacket, datagram);
    bus_.subscribe(kChTruth, datagram);
    bus_.subscribe(kChRun, [this, exit_on_end](const std::string &ch, const void *data, size_t len, int64_t) {
        try {
            const auto h = decode<spo_lcm::spo_run_header_t>(data, len, ch);
            if (h.phase == 0 && h.design_sha256 != fw_.design_sha256) {
                core_->refuse("run header names design " + h.design_sha256.substr(0, 12) + ", this observer was built for " +
                                  fw_.design_sha256.substr(0, 12),
                              -1, 0);
            }
            if (h.phase == 1 && exit_on_end) done_ = true;
            if (h.phase == 2) done_ = aborted_ = true;
        } catch (const HarnessError &e) {
            core_->refuse(e.what(), -1, 0);
        }
    });
}

const spo_lcm::spo_estimate_t *observe_datagram(ObserverCore &core, const std::string &channel, const void *data, size_t len) {
    if (channel == kChPacket) {
        spo_lcm::spo_packet_t p;
        try {
            p = decode<spo_lcm::spo_packet_t>(data, len, kChPacket);
        } catch (const HarnessError &e) {
            core.refuse(e.what(), -1, 0);
            return nullptr;
        }
        core.offer(p);
        return nullptr;
    }
    try {
        const auto tr = decode<spo_lcm::spo_truth_t>(data, len, kChTruth);
        return &core.estimate(tr.utime);
    } catch (const HarnessError &e) {
        core.refuse(e.what(), -1, 0);
        return nullptr;
    }
}

}  // namespace spoh
