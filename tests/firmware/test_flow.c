/*
 * The exact flow, signal ranges, divergence and recovery, the ABI guard of
 * the configuration, and the per-node applied stamps (one behaviour per
 * test). Exact-flow tables are computed by the test itself in double
 * (exact_ref.c, an independent matrix exponential) and checked against
 * closed forms; expected values never come from the library.
 */
#include <float.h>
#include <stdlib.h>
#include <string.h>

#include "exact_ref.h"
#include "paper_config.h"
#include "spo_test_util.h"

static spo_diag_t diag_of(const spo_observer_t *o)
{
    spo_diag_t d;
    assert_int_equal(spo_get_diag(o, &d), SPO_OK);
    return d;
}

/* estimate in double; the status of spo_get_estimate is returned */
static spo_status_t estimate(const spo_observer_t *o, double *x, double *z)
{
    spo_real_t xr[SPO_MAX_NX], zr[SPO_MAX_NZ];
    size_t i;
    const spo_status_t st = spo_get_estimate(o, xr, SPO_MAX_NX, zr, SPO_MAX_NZ);
    for (i = 0; i < o->cfg->n_x; i++) {
        x[i] = from_real(xr[i]);
    }
    for (i = 0; i < o->cfg->n_z; i++) {
        z[i] = from_real(zr[i]);
    }
    return st;
}

/* Run spo_init with a broken configuration on a running instance: the
 * status, the named field, and an instance left byte-identical. */
static void expect_rejected(const spo_config_t *bad, spo_status_t st, const char *names)
{
    spo_observer_t o, before;
    const char *problem = spo_config_problem(bad);
    if (problem == NULL || strstr(problem, names) == NULL) {
        print_error("problem \"%s\" does not name \"%s\"\n", problem ? problem : "(none)", names);
        fail();
    }
    assert_int_equal(spo_init(&o, &multinode_cfg, 100u), SPO_OK);
    assert_int_equal(spo_advance(&o, 5100u), SPO_OK);
    memcpy(&before, &o, sizeof o);
    assert_int_equal(spo_init(&o, bad, 0u), st);
    assert_memory_equal(&o, &before, sizeof o);
}

/* ---------------------------------------------------------- exact flow */

/* x' = -x + 0.5 z, z' = 2 x - 4 z, no injection: e^{Mt} in closed form,
 * e^{st}(cosh(qt) I + sinh(qt)/q (M - sI)), s = tr/2, q = sqrt(s^2 - det). */
static const spo_node_cfg_t one_slow[] = {{SPO_CH_SLOW, 0, 1}};
static const spo_coef_t lin_A11[] = {SPO_COEF(-1.0)};
static const spo_coef_t lin_A12[] = {SPO_COEF(0.5)};
static const spo_coef_t lin_A21[] = {SPO_COEF(2.0)};
static const spo_coef_t lin_A22[] = {SPO_COEF(-4.0)};
static const spo_coef_t lin_zero[] = {SPO_COEF(0.0)};
static const spo_real_t lin_x0[] = {SPO_REAL(1.0)};
static const spo_real_t lin_z0[] = {SPO_REAL(-1.0)};
static const spo_config_t lin_cfg =
    TEST_CFG_1X1(one_slow, lin_A11, lin_A12, lin_A21, lin_A22, lin_zero, lin_zero, lin_zero,
                 lin_x0, lin_z0, 1000u, 1000000u, SPO_Q_SIG, SPO_Q_COEF, SPO_REAL(100.0));

static void closed_form(double t, double *x, double *z)
{
    const double m11 = -1.0, m12 = 0.5, m21 = 2.0, m22 = -4.0;
    const double s = 0.5 * (m11 + m22), det = m11 * m22 - m12 * m21;
    const double q = sqrt(s * s - det);
    const double e = exp(s * t), c = cosh(q * t), sh = sinh(q * t) / q;
    *x = e * (c * 1.0 + sh * ((m11 - s) * 1.0 + m12 * -1.0));
    *z = e * (c * -1.0 + sh * (m21 * 1.0 + (m22 - s) * -1.0));
}

static xr_config_t g_x; /* large: static */

static void make_exact(const spo_config_t *base, uint32_t step_us)
{
    xr_system_t s;
    xr_system_of(base, &s);
    assert_int_equal(xr_make(base, &s, step_us, &g_x), 0);
}

