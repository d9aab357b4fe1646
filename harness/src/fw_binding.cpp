#include "fw_binding.hpp"

#include <cmath>
#include <limits>
#include <utility>

extern "C" {
#include "spo/spo.h"
#include "spo_design.h"
}

namespace spoh {
namespace {

#if defined(SPO_FIXED) && SPO_FIXED
constexpr bool kFixed = true;
#else
constexpr bool kFixed = false;
#endif

// Plant units -> firmware scalar. Fixed point: round half away from zero to
// Q(q_sig) and saturate to the int32 range (counted in *sat).
spo_real_t to_real(double v, uint32_t *sat) {
    if constexpr (kFixed) {
        const double scaled = std::ldexp(v, spo_design.q_sig);
        const double r = scaled >= 0 ? std::floor(scaled + 0.5) : std::ceil(scaled - 0.5);
        constexpr double lo = static_cast<double>(std::numeric_limits<int32_t>::min());
        constexpr double hi = static_cast<double>(std::numeric_limits<int32_t>::max());
        if (r < lo || r > hi) {
            ++*sat;
            return static_cast<spo_real_t>(r < lo ? std::numeric_limits<int32_t>::min() : std::numeric_limits<int32_t>::max());
        }
        return static_cast<spo_real_t>(r);
    } else {
        (void)sat;
        return static_cast<spo_real_t>(v);
    }
}

double from_real(spo_real_t v) {
    if constexpr (kFixed) {
        return std::ldexp(static_cast<double>(v), -spo_design.q_sig);
    } else {
        return static_cast<double>(v);
    }
}

// Into a message field that keeps its capacity from one estimate to the
// next (the harness fills one message per recording instant).
void from_real(const spo_real_t *v, size_t n, std::vector<double> &out) {
    out.resize(n);
    for (size_t i = 0; i < n; ++i) out[i] = from_real(v[i]);
}

// The held values of one channel and, for an output channel, the observer's
// outputs held with them (y_hat, yo_hat of spo_get_held), from one call.
void held(const spo_observer_t *o, uint8_t ch, size_t n, std::vector<double> &y_out, std::vector<double> *yo_out) {
    spo_real_t y[SPO_MAX_NY + SPO_MAX_NU + 1], yo[SPO_MAX_NY + SPO_MAX_NU + 1];
    if (spo_get_held(o, ch, y, yo, n) != SPO_OK) throw HarnessError("firmware: spo_get_held failed");
    from_real(y, n, y_out);
    if (yo_out) from_real(yo, n, *yo_out);
}
}  // namespace

FwInfo firmware_info() {
    FwInfo f;
    f.design_name = SPO_DESIGN_NAME;
    f.design_sha256 = SPO_DESIGN_JSON_SHA256;
    f.build = kFixed ? "q" : "f32";
    f.n_x = spo_design.n_x;
    f.n_z = spo_design.n_z;
    f.n_ys = spo_design.n_ys;
    f.n_yf = spo_design.n_yf;
    f.n_u = spo_design.n_u;
    for (unsigned i = 0; i < spo_design.n_nodes; ++i) {
        f.nodes.push_back({spo_design.nodes[i].channel, spo_design.nodes[i].first, spo_design.nodes[i].count});
    }
    f.max_step_us = spo_design.max_step_us;
    f.flow = spo_design.flow == SPO_FLOW_EXACT ? "exact" : "euler";
    f.n_pow = spo_design.n_pow;
    for (int i = 0; i < 3; ++i) f.mati_us[i] = spo_design.mati_us[i];
    f.q_sig = spo_design.q_sig;
    f.q_coef = spo_design.q_coef;
    f.range_x = from_real(spo_design.range_x);
    f.range_z = from_real(spo_design.range_z);
    f.range_ys = from_real(spo_design.range_ys);
    f.range_yf = from_real(spo_design.range_yf);
    f.range_u = from_real(spo_design.range_u);
    return f;
}

struct FwObserver::Impl {
    spo_observer_t obs;
};

FwObserver::FwObserver(uint32_t t0_us) : impl_(std::make_unique<Impl>()) {
    const spo_status_t s = spo_init(&impl_->obs, &spo_design, t0_us);
    if (s != SPO_OK) throw HarnessError("firmware: spo_init rejected the compiled configuration (status " + std::to_string(s) + ")");
}

FwObserver::~FwObserver() = default;

int FwObserver::receive(int node, uint32_t t_us, const std::vector<double> &values) {
    spo_real_t buf[256];
    const size_t n = values.size() > 255 ? 255 : values.size();
    for (size_t i = 0; i < n; ++i) buf[i] = to_real(values[i], &harness_saturations_);
    return spo_receive(&impl_->obs, static_cast<uint8_t>(node), t_us, buf, static_cast<uint8_t>(n));
}

int FwObserver::advance(uint32_t t_us) { return spo_advance(&impl_->obs, t_us); }

FwDiag FwObserver::diag() const {
    spo_diag_t d;
    if (spo_get_diag(&impl_->obs, &d) != SPO_OK) throw HarnessError("firmware: spo_get_diag failed");
    FwDiag f;
    f.t_us = d.t_us;
    f.accepted = d.accepted;
    f.rejected_node = d.rejected_node;
    f.rejected_length = d.rejected_length;
    f.rejected_nonfinite = d.rejected_nonfinite;
    f.rejected_stale = d.rejected_stale;
    f.queue_overflows = d.queue_overflows;
    f.saturations = d.saturations;
    f.mati_exceeded_mask = d.mati_exceeded_mask;
    f.rejected_range = d.rejected_range;
    f.divergences = d.divergences;
    f.diverged = d.diverged != 0u;
    f.mati_channel_mask = d.mati_channel_mask;
    f.last_error = static_cast<int>(d.last_error);
    return f;
}

std::vector<FwApplied> FwObserver::applied() const {
    std::vector<FwApplied> out(spo_design.n_nodes);
    for (unsigned j = 0; j < spo_design.n_nodes; ++j) {
        if (spo_node_applied(&impl_->obs, static_cast<uint8_t>(j), &out[j].t_us, &out[j].count) != SPO_OK) {
            throw HarnessError("firmware: spo_node_applied failed");
        }
    }
    return out;
}

int FwObserver::recover() { return spo_recover(&impl_->obs, nullptr, nullptr); }

void FwObserver::fill_estimate(spo_lcm::spo_estimate_t &e) const {
    const spo_observer_t *o = &impl_->obs;
    const spo_config_t &c = spo_design;
    spo_real_t x[SPO_MAX_NX], z[SPO_MAX_NZ];
    // SPO_ERR_DIVERGED still copies the estimate: the record shows it, diag() flags it.
    const spo_status_t st = spo_get_estimate(o, x, c.n_x, z, c.n_z);
    if (st != SPO_OK && st != SPO_ERR_DIVERGED) throw HarnessError("firmware: spo_get_estimate failed");
    e.n_x = static_cast<int16_t>(c.n_x);
    from_real(x, c.n_x, e.x_o);
    e.n_z = static_cast<int16_t>(c.n_z);
    from_real(z, c.n_z, e.z_o);
    e.n_ys = static_cast<int16_t>(c.n_ys);
    held(o, SPO_CH_SLOW, c.n_ys, e.ys_held, &e.yos_held);
    e.n_yf = static_cast<int16_t>(c.n_yf);
    held(o, SPO_CH_FAST, c.n_yf, e.yf_held, &e.yof_held);
    e.n_u = static_cast<int16_t>(c.n_u);
    held(o, SPO_CH_INPUT, c.n_u, e.u_held, nullptr);
    spo_diag_t d;
    if (spo_get_diag(o, &d) != SPO_OK) throw HarnessError("firmware: spo_get_diag failed");
    e.fw_t_us = d.t_us;
    e.accepted = static_cast<int64_t>(d.accepted);
    e.rejected_node = static_cast<int64_t>(d.rejected_node);
    e.rejected_length = static_cast<int64_t>(d.rejected_length);
    e.rejected_nonfinite = static_cast<int64_t>(d.rejected_nonfinite);
    e.rejected_stale = static_cast<int64_t>(d.rejected_stale);
    e.queue_overflows = static_cast<int64_t>(d.queue_overflows);
    e.saturations = static_cast<int64_t>(d.saturations);
    e.mati_exceeded_mask = static_cast<int32_t>(d.mati_exceeded_mask);
    e.last_error = static_cast<int32_t>(d.last_error);
    e.rejected_range = static_cast<int64_t>(d.rejected_range);
    e.divergences = static_cast<int64_t>(d.divergences);
    e.fw_diverged = d.diverged != 0u ? 1 : 0;
    e.mati_channel_mask = static_cast<int32_t>(d.mati_channel_mask);
    e.harness_saturations = static_cast<int64_t>(harness_saturations_);
}

}  // namespace spoh
