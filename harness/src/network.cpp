#include "network.hpp"

#include <algorithm>
#include <cmath>

namespace spoh {

OutputSchedule::OutputSchedule(const Design &d, const NetworkSpec &n, uint64_t seed)
    : mode_(n.timing), rng_(Rng::derive(seed, 0x7111)) {
    auto bound = [&n](std::optional<double> over, double design, const char *name, bool is_mati) {
        if (!over) return design;
        if (!(*over > 0)) throw HarnessError(std::string("network: ") + name + " must be > 0");
        if (is_mati && *over > design + 1e-12 && !n.beyond_certificate) {
            throw HarnessError(std::string("network: ") + name + " = " + std::to_string(*over) +
                               " s exceeds the design's certified " + std::to_string(design) +
                               " s (beyond_certificate = true runs it anyway, outside the theorem)");
        }
        return *over;
    };
    const double mati_s = bound(n.tau_mati_s, d.tau_mati_s, "tau_mati_s", true);
    const double miati_s = bound(n.tau_miati_s, std::min(d.tau_miati_s, mati_s), "tau_miati_s", false);
    const double mati_f = bound(n.tau_mati_f, d.tau_mati_f, "tau_mati_f", true);
    const double miati_f = bound(n.tau_miati_f, std::min(d.tau_miati_f, mati_f / 2), "tau_miati_f", false);
    if (miati_s > mati_s) {
        throw HarnessError("network: tau_miati_s = " + std::to_string(miati_s) + " s exceeds tau_mati_s = " + std::to_string(mati_s) +
                           " s (eqn: timer eqn1 - Observer needs tau_miati_s <= tau_mati_s)");
    }
    if (miati_f > mati_f / 2 + 1e-12) {
        throw HarnessError("network: tau_miati_f = " + std::to_string(miati_f) + " s exceeds tau_mati_f / 2 = " + std::to_string(mati_f / 2) +
                           " s (section Network: eqn: Stefan timer - Observer can only be met with tau_miati_f <= tau_mati_f / 2)");
    }
    // Whole microseconds: MATIs round down, MIATIs to the nearest, and a
    // MIATI of exactly half the MATI stays half of the rounded MATI (the
    // closest spacing is then at most 0.5 us below the real-valued MIATI).
    mati_s_ = static_cast<int64_t>(std::floor(mati_s * 1e6 + 1e-6));
    miati_s_ = std::min(mati_s_, static_cast<int64_t>(std::llround(miati_s * 1e6)));
    mati_f_ = static_cast<int64_t>(std::floor(mati_f * 1e6 + 1e-6));
    miati_f_ = std::min(mati_f_ / 2, static_cast<int64_t>(std::llround(miati_f * 1e6)));
    if (miati_f_ < 1 || miati_s_ < 1) throw HarnessError("network: the MIATIs must be at least 1 us");
    if (mati_s_ < mati_f_ + 2 * miati_f_) {
        if (d.needs_miati) {
            throw HarnessError("network: tau_mati_s = " + std::to_string(mati_s_ * 1e-6) + " s is below tau_mati_f + 2 tau_miati_f = " +
                               std::to_string((mati_f_ + 2 * miati_f_) * 1e-6) +
                               " s: no fast instant fits between two slow ones under eqn: Stefan timer - Observer, "
                               "which the design's certificate rests on");
        }
        independent_ = true;
    }
    period_[kSlow] = n.slow_period_s ? s_to_us(*n.slow_period_s) : mati_s_;
    period_[kFast] = n.fast_period_s ? s_to_us(*n.fast_period_s) : mati_f_;
    const int64_t lo[2] = {miati_s_, miati_f_}, hi[2] = {mati_s_, mati_f_};
    const char *names[2] = {"slow", "fast"};
    const char *bounds[2] = {"[tau_miati_s, tau_mati_s]", "[tau_miati_f, tau_mati_f]"};
    auto range = [&](int ch) { return std::string(bounds[ch]) + " = [" + std::to_string(lo[ch] * 1e-6) + ", " + std::to_string(hi[ch] * 1e-6) + "] s"; };
    if (mode_ == "periodic") {
        for (int ch = 0; ch < 2; ++ch) {
            if (period_[ch] < lo[ch] || period_[ch] > hi[ch]) {
                throw HarnessError(std::string("network: ") + names[ch] + "_period_s must lie in " + range(ch));
            }
        }
    }
    if (mode_ == "schedule") {
        const std::vector<double> *lists[2] = {&n.slow_intervals_s, &n.fast_intervals_s};
        for (int ch = 0; ch < 2; ++ch) {
            for (size_t i = 0; i < lists[ch]->size(); ++i) {
                const int64_t v = s_to_us((*lists[ch])[i]);
                if (v < lo[ch] || v > hi[ch]) {
                    throw HarnessError(std::string("network: ") + names[ch] + "_intervals_s[" + std::to_string(i) + "] = " +
                                       std::to_string((*lists[ch])[i]) + " s is outside " + range(ch));
                }
                intervals_[ch].push_back(v);
            }
        }
    }
    next_s_ = draw_slow();
    if (independent_) next_f_ = draw_fast();
}

int64_t OutputSchedule::draw(Channel ch, int64_t last) {
    const int64_t miati = ch == kSlow ? miati_s_ : miati_f_, mati = ch == kSlow ? mati_s_ : mati_f_;
    if (mode_ == "periodic") return last + period_[ch];
    if (mode_ == "worst_case") return last + mati;
    if (mode_ == "schedule") {
        const std::vector<int64_t> &v = intervals_[ch];
        const int64_t dt = v[next_interval_[ch]];
        next_interval_[ch] = (next_interval_[ch] + 1) % v.size();
        return last + dt;
    }
    return last + miati + static_cast<int64_t>(rng_.uniform() * static_cast<double>(mati - miati + 1));
}

double OutputSchedule::max_rate(Channel ch) const {
    int64_t shortest = ch == kSlow ? miati_s_ : miati_f_;
    if (mode_ == "periodic") shortest = period_[ch];
    if (mode_ == "worst_case") shortest = ch == kSlow ? mati_s_ : mati_f_;
    if (mode_ == "schedule") shortest = *std::min_element(intervals_[ch].begin(), intervals_[ch].end());
    const double rate = 1e6 / static_cast<double>(shortest);
    // the instant inserted before each slow one exists only under the timer model
    return ch == kFast && !independent_ ? rate + max_rate(kSlow) : rate;
}

void OutputSchedule::emit(int64_t t, Channel ch) {
    // Re-check eqn: Stefan timer - Observer against the previous instants
    // (t = 0 is the initial synchronisation of every node).
    if (!independent_ && t - prev_any_ < miati_f_) throw HarnessError("network: internal error, eqn: timer eqn3 - Observer violated");
    if (ch == kSlow) {
        const int64_t dt = t - prev_s_;
        if (dt < miati_s_ || dt > mati_s_) throw HarnessError("network: internal error, eqn: timer eqn1 - Observer violated");
        prev_s_ = t;
    } else {
        const int64_t dt = t - prev_f_;
        if (dt < miati_f_ || dt > mati_f_) throw HarnessError("network: internal error, eqn: timer eqn2 - Observer violated");
        prev_f_ = t;
    }
    prev_any_ = t;
    out_.push_back({t, ch});
}

// The slow instants follow their own mode exactly. Fast instants follow
// theirs, except that the last fast instant p before a slow instant ts must
// lie in F = [ts - mati_f + miati_f, ts - miati_f] (then the next fast one
// can be placed in [ts + miati_f, p + mati_f]); a candidate fast instant is
// moved, as little as possible, whenever keeping it would make F unreachable.
// Reachable from p: p itself and [p + miati_f, inf), because with
// mati_f >= 2 miati_f every length >= miati_f splits into admissible gaps.
void OutputSchedule::iterate() {
    if (independent_) {
        if (next_s_ <= next_f_) {
            emit(next_s_, kSlow);
            last_s_ = next_s_;
            next_s_ = draw_slow();
        } else {
            emit(next_f_, kFast);
            last_f_ = next_f_;
            next_f_ = draw_fast();
        }
        return;
    }
    const int64_t p = last_f_, ts = next_s_;
    const int64_t f_lo = ts - mati_f_ + miati_f_, f_hi = ts - miati_f_, g_hi = ts - 2 * miati_f_;
    auto ok = [&](int64_t x) { return (x >= f_lo && x <= f_hi) || x <= g_hi; };
    const int64_t tf = draw_fast();
    if (p >= f_lo && p <= f_hi && tf > f_hi) {
        emit(ts, kSlow);
        last_s_ = ts;
        const int64_t f = std::clamp(tf, ts + miati_f_, p + mati_f_);
        emit(f, kFast);
        last_f_ = f;
        next_s_ = draw_slow();
        return;
    }
    if (tf <= f_hi && ok(tf)) {
        emit(tf, kFast);
        last_f_ = tf;
        return;
    }
    const int64_t lo = p + miati_f_, hi = std::min(p + mati_f_, f_hi);
    int64_t best = -1;
    auto consider = [&](int64_t a, int64_t b) {
        if (a > b) return;
        const int64_t x = std::clamp(tf, a, b);
        if (best < 0 || std::llabs(x - tf) < std::llabs(best - tf)) best = x;
    };
    consider(std::max(lo, f_lo), hi);
    consider(lo, std::min(hi, g_hi));
    if (best < 0) throw HarnessError("network: internal error, no admissible fast instant before the slow one");
    emit(best, kFast);
    last_f_ = best;
}

Instant OutputSchedule::next() {
    while (out_.empty()) iterate();
    Instant i = out_.front();
    out_.pop_front();
    return i;
}

Protocol::Protocol(ProtocolKind kind, std::vector<int> nodes, const std::string &channel_name)
    : kind_(kind), nodes_(std::move(nodes)) {
    if (nodes_.empty()) throw HarnessError("network: the " + channel_name + " channel has no node");
    if (kind_ == ProtocolKind::kSingle && nodes_.size() != 1) {
        throw HarnessError(std::string("network: protocol '") + protocol_kind_name(kind_) + "' on the " + channel_name +
                           " channel, which has " + std::to_string(nodes_.size()) + " nodes; use " +
                           protocol_kind_name(ProtocolKind::kRoundRobin) + " or " + protocol_kind_name(ProtocolKind::kTod));
    }
}

int Protocol::pick(const std::vector<double> &err) {
    if (kind_ == ProtocolKind::kTod) {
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
