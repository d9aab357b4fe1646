#include "network.hpp"

#include <algorithm>
#include <cmath>

namespace spoh {

OutputSchedule::OutputSchedule(const Design &d, const NetworkSpec &n, uint64_t seed)
    : mode_(n.timing), rng_(Rng::derive(seed, 0x7111)) {
    // Round the MATIs down and the MIATIs up to whole microseconds, so that
    // integer instants never leave the certified window.
    mati_s_ = static_cast<int64_t>(std::floor(d.tau_mati_s * 1e6 + 1e-6));
    miati_s_ = static_cast<int64_t>(std::ceil(d.tau_miati_s * 1e6 - 1e-6));
    mati_f_ = static_cast<int64_t>(std::floor(d.tau_mati_f * 1e6 + 1e-6));
    miati_f_ = static_cast<int64_t>(std::ceil(d.tau_miati_f * 1e6 - 1e-6));
    if (miati_s_ > mati_s_ || miati_f_ > mati_f_ || miati_f_ < 1) {
        throw HarnessError("network: the design's MIATI/MATI leave no whole microsecond between them");
    }
    if (2 * miati_f_ > mati_f_) {
        throw HarnessError("network: tau_miati_f must be at most tau_mati_f / 2 (section Network of the paper)");
    }
    period_s_ = n.slow_period_s ? s_to_us(*n.slow_period_s) : mati_s_;
    period_f_ = n.fast_period_s ? s_to_us(*n.fast_period_s) : mati_f_;
    if (mode_ == "periodic") {
        if (period_s_ < miati_s_ || period_s_ > mati_s_) {
            throw HarnessError("network: slow_period_s must lie in [tau_miati_s, tau_mati_s] = [" +
                               std::to_string(miati_s_ * 1e-6) + ", " + std::to_string(mati_s_ * 1e-6) + "] s");
        }
        if (period_f_ < miati_f_ || period_f_ > mati_f_) {
            throw HarnessError("network: fast_period_s must lie in [tau_miati_f, tau_mati_f] = [" +
                               std::to_string(miati_f_ * 1e-6) + ", " + std::to_string(mati_f_ * 1e-6) + "] s");
        }
    }
    next_s_ = draw_slow();
}

int64_t OutputSchedule::draw_slow() {
    if (mode_ == "periodic") return last_s_ + period_s_;
    if (mode_ == "worst_case") return last_s_ + mati_s_;
    return last_s_ + miati_s_ + static_cast<int64_t>(rng_.uniform() * static_cast<double>(mati_s_ - miati_s_ + 1));
}

int64_t OutputSchedule::draw_fast() {
    if (mode_ == "periodic") return last_f_ + period_f_;
    if (mode_ == "worst_case") return last_f_ + mati_f_;
    return last_f_ + miati_f_ + static_cast<int64_t>(rng_.uniform() * static_cast<double>(mati_f_ - miati_f_ + 1));
}

void OutputSchedule::emit(int64_t t, Channel ch) {
    // Re-check eqn: Stefan timer - Observer against the previous instants.
    const bool first_any = prev_any_ == 0 && prev_s_ == 0 && prev_f_ == 0;
    if (!first_any && t - prev_any_ < miati_f_) throw HarnessError("network: internal error, eqn: timer eqn3 violated");
    if (ch == kSlow) {
        const int64_t dt = t - prev_s_;
        if (dt < miati_s_ || dt > mati_s_) throw HarnessError("network: internal error, eqn: timer eqn1 violated");
        prev_s_ = t;
    } else {
        const int64_t dt = t - prev_f_;
        if (dt < miati_f_ || dt > mati_f_) throw HarnessError("network: internal error, eqn: timer eqn2 violated");
        prev_f_ = t;
    }
    prev_any_ = t;
    out_.push_back({t, ch});
}

void OutputSchedule::iterate() {
    for (int attempt = 0; attempt < 3; ++attempt) {
        int64_t tf = draw_fast();
        const int64_t ts = next_s_;
        if (ts >= tf + miati_f_) {  // no slow instant near: a plain fast one
            emit(tf, kFast);
            last_f_ = tf;
            return;
        }
        if (ts >= last_f_ + miati_f_ && ts + miati_f_ <= last_f_ + mati_f_) {
            // The slow instant fits inside this fast interval: delay the fast
            // one, if needed, to keep tau_miati_f after it.
            emit(ts, kSlow);
            last_s_ = ts;
            tf = std::max(tf, ts + miati_f_);
            emit(tf, kFast);
            last_f_ = tf;
            next_s_ = draw_slow();
            return;
        }
        if (ts - miati_f_ >= last_f_ + miati_f_) {
            // Too late for this interval: close it just before the slow instant.
            emit(ts - miati_f_, kFast);
            last_f_ = ts - miati_f_;
            return;
        }
        // Neither fits (possible only when tau_mati_f < 3 tau_miati_f): move
        // the slow instant earlier inside its own window.
        const int64_t ts2 = last_f_ + mati_f_ - miati_f_;
        if (ts2 < last_s_ + miati_s_ || ts2 >= ts) {
            throw HarnessError("network: cannot place a slow transmission within its window and tau_miati_f of the fast ones; widen the slow window or shrink tau_miati_f");
        }
        next_s_ = ts2;
    }
    throw HarnessError("network: internal error, no admissible instant found");
}

Instant OutputSchedule::next() {
    while (out_.empty()) iterate();
    Instant i = out_.front();
    out_.pop_front();
    return i;
}

Protocol::Protocol(std::string kind, std::vector<int> nodes, const std::string &channel_name)
    : kind_(std::move(kind)), nodes_(std::move(nodes)) {
    if (nodes_.empty()) throw HarnessError("network: the " + channel_name + " channel has no node");
    if (kind_ == "single" && nodes_.size() != 1) {
        throw HarnessError("network: protocol 'single' on the " + channel_name + " channel, which has " +
                           std::to_string(nodes_.size()) + " nodes; use round_robin or tod");
    }
    if (kind_ != "single" && kind_ != "round_robin" && kind_ != "tod") {
        throw HarnessError("network: unknown protocol '" + kind_ + "'");
    }
}

int Protocol::pick(const std::vector<double> &err) {
    if (kind_ == "tod") {
        // Try-once-discard: the node with the largest network-induced error
        // wins; ties go to the lowest index.
        size_t best = 0;
        for (size_t i = 1; i < nodes_.size(); ++i) {
            if (err[i] > err[best]) best = i;
        }
        return nodes_[best];
    }
    const int n = nodes_[turn_ % nodes_.size()];
    ++turn_;
    return n;
}

}  // namespace spoh
