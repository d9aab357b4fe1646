#include "plant.hpp"

#include <algorithm>
#include <cmath>
#include <unsupported/Eigen/MatrixFunctions>

namespace spoh {

Plant::Plant(const Design &d, std::vector<InputProfile> u, const Vec &x0, const Vec &z0)
    : nx_(d.n_x()), nz_(d.n_z()), C1s_(d.C1s), C2s_(d.C2s), C2f_(d.C2f), u_(std::move(u)) {
    if (static_cast<int>(u_.size()) != d.n_u()) throw HarnessError("plant: wrong number of input profiles");
    if (x0.size() != nx_ || z0.size() != nz_) throw HarnessError("plant: initial state has the wrong size");
    const int n = nx_ + nz_;
    // eqn: plant with the fast rows divided by epsilon.
    Mat A(n, n), B(n, d.n_u());
    A << d.A11, d.A12, d.A21 / d.epsilon, d.A22 / d.epsilon;
    B << d.B1, d.B2 / d.epsilon;
    int ng = 0;
    for (const auto &p : u_) ng += p.gen_dim();
    M_ = Mat::Zero(n + ng, n + ng);
    M_.topLeftCorner(n, n) = A;
    int off = n;
    for (size_t j = 0; j < u_.size(); ++j) {
        const int gd = u_[j].gen_dim();
        M_.block(0, off, n, gd) = B.col(static_cast<Eigen::Index>(j)) * u_[j].c();
        M_.block(off, off, gd, gd) = u_[j].S();
        off += gd;
        for (double b : u_[j].breakpoints()) breaks_.push_back(b);
    }
    std::sort(breaks_.begin(), breaks_.end());
    w_.resize(n);
    w_ << x0, z0;
}

const Mat &Plant::flow(double dt) {
    const long long key = std::llround(dt * 1e9);
    auto it = cache_.find(key);
    if (it != cache_.end()) return it->second;
    if (cache_.size() > 4096) cache_.clear();  // random timing: bounded memory
    Mat e = (M_ * dt).exp();
    return cache_.emplace(key, std::move(e)).first->second;
}

void Plant::step(double dt) {
    if (dt <= 0) return;
    const int n = nx_ + nz_;
    Vec s(M_.rows());
    s.head(n) = w_;
    int off = n;
    for (const auto &p : u_) {
        s.segment(off, p.gen_dim()) = p.g(t_);
        off += p.gen_dim();
    }
    const Mat &E = flow(dt);
    w_ = E.topRows(n) * s;
    t_ += dt;
}

void Plant::advance_to(double t) {
    if (t < t_ - 1e-12) throw HarnessError("plant: cannot step back in time");
    for (double b : breaks_) {
        if (b > t_ && b < t) step(b - t_);
    }
    step(t - t_);
    t_ = t;
}

Vec Plant::u(double t) const {
    Vec v(static_cast<Eigen::Index>(u_.size()));
    for (size_t j = 0; j < u_.size(); ++j) v(static_cast<Eigen::Index>(j)) = u_[j].value(t);
    return v;
}

Vec Plant::u_dot(double t) const {
    Vec v(static_cast<Eigen::Index>(u_.size()));
    for (size_t j = 0; j < u_.size(); ++j) v(static_cast<Eigen::Index>(j)) = u_[j].derivative(t);
    return v;
}

double Plant::u_dot_sup(double t) const {
    double s = 0;
    for (const auto &p : u_) s += p.derivative_sup(t) * p.derivative_sup(t);
    return std::sqrt(s);
}

}  // namespace spoh
