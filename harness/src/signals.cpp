#include "signals.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace spoh {
namespace {
uint64_t splitmix(uint64_t &x) {
    uint64_t z = (x += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}
uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
}  // namespace

Rng::Rng(uint64_t seed) {
    uint64_t x = seed;
    for (auto &s : s_) s = splitmix(x);
}

uint64_t Rng::next() {
    const uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
}

double Rng::uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
double Rng::uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
double Rng::gaussian() {
    const double u1 = 1.0 - uniform();  // (0, 1]
    const double u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}
uint64_t Rng::derive(uint64_t seed, uint64_t stream) {
    uint64_t x = seed ^ (stream * 0xd1b54a32d192ed03ULL);
    return splitmix(x);
}

double InputProfile::value(double t) const {
    switch (kind) {
        case kConstant: return value_;
        case kRamp: return a * t + b;
        case kSinusoid: return offset + amplitude * std::sin(omega * t + phase);
        case kRateLimitedStep: {
            if (t <= t_step) return initial;
            const double dir = final_ >= initial ? 1.0 : -1.0;
            const double u = initial + dir * rate * (t - t_step);
            return dir > 0 ? std::min(u, final_) : std::max(u, final_);
        }
        case kTriangle: {
            const double p = t / period - std::floor(t / period);
            return offset + amplitude * (p < 0.5 ? 2 * p : 2 - 2 * p);
        }
    }
    return 0;
}

double InputProfile::derivative(double t) const {
    switch (kind) {
        case kConstant: return 0;
        case kRamp: return a;
        case kSinusoid: return amplitude * omega * std::cos(omega * t + phase);
        case kRateLimitedStep: {
            const double t_end = t_step + std::fabs(final_ - initial) / rate;
            if (t < t_step || t >= t_end) return 0;
            return final_ >= initial ? rate : -rate;
        }
        case kTriangle: {
            const double p = t / period - std::floor(t / period);
            return (p < 0.5 ? 2 : -2) * amplitude / period;
        }
    }
    return 0;
}

double InputProfile::derivative_sup(double t) const {
    switch (kind) {
        case kConstant: return 0;
        case kRamp: return std::fabs(a);
        case kSinusoid: {
            // |A w cos(w s + phase)| reaches its sup within half a period.
            if (omega == 0) return 0;
            if (std::fabs(omega) * t >= M_PI) return std::fabs(amplitude * omega);
            double m = 0;
            const int n = 256;
            for (int i = 0; i <= n; ++i) m = std::max(m, std::fabs(derivative(t * i / n)));
            return m;
        }
        case kRateLimitedStep: return (t >= t_step && final_ != initial) ? rate : 0;
        case kTriangle: return 2 * std::fabs(amplitude) / period;
    }
    return 0;
}

Mat InputProfile::S() const {
    if (kind == kSinusoid) {
        Mat s = Mat::Zero(3, 3);
        s(1, 2) = omega;
        s(2, 1) = -omega;
        return s;
    }
    Mat s = Mat::Zero(2, 2);
    s(0, 1) = 1;
    return s;
}

void InputProfile::g(double t0, double t1, double *out) const {
    if (kind == kSinusoid) {
        out[0] = offset;
        out[1] = amplitude * std::sin(omega * t0 + phase);
        out[2] = amplitude * std::cos(omega * t0 + phase);
        return;
    }
    out[0] = value(t0);
    // A triangle's slope is read inside the segment: t0 may sit on a corner.
    out[1] = derivative(kind == kTriangle ? 0.5 * (t0 + t1) : t0);
}

Eigen::RowVectorXd InputProfile::c() const {
    Eigen::RowVectorXd r = Eigen::RowVectorXd::Zero(gen_dim());
    r(0) = 1;
    if (kind == kSinusoid) r(1) = 1;
    return r;
}

double InputProfile::next_break(double t) const {
    constexpr double kNone = std::numeric_limits<double>::infinity();
    if (kind == kRateLimitedStep) {
        const double t_end = t_step + std::fabs(final_ - initial) / rate;
        if (t_step > t) return t_step;
        return t_end > t ? t_end : kNone;
    }
    if (kind == kTriangle) {
        // Corners every half period; one within 0.1 us of t (rounding: the
        // plant's instants are whole microseconds) is t itself.
        const double h = 0.5 * period;
        double corner = h * (std::floor(t / h) + 1);
        while (corner <= t + 1e-7) corner += h;
        return corner;
    }
    return kNone;
}

double NoiseModel::sample(double t, Rng &rng) const {
    switch (kind) {
        case kNone: return 0;
        case kSinusoid: return amplitude * std::sin(omega * t + phase);
        case kUniform: return rng.uniform(-bound, bound);
        case kGaussian: return std::clamp(sigma * rng.gaussian(), -clip, clip);
    }
    return 0;
}

}  // namespace spoh
