/*
 * Unit tests of the scalar operations (firmware/src/spo_arith.h). The
 * fixed-point routines are checked against exact 128-bit integer
 * arithmetic and against hand-worked values; the float build against IEEE
 * facts.
 */
#include <stdlib.h>
#include <string.h>

#include "spo_arith.h"
#include "spo_test_util.h"

#if SPO_TEST_FIXED

__extension__ typedef __int128 i128;

/* Exact round-half-away-from-zero of n / 2^s, then int32 clamp. */
static int64_t __attribute__((unused)) ref_round_shift(i128 n, unsigned s, int *sat)
{
    const i128 half = (i128)1 << (s - 1u);
    const i128 mag = (n < 0) ? -n : n;
    const i128 q = (mag + half) >> s;
    const i128 r = (n < 0) ? -q : q;
    *sat = 0;
    if (r > INT32_MAX) {
        *sat = 1;
        return INT32_MAX;
    }
    if (r < INT32_MIN) {
        *sat = 1;
        return INT32_MIN;
    }
    return (int64_t)r;
}

/* xorshift64*, seeded: deterministic pseudo-random test vectors */
static uint64_t rng_next(uint64_t *s)
{
    *s ^= *s >> 12;
    *s ^= *s << 25;
    *s ^= *s >> 27;
    return *s * UINT64_C(2685821657736338717);
}

static void acc_to_real_rounds_half_away_from_zero(void **state)
{
    spo_num_t num = {20u, 22u, 0u};
    (void)state;
    /* 2^22 units of Q42 = one Q20 LSB; 2^21 is exactly half an LSB */
    assert_int_equal(spo_s_acc_to_real(&num, INT64_C(3) << 21), 2);    /* 1.5 -> 2 */
    assert_int_equal(spo_s_acc_to_real(&num, -(INT64_C(3) << 21)), -2); /* -1.5 -> -2 */
    assert_int_equal(spo_s_acc_to_real(&num, (INT64_C(1) << 21) - 1), 0);
    assert_int_equal(spo_s_acc_to_real(&num, -((INT64_C(1) << 21) - 1)), 0);
    assert_int_equal(spo_s_acc_to_real(&num, INT64_C(5) << 22), 5);
    assert_int_equal(num.sat, 0u);
}

static void acc_to_real_saturates_and_counts(void **state)
{
    spo_num_t num = {20u, 22u, 0u};
    (void)state;
    assert_int_equal(spo_s_acc_to_real(&num, INT64_C(0x80000000) << 22), INT32_MAX);
    assert_int_equal(spo_s_acc_to_real(&num, INT64_MIN), INT32_MIN);
    assert_int_equal(spo_s_acc_to_real(&num, -(INT64_C(0x80000000) << 22)), INT32_MIN);
    assert_int_equal(num.sat, 2u); /* -2^31 exactly is representable */
}

static void mac_accumulates_exact_products_and_saturates(void **state)
{
    spo_num_t num = {20u, 22u, 0u};
    spo_acc_t acc = 0;
    (void)state;
    acc = spo_s_mac(&num, acc, INT32_MIN, INT32_MIN); /* 2^62 exact */
    assert_true(acc == (INT64_C(1) << 62));
    assert_int_equal(num.sat, 0u);
    acc = spo_s_mac(&num, acc, INT32_MIN, INT32_MIN); /* 2^63 overflows */
    assert_true(acc == INT64_MAX);
    assert_int_equal(num.sat, 1u);
    acc = spo_s_mac(&num, INT64_MIN + 5, 3, -2);
    assert_true(acc == INT64_MIN);
    assert_int_equal(num.sat, 2u);
}

static void sub_saturates_to_int32(void **state)
{
    spo_num_t num = {20u, 22u, 0u};
    (void)state;
    assert_int_equal(spo_s_sub(&num, 7, 10), -3);
    assert_int_equal(spo_s_sub(&num, INT32_MAX, -1), INT32_MAX);
    assert_int_equal(spo_s_sub(&num, INT32_MIN, 1), INT32_MIN);
    assert_int_equal(num.sat, 2u);
}

static void step_converts_microseconds_to_q31_seconds(void **state)
{
    uint32_t us;
    (void)state;
    assert_int_equal(spo_s_step(1000000u), UINT32_C(0x80000000)); /* 1 s */
    assert_int_equal(spo_s_step(500000u), UINT32_C(0x40000000));
    for (us = 1u; us <= 1000000u; us += 997u) {
        /* exact value us * 2^31 / 1e6, rounded: within half an LSB plus
         * the 1.4e-10 relative error of the constant */
        const double exact = (double)us * 2147.483648;
        assert_true(fabs((double)spo_s_step(us) - exact) <= 0.5 + exact * 2e-10);
    }
}