/* Float: every flow is a few roundings of |state| <= 1 (2^-24) per piece,
 * compensated; the coefficients of lin_cfg are exact in both builds.
 * Fixed: Q20 states (LSB 9.5e-7), residue-carried updates: a few LSB. */
static double exact_tol(void) { return SPO_TEST_FIXED ? 8.0 * real_lsb() : 1e-6; }

static void exact_flow_matches_closed_form_for_any_flow_length(void **state)
{
    /* full steps, remainders of every bit pattern, one and many pieces */
    static const uint32_t dts[] = {1u, 2u, 3u, 999u, 1000u, 1001u, 1023u, 1024u, 12345u,
                                   250000u, 777777u};
    spo_observer_t o;
    double x, z, xe, ze, t = 0.0;
    uint32_t now = 0u;
    size_t k;
    (void)state;
    make_exact(&lin_cfg, 1000u);
    assert_null(spo_config_problem(&g_x.cfg));
    assert_int_equal(g_x.cfg.n_pow, 10u); /* bit length of 999 */
    assert_int_equal(spo_init(&o, &g_x.cfg, 0u), SPO_OK);
    for (k = 0; k < sizeof dts / sizeof dts[0]; k++) {
        now += dts[k];
        t += (double)dts[k] * 1e-6;
        assert_int_equal(spo_advance(&o, now), SPO_OK);
        assert_int_equal(estimate(&o, &x, &z), SPO_OK);
        closed_form(t, &xe, &ze);
        ASSERT_NEAR(x, xe, exact_tol());
        ASSERT_NEAR(z, ze, exact_tol());
    }
}

/* The Euler flow of the same system over the same 1 s is off by ~1e-4
 * (test_spo's halving test); the exact flow is not, whatever the split. */
static void exact_flow_is_the_same_in_one_advance_or_in_ragged_pieces(void **state)
{
    spo_observer_t a, b;
    double xa, za, xb, zb, xe, ze;
    uint32_t t = 0u, r = 12345u;
    (void)state;
    make_exact(&lin_cfg, 1000u);
    assert_int_equal(spo_init(&a, &g_x.cfg, 0u), SPO_OK);
    assert_int_equal(spo_init(&b, &g_x.cfg, 0u), SPO_OK);
    assert_int_equal(spo_advance(&a, 1000000u), SPO_OK);
    while (t < 1000000u) {
        r = r * 1103515245u + 12345u;
        t += 1u + (r >> 16) % 3000u;
        if (t > 1000000u) {
            t = 1000000u;
        }
        assert_int_equal(spo_advance(&b, t), SPO_OK);
    }
    (void)estimate(&a, &xa, &za);
    (void)estimate(&b, &xb, &zb);
    closed_form(1.0, &xe, &ze);
    ASSERT_NEAR(xa, xe, exact_tol());
    ASSERT_NEAR(xb, xe, exact_tol());
    ASSERT_NEAR(zb, ze, exact_tol());
    ASSERT_NEAR(xa, xb, 2.0 * exact_tol());
}

/* After jumps (all held values non-zero), one full step equals
 * w + Psi w + G v of the double tables, v = (u, ys - yos, yf - yof) held. */
