/*
 * spo — private scalar operations behind spo_scalar.h.
 *
 * The observer calls only these operations, so one source serves both
 * numeric builds. Every fixed-point routine states its scaling, rounding
 * and saturation; a saturation increments num->sat, which the caller folds
 * into the diagnostics counter (no hidden state: the context lives on the
 * caller's stack).
 *
 * Fixed point (SPO_FIXED=1):
 *   real  int32 Q(q_sig)          coef int32 Q(q_coef)
 *   acc   int64 Q(q_sig + q_coef) — exact product of coef x real
 *   step  uint32 Q31 seconds (0 < h <= 1 s)
 *   comp  int32 rounding residue of a state, units of 2^-31 LSB
 * Rounding is to nearest, ties away from zero, everywhere a result loses
 * bits. Saturation clamps to the destination type's range and is counted.
 * No floating point is used; the operations are plain integer arithmetic
 * on magnitudes so that no signed overflow or negative shift can happen.
 */
#ifndef SPO_SRC_SPO_ARITH_H
#define SPO_SRC_SPO_ARITH_H

#include <stdint.h>
#include <string.h>

#include "spo/spo_scalar.h"

/* Per-call numeric context (on the caller's stack). */
typedef struct {
    uint8_t q_sig;  /* fractional bits of reals (fixed build) */
    uint8_t q_coef; /* fractional bits of coefficients (fixed build) */
    uint32_t sat;   /* saturations during this call */
} spo_num_t;

static inline void spo_num_sat(spo_num_t *num)
{
    if (num->sat != UINT32_MAX) {
        num->sat++;
    }
}

#if defined(SPO_FIXED) && SPO_FIXED

typedef uint32_t spo_step_t; /* Euler step h in Q31 seconds */

/* 2^51 / 1e6 rounded: h_q31 = round(dt_us * 2^31 / 1e6) without division,
 * as (dt_us * SPO_US_TO_Q51 + 2^19) >> 20. Relative error of the constant
 * 1.4e-10; dt_us <= 1e6 keeps the product below 2^52. */
#define SPO_US_TO_Q51 UINT64_C(2251799814)

static inline spo_acc_t spo_s_acc_zero(void) { return 0; }

/* Saturating int64 addition (result Q(q_sig+q_coef), same as inputs). */
static inline spo_acc_t spo_s_acc_add(spo_num_t *num, spo_acc_t a, spo_acc_t b)
{
    if (b > 0 && a > INT64_MAX - b) {
        spo_num_sat(num);
        return INT64_MAX;
    }
    if (b < 0 && a < INT64_MIN - b) {
        spo_num_sat(num);
        return INT64_MIN;
    }
    return a + b;
}

/* Exact 32 x 32 -> 64 bit products. ARMv6-M (Cortex-M0/M0+) has only a
 * 32-bit MULS, and GCC turns a 64-bit product into a call to __aeabi_lmul
 * (a 64 x 64 multiply); four 16 x 16 products of the halves are cheaper and
 * inline. Elsewhere the compiler's own widening multiply (UMULL / SMULL, one
 * instruction on ARMv7-M) is used. All arithmetic is on unsigned values, so
 * nothing is implementation-defined; the signed product is the unsigned one
 * minus the two's complement corrections, modulo 2^64. */
static inline uint64_t spo_umul32(uint32_t a, uint32_t b)
{
#if defined(__ARM_ARCH_6M__)
    const uint32_t al = a & 0xFFFFu, ah = a >> 16, bl = b & 0xFFFFu, bh = b >> 16;
    const uint32_t ll = al * bl, lh = al * bh, hl = ah * bl;
    const uint32_t mid = lh + hl; /* may carry out of 32 bits */
    const uint32_t carry = (mid < lh) ? 0x10000u : 0u;
    const uint32_t lo = ll + (mid << 16);
    const uint32_t hi = ah * bh + (mid >> 16) + carry + ((lo < ll) ? 1u : 0u);
    return ((uint64_t)hi << 32) | lo;
#else
    return (uint64_t)a * b;
#endif
}

/* c * s as the two's complement bit pattern of the exact int64 product. */
static inline uint64_t spo_smul32(int32_t c, int32_t s)
{
    const uint32_t uc = (uint32_t)c, us = (uint32_t)s;
    uint64_t p = spo_umul32(uc, us);
    if (c < 0) {
        p -= (uint64_t)us << 32;
    }
    if (s < 0) {
        p -= (uint64_t)uc << 32;
    }
    return p;
}

