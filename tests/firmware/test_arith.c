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
#else
        cmocka_unit_test(finite_check_uses_exponent_bits),
        cmocka_unit_test(float_euler_is_s_plus_h_f),
        cmocka_unit_test(float_euler_compensation_keeps_sub_ulp_increments),
#endif
    };
    return cmocka_run_group_tests_name(SPO_TEST_VARIANT, tests, NULL, NULL);
}