static void exact_step_after_jumps_is_phi_w_plus_gamma_m_v(void **state)
{
    static const double ys[3] = {0.7, -0.3, 1.1}, yf[2] = {0.4, -0.9}, u[2] = {0.25, -0.5};
    spo_observer_t o;
    spo_real_t v3[3], v2[2], v1[1];
    double x[SPO_MAX_NX], z[SPO_MAX_NZ], w[SPO_MAX_N], vv[SPO_MAX_M];
    double ysh[SPO_MAX_NY], yosh[SPO_MAX_NY], yfh[SPO_MAX_NY], yofh[SPO_MAX_NY];
    spo_real_t a[SPO_MAX_NY], b[SPO_MAX_NY];
    size_t i;
    (void)state;
    make_exact(&multinode_cfg, 256u);
    assert_int_equal(spo_init(&o, &g_x.cfg, 0u), SPO_OK);
    v2[0] = to_real(ys[0]);
    v2[1] = to_real(ys[1]);
    v1[0] = to_real(ys[2]);
    assert_int_equal(spo_receive(&o, MN_SLOW_A, 1000u, v2, 2u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_SLOW_B, 1100u, v1, 1u), SPO_OK);
    v1[0] = to_real(yf[0]);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 1200u, v1, 1u), SPO_OK);
    v1[0] = to_real(yf[1]);
    assert_int_equal(spo_receive(&o, MN_FAST_B, 1300u, v1, 1u), SPO_OK);
    v3[0] = to_real(u[0]);
    v3[1] = to_real(u[1]);
    assert_int_equal(spo_receive(&o, MN_INPUT, 1400u, v3, 2u), SPO_OK);
    assert_int_equal(spo_advance(&o, 1400u), SPO_OK);
    (void)estimate(&o, x, z);
    assert_int_equal(spo_get_held(&o, SPO_CH_SLOW, a, b, SPO_MAX_NY), SPO_OK);
    for (i = 0; i < 3u; i++) {
        ysh[i] = from_real(a[i]);
        yosh[i] = from_real(b[i]);
    }
    assert_int_equal(spo_get_held(&o, SPO_CH_FAST, a, b, SPO_MAX_NY), SPO_OK);
    for (i = 0; i < 2u; i++) {
        yfh[i] = from_real(a[i]);
        yofh[i] = from_real(b[i]);
    }
    for (i = 0; i < 3u; i++) {
        w[i] = x[i];
    }
    for (i = 0; i < 2u; i++) {
        w[3u + i] = z[i];
    }
    vv[0] = u[0];
    vv[1] = u[1];
    for (i = 0; i < 3u; i++) {
        vv[2u + i] = ysh[i] - yosh[i];
    }
    for (i = 0; i < 2u; i++) {
        vv[5u + i] = yfh[i] - yofh[i];
    }
    xr_flow_ref(&g_x, w, vv, 256u); /* one full step */
    assert_int_equal(spo_advance(&o, 1656u), SPO_OK);
    (void)estimate(&o, x, z);
    for (i = 0; i < 3u; i++) {
        ASSERT_NEAR(x[i], w[i], exact_tol() + 2e-6 * fabs(w[i]));
    }
    for (i = 0; i < 2u; i++) {
        ASSERT_NEAR(z[i], w[3u + i], exact_tol() + 2e-6 * fabs(w[3u + i]));
    }
}

/* The double reference composes its tables like the runtime; composition
 * is exact: it equals one matrix exponential of the whole interval. */
static void composed_double_tables_equal_one_exponential(void **state)
{
    xr_system_t s;
    double gamma[XR_MAXN][XR_MAXN], phi[XR_MAXN][XR_MAXN];
    double w[SPO_MAX_N] = {0.5, -0.25, 1.0, 0.75, -0.5}, v[SPO_MAX_M] = {0.1, 0.2, 0.3, 0.4, 0.5,
                                                                         0.6, 0.7};
    double want[SPO_MAX_N];
    size_t i, j;
    (void)state;
    make_exact(&multinode_cfg, 256u);
    xr_system_of(&multinode_cfg, &s);
    xr_flow(&s, 100003e-6, gamma, phi);
    for (i = 0; i < s.n; i++) {
        double a = 0.0;
        for (j = 0; j < s.n; j++) {
            size_t k;
            double mv = 0.0;
            for (k = 0; k < s.m; k++) {
                mv += s.M[j][k] * v[k];
            }
            a += phi[i][j] * w[j] + gamma[i][j] * mv;
        }
        want[i] = a;
    }
    xr_flow_ref(&g_x, w, v, 100003u);
    for (i = 0; i < s.n; i++) {
        ASSERT_NEAR(w[i], want[i], 1e-12 * (1.0 + fabs(want[i])));
    }
}