/* Two's complement bits -> int64 without implementation-defined conversion. */
static inline int64_t spo_s_from_bits(uint64_t v)
{
    return (v <= (uint64_t)INT64_MAX) ? (int64_t)v : -(int64_t)(UINT64_MAX - v) - 1;
}

/* acc + c * s. The product of two int32 is exact in int64 (|c s| <= 2^62);
 * the addition saturates (counted). */
static inline spo_acc_t spo_s_mac(spo_num_t *num, spo_acc_t acc, spo_coef_t c, spo_real_t s)
{
    return spo_s_acc_add(num, acc, spo_s_from_bits(spo_smul32(c, s)));
}

/* acc + sum_k r[k] v[k] with every addition saturating (counted): the Euler
 * flow's derivative, whose coefficients are not bounded by the configuration
 * checks (one Q format, any int32 value). */
static inline spo_acc_t spo_s_dot_sat(spo_num_t *num, spo_acc_t acc, const spo_coef_t *r,
                                      const spo_real_t *v, size_t n)
{
    size_t k;
    for (k = 0; k < n; k++) {
        acc = spo_s_mac(num, acc, r[k], v[k]);
    }
    return acc;
}

/* acc + sum_k r[k] v[k] without saturation checks, for the exact flow's
 * tables: spo_init requires sum_k |r[k]| <= 2^32 - 1 over a whole table row
 * (Psi and G together), so with |v[k]| <= 2^31 the row's sum stays below
 * 2^63 in magnitude. The sum is formed modulo 2^64 (defined behaviour);
 * being below 2^63 it is the exact result. */
static inline spo_acc_t spo_s_dot(spo_num_t *num, spo_acc_t acc, const spo_coef_t *r,
                                  const spo_real_t *v, size_t n)
{
    uint64_t a = (uint64_t)acc;
    size_t k;
    (void)num;
    for (k = 0; k < n; k++) {
        a += spo_smul32(r[k], v[k]);
    }
    return spo_s_from_bits(a);
}

/* Clamp a signed magnitude to int32, counting saturation. */
static inline spo_real_t spo_s_clamp(spo_num_t *num, int neg, uint64_t mag)
{
    if (neg) {
        if (mag > UINT64_C(0x80000000)) {
            spo_num_sat(num);
            return INT32_MIN;
        }
        /* mag <= 2^31: -(mag) fits; form it without overflowing int32. */
        return (spo_real_t)(-(int64_t)mag);
    }
    if (mag > UINT64_C(0x7FFFFFFF)) {
        spo_num_sat(num);
        return INT32_MAX;
    }
    return (spo_real_t)mag;
}

static inline uint64_t spo_s_mag64(int64_t v)
{
    return (v < 0) ? (UINT64_C(0) - (uint64_t)v) : (uint64_t)v;
}

/* Q(q_sig+q_coef) int64 -> Q(q_sig) int32: drop q_coef bits rounding to
 * nearest (ties away from zero), saturate to int32. */
static inline spo_real_t spo_s_acc_to_real(spo_num_t *num, spo_acc_t acc)
{
    const uint64_t mag = spo_s_mag64(acc);
    const uint64_t half = UINT64_C(1) << (num->q_coef - 1u);
    /* mag <= 2^63 and half <= 2^29: the sum cannot wrap. */
    return spo_s_clamp(num, acc < 0, (mag + half) >> num->q_coef);
}

/* a - b in Q(q_sig), saturating to int32. */
static inline spo_real_t spo_s_sub(spo_num_t *num, spo_real_t a, spo_real_t b)
{
    const int64_t d = (int64_t)a - (int64_t)b;
    return spo_s_clamp(num, d < 0, spo_s_mag64(d));
}

/* a + b in Q(q_sig), saturating to int32. */
static inline spo_real_t spo_s_add(spo_num_t *num, spo_real_t a, spo_real_t b)
{
    const int64_t d = (int64_t)a + (int64_t)b;
    return spo_s_clamp(num, d < 0, spo_s_mag64(d));
}

/* Euler step in seconds from microseconds, 0 < dt_us <= 1e6 (checked by
 * spo_init through max_step_us). Rounded to nearest; exact to 2^-31 s. */
static inline spo_step_t spo_s_step(uint32_t dt_us)
{
    return (spo_step_t)(((uint64_t)dt_us * SPO_US_TO_Q51 + (UINT64_C(1) << 19)) >> 20);
}

