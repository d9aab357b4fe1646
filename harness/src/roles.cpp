#include "roles.hpp"

#include <algorithm>
#include <chrono>
#include <cinttypes>
#include <cmath>
#include <iterator>
#include <limits>
#include <thread>

namespace spoh {
namespace {

Vec init_state(const std::vector<double> &v, int n, const std::string &what) {
    if (v.empty()) return Vec::Zero(n);
    if (static_cast<int>(v.size()) != n) {
        throw HarnessError("initial." + what + " has " + std::to_string(v.size()) + " entries, the design has " + std::to_string(n) + " states");
    }
    return to_vec(v);
}

std::vector<InputProfile> case_inputs(const CaseSpec &c, const Design &d) { return expand(c.u, d.n_u(), "u"); }

Mat feedback_of(const CaseSpec &c) {
    if (c.feedback.empty()) return Mat();
    Mat K(static_cast<Eigen::Index>(c.feedback.size()), static_cast<Eigen::Index>(c.feedback[0].size()));
    for (Eigen::Index i = 0; i < K.rows(); ++i) {
        for (Eigen::Index j = 0; j < K.cols(); ++j) K(i, j) = c.feedback[static_cast<size_t>(i)][static_cast<size_t>(j)];
    }
    return K;
}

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

// Copy into a vector that keeps its capacity from one message to the next.
template <class V>
void assign(std::vector<double> &out, const V &v) {
    out.resize(static_cast<size_t>(v.size()));
    for (Eigen::Index i = 0; i < v.size(); ++i) out[static_cast<size_t>(i)] = v(i);
}

bool all_finite(const std::vector<double> &v) {
    for (double x : v) {
        if (!std::isfinite(x)) return false;
    }
    return true;
}

}  // namespace

// ---------------------------------------------------------------- plant role

PlantRole::PlantRole(const Design &d, const CaseSpec &c, const RunInfo &info, PlantLink &link)
    : d_(d),
      c_(c),
      info_(info),
      link_(link),
      plant_(d, case_inputs(c, d), init_state(c.x_p0, d.n_x(), "x_p"), init_state(c.z_p0, d.n_z(), "z_p"), feedback_of(c)),
      schedule_(d, c.network, info.seed),
      proto_s_(c.network.slow_protocol.value_or(d.protocol_slow), d.nodes_of(kSlow), "slow"),
      proto_f_(c.network.fast_protocol.value_or(d.protocol_fast), d.nodes_of(kFast), "fast"),
      input_nodes_(d.nodes_of(kInput)),
      net_rng_(Rng::derive(info.seed, 0x2e7)) {
    if (input_nodes_.empty()) throw HarnessError("design: no input node carries u_s");
    // The packets per simulated second this timing can produce: each slow
    // instant sends one slow and every input node's packet, each fast one
    // packet; a duplicated packet arrives twice.
    const double rate = (schedule_.max_rate(kSlow) * (1.0 + static_cast<double>(input_nodes_.size())) + schedule_.max_rate(kFast)) *
                        (c.network.duplicate > 0 ? 2.0 : 1.0);
    if (rate > c.network.max_packet_rate) {
        char buf[200];
        std::snprintf(buf, sizeof buf,
                      "network: this timing can produce %.6g packets per simulated second, more than max_packet_rate = %.6g "
                      "(raise it in [network] or with --max-packet-rate if that is meant)",
                      rate, c.network.max_packet_rate);
        throw HarnessError(buf);
    }
    noise_[kSlow] = expand(c.v1, d.n_ys(), "v1");
    noise_[kFast] = expand(c.v2, d.n_yf(), "v2");
    const int rows[2] = {d.n_ys(), d.n_yf()};
    for (int ch = 0; ch < 2; ++ch) {
        for (int r = 0; r < rows[ch]; ++r) {
            noise_rng_[ch].emplace_back(Rng::derive(info.seed, 0x100u + 64u * static_cast<uint64_t>(ch) + static_cast<uint64_t>(r)));
        }
        v_cur_[ch] = Vec::Zero(rows[ch]);
        v_held_[ch] = Vec::Zero(rows[ch]);
        y_tx_[ch] = Vec::Zero(rows[ch]);
        y_[ch] = Vec::Zero(rows[ch]);
    }
    seq_.assign(d.nodes.size(), 0);
    delivered_seq_.assign(d.nodes.size(), -1);
}

void PlantRole::publish_header(int8_t phase, int64_t utime) {
    spo_lcm::spo_run_header_t h;
    h.utime = utime;
    h.phase = phase;
    h.scenario = info_.scenario;
    h.case_name = info_.case_name;
    h.scenario_file = info_.scenario_file;
    h.design_name = info_.design_name;
    h.design_sha256 = info_.design_sha256;
    h.seed = static_cast<int64_t>(info_.seed);
    h.build = info_.build;
    h.mode = info_.mode;
    h.record_mode = info_.record_mode;
    h.duration_us = info_.duration_us;
    h.record_us = info_.record_us;
    h.t0_us = info_.t0_tick;
    link_.header(h);
}

void PlantRole::update_noise_sup() {
    for (int ch = 0; ch < 2; ++ch) v_sup_[ch] = std::max(v_sup_[ch], v_cur_[ch].norm());
}

// Sample node `node` now (sample instant = transmission instant) and hand
// the packet to the network.
void PlantRole::send_node(int node, int64_t t_us, bool initial) {
    const NodeSpec &n = d_.nodes[static_cast<size_t>(node)];
    spo_lcm::spo_packet_t p;
    p.channel = static_cast<int8_t>(n.channel);
    p.node = static_cast<int16_t>(node);
    p.seq = seq_[static_cast<size_t>(node)]++;
    p.sample_utime = t_us;
    p.num_values = static_cast<int16_t>(n.count);
    p.values.resize(static_cast<size_t>(n.count));
    p.noise.resize(static_cast<size_t>(n.count));
    if (n.channel == kInput) {
        plant_.u(us_to_s(t_us), u_);
        for (int k = 0; k < n.count; ++k) {
            p.values[static_cast<size_t>(k)] = u_[static_cast<size_t>(n.first + k)];
            p.noise[static_cast<size_t>(k)] = 0;
        }
    } else {
        Vec &y = y_[n.channel];
        if (n.channel == kSlow) plant_.y_s(y);
        else plant_.y_f(y);
        for (int k = 0; k < n.count; ++k) {
            const int r = n.first + k;
            p.values[static_cast<size_t>(k)] = y(r) + v_cur_[n.channel](r);
            p.noise[static_cast<size_t>(k)] = v_cur_[n.channel](r);
            y_tx_[n.channel](r) = p.values[static_cast<size_t>(k)];
        }
    }
    counts_.sent[n.channel]++;
    // Loss, delay and duplication; the packets of the initial synchronisation are always delivered at once.
    if (!initial && c_.network.loss > 0 && net_rng_.uniform() < c_.network.loss) {
        counts_.lost++;
        return;
    }
    int64_t arrival = t_us;
    if (!initial) {
        double delay = c_.network.delay_s;
        if (c_.network.jitter_s > 0) delay += net_rng_.uniform(0, c_.network.jitter_s);
        arrival = t_us + s_to_us(delay);
    }
    p.utime = arrival;
    p.arrival_utime = arrival;
    if (!initial && c_.network.duplicate > 0 && net_rng_.uniform() < c_.network.duplicate) {
        spo_lcm::spo_packet_t q = p;
        q.utime = q.arrival_utime = arrival + std::max<int64_t>(1, s_to_us(c_.network.duplicate_gap_s));
        schedule_delivery({arrival, order_++, std::move(p)});
        schedule_delivery({q.utime, order_++, std::move(q)});
        counts_.duplicated++;
        return;
    }
    schedule_delivery({arrival, order_++, std::move(p)});
}

void PlantRole::schedule_delivery(Delivery &&dv) {
    pending_.push_back(std::move(dv));
    std::push_heap(pending_.begin(), pending_.end(), std::greater<Delivery>());
}

void PlantRole::transmit(int64_t t_us, Channel ch) {
    const double t = us_to_s(t_us);
    // Sensor noise at this sample instant, for every row of the channel (the
    // try-once-discard protocol compares all nodes' current errors).
    for (size_t r = 0; r < noise_[ch].size(); ++r) {
        v_cur_[ch](static_cast<Eigen::Index>(r)) = noise_[ch][r].sample(t, noise_rng_[ch][r]);
    }
    update_noise_sup();
    Protocol &proto = ch == kSlow ? proto_s_ : proto_f_;
    Vec &y = y_[ch];
    if (ch == kSlow) plant_.y_s(y);
    else plant_.y_f(y);
    y += v_cur_[ch];
    err_.clear();
    for (int node : proto.nodes()) {
        const NodeSpec &n = d_.nodes[static_cast<size_t>(node)];
        err_.push_back((y.segment(n.first, n.count) - y_tx_[ch].segment(n.first, n.count)).norm());
    }
    send_node(proto.pick(err_), t_us, false);
    if (ch == kSlow) {
        // The input node transmits at the slow instants (docs/harness.md).
        for (int node : input_nodes_) send_node(node, t_us, false);
    }
}

void PlantRole::deliver(const Delivery &dv) {
    const spo_lcm::spo_packet_t &p = dv.pkt;
    const NodeSpec &n = d_.nodes[static_cast<size_t>(p.node)];
    if (n.channel != kInput) {
        for (int k = 0; k < n.count; ++k) v_held_[n.channel](n.first + k) = p.noise[static_cast<size_t>(k)];
    }
    counts_.delivered[n.channel]++;
    delivered_seq_[static_cast<size_t>(p.node)] = p.seq;
    link_.packet(p);
}

void PlantRole::record(int64_t t_us) {
    const double t = us_to_s(t_us);
    for (int ch = 0; ch < 2; ++ch) {
        for (size_t r = 0; r < noise_[ch].size(); ++r) {
            // Deterministic noise is a function of time; random noise keeps its last draw.
            if (!noise_[ch][r].is_random()) {
                v_cur_[ch](static_cast<Eigen::Index>(r)) = noise_[ch][r].sample(t, noise_rng_[ch][r]);
            }
        }
    }
    update_noise_sup();
    spo_lcm::spo_truth_t &m = truth_;
    m.utime = t_us;
    m.n_x = static_cast<int16_t>(d_.n_x());
    assign(m.x_p, plant_.x());
    m.n_z = static_cast<int16_t>(d_.n_z());
    assign(m.z_p, plant_.z());
    m.n_u = static_cast<int16_t>(d_.n_u());
    plant_.u(t, m.u_s);
    plant_.u_dot(t, m.u_dot);
    m.n_ys = static_cast<int16_t>(d_.n_ys());
    assign(m.v1, v_cur_[kSlow]);
    m.n_yf = static_cast<int16_t>(d_.n_yf());
    assign(m.v2, v_cur_[kFast]);
    assign(m.v1_held, v_held_[kSlow]);
    assign(m.v2_held, v_held_[kFast]);
    m.v1_sup = v_sup_[kSlow];
    m.v2_sup = v_sup_[kFast];
    m.u_dot_sup = plant_.u_dot_sup(t);
    for (int i = 0; i < 3; ++i) {
        m.sent[i] = counts_.sent[i];
        m.delivered[i] = counts_.delivered[i];
    }
    m.n_nodes = static_cast<int16_t>(delivered_seq_.size());
    m.delivered_seq = delivered_seq_;
    link_.truth(m);
}

void PlantRole::run() {
    publish_header(0, 0);
    const int64_t dur = info_.duration_us, rec = info_.record_us;
    if (c_.network.initial_sync) {
        // The paper's initial condition e_s(0) = 0, e_f(0) = 0: every node's
        // value is held by the observer from t = 0 on.
        for (size_t i = 0; i < d_.nodes.size(); ++i) send_node(static_cast<int>(i), 0, true);
    }
    Instant next = schedule_.next();
    int64_t k_rec = 0;
    constexpr int64_t kNever = std::numeric_limits<int64_t>::max();
    for (;;) {
        int64_t t_rec = k_rec * rec;
        if (t_rec > dur) t_rec = (k_rec - 1) * rec < dur ? dur : kNever;
        const int64_t t_del = pending_.empty() ? kNever : pending_.front().arrival_us;
        const int64_t t = std::min({next.t_us, t_del, t_rec});
        if (t == kNever || t > dur) break;
        plant_.advance_to(t);
        if (next.t_us == t) {  // order at one instant: transmit, deliver, record
            transmit(t, next.channel);
            next = schedule_.next();
        } else if (t_del == t) {
            link_.pace(t);
            std::pop_heap(pending_.begin(), pending_.end(), std::greater<Delivery>());
            const Delivery dv = std::move(pending_.back());
            pending_.pop_back();
            deliver(dv);
        } else {
            link_.pace(t);
            record(t);
            ++k_rec;
        }
    }
    publish_header(1, dur);
}

// ------------------------------------------------------------- live plant link

LivePlantLink::LivePlantLink(Bus &bus, double speed, double peer_timeout_s)
    : BusPlantLink(bus, false), speed_(speed), watch_(bus, peer_timeout_s), wall_start_us_(steady_us()) {
    if (peer_timeout_s > 0) {
        // Only heard, for the liveness of the peers (Bus::last_heard_us).
        auto heard = [](const std::string &, const void *, size_t, int64_t) {};
        bus_.subscribe(kChEstimate, heard);
        bus_.subscribe(kChError, heard);
    }
}

void LivePlantLink::check_peers(int64_t t_us) {
    try {
        watch_.check({kChEstimate}, "observer");
        watch_.check({kChError}, "monitor");
    } catch (const PeerLost &) {
        if (plant_) plant_->publish_header(2, t_us);  // the other roles stop at once instead of timing out
        throw;
    }
}

void LivePlantLink::pace(int64_t t_us) {
    const int64_t target = wall_start_us_ + static_cast<int64_t>(static_cast<double>(t_us) / speed_);
    // Wait on the bus rather than sleep, so that the peers' messages are
    // heard (and a dead peer noticed) while the plant keeps time.
    for (;;) {
        check_peers(t_us);
        const int64_t left = target - steady_us();
        if (left <= 0) break;
        if (left < 1000) {
            std::this_thread::sleep_for(std::chrono::microseconds(left));
            break;
        }
        bus_.handle_timeout(static_cast<int>(std::min<int64_t>(left / 1000, 50)));
    }
    bus_.drain();
}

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

// ---------------------------------------------------------------- direct link

void DirectLink::packet(const spo_lcm::spo_packet_t &p) { obs_.offer(p); }

}  // namespace spoh