static void init_rejects_exact_tables_that_do_not_match(void **state)
{
    static xr_config_t other;
    xr_system_t s;
    spo_config_t c;
    (void)state;
    make_exact(&multinode_cfg, 500u);
    assert_null(spo_config_problem(&g_x.cfg));
    c = g_x.cfg; c.Psi = NULL; expect_rejected(&c, SPO_ERR_CONFIG, "Psi is NULL");
    c = g_x.cfg; c.G = NULL; expect_rejected(&c, SPO_ERR_CONFIG, "G is NULL");
    c = g_x.cfg; c.Psi_pow = NULL; expect_rejected(&c, SPO_ERR_CONFIG, "Psi_pow is NULL");
    c = g_x.cfg; c.G_pow = NULL; expect_rejected(&c, SPO_ERR_CONFIG, "G_pow is NULL");
    c = g_x.cfg; c.n_pow = 8u; expect_rejected(&c, SPO_ERR_CONFIG, "n_pow");
    c = g_x.cfg; c.max_step_us = 1000u; expect_rejected(&c, SPO_ERR_CONFIG, "n_pow");
    c = g_x.cfg; c.flow = 2u; expect_rejected(&c, SPO_ERR_CONFIG, "flow");
    /* tables of the right sizes for another step (same n_pow: 400 vs 500) */
    xr_system_of(&multinode_cfg, &s);
    assert_int_equal(xr_make(&multinode_cfg, &s, 400u, &other), 0);
    c = g_x.cfg; c.Psi = other.psi; c.G = other.g;
    expect_rejected(&c, SPO_ERR_CONFIG, "full-step table");
    /* levels one place off: table k holds 2^(k+1) us */
    c = g_x.cfg; c.Psi_pow = g_x.psi_pow + 25u; c.G_pow = g_x.g_pow + 35u; c.n_pow = 9u;
    c.max_step_us = 500u;
    expect_rejected(&c, SPO_ERR_CONFIG, "Psi");
    /* all tables for a time unit twice as long: consistent among themselves */
    {
        size_t i, j;
        for (i = 0; i < s.n; i++) {
            for (j = 0; j < s.n; j++) {
                s.A[i][j] *= 2.0;
            }
            for (j = 0; j < s.m; j++) {
                s.M[i][j] *= 2.0;
            }
        }
    }
    assert_int_equal(xr_make(&multinode_cfg, &s, 500u, &other), 0);
    expect_rejected(&other.cfg, SPO_ERR_CONFIG, "1 us table");
#if SPO_TEST_FIXED
    c = g_x.cfg; c.q_rows = NULL; expect_rejected(&c, SPO_ERR_CONFIG, "q_rows is NULL");
    {
        static uint8_t q[(SPO_MAX_POW + 1u) * SPO_MAX_N];
        memcpy(q, g_x.q_rows, sizeof q);
        q[3] = 63u;
        c = g_x.cfg; c.q_rows = q; expect_rejected(&c, SPO_ERR_CONFIG, "q_rows");
        memcpy(q, g_x.q_rows, sizeof q);
        q[3] = 0u;
        expect_rejected(&c, SPO_ERR_CONFIG, "q_rows");
    }
    {
        static spo_coef_t big[SPO_MAX_N * SPO_MAX_N];
        memcpy(big, g_x.psi, sizeof big);
        big[0] = INT32_MAX;
        big[1] = INT32_MAX;
        big[2] = INT32_MAX;
        c = g_x.cfg; c.Psi = big; expect_rejected(&c, SPO_ERR_CONFIG, "2^32 - 1");
    }
#else
    {
        static spo_coef_t nan_t[SPO_MAX_N * SPO_MAX_N];
        memcpy(nan_t, g_x.psi, sizeof nan_t);
        nan_t[4] = (float)NAN;
        c = g_x.cfg; c.Psi = nan_t; expect_rejected(&c, SPO_ERR_CONFIG, "Psi has a NaN");
    }
#endif
}

/* A 1 us step has no power-of-two tables (n_pow = 0) and is valid. */
static void one_microsecond_step_needs_no_power_of_two_tables(void **state)
{
    spo_observer_t o;
    double x, z, xe, ze;
    (void)state;
    make_exact(&lin_cfg, 1u);
    assert_int_equal(g_x.cfg.n_pow, 0u);
    assert_null(spo_config_problem(&g_x.cfg));
    assert_int_equal(spo_init(&o, &g_x.cfg, 0u), SPO_OK);
    assert_int_equal(spo_advance(&o, 2000u), SPO_OK);
    (void)estimate(&o, &x, &z);
    closed_form(2e-3, &xe, &ze);
    ASSERT_NEAR(x, xe, exact_tol());
    ASSERT_NEAR(z, ze, exact_tol());
}

/* -------------------------------------------------------------- ranges */

