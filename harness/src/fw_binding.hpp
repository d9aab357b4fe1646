// The observer node's view of the firmware: the one translation unit that
// includes spo.h and the generated configuration, compiled once per build
// (float32 with libspo_f32.a, Q fixed point with -DSPO_FIXED=1 and libspo_q.a).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "basics.hpp"
#include "spo_lcm/spo_estimate_t.hpp"

namespace spoh {

struct FwNode {
    int channel, first, count;
};

struct FwInfo {
    std::string design_name;
    std::string design_sha256;
    std::string build;  // "f32" | "q"
    std::string flow;   // "euler" | "exact" (spo_config_t.flow)
    int n_x, n_z, n_ys, n_yf, n_u;
    std::vector<FwNode> nodes;
    uint32_t max_step_us;
    int n_pow;  // exact flow: power-of-two tables (0 for Euler)
    uint32_t mati_us[3];
    int q_sig, q_coef;
    // signal ranges of the configuration in plant units: packets beyond them are
    // refused (SPO_ERR_RANGE), estimates beyond them are a divergence
    double range_x, range_z, range_ys, range_yf, range_u;
};

// spo_diag_t, every field (docs/firmware.md, "Diagnostics").
struct FwDiag {
    uint32_t t_us, accepted, rejected_node, rejected_length, rejected_nonfinite, rejected_stale;
    uint32_t queue_overflows, saturations, mati_exceeded_mask, rejected_range, divergences;
    bool diverged;  // sticky until recover()
    uint32_t mati_channel_mask;  // bit ch: channel ch past its certified MATI
    int last_error;
};

// What the firmware itself reports as applied, per node (spo_node_applied): the
// number of packets of that node that took effect (a sequence number, mod 2^32) and
// the stamp of the last one (valid when count != 0).
struct FwApplied {
    uint32_t count;
    uint32_t t_us;
};

FwInfo firmware_info();

// Owns one spo_observer_t initialised from the generated spo_design.
class FwObserver {
  public:
    explicit FwObserver(uint32_t t0_us);
    ~FwObserver();
    FwObserver(const FwObserver &) = delete;
    FwObserver &operator=(const FwObserver &) = delete;

    // Values in plant units; converted to Q(q_sig) with rounding and
    // saturation in fixed-point builds (saturations are counted).
    // Returns the spo_status_t (0 = SPO_OK: queued).
    int receive(int node, uint32_t t_us, const std::vector<double> &values);
    int advance(uint32_t t_us);
    // The estimate, the held values (spo_get_held) and every spo_diag_t
    // field, in plant units, written into the SPO_ESTIMATE message.
    void fill_estimate(spo_lcm::spo_estimate_t &e) const;
    uint32_t harness_saturations() const { return harness_saturations_; }
    FwDiag diag() const;
    // One entry per node of the configuration, in node order.
    std::vector<FwApplied> applied() const;
    // spo_recover to the configuration's initial estimate (0 if none): clears the
    // divergence flag; returns the spo_status_t.
    int recover();

  private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
    uint32_t harness_saturations_ = 0;
};

}  // namespace spoh
