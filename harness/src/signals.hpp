// Input profiles for u_s and measurement-noise models for v1, v2.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common.hpp"

namespace spoh {

// Deterministic pseudo-random numbers: splitmix64-seeded xoshiro256**, with
// our own uniform and Gaussian transforms so a seed gives the same draws with
// any standard library.
class Rng {
  public:
    explicit Rng(uint64_t seed);
    uint64_t next();
    double uniform();                       // [0, 1)
    double uniform(double lo, double hi);   // [lo, hi)
    double gaussian();                      // N(0, 1), Box-Muller
    static uint64_t derive(uint64_t seed, uint64_t stream);

  private:
    uint64_t s_[4];
};

// One component of u_s. Every profile is, piecewise between its breakpoints,
// the output u = c g of a linear generator g' = S g, so the plant can be
// discretised exactly with the augmented state (w, g).
struct InputProfile {
    enum Kind { kConstant, kRamp, kSinusoid, kRateLimitedStep, kTriangle } kind = kConstant;
    double value_ = 0;                                    // constant
    double a = 0, b = 0;                                  // ramp a t + b
    double amplitude = 0, omega = 0, phase = 0, offset = 0;  // offset + amplitude sin(omega t + phase)
    double initial = 0, final_ = 0, t_step = 0, rate = 1;    // rate-limited step
    double period = 1;  // triangle: offset + amplitude tri(t / period), tri rising 0 -> 1 -> 0

    double value(double t) const;
    double derivative(double t) const;
    int gen_dim() const { return kind == kSinusoid ? 3 : 2; }
    Mat S() const;                 // generator matrix on a segment
    // Generator state at t0 for the segment [t0, t1] between breakpoints (the
    // slope of a piecewise-linear profile is the one inside the segment, so a
    // t0 on a breakpoint is never read on the wrong side of it).
    void g(double t0, double t1, double *out) const;
    Eigen::RowVectorXd c() const;  // u = c g
    // The first instant after t where the derivative jumps (the plant steps to
    // it exactly); +inf if none.
    double next_break(double t) const;
    // sup over t >= 0 of |du/dt| up to time t.
    double derivative_sup(double t) const;
};

// One row of v1 or v2.
struct NoiseModel {
    enum Kind { kNone, kSinusoid, kUniform, kGaussian } kind = kNone;
    double amplitude = 0, omega = 0, phase = 0;  // amplitude sin(omega t + phase)
    double bound = 0;                            // uniform on [-bound, bound]
    double sigma = 0, clip = 0;                  // N(0, sigma^2) clipped to [-clip, clip]

    // Sensor noise at a sample instant; random kinds draw a fresh value.
    double sample(double t, Rng &rng) const;
    bool is_random() const { return kind == kUniform || kind == kGaussian; }
};

}  // namespace spoh