static void init_rejects_ranges_that_are_not_positive(void **state)
{
    spo_config_t c;
    (void)state;
    c = multinode_cfg; c.range_x = 0; expect_rejected(&c, SPO_ERR_CONFIG, "range_x");
    c = multinode_cfg; c.range_z = -1; expect_rejected(&c, SPO_ERR_CONFIG, "range_z");
    c = multinode_cfg; c.range_ys = 0; expect_rejected(&c, SPO_ERR_CONFIG, "range_ys");
    c = multinode_cfg; c.range_yf = 0; expect_rejected(&c, SPO_ERR_CONFIG, "range_yf");
    c = multinode_cfg; c.range_u = 0; expect_rejected(&c, SPO_ERR_CONFIG, "range_u");
#if !SPO_TEST_FIXED
    c = multinode_cfg; c.range_u = (float)NAN; expect_rejected(&c, SPO_ERR_CONFIG, "range_u");
    c = multinode_cfg; c.range_x = (float)INFINITY; expect_rejected(&c, SPO_ERR_CONFIG, "range_x");
#endif
    /* multinode's x0 = (0.5, -0.25, 1.0): a range of 0.75 leaves x0[2] out */
    c = multinode_cfg; c.range_x = SPO_REAL(0.75); expect_rejected(&c, SPO_ERR_CONFIG, "x0");
    c = multinode_cfg; c.range_z = SPO_REAL(0.5); /* |z0| = 0.75, 0.5: 0.75 is out */
    expect_rejected(&c, SPO_ERR_CONFIG, "z0");
}

static void value_beyond_its_channel_range_is_refused_counted_and_state_untouched(void **state)
{
    spo_observer_t o, before;
    const spo_real_t ok1[1] = {to_real(MN_RANGE)}; /* on the boundary: in range */
    const spo_real_t bad1[1] = {to_real(-MN_RANGE - 1.0)};
    const spo_real_t bad2[2] = {to_real(0.5), to_real(MN_RANGE + 1.0)};
    spo_diag_t d;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    memcpy(&before, &o, sizeof o);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 10u, bad1, 1u), SPO_ERR_RANGE);
    assert_int_equal(spo_receive(&o, MN_INPUT, 10u, bad2, 2u), SPO_ERR_RANGE);
    assert_memory_equal(o.ring, before.ring, sizeof o.ring);
    assert_int_equal((uint32_t)o.head, (uint32_t)before.head);
    d = diag_of(&o);
    assert_int_equal(d.rejected_range, 2u);
    assert_int_equal(d.last_error, SPO_ERR_RANGE);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 20u, ok1, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 30u), SPO_OK);
    d = diag_of(&o);
    assert_int_equal(d.accepted, 1u);
    assert_int_equal(d.rejected_range, 2u);
}

#if !SPO_TEST_FIXED
/* The hostile packet of the float build: FLT_MAX is finite. It is refused
 * as out of range; with a range that admits it, the estimate that it
 * drives to infinity is reported, never a silent NaN with SPO_OK. */
static void flt_max_packet_is_refused_or_its_divergence_reported(void **state)
{
    spo_observer_t o;
    spo_config_t wide;
    const spo_real_t huge[1] = {FLT_MAX};
    const spo_real_t small[1] = {0.5f};
    double x[SPO_MAX_NX], z[SPO_MAX_NZ];
    spo_diag_t d;
    uint32_t t;
    (void)state;
    assert_int_equal(spo_init(&o, &paper_cfg, 0u), SPO_OK);
    assert_int_equal(spo_receive(&o, PAPER_NODE_SLOW, 0u, huge, 1u), SPO_ERR_RANGE);
    assert_int_equal(spo_advance(&o, 2000000u), SPO_OK);
    assert_int_equal(estimate(&o, x, z), SPO_OK);
    assert_true(isfinite(x[0]) && isfinite(x[1]) && isfinite(z[0]) && isfinite(z[1]));

    wide = paper_cfg;
    wide.range_ys = FLT_MAX;
    assert_int_equal(spo_init(&o, &wide, 0u), SPO_OK);
    assert_int_equal(spo_receive(&o, PAPER_NODE_SLOW, 0u, huge, 1u), SPO_OK);
    for (t = 10000u; t <= 2000000u; t += 10000u) {
        const spo_status_t st = spo_advance(&o, t);
        const spo_status_t se = estimate(&o, x, z);
        const int finite = isfinite(x[0]) && isfinite(x[1]) && isfinite(z[0]) && isfinite(z[1]);
        if (!finite || fabs(x[0]) > 1000.0 || fabs(x[1]) > 1000.0) {
            assert_int_equal(st, SPO_ERR_DIVERGED);
            assert_int_equal(se, SPO_ERR_DIVERGED);
        }
    }
    d = diag_of(&o);
    assert_int_equal(d.diverged, 1u);
    assert_int_equal(d.divergences, 1u);
    /* normal packets afterwards: the flag stays until recovery */
    assert_int_equal(spo_receive(&o, PAPER_NODE_SLOW, 2000001u, small, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 2100000u), SPO_ERR_DIVERGED);
}
#endif

