#include "plant.hpp"

#include <algorithm>
#include <cmath>
#include <unsupported/Eigen/MatrixFunctions>

namespace spoh {

Plant::Plant(const Design &d, std::vector<InputProfile> u, const Vec &x0, const Vec &z0, const Mat &K)
    : nx_(d.n_x()), nz_(d.n_z()), C1s_(d.C1s), C2s_(d.C2s), C2f_(d.C2f), u_(std::move(u)) {
    if (static_cast<int>(u_.size()) != d.n_u()) throw HarnessError("plant: wrong number of input profiles");
    if (x0.size() != nx_ || z0.size() != nz_) throw HarnessError("plant: initial state has the wrong size");
    const int n = nx_ + nz_;
    if (K.size() != 0 && (K.rows() != d.n_u() || K.cols() != n)) {
        throw HarnessError("feedback is " + std::to_string(K.rows()) + "x" + std::to_string(K.cols()) + ", the design needs " +
                           std::to_string(d.n_u()) + "x" + std::to_string(n) + " (one row per input, one column per state x_p, z_p)");
    }
    // eqn: plant with the fast rows divided by epsilon.
    Mat A(n, n), B(n, d.n_u());
    A << d.A11, d.A12, d.A21 / d.epsilon, d.A22 / d.epsilon;
    B << d.B1, d.B2 / d.epsilon;
    B_ = B;
    K_ = K;
    A_cl_ = K.size() != 0 ? Mat(A - B * K) : A;
    int ng = 0;
    for (const auto &p : u_) ng += p.gen_dim();
    M_ = Mat::Zero(n + ng, n + ng);
    M_.topLeftCorner(n, n) = A_cl_;
    int off = n;
    for (size_t j = 0; j < u_.size(); ++j) {
        const int gd = u_[j].gen_dim();
        M_.block(0, off, n, gd) = B.col(static_cast<Eigen::Index>(j)) * u_[j].c();
        M_.block(off, off, gd, gd) = u_[j].S();
        off += gd;
    }
    w_.resize(n);
    w_ << x0, z0;
    s_.resize(n + ng);
    track_u_dot();
}

// exp(M a) exp(M b) = exp(M (a + b)): any whole number of microseconds from
// a few matrix exponentials, so random timing (thousands of distinct
// intervals) costs one or two products per new interval, not an exponential.
const Mat &Plant::digit(int level, int d) {
    if (static_cast<int>(digits_.size()) <= level) digits_.resize(static_cast<size_t>(level) + 1);
    std::vector<Mat> &row = digits_[static_cast<size_t>(level)];
    if (row.empty()) row.resize(64);
    Mat &t = row[static_cast<size_t>(d)];
    if (t.size() == 0) {
        for (int b = 0; b < 6; ++b) {
            if (((d >> b) & 1) == 0) continue;
            const size_t k = static_cast<size_t>(6 * level + b);
            while (pow2_.size() <= k) pow2_.push_back((M_ * (1e-6 * std::ldexp(1.0, static_cast<int>(pow2_.size())))).exp());
            t = t.size() == 0 ? pow2_[k] : (pow2_[k] * t).eval();
        }
    }
    return t;
}

const Mat &Plant::flow_us(int64_t dt_us) {
    auto it = cache_us_.find(dt_us);
    if (it != cache_us_.end()) return it->second;
    if (cache_us_.size() >= 4096) cache_us_.clear();  // bounded memory
    Mat e;
    for (int level = 0; (dt_us >> (6 * level)) != 0; ++level) {
        const int d = static_cast<int>((dt_us >> (6 * level)) & 63);
        if (d == 0) continue;
        const Mat &t = digit(level, d);
        e = e.size() == 0 ? t : (t * e).eval();
    }
    return cache_us_.emplace(dt_us, std::move(e)).first->second;
}

const Mat &Plant::flow_s(double dt) {
    const long long key = std::llround(dt * 1e9);
    auto it = cache_s_.find(key);
    if (it != cache_s_.end()) return it->second;
    if (cache_s_.size() >= 4096) cache_s_.clear();
    Mat e = (M_ * dt).exp();
    return cache_s_.emplace(key, std::move(e)).first->second;
}

// One exact step from t_ to t1 (= t_ + dt) inside a segment of every input;
// dt_us >= 0 when dt is that whole number of microseconds.
void Plant::step_to(double t1, double dt, int64_t dt_us) {
    if (dt > 0) {
        const int n = nx_ + nz_;
        s_.head(n) = w_;
        int off = n;
        for (const auto &p : u_) {
            p.g(t_, t1, s_.data() + off);
            off += p.gen_dim();
        }
        const Mat &E = dt_us >= 0 ? flow_us(dt_us) : flow_s(dt);
        w_.noalias() = E.topRows(n) * s_;
    }
    t_ = t1;
}

void Plant::advance_to(int64_t t_us) {
    if (t_us < t_us_) throw HarnessError("plant: cannot step back in time");
    const double t = us_to_s(t_us);
    bool split = false;
    for (;;) {
        double b = t;
        for (const auto &p : u_) b = std::min(b, p.next_break(t_));
        if (!(b < t)) break;
        step_to(b, b - t_, -1);
        split = true;
    }
    // Between whole microseconds the step is exact in integers, so equal
    // intervals give the same exponential however long the run.
    if (split) step_to(t, t - t_, -1);
    else step_to(t, us_to_s(t_us - t_us_), t_us - t_us_);
    t_us_ = t_us;
    track_u_dot();
}

void Plant::track_u_dot() {
    if (K_.size() == 0) return;
    u_dot(t_, r_dot_);
    double s = 0;
    for (double v : r_dot_) s += v * v;
    u_dot_max_ = std::max(u_dot_max_, std::sqrt(s));
}

void Plant::u(double t, std::vector<double> &out) const {
    out.resize(u_.size());
    for (size_t j = 0; j < u_.size(); ++j) out[j] = u_[j].value(t);
    if (K_.size() == 0) return;
    for (size_t j = 0; j < u_.size(); ++j) out[j] -= K_.row(static_cast<Eigen::Index>(j)).dot(w_);
}

void Plant::u_dot(double t, std::vector<double> &out) const {
    out.resize(u_.size());
    for (size_t j = 0; j < u_.size(); ++j) out[j] = u_[j].derivative(t);
    if (K_.size() == 0) return;
    // u = r - K w, w' = A w + B u: u' = r' - K (A w + B u).
    u(t, r_);
    const Vec wdot = A_cl_ * w_ + B_ * (Eigen::Map<const Vec>(r_.data(), static_cast<Eigen::Index>(r_.size())) + K_ * w_);
    for (size_t j = 0; j < u_.size(); ++j) out[j] -= K_.row(static_cast<Eigen::Index>(j)).dot(wdot);
}

double Plant::u_dot_sup(double t) const {
    if (K_.size() != 0) return u_dot_max_;
    double s = 0;
    for (const auto &p : u_) s += p.derivative_sup(t) * p.derivative_sup(t);
    return std::sqrt(s);
}

}  // namespace spoh
