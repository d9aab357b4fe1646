#include "roles.hpp"

#include <algorithm>
#include <chrono>
#include <iterator>
#include <cinttypes>
#include <cmath>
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

// ---------------------------------------------------------------- plant role

PlantRole::PlantRole(const Design &d, const Scenario &s, const CaseSpec &c, const RunInfo &info, Bus &bus,
                     bool drain_after_publish, double speed, double peer_timeout_s)
    : d_(d),
      s_(s),
      c_(c),
      info_(info),
      bus_(bus),
      drain_(drain_after_publish),
      speed_(speed),
      plant_(d, case_inputs(c, d), init_state(s.x_p0, d.n_x(), "x_p"), init_state(s.z_p0, d.n_z(), "z_p")),
      schedule_(d, c.network, info.seed),
      proto_s_(c.network.slow_protocol.value_or(d.protocol_slow), d.nodes_of(kSlow), "slow"),
      proto_f_(c.network.fast_protocol.value_or(d.protocol_fast), d.nodes_of(kFast), "fast"),
      input_nodes_(d.nodes_of(kInput)),
      net_rng_(Rng::derive(info.seed, 0x2e7)),
      watch_(bus, peer_timeout_s) {
    if (input_nodes_.empty()) throw HarnessError("design: no input node carries u_s");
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
    }
    seq_.assign(d.nodes.size(), 0);
    delivered_seq_.assign(d.nodes.size(), -1);
    if (peer_timeout_s > 0) {
        // Only heard, for the liveness of the peers (Bus::last_heard_us).
        auto heard = [](const std::string &, const void *, size_t, int64_t) {};
        bus_.subscribe(kChEstimate, heard);
        bus_.subscribe(kChError, heard);
    }
}

void PlantRole::check_peers(int64_t t_us) {
    try {
        watch_.check({kChEstimate}, "observer");
        watch_.check({kChError}, "monitor");
    } catch (const PeerLost &) {
        publish_header(2, t_us);  // the other roles stop at once instead of timing out
        throw;
    }
}

void PlantRole::after_publish() {
    if (drain_) bus_.drain();
}

void PlantRole::pace(int64_t t_us) {
    if (speed_ <= 0) return;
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
    h.duration_us = info_.duration_us;
    h.record_us = info_.record_us;
    bus_.publish(kChRun, h);
    after_publish();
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
        const Vec u = plant_.u(us_to_s(t_us));
        for (int k = 0; k < n.count; ++k) {
            p.values[static_cast<size_t>(k)] = u(n.first + k);
            p.noise[static_cast<size_t>(k)] = 0;
        }
    } else {
        const Vec y = n.channel == kSlow ? plant_.y_s() : plant_.y_f();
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
    pending_.push({arrival, order_++, p});
    if (!initial && c_.network.duplicate > 0 && net_rng_.uniform() < c_.network.duplicate) {
        spo_lcm::spo_packet_t q = p;
        q.utime = q.arrival_utime = arrival + std::max<int64_t>(1, s_to_us(c_.network.duplicate_gap_s));
        pending_.push({q.utime, order_++, q});
        counts_.duplicated++;
    }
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
    const Vec y = (ch == kSlow ? plant_.y_s() : plant_.y_f()) + v_cur_[ch];
    std::vector<double> err;
    for (int node : proto.nodes()) {
        const NodeSpec &n = d_.nodes[static_cast<size_t>(node)];
        err.push_back((y.segment(n.first, n.count) - y_tx_[ch].segment(n.first, n.count)).norm());
    }
    send_node(proto.pick(err), t_us, false);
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
    bus_.publish(kChPacket, p);
    after_publish();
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
    spo_lcm::spo_truth_t m;
    m.utime = t_us;
    m.n_x = static_cast<int16_t>(d_.n_x());
    m.x_p = to_std(plant_.x());
    m.n_z = static_cast<int16_t>(d_.n_z());
    m.z_p = to_std(plant_.z());
    m.n_u = static_cast<int16_t>(d_.n_u());
    m.u_s = to_std(plant_.u(t));
    m.u_dot = to_std(plant_.u_dot(t));
    m.n_ys = static_cast<int16_t>(d_.n_ys());
    m.v1 = to_std(v_cur_[kSlow]);
    m.n_yf = static_cast<int16_t>(d_.n_yf());
    m.v2 = to_std(v_cur_[kFast]);
    m.v1_held = to_std(v_held_[kSlow]);
    m.v2_held = to_std(v_held_[kFast]);
    m.v1_sup = v_sup_[kSlow];
    m.v2_sup = v_sup_[kFast];
    m.u_dot_sup = plant_.u_dot_sup(t);
    for (int i = 0; i < 3; ++i) {
        m.sent[i] = counts_.sent[i];
        m.delivered[i] = counts_.delivered[i];
    }
    m.n_nodes = static_cast<int16_t>(delivered_seq_.size());
    m.delivered_seq = delivered_seq_;
    bus_.publish(kChTruth, m);
    after_publish();
}