/* -------------------------------------------------- divergence, recovery */

/* x' = 100 x from x = 1 leaves range_x = 1500 after ~73 ms (Euler 500 us:
 * 1.05^n > 1500 from n = 150). */
static const spo_coef_t blow_A11[] = {SPO_COEF(100.0)};
static const spo_real_t blow_x0[] = {SPO_REAL(1.0)};
static const spo_config_t blow_cfg =
    TEST_CFG_1X1(one_slow, blow_A11, lin_zero, lin_zero, lin_zero, lin_zero, lin_zero, lin_zero,
                 blow_x0, NULL, 500u, 150000u, SPO_Q_SIG, SPO_Q_COEF, SPO_REAL(1500.0));

static void divergence_is_reported_once_and_stays_until_recovery(void **state)
{
    spo_observer_t o;
    double x, z;
    spo_diag_t d;
    (void)state;
    assert_int_equal(spo_init(&o, &blow_cfg, 0u), SPO_OK);
    assert_int_equal(spo_advance(&o, 74500u), SPO_OK); /* 149 steps: 1.05^149 = 1438 */
    assert_int_equal(diag_of(&o).diverged, 0u);
    assert_int_equal(spo_advance(&o, 75000u), SPO_ERR_DIVERGED); /* 1510 > 1500 */
    assert_int_equal(estimate(&o, &x, &z), SPO_ERR_DIVERGED);
    ASSERT_NEAR(x, pow(1.05, 150.0), 1e-3 * pow(1.05, 150.0)); /* still copied */
    d = diag_of(&o);
    assert_int_equal(d.diverged, 1u);
    assert_int_equal(d.divergences, 1u);
    assert_int_equal(d.last_error, SPO_ERR_DIVERGED);
    assert_int_equal(spo_advance(&o, 80000u), SPO_ERR_DIVERGED);
    assert_int_equal(diag_of(&o).divergences, 1u); /* one episode */
    /* recovery to the configured initial estimate */
    assert_int_equal(spo_recover(&o, NULL, NULL), SPO_OK);
    assert_int_equal(estimate(&o, &x, &z), SPO_OK);
    assert_true(x == 1.0 && z == 0.0);
    d = diag_of(&o);
    assert_int_equal(d.diverged, 0u);
    assert_int_equal(d.divergences, 1u);
    assert_int_equal(spo_advance(&o, 80500u), SPO_OK); /* one step: 1.05 */
    (void)estimate(&o, &x, &z);
    ASSERT_NEAR(x, 1.05, 1e-5);
    /* and again: a second episode is counted */
    assert_int_equal(spo_advance(&o, 160000u), SPO_ERR_DIVERGED);
    assert_int_equal(diag_of(&o).divergences, 2u);
}

static void recovery_to_a_given_estimate_checks_it_and_zeroes_innovations(void **state)
{
    spo_observer_t o, before;
    const spo_real_t y2[2] = {to_real(0.7), to_real(-0.3)};
    const spo_real_t x_ok[3] = {to_real(0.1), to_real(0.2), to_real(0.3)};
    const spo_real_t z_ok[2] = {to_real(-0.1), to_real(-0.2)};
    const spo_real_t x_far[3] = {to_real(0.1), to_real(MN_RANGE + 1.0), to_real(0.3)};
    spo_real_t y[SPO_MAX_NY], yo[SPO_MAX_NY];
    double x[SPO_MAX_NX], z[SPO_MAX_NZ];
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_SLOW_A, 100u, y2, 2u), SPO_OK);
    assert_int_equal(spo_advance(&o, 5000u), SPO_OK);
    memcpy(&before, &o, sizeof o);
    assert_int_equal(spo_recover(&o, x_far, NULL), SPO_ERR_RANGE);
    assert_memory_equal(o.w, before.w, sizeof o.w);
    assert_memory_equal(o.yos_hat, before.yos_hat, sizeof o.yos_hat);