/* The error-feedback Euler update computed with exact 128-bit integers:
 * V = d h / 2^S + comp / 2^31 (in LSB), with the fraction of d h / 2^S
 * truncated to 31 bits; the state moves by round(V) (ties away from zero)
 * and the residue keeps V - round(V). */
static void ref_euler(int32_t s, int32_t comp, int64_t d, uint32_t h, unsigned qc, int64_t *out,
                      int32_t *comp_out, int *sat)
{
    const unsigned sh = 31u + qc;
    const i128 x = (i128)(d < 0 ? -(i128)d : (i128)d) * (i128)h;
    const i128 ip = x >> sh;
    const i128 fp = (x & (((i128)1 << sh) - 1)) >> qc;
    const i128 r = (d < 0 ? -fp : fp) + comp;
    const i128 one = (i128)1 << 31, half = (i128)1 << 30;
    const i128 k = (r >= half) ? 1 : (r <= -half ? -1 : 0);
    const i128 next = (i128)s + (d < 0 ? -ip : ip) + k;
    *sat = 0;
    if (next > INT32_MAX) {
        *out = INT32_MAX;
        *sat = 1;
    } else if (next < INT32_MIN) {
        *out = INT32_MIN;
        *sat = 1;
    } else {
        *out = (int64_t)next;
    }
    *comp_out = *sat ? 0 : (int32_t)(r - k * one);
}

static void euler_update_matches_exact_128_bit_arithmetic(void **state)
{
    uint64_t seed = UINT64_C(0x9E3779B97F4A7C15);
    int i;
    (void)state;
    for (i = 0; i < 200000; i++) {
        const unsigned qc = 1u + (unsigned)(rng_next(&seed) % 30u);
        spo_num_t num = {20u, (uint8_t)qc, 0u};
        const int32_t s = (int32_t)(uint32_t)rng_next(&seed);
        const int32_t comp0 = (int32_t)(rng_next(&seed) % (UINT64_C(1) << 31)) - (1 << 30);
        /* derivatives of every magnitude, including the extremes */
        const unsigned bits = (unsigned)(rng_next(&seed) % 63u);
        int64_t d = (int64_t)(rng_next(&seed) >> (63u - bits));
        const uint32_t h = spo_s_step(1u + (uint32_t)(rng_next(&seed) % 1000000u));
        int32_t comp = comp0, comp_ref;
        int64_t expect;
        int sat_ref;
        spo_real_t got;
        if (rng_next(&seed) & 1u) {
            d = -d;
        }
        if (i == 0) {
            d = INT64_MIN;
        }
        ref_euler(s, comp0, d, h, qc, &expect, &comp_ref, &sat_ref);
        got = spo_s_euler(&num, s, &comp, d, h);
        if ((int64_t)got != expect || comp != comp_ref || (num.sat != 0u) != (sat_ref != 0)) {
            print_error("s=%d comp=%d d=%lld h=%u qc=%u: got %d/%d want %lld/%d\n", s, comp0,
                        (long long)d, h, qc, got, comp, (long long)expect, comp_ref);
            fail();
        }
    }
}

static void euler_step_of_hand_example(void **state)
{
    /* x = 1.0 (Q20), derivative -2.0 (Q42), h = 0.5 ms: x + h f = 0.999 */
    spo_num_t num = {20u, 22u, 0u};
    const spo_real_t x = 1 << 20;
    const spo_acc_t f = -(INT64_C(2) << 42);
    spo_real_t comp = 0;
    /* h is 500 us rounded to Q31: 1073741.824 -> 1073742, so the exact
     * new value is 2^20 - 2 h_q31 2^20 / 2^31 = 1047527.42383 LSB */
    const double exact = 1048576.0 - 2.0 * 1073742.0 / 2048.0;
    (void)state;
    assert_int_equal(spo_s_step(500u), 1073742u);
    assert_int_equal(spo_s_euler(&num, x, &comp, f, spo_s_step(500u)), 1047527);
    assert_true(fabs((double)comp / 2147483648.0 - (exact - 1047527.0)) < 1e-9);
}

/* The point of the residue: increments smaller than half an LSB are not
 * lost. 0.3 LSB per step for 10000 steps must add up to 3000 LSB. */
static void euler_sub_lsb_increments_accumulate(void **state)
{
    spo_num_t num = {20u, 22u, 0u};
    spo_real_t s = 0, comp = 0;
    const spo_step_t h = spo_s_step(1000000u); /* 1 s: d in LSB/s x 2^22 */
    const spo_acc_t d = (spo_acc_t)(0.3 * (double)(1 << 22));
    int i;
    (void)state;
    for (i = 0; i < 10000; i++) {
        s = spo_s_euler(&num, s, &comp, d, h);
    }
    assert_true(abs(s - 3000) <= 1);
    for (i = 0; i < 10000; i++) {
        s = spo_s_euler(&num, s, &comp, -d, h);
    }
    assert_true(abs(s) <= 1);
}

