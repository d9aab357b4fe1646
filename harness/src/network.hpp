// The network of the paper's section "Network": transmission instants that
// satisfy eqn: Stefan timer - Observer, node scheduling on a channel with
// several nodes, and optional loss / duplication / delay.
#pragma once

#include <cstdint>
#include <deque>
#include <string>
#include <vector>

#include "design.hpp"
#include "scenario.hpp"
#include "signals.hpp"

namespace spoh {

struct Instant {
    int64_t t_us;
    Channel channel;  // kSlow or kFast (the shared output channel)
};

// Instants of T^s and T^f. The slow instants follow their own timing mode
// exactly; the fast instants are placed around them so that
//   eqn: timer eqn1 - Observer   tau_miati^s <= t^s_{k+1} - t^s_k <= tau_mati^s
//   eqn: timer eqn2 - Observer   tau_miati^f <= t^f_{k+1} - t^f_k <= tau_mati^f
//   eqn: timer eqn3 - Observer   tau_miati^f <= t_{k+1} - t_k  (any two)
// hold; slow and fast never coincide. Every emitted instant is re-checked
// against these bounds (an internal error is raised if one ever failed).
//
// That model needs tau_mati^s >= tau_mati^f + 2 tau_miati^f (a fast instant
// between two slow ones). A certificate that does not rest on it (the direct
// certificate, design.json `certificate.needs_miati` false: it holds for every
// interleaving of the two channels, docs/theory.md A12) may certify MATIs
// below that limit; the two channels are then scheduled independently, each
// by eqn1 / eqn2 alone (eqn3 dropped, a slow and a fast instant may coincide:
// the slow one is sent first), so that the harness runs every timing the
// issued certificate covers.
class OutputSchedule {
  public:
    OutputSchedule(const Design &d, const NetworkSpec &n, uint64_t seed);
    Instant next();
    int64_t miati_s_us() const { return miati_s_; }
    int64_t mati_s_us() const { return mati_s_; }
    int64_t miati_f_us() const { return miati_f_; }
    int64_t mati_f_us() const { return mati_f_; }
    // Most instants per simulated second the timing mode can produce on a
    // channel (from its shortest interval; under the timer model the fast
    // channel also gets the instant it may have to insert before each slow one).
    double max_rate(Channel ch) const;
    // Whether the channels are scheduled independently (see above).
    bool independent() const { return independent_; }

  private:
    // The instant after `last` in the timing mode: `period`, the MATI,
    // uniform in [MIATI, MATI], or the next interval of the channel's list.
    int64_t draw(Channel ch, int64_t last);
    int64_t draw_slow() { return draw(kSlow, last_s_); }
    int64_t draw_fast() { return draw(kFast, last_f_); }
    void iterate();
    void emit(int64_t t, Channel ch);

    std::string mode_;
    int64_t miati_s_, mati_s_, miati_f_, mati_f_;
    int64_t period_[2];
    std::vector<int64_t> intervals_[2];  // schedule mode, microseconds
    size_t next_interval_[2] = {0, 0};
    Rng rng_;
    bool independent_ = false;
    int64_t last_s_ = 0, last_f_ = 0, next_s_ = 0, next_f_ = 0;
    int64_t prev_any_ = 0, prev_s_ = 0, prev_f_ = 0;
    std::deque<Instant> out_;
};

// Which node of a channel transmits at an instant of that channel.
class Protocol {
  public:
    Protocol(ProtocolKind kind, std::vector<int> nodes, const std::string &channel_name);
    // err[i]: |network-induced error| of nodes()[i] now (used by try-once-discard).
    int pick(const std::vector<double> &err);
    const std::vector<int> &nodes() const { return nodes_; }
    ProtocolKind kind() const { return kind_; }

  private:
    ProtocolKind kind_;
    std::vector<int> nodes_;
    size_t turn_ = 0;
};

}  // namespace spoh