/* s + h * d with error feedback: d is the derivative in Q(q_sig+q_coef)
 * (int64), h in Q31 s, *comp the carried rounding residue of s in units of
 * 2^-31 LSB of Q(q_sig), |*comp| <= 2^30.
 *
 * Why the residue: a slow state whose per-step increment is a fraction of
 * an LSB would otherwise lose (or gain) up to half an LSB every step, all
 * with the same sign, and the slow error mode of the paper's observer is
 * nearly undamped, so that bias integrates (0.5 LSB x 2000 steps/s). With
 * the residue carried forward, s + *comp 2^-31 follows the exact Euler
 * recurrence up to 2^-31 LSB per step and s is within half an LSB of it.
 *
 * The exact increment |d| h / 2^S (S = 31 + q_coef, 32..61) is formed from
 * 32-bit halves of |d| so that no intermediate exceeds 2^64:
 *   |d| = dh 2^32 + dl,  A = dh h < 2^62,  B = dl h < 2^63
 *   Y = (A mod 2^(S-32)) 2^32 + B < 2^61 + 2^63
 *   integer part  I = (A >> (S-32)) + (Y >> S)       (<= 2^62 + 2^2)
 *   fraction      F = (Y mod 2^S) >> q_coef          (Q31 of an LSB, truncated)
 * Then with r = +/-F + *comp (|r| < 1.5 2^31) the step is I +/- k, where
 * k = round(r / 2^31) in {-1, 0, 1} (ties away from zero), and the new
 * residue is r - k 2^31. The state saturates to int32 (counted); the
 * residue of a saturated state is cleared. */
static inline spo_real_t spo_s_euler(spo_num_t *num, spo_real_t s, spo_real_t *comp, spo_acc_t d,
                                     spo_step_t h)
{
    const uint64_t mag = spo_s_mag64(d);
    const unsigned int shift = 31u + num->q_coef;
    const unsigned int hi_shift = shift - 32u;
    const uint64_t a = spo_umul32((uint32_t)(mag >> 32), h);
    const uint64_t b = spo_umul32((uint32_t)(mag & UINT64_C(0xFFFFFFFF)), h);
    const uint64_t y = ((a & ((UINT64_C(1) << hi_shift) - 1u)) << 32) + b;
    const uint64_t ipart = (a >> hi_shift) + (y >> shift);
    const int64_t fpart = (int64_t)((y & ((UINT64_C(1) << shift) - 1u)) >> num->q_coef);
    const int64_t r = ((d < 0) ? -fpart : fpart) + (int64_t)*comp;
    const int64_t one = INT64_C(1) << 31, half = INT64_C(1) << 30;
    const int64_t k = (r >= half) ? 1 : ((r <= -half) ? -1 : 0);
    /* ipart <= 2^62 + 4: s +/- ipart + k fits in int64. */
    const int64_t next =
        ((d < 0) ? ((int64_t)s - (int64_t)ipart) : ((int64_t)s + (int64_t)ipart)) + k;
    const uint32_t sat_before = num->sat;
    const spo_real_t out = spo_s_clamp(num, next < 0, spo_s_mag64(next));
    *comp = (num->sat == sat_before) ? (spo_real_t)(r - k * one) : 0;
    return out;
}

/* s + acc / 2^q with error feedback, for the exact flow: acc is the
 * increment in Q(q_sig + q) (int64, |acc| < 2^63), 1 <= q <= 62, *comp the
 * carried residue of s in units of 2^-31 LSB (|*comp| <= 2^30), as in
 * spo_s_euler. The integer part I = |acc| >> q (<= 2^62) moves the state;
 * the fraction, as 31 bits (truncated when q > 31, exact when q <= 31), plus
 * the residue is rounded to k in {-1, 0, 1} and the rest carried. The state
 * saturates to int32 (counted; residue cleared). */
static inline spo_real_t spo_s_inc(spo_num_t *num, spo_real_t s, spo_real_t *comp, spo_acc_t acc,
                                   unsigned int q)
{
    const uint64_t mag = spo_s_mag64(acc);
    const uint64_t ipart = mag >> q;
    const uint64_t frac = mag & ((UINT64_C(1) << q) - 1u);
    const int64_t f31 = (int64_t)((q >= 31u) ? (frac >> (q - 31u)) : (frac << (31u - q)));
    const int64_t r = ((acc < 0) ? -f31 : f31) + (int64_t)*comp;
    const int64_t one = INT64_C(1) << 31, half = INT64_C(1) << 30;
    const int64_t k = (r >= half) ? 1 : ((r <= -half) ? -1 : 0);
    const int64_t next =
        ((acc < 0) ? ((int64_t)s - (int64_t)ipart) : ((int64_t)s + (int64_t)ipart)) + k;
    const uint32_t sat_before = num->sat;
    const spo_real_t out = spo_s_clamp(num, next < 0, spo_s_mag64(next));
    *comp = (num->sat == sat_before) ? (spo_real_t)(r - k * one) : 0;
    return out;
}