/* The exact flow's increment with exact 128-bit integers: I = floor(acc /
 * 2^q), F = acc - I 2^q, f = floor(F 2^31 / 2^q), r = f + comp; one more
 * LSB when r >= 2^30 (and r - 2^31 kept), clamp to int32. */
static void ref_inc(int32_t s, int32_t comp, int64_t acc, unsigned q, int64_t *out,
                    int32_t *comp_out, int *sat)
{
    const i128 a = acc;
    i128 ip = a >> q; /* arithmetic shift of the compiler used for the tests: floor */
    i128 fp, r, next;
    if (a < 0 && (a & (((i128)1 << q) - 1)) != 0 && ip * ((i128)1 << q) > a) {
        ip -= 1; /* never taken with an arithmetic shift; kept to state the floor */
    }
    fp = a - ip * ((i128)1 << q);
    fp = (q >= 31u) ? (fp >> (q - 31u)) : (fp << (31u - q));
    r = fp + comp;
    next = (i128)s + ip;
    if (r >= ((i128)1 << 30)) {
        r -= (i128)1 << 31;
        next += 1;
    }
    *sat = 0;
    if (next > INT32_MAX) {
        *out = INT32_MAX;
        *sat = 1;
    } else if (next < INT32_MIN) {
        *out = INT32_MIN;
        *sat = 1;
    } else {
        *out = (int64_t)next;
    }
    *comp_out = *sat ? 0 : (int32_t)r;
}

static void exact_increment_matches_exact_128_bit_arithmetic(void **state)
{
    uint64_t seed = UINT64_C(0xD1B54A32D192ED03);
    int i;
    (void)state;
    for (i = 0; i < 200000; i++) {
        const unsigned q = 1u + (unsigned)(rng_next(&seed) % 62u);
        spo_num_t num = {20u, 22u, 0u};
        const int32_t s = (int32_t)(uint32_t)rng_next(&seed);
        const int32_t comp0 = (int32_t)(rng_next(&seed) % (UINT64_C(1) << 31)) - (1 << 30);
        const unsigned bits = (unsigned)(rng_next(&seed) % 63u);
        int64_t acc = (int64_t)(rng_next(&seed) >> (63u - bits)); /* |acc| < 2^63 */
        int32_t comp = comp0, comp_ref;
        int64_t expect;
        int sat_ref;
        spo_real_t got;
        if (rng_next(&seed) & 1u) {
            acc = -acc;
        }
        ref_inc(s, comp0, acc, q, &expect, &comp_ref, &sat_ref);
        got = spo_s_inc(&num, s, &comp, acc, q);
        if ((int64_t)got != expect || comp != comp_ref || (num.sat != 0u) != (sat_ref != 0)) {
            print_error("s=%d comp=%d acc=%lld q=%u: got %d/%d want %lld/%d\n", s, comp0,
                        (long long)acc, q, got, comp, (long long)expect, comp_ref);
            fail();
        }
        /* the residue invariant of the next call */
        assert_true(num.sat != 0u || (comp >= -(1 << 30) && comp < (1 << 30)));
    }
}

/* Sub-LSB increments of the exact flow accumulate instead of rounding away:
 * 3/8 LSB a thousand times moves the state by 375 LSB. */
static void exact_increment_keeps_sub_lsb_increments(void **state)
{
    spo_num_t num = {20u, 22u, 0u};
    spo_real_t s = 1000, comp = 0;
    int i;
    (void)state;
    for (i = 0; i < 1000; i++) {
        s = spo_s_inc(&num, s, &comp, (int64_t)3 << 37, 40u); /* 3 2^37 / 2^40 = 3/8 */
    }
    assert_int_equal(s, 1375);
}

/* The dot product of the exact flow (no saturation checks; rows bounded by
 * spo_init) and its products from 16-bit halves are the exact sums. */
