/*
 * spo — the float32 backend of spo_arith.h: IEEE-754 binary32 with a fused
 * multiply-add where the target has one, no <math.h>.
 */
#ifndef SPO_SRC_SPO_ARITH_F32_H
#define SPO_SRC_SPO_ARITH_F32_H

#ifndef SPO_SRC_SPO_ARITH_H
#error "included by spo_arith.h, which defines spo_num_t first"
#endif

typedef float spo_step_t; /* Euler step in seconds */

static inline spo_acc_t spo_s_acc_zero(void) { return 0.0f; }

static inline spo_acc_t spo_s_acc_add(spo_num_t *num, spo_acc_t a, spo_acc_t b)
{
    (void)num;
    return a + b;
}

/* acc + c * s, fused (one rounding) where the FPU has a fused multiply-add
 * (Cortex-M4F VFMA: one instruction instead of VMUL + VADD), else two
 * roundings. Either is within the error the float tests allow.
 * -DSPO_FORCE_FMAF=1 fuses on any GCC target, through libm's fmaf where the
 * host has no FMA instruction (link -lm): with -ffp-contract=off such a
 * host build rounds exactly where the M4F build does, which is what the
 * processor-in-the-loop replay compares bit for bit (docs/firmware.md). */
#if defined(__GNUC__) && (defined(__ARM_FEATURE_FMA) || defined(__FMA__) || \
                          (defined(SPO_FORCE_FMAF) && SPO_FORCE_FMAF))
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

/* a[r] += p_r . x over `cols` columns for the four rows r = 0..3: each x[j]
 * is loaded once per four products and the four sums stay in FPU
 * registers. On an ARMv7E-M FPU (Cortex-M4F/M7) two columns per iteration
 * go through an assembly loop that loads each row's pair with one VLDMIA,
 * which C cannot express; it performs exactly the C loop's fused
 * multiply-adds in the same order, so both give the same bits.
 * -DSPO_NO_ASM selects the C loop. a[r] = a_in[r] + p_r . x (a may be a_in). */
static inline void spo_s_dot4(spo_num_t *num, spo_acc_t *a, const spo_acc_t *a_in,
                              const spo_coef_t *p0, const spo_coef_t *p1, const spo_coef_t *p2,
                              const spo_coef_t *p3, const spo_real_t *x, size_t cols, int sat)
{
    float a0 = a_in[0], a1 = a_in[1], a2 = a_in[2], a3 = a_in[3];
    size_t n = cols;
    (void)num;
    (void)sat;
#if defined(__GNUC__) && defined(__ARM_ARCH_7EM__) && defined(__ARM_FP) && \
    defined(__ARM_FEATURE_FMA) && !defined(SPO_NO_ASM)
    if (n >= 2u) {
        size_t k = n / 2u;
        n -= 2u * k;
        __asm__ volatile("1:\n\t"
                         "vldmia %[x]!, {s0-s1}\n\t"
                         "vldmia %[p0]!, {s2-s3}\n\t"
                         "vldmia %[p1]!, {s4-s5}\n\t"
                         "vldmia %[p2]!, {s6-s7}\n\t"
                         "vldmia %[p3]!, {s8-s9}\n\t"
                         "vfma.f32 %[a0], s2, s0\n\t"
                         "vfma.f32 %[a1], s4, s0\n\t"
                         "vfma.f32 %[a2], s6, s0\n\t"
                         "vfma.f32 %[a3], s8, s0\n\t"
                         "vfma.f32 %[a0], s3, s1\n\t"
                         "vfma.f32 %[a1], s5, s1\n\t"
                         "vfma.f32 %[a2], s7, s1\n\t"
                         "vfma.f32 %[a3], s9, s1\n\t"
                         "subs %[k], %[k], #1\n\t"
                         "bne 1b"
                         : [a0] "+t"(a0), [a1] "+t"(a1), [a2] "+t"(a2), [a3] "+t"(a3),
                           [p0] "+r"(p0), [p1] "+r"(p1), [p2] "+r"(p2), [p3] "+r"(p3),
                           [x] "+r"(x), [k] "+r"(k)
                         :
                         : "s0", "s1", "s2", "s3", "s4", "s5", "s6", "s7", "s8", "s9", "cc",
                           "memory");
    }
#endif
    for (; n > 0u; n--) {
        const float v = *x++;
        a0 = SPO_FMAF(a0, *p0++, v);
        a1 = SPO_FMAF(a1, *p1++, v);
        a2 = SPO_FMAF(a2, *p2++, v);
        a3 = SPO_FMAF(a3, *p3++, v);
    }
    a[0] = a0;
    a[1] = a1;
    a[2] = a2;
    a[3] = a3;
}

