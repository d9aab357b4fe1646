#include "errors.hpp"

#include <cmath>

namespace spoh {

ErrorModel::ErrorModel(const Design &d) : d_(d) {}

// H-bar with the coefficients host_design computed (design.json `coords`,
// compiled in through spo_model.h): the one definition of H-bar is
// host_design.certificates.matrices.
Vec ErrorModel::hbar(const Vec &delta_x, const Vec &e_ys, const Vec &e_us, const Vec &v1_hat,
                     const Vec &v2_hat) const {
    Vec out;
    hbar(delta_x, e_ys, e_us, v1_hat, v2_hat, out);
    return out;
}

void ErrorModel::hbar(const Vec &delta_x, const Vec &e_ys, const Vec &e_us, const Vec &v1_hat, const Vec &v2_hat,
                      Vec &out) const {
    s4_ = e_ys + v1_hat;
    out.noalias() = d_.Hx * delta_x;
    out.noalias() += d_.Hys * s4_;
    out.noalias() += d_.Hv2 * v2_hat;
    out.noalias() += d_.Hus * e_us;
}

ErrorCoords ErrorModel::compute(const ErrorInputs &in) const {
    ErrorCoords e;
    compute(in, e);
    return e;
}

void ErrorModel::compute(const ErrorInputs &in, ErrorCoords &e) const {
    e.delta_x = in.x_o - in.x_p;
    e.delta_z = in.z_o - in.z_p;
    // eqn: ideal errors: e_ys = e_ps - e_os, e_ps = y-hat_ps - y_ps with the
    // noise-free held output y-hat_ps = (held noisy output) - v-hat_1.
    s1_.noalias() = d_.C1s * in.x_p;
    s2_.noalias() = d_.C1s * in.x_o;
    e.e_ys = ((in.ys_held - in.v1_held) - s1_) - (in.yos_held - s2_);
    e.e_us = in.u_held - in.u_s;  // eqn: real plant network-induced errors
    s1_.noalias() = d_.C2s * in.x_p;
    s1_.noalias() += d_.C2f * in.z_p;
    s2_.noalias() = d_.C2s * in.x_o;
    s2_.noalias() += d_.C2f * in.z_o;
    e.e_f = ((in.yf_held - in.v2_held) - s1_) - (in.yof_held - s2_);
    hbar(e.delta_x, e.e_ys, e.e_us, in.v1_held, in.v2_held, s1_);
    e.delta_y = e.delta_z - s1_;
    // |xi|_E, distance to the attractor E = {delta_x = 0, e_s = 0, delta_y = 0, e_f = 0}.
    e.xi_norm = std::sqrt(e.delta_x.squaredNorm() + e.e_ys.squaredNorm() + e.e_us.squaredNorm() +
                          e.delta_y.squaredNorm() + e.e_f.squaredNorm());
}

}  // namespace spoh
