// The plant role: plant simulation, sensors and network, and the links that
// carry its messages (over a bus, paced live, or by direct calls).
#include <algorithm>
#include <chrono>
#include <limits>
#include <thread>

#include "roles.hpp"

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

// Copy into a vector that keeps its capacity from one message to the next.
template <class V>
void assign(std::vector<double> &out, const V &v) {
    out.resize(static_cast<size_t>(v.size()));
    for (Eigen::Index i = 0; i < v.size(); ++i) out[static_cast<size_t>(i)] = v(i);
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

// ---------------------------------------------------------------- direct link

void DirectLink::packet(const spo_lcm::spo_packet_t &p) { obs_.offer(p); }

}  // namespace spoh