static inline spo_acc_t spo_s_dot1(spo_num_t *num, spo_acc_t a, const spo_coef_t *p,
                                   const spo_real_t *x, size_t cols, int sat)
{
    (void)sat;
    return spo_s_dot(num, a, p, x, cols);
}

static inline spo_acc_t spo_s_acc_clamp62(spo_num_t *num, spo_acc_t acc)
{
    (void)num;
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
    const float inc = SPO_FMAF(-*comp, h, d);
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

/* `count` flow steps of n = 4 states (the paper example's size) with the
 * 16 coefficients t (row-major), the forcing g, the states w and their
 * carried rounding wc held in the FPU's 32 registers for all the steps,
 * where the general loops of spo.c reload them every step (Cortex-M4F: 50
 * instructions per step instead of 143 Euler, 125 exact; docs/firmware.md).
 * Each row's sum is formed column by column from g as spo_s_dot4 forms it,
 * every increment from the old w before any state moves, and each state is
 * updated by spo_s_euler (euler: w <- w + h (g + t w)) or spo_s_inc (exact:
 * w <- w + (g + t w)), so the bits are those of the general loops:
 * check_asm.py compares both in unicorn, -DSPO_NO_ASM selecting the general
 * loops. */
#if !defined(SPO_NO_ASM)
#define SPO_S_FLOW4 1
#define SPO_S_ROW4(d, k)                   \
    do {                                   \
        d = SPO_FMAF(g##k, t##k##0, w0);   \
        d = SPO_FMAF(d, t##k##1, w1);      \
        d = SPO_FMAF(d, t##k##2, w2);      \
        d = SPO_FMAF(d, t##k##3, w3);      \
    } while (0)
static inline void spo_s_flow4(spo_num_t *num, spo_real_t *w, spo_real_t *wc, const spo_acc_t *g,
                               const spo_coef_t *t, int euler, spo_step_t h, uint32_t count)
{
    float w0 = w[0], w1 = w[1], w2 = w[2], w3 = w[3];
    float c0 = wc[0], c1 = wc[1], c2 = wc[2], c3 = wc[3];
    const float g0 = g[0], g1 = g[1], g2 = g[2], g3 = g[3];
    const float t00 = t[0], t01 = t[1], t02 = t[2], t03 = t[3];
    const float t10 = t[4], t11 = t[5], t12 = t[6], t13 = t[7];
    const float t20 = t[8], t21 = t[9], t22 = t[10], t23 = t[11];
    const float t30 = t[12], t31 = t[13], t32 = t[14], t33 = t[15];
    for (; count > 0u; count--) {
        float d0, d1, d2, d3;
        SPO_S_ROW4(d0, 0);
        SPO_S_ROW4(d1, 1);
        SPO_S_ROW4(d2, 2);
        SPO_S_ROW4(d3, 3);
        if (euler) {
            w0 = spo_s_euler(num, w0, &c0, d0, h);
            w1 = spo_s_euler(num, w1, &c1, d1, h);
            w2 = spo_s_euler(num, w2, &c2, d2, h);
            w3 = spo_s_euler(num, w3, &c3, d3, h);
        } else {
            w0 = spo_s_inc(num, w0, &c0, d0, 0u);
            w1 = spo_s_inc(num, w1, &c1, d1, 0u);
            w2 = spo_s_inc(num, w2, &c2, d2, 0u);
            w3 = spo_s_inc(num, w3, &c3, d3, 0u);
        }
    }
    w[0] = w0;
    w[1] = w1;
    w[2] = w2;
    w[3] = w3;
    wc[0] = c0;
    wc[1] = c1;
    wc[2] = c2;
    wc[3] = c3;
}
#undef SPO_S_ROW4
#endif

/* IEEE-754 binary32: non-finite iff the exponent field is all ones. Done on
 * the bits so the library needs no <math.h>. */
static inline int spo_s_is_finite(spo_real_t v)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    return (bits & UINT32_C(0x7F800000)) != UINT32_C(0x7F800000);
}

static inline spo_real_t spo_s_half(spo_real_t v) { return v * 0.5f; }

/* |v| <= range for finite v (NaN compares false: not within). */
static inline int spo_s_within(spo_real_t v, spo_real_t range)
{
    return v <= range && v >= -range;
}

#endif /* SPO_SRC_SPO_ARITH_F32_H */