void PlantRole::run() {
    wall_start_us_ = steady_us();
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
        const int64_t t_del = pending_.empty() ? kNever : pending_.top().arrival_us;
        const int64_t t = std::min({next.t_us, t_del, t_rec});
        if (t == kNever || t > dur) break;
        plant_.advance_to(us_to_s(t));
        if (next.t_us == t) {  // order at one instant: transmit, deliver, record
            transmit(t, next.channel);
            next = schedule_.next();
        } else if (t_del == t) {
            pace(t);
            const Delivery dv = pending_.top();
            pending_.pop();
            deliver(dv);
        } else {
            pace(t);
            record(t);
            ++k_rec;
        }
    }
    publish_header(1, dur);
}

// ------------------------------------------------------------- observer role

ObserverRole::ObserverRole(const Design &d, Bus &bus, bool exit_on_end, bool drain_on_arrival)
    : d_(d), bus_(bus), fw_(firmware_info()), drain_on_arrival_(drain_on_arrival) {
    obs_ = std::make_unique<FwObserver>(0);
    applied_seq_.assign(d.nodes.size(), -1);
    bus_.subscribe(kChPacket, [this](const std::string &, const void *data, size_t len, int64_t) { on_packet(data, len); });
    bus_.subscribe(kChTruth, [this](const std::string &, const void *data, size_t len, int64_t) { on_truth(data, len); });
    bus_.subscribe(kChRun, [this, exit_on_end](const std::string &ch, const void *data, size_t len, int64_t) {
        try {
            const auto h = decode<spo_lcm::spo_run_header_t>(data, len, ch);
            if (h.phase == 0 && h.design_sha256 != fw_.design_sha256) {
                reject("run header names design " + h.design_sha256.substr(0, 12) + ", this observer was built for " + fw_.design_sha256.substr(0, 12));
            }
            if (h.phase == 1 && exit_on_end) done_ = true;
            if (h.phase == 2) done_ = aborted_ = true;
        } catch (const HarnessError &e) {
            reject(e.what());
        }
    });
}

void ObserverRole::reject(const std::string &why) {
    ++rejected_;
    // One line per rejected message, at most 20, so a flood cannot fill the terminal.
    if (reject_reports_ < 20) {
        std::fprintf(stderr, "spo-harness observer: rejected: %s\n", why.c_str());
        ++reject_reports_;
    }
}

void ObserverRole::on_packet(const void *data, size_t len) {
    try {
        const auto p = decode<spo_lcm::spo_packet_t>(data, len, kChPacket);
        if (p.node < 0 || p.node > 255) throw HarnessError("SPO_PACKET node " + std::to_string(p.node) + " outside 0..255");
        if (p.num_values > 255) throw HarnessError("SPO_PACKET carries " + std::to_string(p.num_values) + " values (at most 255)");
        if (p.arrival_utime < 0 || p.arrival_utime > static_cast<int64_t>(UINT32_MAX)) {
            throw HarnessError("SPO_PACKET arrival_utime " + std::to_string(p.arrival_utime) + " outside the firmware's 32-bit clock");
        }
        if (fw_.build == "q") {
            for (double v : p.values) {
                if (!std::isfinite(v)) throw HarnessError("SPO_PACKET carries a non-finite value (fixed-point build)");
            }
        }
        // Node index, block length, NaN (float build) and stale timestamps are
        // the firmware's to reject: its counters show them in SPO_ESTIMATE.
        const uint32_t t = static_cast<uint32_t>(p.arrival_utime);
        const bool stale = p.arrival_utime < fw_t_us_;  // the firmware will reject it in spo_advance
        if (obs_->receive(p.node, t, p.values) == 0 && !stale) queued_.push_back({p.arrival_utime, p.node, p.seq});
        // Packets are applied at their own stamps either way; draining at once
        // only keeps the firmware queue (SPO_QUEUE_LEN) from overflowing when
        // many packets arrive between two recording instants.
        if (drain_on_arrival_) advance_to(p.arrival_utime);
    } catch (const HarnessError &e) {
        reject(e.what());
    }
}

