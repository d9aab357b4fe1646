// The monitor role: truth and estimate paired, the error coordinates
// handed to the record sinks, SPO_ERROR published.
#include <cmath>
#include <iterator>
#include <limits>

#include "roles.hpp"

namespace spoh {
namespace {

void check_counts(const spo_lcm::spo_truth_t &t, const Design &d) {
    expect_count(t.n_x, d.n_x(), "SPO_TRUTH x_p");
    expect_count(t.n_z, d.n_z(), "SPO_TRUTH z_p");
    expect_count(t.n_u, d.n_u(), "SPO_TRUTH u_s");
    expect_count(t.n_ys, d.n_ys(), "SPO_TRUTH v1");
    expect_count(t.n_yf, d.n_yf(), "SPO_TRUTH v2");
    expect_count(t.n_nodes, static_cast<int>(d.nodes.size()), "SPO_TRUTH delivered_seq");
}

void check_counts(const spo_lcm::spo_estimate_t &e, const Design &d) {
    expect_count(e.n_x, d.n_x(), "SPO_ESTIMATE x_o");
    expect_count(e.n_z, d.n_z(), "SPO_ESTIMATE z_o");
    expect_count(e.n_u, d.n_u(), "SPO_ESTIMATE u_held");
    expect_count(e.n_ys, d.n_ys(), "SPO_ESTIMATE ys_held");
    expect_count(e.n_yf, d.n_yf(), "SPO_ESTIMATE yf_held");
    expect_count(e.n_nodes, static_cast<int>(d.nodes.size()), "SPO_ESTIMATE applied_seq");
}

}  // namespace

// -------------------------------------------------------------- monitor core

const char *unwritten_key(Unwritten u) {
    switch (u) {
        case Unwritten::kDivergence: return "divergence";
        case Unwritten::kLost: return "lost_datagram";
        case Unwritten::kRefused: return "refused_by_observer";
        case Unwritten::kNonFinite: return "nonfinite_rejection";
        case Unwritten::kRange: return "range_rejection";
        case Unwritten::kQueueOverflow: return "queue_overflow";
        case Unwritten::kStale: return "stale_rejection";
        case Unwritten::kMalformed: return "malformed_rejection";
        case Unwritten::kPending: return "not_yet_applied";
        case Unwritten::kCount: break;
    }
    return "?";
}

const char *unwritten_phrase(Unwritten u) {
    switch (u) {
        case Unwritten::kDivergence: return "the estimate was not finite (divergence)";
        case Unwritten::kLost: return "a published packet did not reach the observer";
        case Unwritten::kRefused: return "the observer node refused a packet";
        case Unwritten::kNonFinite: return "the firmware rejected a non-finite packet value";
        case Unwritten::kRange: return "the firmware rejected a packet outside its signal range";
        case Unwritten::kQueueOverflow: return "the firmware's reception queue overflowed";
        case Unwritten::kStale: return "the firmware rejected a stale packet";
        case Unwritten::kMalformed: return "the firmware rejected a malformed packet";
        case Unwritten::kPending: return "a packet was not yet applied";
        case Unwritten::kCount: break;
    }
    return "?";
}

MonitorCore::MonitorCore(const Design &d, std::vector<RecordSink *> sinks) : d_(d), model_(d), sinks_(std::move(sinks)) {}

int64_t MonitorCore::incomplete() const {
    int64_t n = 0;
    for (int64_t k : unwritten_) n += k;
    return n;
}

// v1_held / v2_held are the noise inside the packets the plant published;
// they are the observer's only if it applied the very packet of every output
// node. The input node does not matter: e_us uses the firmware's own u_held.
Unwritten MonitorCore::why_incomplete(const spo_lcm::spo_truth_t &tr, const spo_lcm::spo_estimate_t &es) const {
    // Only a non-finite estimate: one the firmware flags as beyond its range
    // (fw_diverged) is still what it holds, and its error is recorded.
    if (es.diverged || !all_finite(es.x_o) || !all_finite(es.z_o)) return Unwritten::kDivergence;
    for (size_t i = 0; i < d_.nodes.size(); ++i) {
        if (d_.nodes[i].channel == kInput || tr.delivered_seq[i] == es.applied_seq[i]) continue;
        if (es.received_seq[i] != tr.delivered_seq[i]) return Unwritten::kLost;
        switch (es.fate[i]) {
            case kFateRefused: return Unwritten::kRefused;
            case kFateNonFinite: return Unwritten::kNonFinite;
            case kFateRange: return Unwritten::kRange;
            case kFateQueueFull: return Unwritten::kQueueOverflow;
            case kFateStale: return Unwritten::kStale;
            case kFateMalformed: return Unwritten::kMalformed;
            default: return Unwritten::kPending;
        }
    }
    return Unwritten::kCount;  // complete
}

void MonitorCore::pair(const spo_lcm::spo_truth_t &tr, const spo_lcm::spo_estimate_t &es) {
    const Unwritten why = why_incomplete(tr, es);
    if (why != Unwritten::kCount) {
        ++unwritten_[static_cast<int>(why)];
        const Record r{tr.utime, tr, es, false, why, nullptr, std::numeric_limits<double>::quiet_NaN()};
        for (RecordSink *s : sinks_) s->record(r);
        return;
    }
    auto put = [](Vec &v, const std::vector<double> &x) { v = Eigen::Map<const Vec>(x.data(), static_cast<Eigen::Index>(x.size())); };
    put(in_.x_p, tr.x_p);
    put(in_.z_p, tr.z_p);
    put(in_.u_s, tr.u_s);
    put(in_.x_o, es.x_o);
    put(in_.z_o, es.z_o);
    put(in_.ys_held, es.ys_held);
    put(in_.yos_held, es.yos_held);
    put(in_.yf_held, es.yf_held);
    put(in_.yof_held, es.yof_held);
    put(in_.u_held, es.u_held);
    put(in_.v1_held, tr.v1_held);
    put(in_.v2_held, tr.v2_held);
    model_.compute(in_, out_);
    const ErrorCoords &c = out_;
    if (!have_xi0_ && tr.utime == 0) {
        xi0_ = c.xi_norm;
        have_xi0_ = true;
    }
    // eqn: DISS with design.json's constants (the rate applies to t); not
    // known (NaN) if the record at t = 0 never arrived.
    const double t = us_to_s(tr.utime);
    const double bound = !have_xi0_ ? std::numeric_limits<double>::quiet_NaN()
                                    : d_.diss_k * xi0_ * std::exp(-d_.diss_rate * t) + d_.gamma_v1 * tr.v1_sup +
                                          d_.gamma_v2 * tr.v2_sup + d_.gamma_udot * tr.u_dot_sup;
    const Record r{tr.utime, tr, es, true, Unwritten::kCount, &c, bound};
    for (RecordSink *s : sinks_) s->record(r);
    ++rows_;
}

std::string MonitorCore::unwritten_causes() const {
    std::string s;
    for (int i = 0; i < static_cast<int>(Unwritten::kCount); ++i) {
        if (unwritten_[i] == 0) continue;
        s += (s.empty() ? "" : ", ") + std::to_string(unwritten_[i]) + " because " + unwritten_phrase(static_cast<Unwritten>(i));
    }
    return s;
}

void MonitorCore::finish() {
    for (RecordSink *s : sinks_) s->finish();
}

// -------------------------------------------------------------- monitor role

MonitorRole::MonitorRole(const Design &d, Bus &bus, MonitorCore &core, bool log_received) : d_(d), bus_(bus), core_(core) {
    if (log_received) {
        // A log that cannot be written fails the run (Bus rethrows it), not one message.
        bus_.subscribe("SPO_.*", [this](const std::string &ch, const void *data, size_t len, int64_t recv) { bus_.log_raw(ch, recv, data, len); });
    }
    bus_.subscribe(kChTruth, [this](const std::string &, const void *data, size_t len, int64_t) { on_message(data, len, kChTruth, truths_); });
    bus_.subscribe(kChEstimate, [this](const std::string &, const void *data, size_t len, int64_t) { on_message(data, len, kChEstimate, estimates_); });
    bus_.subscribe(kChRun, [this](const std::string &ch, const void *data, size_t len, int64_t) {
        try {
            const int8_t phase = decode<spo_lcm::spo_run_header_t>(data, len, ch).phase;
            if (phase == 1) done_ = true;
            if (phase == 2) done_ = aborted_ = true;
        } catch (const HarnessError &e) {
            std::fprintf(stderr, "spo-harness monitor: rejected: %s\n", e.what());
        }
    });
}

template <class T>
void MonitorRole::on_message(const void *data, size_t len, const char *channel, std::map<int64_t, T> &into) {
    T m;
    try {
        m = decode<T>(data, len, channel);
        check_counts(m, d_);
    } catch (const HarnessError &e) {
        std::fprintf(stderr, "spo-harness monitor: rejected: %s\n", e.what());
        return;
    }
    // Outside the try: a record that cannot be written or published fails the run.
    const int64_t u = m.utime;
    into[u] = std::move(m);
    try_pair(u);
}

void MonitorRole::try_pair(int64_t utime) {
    auto ti = truths_.find(utime);
    auto ei = estimates_.find(utime);
    if (ti == truths_.end() || ei == estimates_.end()) return;
    // Older entries without a partner stay unpaired for good (records are published in time order).
    unpaired_ += std::distance(truths_.begin(), ti) + std::distance(estimates_.begin(), ei);
    core_.pair(ti->second, ei->second);
    truths_.erase(truths_.begin(), std::next(ti));
    estimates_.erase(estimates_.begin(), std::next(ei));
}

void ErrorPublisher::record(const Record &r) {
    if (!r.written) return;
    const ErrorCoords &c = *r.c;
    spo_lcm::spo_error_t m;
    m.utime = r.t_us;
    m.n_x = static_cast<int16_t>(c.delta_x.size());
    m.delta_x = to_std(c.delta_x);
    m.n_z = static_cast<int16_t>(c.delta_z.size());
    m.delta_z = to_std(c.delta_z);
    m.n_ys = static_cast<int16_t>(c.e_ys.size());
    m.e_ys = to_std(c.e_ys);
    m.n_u = static_cast<int16_t>(c.e_us.size());
    m.e_us = to_std(c.e_us);
    m.n_yf = static_cast<int16_t>(c.e_f.size());
    m.e_f = to_std(c.e_f);
    m.delta_y = to_std(c.delta_y);
    m.xi_norm = c.xi_norm;
    m.diss_bound = r.bound;
    bus_.publish(kChError, m);
}

}  // namespace spoh