#if !SPO_TEST_FIXED
    {
        const spo_real_t z_nan[2] = {0.0f, (float)NAN};
        assert_int_equal(spo_recover(&o, NULL, z_nan), SPO_ERR_NONFINITE);
        assert_memory_equal(o.w, before.w, sizeof o.w);
    }
#endif
    assert_int_equal(spo_recover(&o, x_ok, z_ok), SPO_OK);
    assert_int_equal(estimate(&o, x, z), SPO_OK);
    assert_true(x[0] == from_real(x_ok[0]) && x[2] == from_real(x_ok[2]));
    assert_true(z[1] == from_real(z_ok[1]));
    /* every held observer output equals its held measurement: no injection */
    assert_int_equal(spo_get_held(&o, SPO_CH_SLOW, y, yo, SPO_MAX_NY), SPO_OK);
    assert_memory_equal(y, yo, 3u * sizeof y[0]);
    assert_true(from_real(y[0]) == from_real(y2[0]));
    {
        size_t i; /* white box: the held forcing vector's innovations are zero */
        for (i = 0; i < (size_t)o.cfg->n_ys + o.cfg->n_yf; i++) {
            assert_true(o.v[o.cfg->n_u + i] == 0);
        }
    }
}

/* ----------------------------------------------------------------- ABI */

static void configuration_of_another_abi_is_refused_before_anything_is_written(void **state)
{
    spo_config_t c;
    (void)state;
    c = multinode_cfg; c.abi.backend ^= 1u; expect_rejected(&c, SPO_ERR_ABI, "abi");
    c = multinode_cfg; c.abi.max_nx++; expect_rejected(&c, SPO_ERR_ABI, "abi");
    c = multinode_cfg; c.abi.max_nodes--; expect_rejected(&c, SPO_ERR_ABI, "abi");
    c = multinode_cfg; c.abi.queue_len = 32u; expect_rejected(&c, SPO_ERR_ABI, "abi");
    c = multinode_cfg; c.abi.observer_size += 4u; expect_rejected(&c, SPO_ERR_ABI, "abi");
    c = multinode_cfg; c.abi.version = 0u; expect_rejected(&c, SPO_ERR_ABI, "abi");
    memset(&c, 0, sizeof c); /* a configuration without .abi = SPO_ABI_INIT */
    expect_rejected(&c, SPO_ERR_ABI, "abi");
}

/* ----------------------------------------------------- applied stamps */

static void node_applied_counts_only_packets_that_took_effect(void **state)
{
    spo_observer_t o;
    const spo_real_t v[1] = {to_real(0.5)};
    uint32_t t, n;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 1000u), SPO_OK);
    assert_int_equal(spo_node_applied(&o, MN_FAST_A, &t, &n), SPO_OK);
    assert_int_equal(n, 0u);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 1200u, v, 1u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 1500u, v, 1u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 900u, v, 1u), SPO_OK);  /* stale */
    assert_int_equal(spo_receive(&o, MN_FAST_A, 9000u, v, 1u), SPO_OK); /* after the target */
    assert_int_equal(spo_advance(&o, 2000u), SPO_ERR_STALE);
    assert_int_equal(spo_node_applied(&o, MN_FAST_A, &t, &n), SPO_OK);
    assert_int_equal(n, 2u);
    assert_int_equal(t, 1500u);
    assert_int_equal(spo_node_applied(&o, MN_FAST_B, &t, &n), SPO_OK);
    assert_int_equal(n, 0u);
    assert_int_equal(spo_advance(&o, 9000u), SPO_OK);
    assert_int_equal(spo_node_applied(&o, MN_FAST_A, &t, &n), SPO_OK);
    assert_int_equal(n, 3u);
    assert_int_equal(t, 9000u);
    assert_int_equal(spo_node_applied(&o, 9u, &t, &n), SPO_ERR_NODE);
    assert_int_equal(spo_node_applied(&o, 0u, NULL, &n), SPO_ERR_NULL);
    assert_int_equal(diag_of(&o).accepted, 3u);
}