void ObserverRole::advance_to(int64_t t_us) {
    obs_->advance(static_cast<uint32_t>(t_us));
    if (t_us < fw_t_us_) return;  // refused by the firmware (it cannot flow backwards)
    fw_t_us_ = t_us;
    std::stable_sort(queued_.begin(), queued_.end(), [](const Queued &a, const Queued &b) { return a.t_us < b.t_us; });
    size_t k = 0;
    for (; k < queued_.size() && queued_[k].t_us <= t_us; ++k) applied_seq_[static_cast<size_t>(queued_[k].node)] = queued_[k].seq;
    queued_.erase(queued_.begin(), queued_.begin() + static_cast<std::ptrdiff_t>(k));
}

void ObserverRole::on_truth(const void *data, size_t len) {
    try {
        const auto tr = decode<spo_lcm::spo_truth_t>(data, len, kChTruth);
        if (tr.utime < 0 || tr.utime > static_cast<int64_t>(UINT32_MAX)) throw HarnessError("SPO_TRUTH utime outside the firmware's 32-bit clock");
        // Only the recording instant is used: the observer never sees the plant state.
        advance_to(tr.utime);
        spo_lcm::spo_estimate_t e;
        e.utime = tr.utime;
        obs_->fill_estimate(e);
        e.rejected_messages = rejected_;
        e.n_nodes = static_cast<int16_t>(applied_seq_.size());
        e.applied_seq = applied_seq_;
        bus_.publish(kChEstimate, e);
    } catch (const HarnessError &e) {
        reject(e.what());
    }
}

// -------------------------------------------------------------- monitor role

