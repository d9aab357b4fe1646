/*
 * spo — the fixed-point backend of spo_arith.h.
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
#ifndef SPO_SRC_SPO_ARITH_Q_H
#define SPO_SRC_SPO_ARITH_Q_H

#ifndef SPO_SRC_SPO_ARITH_H
#error "included by spo_arith.h, which defines spo_num_t first"
#endif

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

/* Exact 32 x 32 -> 64 bit unsigned product. ARMv6-M (Cortex-M0/M0+) has
 * only a 32-bit MULS, and GCC turns a 64-bit product into a call to
 * __aeabi_lmul (a 64 x 64 multiply); for the unsigned operands of
 * spo_s_euler four 16 x 16 products of the halves, inline, are cheaper
 * (paper example, Euler step: 1405 instructions against 1547). Elsewhere the
 * compiler's widening multiply (UMULL, one instruction on ARMv7-M). */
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

/* c * s as the two's complement bit pattern of the exact int64 product
 * (|c s| <= 2^62; the conversion to uint64 is modular, so defined). The
 * compiler's signed product (SMULL on ARMv7-M, __aeabi_lmul on ARMv6-M)
 * measured cheaper than the halves above plus sign corrections on both. */
static inline uint64_t spo_smul32(int32_t c, int32_t s)
{
    return (uint64_t)((int64_t)c * (int64_t)s);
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
    return spo_s_acc_add(num, acc, (int64_t)c * (int64_t)s);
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
 * being below 2^63 it is the exact result.
 *
 * On ARMv6-M the loop is written in assembly (27 instructions per product
 * and sum instead of about 50 from C): with a = ah 2^16 + al, b = bh 2^16 +
 * bl (ah, bh signed, al, bl unsigned 16-bit), a b = ah bh 2^32 + (ah bl +
 * al bh) 2^16 + al bl, where each of the four 16 x 16 products fits 32 bits;
 * the two middle ones are added as sign-extended 48-bit values. The result
 * is the same modular sum as the C loop, which -DSPO_NO_ASM selects and
 * size-optimised builds (-Os, where GCC cannot spare the eight low
 * registers the loop needs) use. */
static inline spo_acc_t spo_s_dot(spo_num_t *num, spo_acc_t acc, const spo_coef_t *r,
                                  const spo_real_t *v, size_t n)
{
    uint64_t a = (uint64_t)acc;
    (void)num;
#if defined(__GNUC__) && defined(__ARM_ARCH_6M__) && !defined(__OPTIMIZE_SIZE__) && \
    !defined(SPO_NO_ASM)
    if (n > 0u) {
        uint32_t lo = (uint32_t)a, hi = (uint32_t)(a >> 32), t;
        const spo_coef_t *end = r + n;
        /* GCC emits Thumb-1 inline assembly in divided syntax: switch. */
        __asm__ volatile(".syntax unified\n\t"
                         "1:\n\t"
                         "ldmia %[r]!, {r4}\n\t"
                         "ldmia %[v]!, {r5}\n\t"
                         "asrs r6, r4, #16\n\t"
                         "uxth r4, r4\n\t"
                         "asrs r7, r5, #16\n\t"
                         "uxth r5, r5\n\t"
                         "mov %[t], r6\n\t"
                         "muls r6, r7\n\t"
                         "adds %[hi], %[hi], r6\n\t"
                         "muls r7, r4\n\t"
                         "muls r4, r5\n\t"
                         "mov r6, %[t]\n\t"
                         "muls r5, r6\n\t"
                         "movs r6, #0\n\t"
                         "adds %[lo], %[lo], r4\n\t"
                         "adcs %[hi], r6\n\t"
                         "lsls r6, r5, #16\n\t"
                         "asrs r5, r5, #16\n\t"
                         "adds %[lo], %[lo], r6\n\t"
                         "adcs %[hi], r5\n\t"
                         "lsls r6, r7, #16\n\t"
                         "asrs r7, r7, #16\n\t"
                         "adds %[lo], %[lo], r6\n\t"
                         "adcs %[hi], r7\n\t"
                         "cmp %[r], %[end]\n\t"
                         "bne 1b\n\t"
                         ".syntax divided"
                         : [r] "+l"(r), [v] "+l"(v), [lo] "+l"(lo), [hi] "+l"(hi),
                           [t] "=&h"(t) /* scratch: a high register */
                         : [end] "h"(end)
                         : "r4", "r5", "r6", "r7", "cc", "memory");
        a = ((uint64_t)hi << 32) | lo;
    }
#else
    {
        size_t k;
        for (k = 0; k < n; k++) {
            a += spo_smul32(r[k], v[k]);
        }
    }
#endif
    return spo_s_from_bits(a);
}

/* a[r] = a_in[r] + p_r . x over `cols` columns for the four rows r = 0..3
 * (a may be a_in), one row at a time (on a Cortex-M0+ one int64 accumulator already takes two of the
 * eight low registers); `sat` selects the saturating sums (Euler) or the
 * plain ones of spo_s_dot (exact tables, rows bounded by spo_init). */
static inline void spo_s_dot4(spo_num_t *num, spo_acc_t *a, const spo_acc_t *a0,
                              const spo_coef_t *p0, const spo_coef_t *p1, const spo_coef_t *p2,
                              const spo_coef_t *p3, const spo_real_t *x, size_t cols, int sat)
{
    if (sat) {
        a[0] = spo_s_dot_sat(num, a0[0], p0, x, cols);
        a[1] = spo_s_dot_sat(num, a0[1], p1, x, cols);
        a[2] = spo_s_dot_sat(num, a0[2], p2, x, cols);
        a[3] = spo_s_dot_sat(num, a0[3], p3, x, cols);
    } else {
        a[0] = spo_s_dot(num, a0[0], p0, x, cols);
        a[1] = spo_s_dot(num, a0[1], p1, x, cols);
        a[2] = spo_s_dot(num, a0[2], p2, x, cols);
        a[3] = spo_s_dot(num, a0[3], p3, x, cols);
    }
}

static inline spo_acc_t spo_s_dot1(spo_num_t *num, spo_acc_t a, const spo_coef_t *p,
                                   const spo_real_t *x, size_t cols, int sat)
{
    return sat ? spo_s_dot_sat(num, a, p, x, cols) : spo_s_dot(num, a, p, x, cols);
}

/* acc clamped to [-2^62, 2^62] (counted): the forcing of a bounded Euler row. */
static inline spo_acc_t spo_s_acc_clamp62(spo_num_t *num, spo_acc_t acc)
{
    const int64_t lim = INT64_C(1) << 62;
    if (acc > lim || acc < -lim) {
        spo_num_sat(num);
        return (acc > 0) ? lim : -lim;
    }
    return acc;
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
 * The exact product P = |d| h (< 2^94) is formed as three 32-bit words from
 * the two products of h with the halves of |d| (spo_umul32: no 64 x 64
 * multiply, no 64-bit variable shift, which the Cortex-M0+ lacks). With
 * S = 31 + q_coef = 32 + t, t = q_coef - 1 in 0..29:
 *   integer part  I = P >> S            (the words p2:p1 shifted by t)
 *   fraction      F = (P mod 2^S) >> q_coef  (31 bits: Q31 of an LSB, truncated)
 * Then with r = +/-F + *comp (|r| < 1.5 2^31) the step is I +/- k, where
 * k = round(r / 2^31) in {-1, 0, 1} (ties away from zero), and the new
 * residue is r - k 2^31. I >= 2^32 saturates whatever s is; otherwise
 * s +/- I + k is formed in int64. The state saturates to int32 (counted);
 * the residue of a saturated state is cleared. */
static inline spo_real_t spo_s_euler(spo_num_t *num, spo_real_t s, spo_real_t *comp, spo_acc_t d,
                                     spo_step_t h)
{
    const uint64_t mag = spo_s_mag64(d);
    const uint64_t lo = spo_umul32((uint32_t)mag, h);         /* b1:b0 */
    const uint64_t hi = spo_umul32((uint32_t)(mag >> 32), h); /* a1:a0 */
    const uint32_t p0 = (uint32_t)lo;
    const uint32_t p1 = (uint32_t)(lo >> 32) + (uint32_t)hi;
    const uint32_t p2 = (uint32_t)(hi >> 32) + ((p1 < (uint32_t)hi) ? 1u : 0u);
    const unsigned int t = num->q_coef - 1u;
    const uint32_t ih = (t == 0u) ? p2 : (p2 >> t);
    const uint32_t il = (t == 0u) ? p1 : ((p1 >> t) | (p2 << (32u - t)));
    const uint32_t f = ((t == 0u) ? 0u : ((p1 & ((UINT32_C(1) << t) - 1u)) << (31u - t))) |
                       (p0 >> (t + 1u));
    const int64_t r = ((d < 0) ? -(int64_t)f : (int64_t)f) + (int64_t)*comp;
    const int64_t one = INT64_C(1) << 31, half = INT64_C(1) << 30;
    const int64_t k = (r >= half) ? 1 : ((r <= -half) ? -1 : 0);
    const uint32_t sat_before = num->sat;
    spo_real_t out;
    if (ih != 0u) { /* |increment| >= 2^32 LSB: saturates */
        out = spo_s_clamp(num, d < 0, UINT64_C(1) << 32);
    } else {
        const int64_t next =
            ((d < 0) ? ((int64_t)s - (int64_t)il) : ((int64_t)s + (int64_t)il)) + k;
        out = spo_s_clamp(num, next < 0, spo_s_mag64(next));
    }
    *comp = (num->sat == sat_before) ? (spo_real_t)(r - k * one) : 0;
    return out;
}

/* Arithmetic (flooring) right shift of an int32 by 0..31, without the
 * implementation-defined shift of a negative value. */
static inline uint32_t spo_s_asr32(uint32_t x, unsigned int sh)
{
    return ((x & UINT32_C(0x80000000)) != 0u) ? ~(~x >> sh) : (x >> sh);
}

/* s + acc / 2^q with error feedback, for the exact flow: acc is the
 * increment in Q(q_sig + q) (int64, |acc| < 2^63), 1 <= q <= 62, *comp the
 * carried residue of s in units of 2^-31 LSB, -2^30 <= *comp < 2^30.
 *
 *   I = floor(acc / 2^q), F = acc - I 2^q in [0, 2^q),
 *   f = floor(F 2^31 / 2^q) in [0, 2^31)  (exact for q <= 31),
 *   r = f + *comp, k = (r >= 2^30), *comp' = r - k 2^31, s' = s + I + k,
 *
 * so s + *comp 2^-31 advances by acc / 2^q up to the truncation of f
 * (< 2^-31 LSB per update) and s stays within half an LSB of it. Formed on
 * the 32-bit halves of acc (the Cortex-M0+ has no 64-bit shifts): for
 * q >= 32, |I| < 2^31. The state saturates to int32 (counted; residue
 * cleared). */
static inline spo_real_t spo_s_inc(spo_num_t *num, spo_real_t s, spo_real_t *comp, spo_acc_t acc,
                                   unsigned int q)
{
    const uint64_t u = (uint64_t)acc;
    const uint32_t lo = (uint32_t)u, hi = (uint32_t)(u >> 32);
    uint32_t f;
    int64_t next;
    int64_t r;
    if (q >= 32u) {
        const unsigned int sh = q - 32u; /* 0..30 */
        const uint32_t ih = spo_s_asr32(hi, sh); /* I, as int32 bits */
        const uint32_t fh = hi & ((UINT32_C(1) << sh) - 1u);
        f = (fh << (31u - sh)) | (lo >> (sh + 1u));
        next = (int64_t)s + (((ih & UINT32_C(0x80000000)) != 0u) ? -(int64_t)(~ih) - 1
                                                                 : (int64_t)ih);
    } else {
        /* I = acc >> q on 64 bits: high word asr q, low word funnelled */
        const uint32_t ih = spo_s_asr32(hi, q);
        const uint32_t il = (lo >> q) | (hi << (32u - q));
        const uint64_t iu = ((uint64_t)ih << 32) | il;
        f = (lo & ((UINT32_C(1) << q) - 1u)) << (31u - q);
        next = (int64_t)s + spo_s_from_bits(iu); /* |I| <= 2^62 */
    }
    r = (int64_t)f + (int64_t)*comp;
    if (r >= (INT64_C(1) << 30)) {
        r -= INT64_C(1) << 31;
        next += 1;
    }
    {
        const uint32_t sat_before = num->sat;
        const spo_real_t out = spo_s_clamp(num, next < 0, spo_s_mag64(next));
        *comp = (num->sat == sat_before) ? (spo_real_t)r : 0;
        return out;
    }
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

/* v / 2 (v > 0). */
static inline spo_real_t spo_s_half(spo_real_t v) { return (spo_real_t)(v / 2); }

/* |v| <= range (range > 0). */
static inline int spo_s_within(spo_real_t v, spo_real_t range)
{
    return spo_s_mag(v) <= (uint32_t)range;
}

#endif /* SPO_SRC_SPO_ARITH_Q_H */