static void new_counters_saturate_and_applied_sequence_wraps(void **state)
{
    spo_observer_t o;
    const spo_real_t bad[1] = {to_real(2.0 * MN_RANGE)};
    const spo_real_t v[1] = {to_real(0.5)};
    uint32_t t, n;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    /* white box: start one below the top */
    o.rx[o.rx_ver & 1u].rejected_range = UINT32_MAX - 1u;
    o.applied_seq[MN_FAST_A] = UINT32_MAX;
    assert_int_equal(spo_receive(&o, MN_FAST_A, 10u, bad, 1u), SPO_ERR_RANGE);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 10u, bad, 1u), SPO_ERR_RANGE);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 20u, v, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 30u), SPO_OK);
    assert_int_equal(diag_of(&o).rejected_range, UINT32_MAX);
    assert_int_equal(spo_node_applied(&o, MN_FAST_A, &t, &n), SPO_OK);
    assert_int_equal(n, 0u); /* a sequence number: wraps mod 2^32 by design */
    o.main.divergences = UINT32_MAX;
    o.w[0] = to_real(2.0 * MN_RANGE); /* white box: an estimate beyond range */
    assert_int_equal(spo_advance(&o, 40u), SPO_ERR_DIVERGED);
    assert_int_equal(diag_of(&o).divergences, UINT32_MAX);
}

#if SPO_TEST_FIXED
/* The paper configuration, whose Euler rows are bounded (small A), with
 * gains at INT32_MAX: the forcing of the three held terms exceeds 2^62, is
 * clamped there and counted; the derivative still cannot overflow (UBSan
 * in the -san builds); the state clamps and is reported as a divergence. */
static const spo_coef_t big2[] = {INT32_MAX, INT32_MAX};

static void unbounded_forcing_of_bounded_euler_rows_is_clamped_and_counted(void **state)
{
    spo_config_t c = paper_cfg;
    const spo_real_t y[1] = {to_real(PAPER_RANGE)}, yf[1] = {to_real(-PAPER_RANGE)};
    spo_observer_t o;
    spo_diag_t d;
    (void)state;
    c.B1 = big2;
    c.L1s = big2;
    c.L1f = big2;
    assert_int_equal(spo_init(&o, &c, 0u), SPO_OK);
    assert_int_equal(o.euler_bounded, 1u); /* white box: the fast path is taken */
    assert_int_equal(spo_receive(&o, PAPER_NODE_INPUT, 10u, y, 1u), SPO_OK);
    assert_int_equal(spo_receive(&o, PAPER_NODE_SLOW, 20u, y, 1u), SPO_OK);
    assert_int_equal(spo_receive(&o, PAPER_NODE_FAST, 30u, y, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 40u), SPO_OK);
    assert_true(o.c[1] == INT64_C(1) << 62); /* B1 u + L1s r_s + L1f r_f, clamped */
    assert_true(diag_of(&o).saturations > 0u);
    assert_int_equal(spo_receive(&o, PAPER_NODE_FAST, 50u, yf, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 5000u), SPO_ERR_DIVERGED);
    d = diag_of(&o);
    assert_int_equal(d.diverged, 1u);
    assert_int_equal(o.w[1], INT32_MAX);
}
#endif

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(exact_flow_matches_closed_form_for_any_flow_length),
        cmocka_unit_test(exact_flow_is_the_same_in_one_advance_or_in_ragged_pieces),
        cmocka_unit_test(exact_step_after_jumps_is_phi_w_plus_gamma_m_v),
        cmocka_unit_test(composed_double_tables_equal_one_exponential),
        cmocka_unit_test(init_rejects_exact_tables_that_do_not_match),
        cmocka_unit_test(one_microsecond_step_needs_no_power_of_two_tables),
        cmocka_unit_test(init_rejects_ranges_that_are_not_positive),
        cmocka_unit_test(value_beyond_its_channel_range_is_refused_counted_and_state_untouched),
#if !SPO_TEST_FIXED
        cmocka_unit_test(flt_max_packet_is_refused_or_its_divergence_reported),
#endif
        cmocka_unit_test(divergence_is_reported_once_and_stays_until_recovery),
        cmocka_unit_test(recovery_to_a_given_estimate_checks_it_and_zeroes_innovations),
        cmocka_unit_test(configuration_of_another_abi_is_refused_before_anything_is_written),
        cmocka_unit_test(node_applied_counts_only_packets_that_took_effect),
        cmocka_unit_test(new_counters_saturate_and_applied_sequence_wraps),
#if SPO_TEST_FIXED
        cmocka_unit_test(unbounded_forcing_of_bounded_euler_rows_is_clamped_and_counted),
#endif
    };
    return cmocka_run_group_tests_name(SPO_TEST_VARIANT, tests, NULL, NULL);
}
