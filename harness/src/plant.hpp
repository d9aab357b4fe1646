// The plant of eqn: plant, integrated exactly: between breakpoints of the
// input every profile is the output of a linear generator, so the augmented
// state (x_p, z_p, g) obeys a linear ODE whose flow is the matrix exponential
// (no step-size error, unlike the observer's Euler flow).
#pragma once

#include <map>
#include <vector>

#include "design.hpp"
#include "signals.hpp"

namespace spoh {

class Plant {
  public:
    // K (n_u x (n_x + n_z), or empty): state feedback u_s = r(t) - K (x_p, z_p)
    // with r the input profiles, a controller on the true state (the
    // observer is not in the loop); the closed loop A - B K is integrated
    // exactly like the open one.
    Plant(const Design &d, std::vector<InputProfile> u, const Vec &x0, const Vec &z0, const Mat &K = Mat());

    // Advance from the current time to t_us (>= current), stepping exactly to
    // every breakpoint of u.
    void advance_to(int64_t t_us);

    double t() const { return t_; }
    Eigen::VectorBlock<const Vec> x() const { return w_.head(nx_); }
    Eigen::VectorBlock<const Vec> z() const { return w_.tail(nz_); }
    // The input and its derivative at the plant's current time t.
    void u(double t, std::vector<double> &out) const;
    void u_dot(double t, std::vector<double> &out) const;
    // sup_{s <= t} |du/ds|: without feedback the profiles' own sups
    // (Euclidean over inputs, per-component sups); with feedback the running
    // maximum of |du/dt| over every instant the plant was advanced to.
    double u_dot_sup(double t) const;
    // y_ps = C1s x_p and y_pf = C2s x_p + C2f z_p into preallocated vectors.
    void y_s(Vec &out) const { out.noalias() = C1s_ * x(); }
    void y_f(Vec &out) const {
        out.noalias() = C2s_ * x();
        out.noalias() += C2f_ * z();
    }
    bool finite() const { return w_.allFinite(); }

  private:
    void step_to(double t1, double dt, int64_t dt_us);
    const Mat &flow_us(int64_t dt_us);
    const Mat &digit(int level, int d);
    const Mat &flow_s(double dt);

    void track_u_dot();

    int nx_, nz_;
    Mat C1s_, C2s_, C2f_;
    Mat A_cl_, B_, K_;  // closed loop A - B K, B of eqn: plant (fast rows / eps), feedback
    double u_dot_max_ = 0;
    mutable std::vector<double> r_, r_dot_;  // scratch
    std::vector<InputProfile> u_;
    Mat M_;  // augmented generator [[A, B c], [0, S]]
    // exp(M dt) for whole microseconds dt = sum_l d_l 64^l: the product of
    // exp(M d_l 64^l us) (each made once from the powers exp(M 2^k us)),
    // cached per dt with a bounded cache whose content does not depend on
    // its history.
    std::vector<Mat> pow2_;
    std::vector<std::vector<Mat>> digits_;
    std::map<int64_t, Mat> cache_us_;
    std::map<long long, Mat> cache_s_;  // steps to or from a breakpoint, keyed by dt in nanoseconds
    double t_ = 0;
    int64_t t_us_ = 0;
    Vec w_;  // (x_p, z_p)
    Vec s_;  // augmented state (w, g) at the start of a step
};

}  // namespace spoh