MonitorRole::MonitorRole(const Design &d, Bus &bus, const std::string &trace_path, bool log_received)
    : d_(d), bus_(bus), model_(d) {
    trace_.reset(std::fopen(trace_path.c_str(), "w"));
    if (!trace_) throw HarnessError("cannot write " + trace_path);
    write_header();
    if (log_received) {
        bus_.subscribe("SPO_.*", [this](const std::string &ch, const void *data, size_t len, int64_t recv) {
            try {
                bus_.log_raw(ch, recv, data, len);
            } catch (const HarnessError &e) {
                std::fprintf(stderr, "spo-harness monitor: %s\n", e.what());
            }
        });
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

void MonitorRole::write_header() {
    std::string h = "t,xi_norm,diss_bound";
    auto cols = [&h](const char *name, int n) {
        for (int i = 0; i < n; ++i) h += std::string(",") + name + "_" + std::to_string(i);
    };
    cols("delta_x", d_.n_x());
    cols("delta_z", d_.n_z());
    cols("e_ys", d_.n_ys());
    cols("e_us", d_.n_u());
    cols("e_f", d_.n_yf());
    cols("delta_y", d_.n_z());
    cols("x_p", d_.n_x());
    cols("z_p", d_.n_z());
    cols("x_o", d_.n_x());
    cols("z_o", d_.n_z());
    cols("u_s", d_.n_u());
    cols("u_held", d_.n_u());
    cols("v1", d_.n_ys());
    cols("v2", d_.n_yf());
    h += ",sent_slow,sent_fast,sent_input,delivered_slow,delivered_fast,delivered_input,accepted,rejected,saturations\n";
    std::fputs(h.c_str(), trace_.get());
}

template <class T>
void MonitorRole::on_message(const void *data, size_t len, const char *channel, std::map<int64_t, T> &into) {
    try {
        T m = decode<T>(data, len, channel);
        check_counts(m, d_);
        const int64_t u = m.utime;
        into[u] = std::move(m);
        try_pair(u);
    } catch (const HarnessError &e) {
        std::fprintf(stderr, "spo-harness monitor: rejected: %s\n", e.what());
    }
}

void MonitorRole::try_pair(int64_t utime) {
    auto ti = truths_.find(utime);
    auto ei = estimates_.find(utime);
    if (ti == truths_.end() || ei == estimates_.end()) return;
    // Older entries without a partner stay unpaired for good (records are published in time order).
    unpaired_ += std::distance(truths_.begin(), ti) + std::distance(estimates_.begin(), ei);
    const auto &tr = ti->second;
    const auto &es = ei->second;
    auto consume = [&] {
        truths_.erase(truths_.begin(), std::next(ti));
        estimates_.erase(estimates_.begin(), std::next(ei));
    };
    // v1_held / v2_held are the noise inside the packets the plant published;
    // they are the observer's only if it applied the same packet of every
    // output node. The input node does not matter: e_us uses the firmware's
    // own u_held.
    for (size_t i = 0; i < d_.nodes.size(); ++i) {
        if (d_.nodes[i].channel != kInput && tr.delivered_seq[i] != es.applied_seq[i]) {
            ++incomplete_;
            consume();
            return;
        }
    }
    ErrorInputs in{to_vec(tr.x_p), to_vec(tr.z_p), to_vec(tr.u_s), to_vec(es.x_o), to_vec(es.z_o),
                   to_vec(es.ys_held), to_vec(es.yos_held), to_vec(es.yf_held), to_vec(es.yof_held),
                   to_vec(es.u_held), to_vec(tr.v1_held), to_vec(tr.v2_held)};
    const ErrorCoords c = model_.compute(in);
    if (!have_xi0_ && utime == 0) {
        xi0_ = c.xi_norm;
        have_xi0_ = true;
    }
    const double t = us_to_s(utime);
    // eqn: DISS with design.json's constants (the rate applies to t); not
    // known (NaN) if the record at t = 0 never arrived.
    const double bound = !have_xi0_ ? std::numeric_limits<double>::quiet_NaN() : d_.diss_k * xi0_ * std::exp(-d_.diss_rate * t) + d_.gamma_v1 * tr.v1_sup +
                         d_.gamma_v2 * tr.v2_sup + d_.gamma_udot * tr.u_dot_sup;
    spo_lcm::spo_error_t m;
    m.utime = utime;
    m.n_x = static_cast<int16_t>(d_.n_x());
    m.delta_x = to_std(c.delta_x);
    m.n_z = static_cast<int16_t>(d_.n_z());
    m.delta_z = to_std(c.delta_z);
    m.n_ys = static_cast<int16_t>(d_.n_ys());
    m.e_ys = to_std(c.e_ys);
    m.n_u = static_cast<int16_t>(d_.n_u());
    m.e_us = to_std(c.e_us);
    m.n_yf = static_cast<int16_t>(d_.n_yf());
    m.e_f = to_std(c.e_f);
    m.delta_y = to_std(c.delta_y);
    m.xi_norm = c.xi_norm;
    m.diss_bound = bound;
    bus_.publish(kChError, m);

    std::string row;
    char buf[40];
    auto put = [&row, &buf](double v) {
        std::snprintf(buf, sizeof buf, ",%.9e", v);
        row += buf;
    };
    auto putv = [&put](const std::vector<double> &v) {
        for (double x : v) put(x);
    };
    std::snprintf(buf, sizeof buf, "%.6f", t);
    row += buf;
    put(c.xi_norm);
    put(bound);
    putv(m.delta_x);
    putv(m.delta_z);
    putv(m.e_ys);
    putv(m.e_us);
    putv(m.e_f);
    putv(m.delta_y);
    putv(tr.x_p);
    putv(tr.z_p);
    putv(es.x_o);
    putv(es.z_o);
    putv(tr.u_s);
    putv(es.u_held);
    putv(tr.v1);
    putv(tr.v2);
    const long long rejected = static_cast<long long>(es.rejected_node) + es.rejected_length + es.rejected_nonfinite +
                               es.rejected_stale + es.queue_overflows + es.rejected_messages;
    std::snprintf(buf, sizeof buf, ",%d,%d,%d", tr.sent[0], tr.sent[1], tr.sent[2]);
    row += buf;
    std::snprintf(buf, sizeof buf, ",%d,%d,%d", tr.delivered[0], tr.delivered[1], tr.delivered[2]);
    row += buf;
    std::snprintf(buf, sizeof buf, ",%d,%lld,%d\n", es.accepted, rejected, es.saturations + es.harness_saturations);
    row += buf;
    std::fputs(row.c_str(), trace_.get());
    ++rows_;
    consume();
}

}  // namespace spoh