/* |v| as an unsigned magnitude (|INT32_MIN| = 2^31 is representable). */
static inline uint32_t spo_s_mag(spo_real_t v)
{
    return (v < 0) ? (0u - (uint32_t)v) : (uint32_t)v;
}

/* Fixed-point values have no NaN/Inf. */
static inline int spo_s_is_finite(spo_real_t v)
{
    (void)v;
    return 1;
}

/* |v| <= range (range > 0). */
static inline int spo_s_within(spo_real_t v, spo_real_t range)
{
    return spo_s_mag(v) <= (uint32_t)range;
}

#else /* float32 */

typedef float spo_step_t; /* Euler step in seconds */

static inline spo_acc_t spo_s_acc_zero(void) { return 0.0f; }

static inline spo_acc_t spo_s_acc_add(spo_num_t *num, spo_acc_t a, spo_acc_t b)
{
    (void)num;
    return a + b;
}

/* acc + c * s, fused (one rounding) where the FPU has a fused multiply-add
 * (Cortex-M4F VFMA: one instruction instead of VMUL + VADD), else two
 * roundings. Either is within the error the float tests allow. */
#if defined(__GNUC__) && (defined(__ARM_FEATURE_FMA) || defined(__FMA__))
#define SPO_FMAF(acc, c, s) __builtin_fmaf((c), (s), (acc))
#else
#define SPO_FMAF(acc, c, s) ((acc) + (c) * (s))
#endif

static inline spo_acc_t spo_s_mac(spo_num_t *num, spo_acc_t acc, spo_coef_t c, spo_real_t s)
{
    (void)num;
    return SPO_FMAF(acc, c, s);
}

static inline spo_acc_t spo_s_dot(spo_num_t *num, spo_acc_t acc, const spo_coef_t *r,
                                  const spo_real_t *v, size_t n)
{
    size_t k;
    (void)num;
    for (k = 0; k < n; k++) {
        acc = SPO_FMAF(acc, r[k], v[k]);
    }
    return acc;
}

/* Float has no saturation: the same dot product. */
static inline spo_acc_t spo_s_dot_sat(spo_num_t *num, spo_acc_t acc, const spo_coef_t *r,
                                      const spo_real_t *v, size_t n)
{
    return spo_s_dot(num, acc, r, v, n);
}

static inline spo_real_t spo_s_acc_to_real(spo_num_t *num, spo_acc_t acc)
{
    (void)num;
    return acc;
}

static inline spo_real_t spo_s_sub(spo_num_t *num, spo_real_t a, spo_real_t b)
{
    (void)num;
    return a - b;
}

static inline spo_real_t spo_s_add(spo_num_t *num, spo_real_t a, spo_real_t b)
{
    (void)num;
    return a + b;
}

static inline spo_step_t spo_s_step(uint32_t dt_us) { return (float)dt_us * 1e-6f; }

/* s + h * d with Kahan compensation: *comp carries the low-order part lost
 * when the small increment h d is added to the larger s, for the same
 * reason as the fixed-point residue (slow modes integrate rounding bias).
 * Needs IEEE semantics: never build with -ffast-math, which would let the
 * compiler simplify the compensation (t - s) - inc to zero. */
static inline spo_real_t spo_s_euler(spo_num_t *num, spo_real_t s, spo_real_t *comp, spo_acc_t d,
                                     spo_step_t h)
{
    const float inc = h * d - *comp;
    const float t = s + inc;
    (void)num;
    *comp = (t - s) - inc;
    return t;
}

/* s + inc with Kahan compensation, for the exact flow (inc is already the
 * increment over the step); q is unused. */
static inline spo_real_t spo_s_inc(spo_num_t *num, spo_real_t s, spo_real_t *comp, spo_acc_t acc,
                                   unsigned int q)
{
    const float inc = acc - *comp;
    const float t = s + inc;
    (void)num;
    (void)q;
    *comp = (t - s) - inc;
    return t;
}

/* IEEE-754 binary32: non-finite iff the exponent field is all ones. Done on
 * the bits so the library needs no <math.h>. */
static inline int spo_s_is_finite(spo_real_t v)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    return (bits & UINT32_C(0x7F800000)) != UINT32_C(0x7F800000);
}

/* |v| <= range for finite v (NaN compares false: not within). */
static inline int spo_s_within(spo_real_t v, spo_real_t range)
{
    return v <= range && v >= -range;
}

#endif /* SPO_FIXED */

#endif /* SPO_SRC_SPO_ARITH_H */
