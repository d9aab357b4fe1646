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
    Plant(const Design &d, std::vector<InputProfile> u, const Vec &x0, const Vec &z0);

    // Advance from the current time to t (>= current), stepping exactly to every breakpoint of u.
    void advance_to(double t);

    double t() const { return t_; }
    Vec x() const { return w_.head(nx_); }
    Vec z() const { return w_.tail(nz_); }
    Vec u(double t) const;
    Vec u_dot(double t) const;
    double u_dot_sup(double t) const;  // sup_{s <= t} |du/ds| (Euclidean over inputs, per-component sups)
    Vec y_s() const { return C1s_ * x(); }
    Vec y_f() const { return C2s_ * x() + C2f_ * z(); }

  private:
    void step(double dt);
    const Mat &flow(double dt);

    int nx_, nz_;
    Mat C1s_, C2s_, C2f_;
    std::vector<InputProfile> u_;
    Mat M_;  // augmented generator [[A, B c], [0, S]]
    std::vector<double> breaks_;
    std::map<long long, Mat> cache_;  // exp(M dt), keyed by dt in nanoseconds
    double t_ = 0;
    Vec w_;  // (x_p, z_p)
};

}  // namespace spoh
