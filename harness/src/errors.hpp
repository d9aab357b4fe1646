// Error coordinates of the paper's section "Change of coordinates".
#pragma once

#include "design.hpp"

namespace spoh {

struct ErrorInputs {
    Vec x_p, z_p, u_s;     // plant
    Vec x_o, z_o;          // observer estimate
    Vec ys_held, yos_held, yf_held, yof_held, u_held;  // firmware held values
    Vec v1_held, v2_held;  // noise contained in the held outputs (v-hat)
};

struct ErrorCoords {
    Vec delta_x, delta_z, e_ys, e_us, e_f, delta_y;
    double xi_norm = 0;
};

class ErrorModel {
  public:
    explicit ErrorModel(const Design &d);
    ErrorCoords compute(const ErrorInputs &in) const;
    // The same into `out`, whose vectors keep their storage from one call to
    // the next (no allocation once sized: one record per recording instant).
    void compute(const ErrorInputs &in, ErrorCoords &out) const;
    // Hbar(delta_x, e_ys, e_us, v-hat) as printed in "Change of coordinates".
    Vec hbar(const Vec &delta_x, const Vec &e_ys, const Vec &e_us, const Vec &v1_hat, const Vec &v2_hat) const;
    void hbar(const Vec &delta_x, const Vec &e_ys, const Vec &e_us, const Vec &v1_hat, const Vec &v2_hat, Vec &out) const;

  private:
    Design d_;
    Mat A11f_inv_;  // (A22 - L2f C2f)^{-1}, eqn: A11f - Observer
    Mat Kx_;        // A21 - L2s C1s - L2f C2s
    mutable Vec s1_, s2_, s3_, s4_;  // scratch of compute(in, out) and hbar(..., out)
};

}  // namespace spoh