static void unsaturated_dot_product_is_exact(void **state)
{
    uint64_t seed = UINT64_C(0x2545F4914F6CDD1D);
    int i;
    (void)state;
    for (i = 0; i < 100000; i++) {
        spo_num_t num = {20u, 22u, 0u};
        int32_t r[8], v[8];
        const size_t n = 1u + (size_t)(rng_next(&seed) % 8u);
        i128 want = 0;
        int64_t acc0;
        size_t k;
        uint64_t l1 = 0u;
        for (k = 0; k < n; k++) {
            r[k] = (int32_t)(uint32_t)rng_next(&seed);
            v[k] = (int32_t)(uint32_t)rng_next(&seed);
            if (rng_next(&seed) % 8u == 0u) {
                v[k] = (rng_next(&seed) & 1u) ? INT32_MIN : INT32_MAX;
            }
        }
        /* scale the row so that its integer sum stays within spo_init's bound */
        for (k = 0; k < n; k++) {
            r[k] = r[k] / (int32_t)n;
            l1 += (uint64_t)(r[k] < 0 ? -(int64_t)r[k] : r[k]);
        }
        assert_true(l1 <= UINT32_MAX);
        acc0 = (int64_t)(rng_next(&seed) >> 2) * ((rng_next(&seed) & 1u) ? 1 : -1) / 4;
        want = acc0;
        for (k = 0; k < n; k++) {
            want += (i128)r[k] * v[k];
        }
        if (want > INT64_MAX || want < INT64_MIN) {
            continue; /* the initial value is a forcing, itself bounded in the runtime */
        }
        assert_true(spo_s_dot(&num, acc0, r, v, n) == (int64_t)want);
        assert_true(spo_s_from_bits(spo_smul32(r[0], v[0])) == (int64_t)((i128)r[0] * v[0]));
        assert_true(spo_umul32((uint32_t)r[0], (uint32_t)v[0]) ==
                    (uint64_t)((unsigned __int128)(uint32_t)r[0] * (uint32_t)v[0]));
    }
}

#else /* float */

static void finite_check_uses_exponent_bits(void **state)
{
    (void)state;
    assert_true(spo_s_is_finite(0.0f));
    assert_true(spo_s_is_finite(-3.4e38f));
    assert_true(spo_s_is_finite(1e-45f)); /* subnormal */
    assert_false(spo_s_is_finite((float)NAN));
    assert_false(spo_s_is_finite((float)INFINITY));
    assert_false(spo_s_is_finite(-(float)INFINITY));
}

static void float_euler_is_s_plus_h_f(void **state)
{
    spo_num_t num = {0u, 0u, 0u};
    float comp = 0.0f;
    (void)state;
    assert_true(fabs(spo_s_euler(&num, 1.0f, &comp, -2.0f, spo_s_step(500u)) - 0.999) < 1e-7);
    assert_true(fabs(spo_s_step(1000000u) - 1.0) < 1e-7);
}

/* Kahan compensation: 1e-8 added 10^6 times to 1.0 gives 1.01 (a plain
 * float sum would stay at 1.0, the increment being below half an ulp). */
static void float_euler_compensation_keeps_sub_ulp_increments(void **state)
{
    spo_num_t num = {0u, 0u, 0u};
    float s = 1.0f, comp = 0.0f;
    int i;
    (void)state;
    for (i = 0; i < 1000000; i++) {
        s = spo_s_euler(&num, s, &comp, 1e-2f, 1e-6f);
    }
    assert_true(fabs((double)s - 1.01) < 1e-6);
}

/* The float exact-flow increment is a Kahan-compensated addition. */
static void float_exact_increment_compensates(void **state)
{
    spo_num_t num = {0u, 0u, 0u};
    spo_real_t s = 1.0f, comp = 0.0f;
    int i;
    (void)state;
    for (i = 0; i < 1000000; i++) {
        s = spo_s_inc(&num, s, &comp, 1e-8f, 0u); /* below half an ulp of 1 */
    }
    assert_true(fabs((double)s - comp - 1.01) < 1e-7);
    assert_true(fabs((double)s - 1.01) < 2e-7);
}

#endif

int main(void)
{
    const struct CMUnitTest tests[] = {
#if SPO_TEST_FIXED
        cmocka_unit_test(acc_to_real_rounds_half_away_from_zero),
        cmocka_unit_test(acc_to_real_saturates_and_counts),
        cmocka_unit_test(mac_accumulates_exact_products_and_saturates),
        cmocka_unit_test(sub_saturates_to_int32),
        cmocka_unit_test(step_converts_microseconds_to_q31_seconds),
        cmocka_unit_test(euler_update_matches_exact_128_bit_arithmetic),
        cmocka_unit_test(euler_step_of_hand_example),
        cmocka_unit_test(euler_sub_lsb_increments_accumulate),
        cmocka_unit_test(exact_increment_matches_exact_128_bit_arithmetic),
        cmocka_unit_test(exact_increment_keeps_sub_lsb_increments),
        cmocka_unit_test(unsaturated_dot_product_is_exact),
#else
        cmocka_unit_test(finite_check_uses_exponent_bits),
        cmocka_unit_test(float_euler_is_s_plus_h_f),
        cmocka_unit_test(float_euler_compensation_keeps_sub_ulp_increments),
        cmocka_unit_test(float_exact_increment_compensates),
#endif
    };
    return cmocka_run_group_tests_name(SPO_TEST_VARIANT, tests, NULL, NULL);
}
