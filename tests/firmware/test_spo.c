/*
 * Behaviour tests of the spo observer runtime (one behaviour per test).
 * Built for the float32 and the fixed-point backend, with the C11-atomics
 * and the port-hook paths, plain and under ASan+UBSan (tests/firmware/Makefile).
 * Expected values are computed here, in double precision, from the
 * matrices of the configuration, never read back from the library.
 */
#include <pthread.h>
#include <sched.h>
#include <string.h>

#include "paper_config.h"
#include "spo_test_util.h"

/* ------------------------------------------------------------- helpers */

/* The observer state proper: estimates, held values, forcing, ages
 * (contiguous in spo_observer_t), plus time and queue indices. */
static void assert_state_equal(const spo_observer_t *a, const spo_observer_t *b)
{
    const size_t from = offsetof(spo_observer_t, w);
    const size_t to = offsetof(spo_observer_t, main);
    assert_memory_equal((const char *)a + from, (const char *)b + from, to - from);
    assert_int_equal(a->t_us, b->t_us);
    assert_int_equal((uint32_t)a->head, (uint32_t)b->head);
    assert_int_equal((uint32_t)a->tail, (uint32_t)b->tail);
}

static spo_diag_t diag_of(const spo_observer_t *o)
{
    spo_diag_t d;
    assert_int_equal(spo_get_diag(o, &d), SPO_OK);
    return d;
}

static void estimate(const spo_observer_t *o, double *x, double *z)
{
    spo_real_t xr[SPO_MAX_NX], zr[SPO_MAX_NZ];
    size_t i;
    assert_int_equal(spo_get_estimate(o, xr, SPO_MAX_NX, zr, SPO_MAX_NZ), SPO_OK);
    for (i = 0; i < o->cfg->n_x; i++) {
        x[i] = from_real(xr[i]);
    }
    for (i = 0; i < o->cfg->n_z; i++) {
        z[i] = from_real(zr[i]);
    }
}

static void held(const spo_observer_t *o, uint8_t ch, double *y, double *yo)
{
    spo_real_t yr[SPO_MAX_NY], yor[SPO_MAX_NY];
    size_t i;
    assert_int_equal(spo_get_held(o, ch, yr, yor, SPO_MAX_NY), SPO_OK);
    for (i = 0; i < SPO_MAX_NY; i++) {
        y[i] = 0.0;
        yo[i] = 0.0;
    }
    for (i = 0; i < (ch == SPO_CH_SLOW ? o->cfg->n_ys : ch == SPO_CH_FAST ? o->cfg->n_yf : o->cfg->n_u);
         i++) {
        y[i] = from_real(yr[i]);
        yo[i] = from_real(yor[i]);
    }
}

static double row_dot(const double *m, size_t row, size_t cols, const double *v)
{
    double s = 0.0;
    size_t k;
    for (k = 0; k < cols; k++) {
        s += m[row * cols + k] * v[k];
    }
    return s;
}

/* Tolerance of one observer output C x evaluated by the library against
 * the same product in double: float rounds each of <= 5 products and sums
 * (a few 1e-7 relative); the fixed build quantises coefficients to
 * 2^-(q_coef+1) and the result to 2^-(q_sig+1). */
static double output_tol(double scale)
{
#if SPO_TEST_FIXED
    return 8.0 * scale / (double)(1LL << SPO_Q_COEF) + 2.0 * real_lsb();
#else
    return 1e-6 * (1.0 + scale);
#endif
}

/* ----------------------------------------------------------- init tests */

static void valid_configurations_have_no_config_problem(void **state)
{
    (void)state;
    assert_null(spo_config_problem(&paper_cfg));
    assert_null(spo_config_problem(&multinode_cfg));
    assert_string_equal(spo_config_problem(NULL), "cfg is NULL");
}

static void init_rejects_null_arguments(void **state)
{
    spo_observer_t o, before;
    (void)state;
    memset(&o, 0xA5, sizeof o);
    memcpy(&before, &o, sizeof o);
    assert_int_equal(spo_init(NULL, &paper_cfg, 0u), SPO_ERR_NULL);
    assert_int_equal(spo_init(&o, NULL, 0u), SPO_ERR_NULL);
    assert_memory_equal(&o, &before, sizeof o);
}

/* Run spo_init with a broken copy of a valid configuration on an instance
 * that is running: it must fail with SPO_ERR_CONFIG and change nothing. */
static void expect_config_rejected(const spo_config_t *bad, const char *what, const char *names)
{
    spo_observer_t o, before;
    const char *problem = spo_config_problem(bad);
    if (problem == NULL || strstr(problem, names) == NULL) {
        print_error("configuration with %s: problem \"%s\" does not name \"%s\"\n", what,
                    problem == NULL ? "(none)" : problem, names);
        fail();
    }
    assert_int_equal(spo_init(&o, &multinode_cfg, 100u), SPO_OK);
    assert_int_equal(spo_advance(&o, 5100u), SPO_OK);
    memcpy(&before, &o, sizeof o);
    if (spo_init(&o, bad, 0u) != SPO_ERR_CONFIG) {
        print_error("configuration with %s was not rejected\n", what);
        fail();
    }
    assert_memory_equal(&o, &before, sizeof o);
}

static void init_rejects_dimensions_beyond_capacity(void **state)
{
    spo_config_t c;
    (void)state;
    c = multinode_cfg; c.n_x = 0u; expect_config_rejected(&c, "n_x = 0", "n_x");
    c = multinode_cfg; c.n_x = SPO_MAX_NX + 1u; expect_config_rejected(&c, "n_x > SPO_MAX_NX", "n_x");
    c = multinode_cfg; c.n_z = 0u; expect_config_rejected(&c, "n_z = 0", "n_z");
    c = multinode_cfg; c.n_z = SPO_MAX_NZ + 1u; expect_config_rejected(&c, "n_z > SPO_MAX_NZ", "n_z");
    c = multinode_cfg; c.n_ys = SPO_MAX_NY + 1u; expect_config_rejected(&c, "n_ys > SPO_MAX_NY", "n_ys");
    c = multinode_cfg; c.n_yf = SPO_MAX_NY + 1u; expect_config_rejected(&c, "n_yf > SPO_MAX_NY", "n_yf");
    c = multinode_cfg; c.n_u = SPO_MAX_NU + 1u; expect_config_rejected(&c, "n_u > SPO_MAX_NU", "n_u");
    c = multinode_cfg; c.n_nodes = 0u; expect_config_rejected(&c, "no nodes", "n_nodes");
    c = multinode_cfg; c.n_nodes = SPO_MAX_NODES + 1u; expect_config_rejected(&c, "too many nodes", "n_nodes");
    c = multinode_cfg; c.nodes = NULL; expect_config_rejected(&c, "nodes = NULL", "nodes is NULL");
}

static void init_rejects_nodes_that_do_not_partition_channels(void **state)
{
    static const spo_node_cfg_t overlap[] = {
        {SPO_CH_SLOW, 0, 2}, {SPO_CH_FAST, 0, 1}, {SPO_CH_INPUT, 0, 2},
        {SPO_CH_SLOW, 1, 2}, {SPO_CH_FAST, 1, 1}};
    static const spo_node_cfg_t gap[] = {
        {SPO_CH_SLOW, 0, 2}, {SPO_CH_FAST, 0, 1}, {SPO_CH_INPUT, 0, 2}, {SPO_CH_FAST, 1, 1}};
    static const spo_node_cfg_t past_end[] = {
        {SPO_CH_SLOW, 0, 2}, {SPO_CH_FAST, 0, 1}, {SPO_CH_INPUT, 0, 2},
        {SPO_CH_SLOW, 2, 1}, {SPO_CH_FAST, 1, 2}};
    static const spo_node_cfg_t bad_channel[] = {
        {SPO_CH_SLOW, 0, 2}, {SPO_CH_FAST, 0, 1}, {SPO_CH_INPUT, 0, 2},
        {SPO_CH_SLOW, 2, 1}, {3u, 1, 1}};
    static const spo_node_cfg_t empty[] = {
        {SPO_CH_SLOW, 0, 2}, {SPO_CH_FAST, 0, 1}, {SPO_CH_INPUT, 0, 2},
        {SPO_CH_SLOW, 2, 1}, {SPO_CH_FAST, 1, 1}, {SPO_CH_FAST, 1, 0}};
    spo_config_t c;
    (void)state;
    c = multinode_cfg; c.nodes = overlap; expect_config_rejected(&c, "overlapping nodes", "same row");
    c = multinode_cfg; c.nodes = gap; c.n_nodes = 4u; expect_config_rejected(&c, "uncovered slow row", "owned by no node");
    c = multinode_cfg; c.nodes = past_end; expect_config_rejected(&c, "node past channel end", "past the end");
    c = multinode_cfg; c.nodes = bad_channel; expect_config_rejected(&c, "channel 3", "channel");
    c = multinode_cfg; c.nodes = empty; c.n_nodes = 6u; expect_config_rejected(&c, "empty node", "count");
}

static void init_rejects_bad_timing(void **state)
{
    spo_config_t c;
    (void)state;
    c = multinode_cfg; c.max_step_us = 0u; expect_config_rejected(&c, "max_step_us = 0", "max_step_us");
    c = multinode_cfg; c.max_step_us = 1000001u; expect_config_rejected(&c, "max_step_us > 1 s", "max_step_us");
    c = multinode_cfg; c.mati_us[SPO_CH_FAST] = 0u; expect_config_rejected(&c, "fast MATI 0", "mati_us");
    c = multinode_cfg; c.mati_us[SPO_CH_INPUT] = 0u; expect_config_rejected(&c, "input MATI 0", "mati_us");
}

static void init_rejects_missing_or_nonfinite_matrices(void **state)
{
    spo_config_t c;
    (void)state;
    c = multinode_cfg; c.A22_e = NULL; expect_config_rejected(&c, "A22_e = NULL", "A22_e is NULL");
    c = multinode_cfg; c.L2f_e = NULL; expect_config_rejected(&c, "L2f_e = NULL", "L2f_e is NULL");
    c = multinode_cfg; c.B1 = NULL; expect_config_rejected(&c, "B1 = NULL", "B1 is NULL");
#if !SPO_TEST_FIXED
    {
        static spo_coef_t nan_a11[9];
        static spo_real_t inf_z0[2];
        memcpy(nan_a11, multinode_cfg.A11, sizeof nan_a11);
        nan_a11[4] = (float)NAN;
        c = multinode_cfg; c.A11 = nan_a11; expect_config_rejected(&c, "NaN in A11", "A11 has a NaN");
        inf_z0[0] = 0.0f;
        inf_z0[1] = (float)INFINITY;
        c = multinode_cfg; c.z0 = inf_z0; expect_config_rejected(&c, "Inf in z0", "z0 has a NaN");
    }
#endif
}

static void init_rejects_fixed_point_formats_out_of_range(void **state)
{
    spo_config_t c;
    (void)state;
#if SPO_TEST_FIXED
    c = multinode_cfg; c.q_sig = 0u; expect_config_rejected(&c, "q_sig = 0", "q_sig");
    c = multinode_cfg; c.q_sig = 31u; expect_config_rejected(&c, "q_sig = 31", "q_sig");
    c = multinode_cfg; c.q_coef = 0u; expect_config_rejected(&c, "q_coef = 0", "q_coef");
    c = multinode_cfg; c.q_coef = 31u; expect_config_rejected(&c, "q_coef = 31", "q_coef");
#else
    /* The float build ignores the Q formats: any value is accepted. */
    spo_observer_t o;
    c = multinode_cfg; c.q_sig = 0u; c.q_coef = 200u;
    assert_int_equal(spo_init(&o, &c, 0u), SPO_OK);
#endif
}

static void init_sets_initial_estimate_time_and_zero_held_values(void **state)
{
    spo_observer_t o;
    double x[SPO_MAX_NX], z[SPO_MAX_NZ], y[SPO_MAX_NY], yo[SPO_MAX_NY];
    spo_diag_t d;
    uint8_t ch;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 4242u), SPO_OK);
    estimate(&o, x, z);
    assert_true(x[0] == 0.5 && x[1] == -0.25 && x[2] == 1.0);
    assert_true(z[0] == 0.75 && z[1] == -0.5);
    for (ch = 0; ch < SPO_N_CHANNELS; ch++) {
        size_t i;
        held(&o, ch, y, yo);
        for (i = 0; i < SPO_MAX_NY; i++) {
            assert_true(y[i] == 0.0 && yo[i] == 0.0);
        }
    }
    d = diag_of(&o);
    assert_int_equal(d.t_us, 4242u);
    assert_int_equal(d.accepted + d.rejected_node + d.rejected_length + d.rejected_nonfinite +
                         d.rejected_stale + d.queue_overflows + d.saturations + d.mati_exceeded_mask,
                     0u);
    assert_int_equal(d.last_error, SPO_OK);
}

static void calls_on_uninitialised_instance_return_not_init(void **state)
{
    spo_observer_t o;
    spo_real_t v[4] = {0};
    spo_diag_t d;
    uint32_t age;
    uint8_t ex;
    (void)state;
    memset(&o, 0, sizeof o);
    assert_int_equal(spo_receive(&o, 0u, 0u, v, 1u), SPO_ERR_NOT_INIT);
    assert_int_equal(spo_advance(&o, 10u), SPO_ERR_NOT_INIT);
    assert_int_equal(spo_get_estimate(&o, v, 4u, v, 4u), SPO_ERR_NOT_INIT);
    assert_int_equal(spo_get_held(&o, SPO_CH_SLOW, v, v, 4u), SPO_ERR_NOT_INIT);
    assert_int_equal(spo_get_diag(&o, &d), SPO_ERR_NOT_INIT);
    assert_int_equal(spo_node_age(&o, 0u, &age, &ex), SPO_ERR_NOT_INIT);
}

static void getters_reject_null_small_buffers_and_bad_indices(void **state)
{
    spo_observer_t o;
    spo_real_t b[SPO_MAX_NY];
    uint32_t age;
    uint8_t ex;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_advance(NULL, 1u), SPO_ERR_NULL);
    assert_int_equal(spo_receive(NULL, 0u, 0u, b, 2u), SPO_ERR_NULL);
    assert_int_equal(spo_get_estimate(&o, NULL, 3u, b, 2u), SPO_ERR_NULL);
    assert_int_equal(spo_get_estimate(&o, b, 2u, b, 2u), SPO_ERR_ARG);  /* n_x = 3 */
    assert_int_equal(spo_get_estimate(&o, b, 3u, b, 1u), SPO_ERR_ARG);  /* n_z = 2 */
    assert_int_equal(spo_get_held(&o, SPO_CH_SLOW, NULL, b, 3u), SPO_ERR_NULL);
    assert_int_equal(spo_get_held(&o, SPO_CH_SLOW, b, b, 2u), SPO_ERR_ARG); /* n_ys = 3 */
    assert_int_equal(spo_get_held(&o, 3u, b, b, SPO_MAX_NY), SPO_ERR_ARG);
    assert_int_equal(spo_get_diag(&o, NULL), SPO_ERR_NULL);
    assert_int_equal(spo_node_age(&o, 5u, &age, &ex), SPO_ERR_NODE);
    assert_int_equal(spo_node_age(&o, 0u, NULL, &ex), SPO_ERR_NULL);
    assert_int_equal(spo_node_age(&o, 0u, &age, NULL), SPO_ERR_NULL);
}

/* ------------------------------------------------------------ jump tests */

/* Flow the multi-node observer for a while so every state is non-zero. */
static void warm(spo_observer_t *o)
{
    assert_int_equal(spo_init(o, &multinode_cfg, 1000u), SPO_OK);
    assert_int_equal(spo_advance(o, 51000u), SPO_OK);
}

static void slow_jump_resets_only_its_block_to_received_and_C1s_x(void **state)
{
    spo_observer_t o, before;
    double x[SPO_MAX_NX], z[SPO_MAX_NZ];
    double ys0[SPO_MAX_NY], yos0[SPO_MAX_NY], ys[SPO_MAX_NY], yos[SPO_MAX_NY];
    double yf0[SPO_MAX_NY], yof0[SPO_MAX_NY], yf[SPO_MAX_NY], yof[SPO_MAX_NY];
    double u0[SPO_MAX_NY], uo0[SPO_MAX_NY], u[SPO_MAX_NY], uo[SPO_MAX_NY];
    const spo_real_t v_b[1] = {to_real(-1.5)};
    const spo_real_t v_a[2] = {to_real(0.7), to_real(-0.3)};
    (void)state;
    warm(&o);
    /* give node B a held value first, so "untouched" is not just zero */
    assert_int_equal(spo_receive(&o, MN_SLOW_B, 51000u, v_b, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 61000u), SPO_OK);
    held(&o, SPO_CH_SLOW, ys0, yos0);
    held(&o, SPO_CH_FAST, yf0, yof0);
    held(&o, SPO_CH_INPUT, u0, uo0);
    estimate(&o, x, z);
    memcpy(&before, &o, sizeof o);

    assert_int_equal(spo_receive(&o, MN_SLOW_A, 61000u, v_a, 2u), SPO_OK);
    assert_int_equal(spo_advance(&o, 61000u), SPO_OK);
    held(&o, SPO_CH_SLOW, ys, yos);
    held(&o, SPO_CH_FAST, yf, yof);
    held(&o, SPO_CH_INPUT, u, uo);

    /* node A (rows 0, 1): received values and C1s x_o at the jump */
    assert_true(ys[0] == from_real(v_a[0]) && ys[1] == from_real(v_a[1]));
    ASSERT_NEAR(yos[0], row_dot(multinode_C1s, 0, 3, x), output_tol(2.0));
    ASSERT_NEAR(yos[1], row_dot(multinode_C1s, 1, 3, x), output_tol(2.0));
    /* node B (row 2) keeps what it had, and it was not zero */
    assert_true(ys[2] == ys0[2] && yos[2] == yos0[2]);
    assert_true(ys[2] == -1.5 && yos[2] != 0.0);
    /* other channels untouched, estimates not moved by the jump itself */
    assert_memory_equal(yf, yf0, sizeof yf);
    assert_memory_equal(yof, yof0, sizeof yof);
    assert_memory_equal(u, u0, sizeof u);
    assert_memory_equal(o.w, before.w, sizeof o.w);
}

static void fast_jump_resets_only_its_row_to_received_and_C2s_x_plus_C2f_z(void **state)
{
    spo_observer_t o;
    double x[SPO_MAX_NX], z[SPO_MAX_NZ];
    double ys0[SPO_MAX_NY], yos0[SPO_MAX_NY], ys[SPO_MAX_NY], yos[SPO_MAX_NY];
    double yf0[SPO_MAX_NY], yof0[SPO_MAX_NY], yf[SPO_MAX_NY], yof[SPO_MAX_NY];
    double u0[SPO_MAX_NY], uo0[SPO_MAX_NY], u[SPO_MAX_NY], uo[SPO_MAX_NY];
    const spo_real_t v_a[1] = {to_real(2.25)};
    const spo_real_t v_b[1] = {to_real(-0.625)};
    double expected;
    (void)state;
    warm(&o);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 51000u, v_a, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 53000u), SPO_OK);
    held(&o, SPO_CH_SLOW, ys0, yos0);
    held(&o, SPO_CH_FAST, yf0, yof0);
    held(&o, SPO_CH_INPUT, u0, uo0);
    estimate(&o, x, z);

    assert_int_equal(spo_receive(&o, MN_FAST_B, 53000u, v_b, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 53000u), SPO_OK);
    held(&o, SPO_CH_SLOW, ys, yos);
    held(&o, SPO_CH_FAST, yf, yof);
    held(&o, SPO_CH_INPUT, u, uo);

    expected = row_dot(multinode_C2s, 1, 3, x) + row_dot(multinode_C2f, 1, 2, z);
    assert_true(yf[1] == -0.625);
    ASSERT_NEAR(yof[1], expected, output_tol(2.0));
    assert_true(yf[0] == yf0[0] && yof[0] == yof0[0] && yf[0] == 2.25);
    assert_memory_equal(ys, ys0, sizeof ys);
    assert_memory_equal(yos, yos0, sizeof yos);
    assert_memory_equal(u, u0, sizeof u);
}

static void input_jump_sets_only_held_input(void **state)
{
    spo_observer_t o;
    double ys0[SPO_MAX_NY], yos0[SPO_MAX_NY], ys[SPO_MAX_NY], yos[SPO_MAX_NY];
    double yf0[SPO_MAX_NY], yof0[SPO_MAX_NY], yf[SPO_MAX_NY], yof[SPO_MAX_NY];
    double u[SPO_MAX_NY], uo[SPO_MAX_NY];
    const spo_real_t v[2] = {to_real(3.0), to_real(-4.5)};
    (void)state;
    warm(&o);
    held(&o, SPO_CH_SLOW, ys0, yos0);
    held(&o, SPO_CH_FAST, yf0, yof0);
    assert_int_equal(spo_receive(&o, MN_INPUT, 51000u, v, 2u), SPO_OK);
    assert_int_equal(spo_advance(&o, 51000u), SPO_OK);
    held(&o, SPO_CH_INPUT, u, uo);
    held(&o, SPO_CH_SLOW, ys, yos);
    held(&o, SPO_CH_FAST, yf, yof);
    assert_true(u[0] == 3.0 && u[1] == -4.5);
    assert_true(uo[0] == 0.0 && uo[1] == 0.0); /* input has no observer output */
    assert_memory_equal(ys, ys0, sizeof ys);
    assert_memory_equal(yos, yos0, sizeof yos);
    assert_memory_equal(yf, yf0, sizeof yf);
    assert_memory_equal(yof, yof0, sizeof yof);
}

/* The flow after jumps is `eqn: observer` with the held innovations: one
 * Euler step computed here in double from the matrices and held values. */
static void euler_step_after_jumps_follows_observer_equation(void **state)
{
    /* multinode matrices in double (same numbers as paper_config.c) */
    static const double A11[] = {-1.0, 0.2, 0.0, 0.1, -0.5, 0.3, 0.0, -0.2, -0.8};
    static const double A12[] = {0.5, 0.0, 0.0, 0.4, 0.1, 0.1};
    static const double A21e[] = {2.0, 0.0, 1.0, 0.0, 3.0, -1.0};
    static const double A22e[] = {-20.0, 1.0, 0.0, -30.0};
    static const double B1[] = {1.0, 0.0, 0.0, 0.5, 0.2, 0.0};
    static const double B2e[] = {0.0, 1.0, 2.0, 0.0};
    static const double L1s[] = {0.5, 0.0, 0.1, 0.0, 0.4, 0.0, 0.0, 0.0, 0.3};
    static const double L1f[] = {0.2, 0.0, 0.0, 0.1, 0.0, 0.0};
    static const double L2se[] = {1.0, 0.0, 0.0, 0.0, 2.0, 0.5};
    static const double L2fe[] = {5.0, 0.0, 0.0, 4.0};
    const spo_real_t vs[2] = {to_real(0.9), to_real(-0.4)};
    const spo_real_t vf[1] = {to_real(1.3)};
    const spo_real_t vu[2] = {to_real(0.6), to_real(-0.2)};
    spo_observer_t o;
    double x[3], z[2], x1[3], z1[2], ys[SPO_MAX_NY], yos[SPO_MAX_NY], yf[SPO_MAX_NY],
        yof[SPO_MAX_NY], u[SPO_MAX_NY], uo[SPO_MAX_NY], rs[3], rf[2];
    const double h = 250e-6;
    size_t i;
    (void)state;
    warm(&o);
    assert_int_equal(spo_receive(&o, MN_SLOW_A, 51000u, vs, 2u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 51000u, vf, 1u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_INPUT, 51000u, vu, 2u), SPO_OK);
    assert_int_equal(spo_advance(&o, 51000u), SPO_OK);
    estimate(&o, x, z);
    held(&o, SPO_CH_SLOW, ys, yos);
    held(&o, SPO_CH_FAST, yf, yof);
    held(&o, SPO_CH_INPUT, u, uo);
    for (i = 0; i < 3; i++) {
        rs[i] = ys[i] - yos[i];
    }
    for (i = 0; i < 2; i++) {
        rf[i] = yf[i] - yof[i];
    }
    assert_int_equal(spo_advance(&o, 51250u), SPO_OK); /* exactly one step */
    estimate(&o, x1, z1);
    for (i = 0; i < 3; i++) {
        const double dx = row_dot(A11, i, 3, x) + row_dot(A12, i, 2, z) + row_dot(B1, i, 2, u) +
                          row_dot(L1s, i, 3, rs) + row_dot(L1f, i, 2, rf);
        ASSERT_NEAR(x1[i], x[i] + h * dx, output_tol(2.0));
    }
    for (i = 0; i < 2; i++) {
        const double dz = row_dot(A21e, i, 3, x) + row_dot(A22e, i, 2, z) + row_dot(B2e, i, 2, u) +
                          row_dot(L2se, i, 3, rs) + row_dot(L2fe, i, 2, rf);
        ASSERT_NEAR(z1[i], z[i] + h * dz, output_tol(2.0));
    }
}

/* ------------------------------------------------------------ flow tests */

/* x' = -x + 0.5 z, z' = 2 x - 4 z, no output injection: closed form
 * e^{Mt} = e^{st}(cosh(qt) I + sinh(qt)/q (M - sI)), s = tr/2,
 * q = sqrt(s^2 - det). */
static const spo_node_cfg_t lin_nodes[] = {{SPO_CH_SLOW, 0, 1}};
static const spo_coef_t lin_A11[] = {SPO_COEF(-1.0)};
static const spo_coef_t lin_A12[] = {SPO_COEF(0.5)};
static const spo_coef_t lin_A21[] = {SPO_COEF(2.0)};
static const spo_coef_t lin_A22[] = {SPO_COEF(-4.0)};
static const spo_coef_t lin_zero[] = {SPO_COEF(0.0)};
static const spo_real_t lin_x0[] = {SPO_REAL(1.0)};
static const spo_real_t lin_z0[] = {SPO_REAL(-1.0)};
static const spo_config_t lin_cfg =
    TEST_CFG_1X1(lin_nodes, lin_A11, lin_A12, lin_A21, lin_A22, lin_zero, lin_zero, lin_zero,
                 lin_x0, lin_z0, 1000u, 1000000u, SPO_Q_SIG, SPO_Q_COEF, SPO_REAL(100.0));

static void closed_form(double t, double *x, double *z)
{
    const double m11 = -1.0, m12 = 0.5, m21 = 2.0, m22 = -4.0;
    const double s = 0.5 * (m11 + m22), det = m11 * m22 - m12 * m21;
    const double q = sqrt(s * s - det);
    const double e = exp(s * t), c = cosh(q * t), sh = sinh(q * t) / q;
    const double x0 = 1.0, z0 = -1.0;
    *x = e * (c * x0 + sh * ((m11 - s) * x0 + m12 * z0));
    *z = e * (c * z0 + sh * (m21 * x0 + (m22 - s) * z0));
}

static double euler_error_at_1s(uint32_t step_us)
{
    spo_config_t c = lin_cfg;
    spo_observer_t o;
    double x, z, xe, ze;
    uint32_t t;
    c.max_step_us = step_us;
    assert_int_equal(spo_init(&o, &c, 0u), SPO_OK);
    for (t = 10000u; t <= 1000000u; t += 10000u) {
        assert_int_equal(spo_advance(&o, t), SPO_OK);
    }
    estimate(&o, &x, &z);
    closed_form(1.0, &xe, &ze);
    return sqrt((x - xe) * (x - xe) + (z - ze) * (z - ze));
}

static void euler_flow_error_against_closed_form_halves_with_step(void **state)
{
    const double e2 = euler_error_at_1s(2000u);
    const double e1 = euler_error_at_1s(1000u);
    const double eh = euler_error_at_1s(500u);
    (void)state;
    print_message("Euler error at t=1 s: h=2ms %.4g, 1ms %.4g, 0.5ms %.4g\n", e2, e1, eh);
    /* first order: the global error is C h + O(h^2) (h |lambda|max <= 0.009) */
    assert_true(e2 / e1 > 1.9 && e2 / e1 < 2.1);
    assert_true(e1 / eh > 1.9 && e1 / eh < 2.1);
    /* and it is small: |C| <= T/2 max|M^2 x| ~ 1 for this system */
    assert_true(e1 < 1e-3);
}

static void packet_between_ticks_takes_effect_at_its_own_time(void **state)
{
    spo_observer_t o, ref;
    double x_at[SPO_MAX_NX], z_at[SPO_MAX_NZ], x_tick[SPO_MAX_NX], z_tick[SPO_MAX_NZ];
    double ys[SPO_MAX_NY], yos[SPO_MAX_NY];
    const spo_real_t v[2] = {to_real(0.1), to_real(0.2)};
    uint32_t age;
    uint8_t ex;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_init(&ref, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_advance(&o, 10000u), SPO_OK);            /* tick */
    assert_int_equal(spo_receive(&o, MN_SLOW_A, 13300u, v, 2u), SPO_OK); /* between ticks */
    assert_int_equal(spo_advance(&o, 20000u), SPO_OK);            /* next tick */

    /* the reference flows without packets: x(13.3 ms) and x(20 ms) */
    assert_int_equal(spo_advance(&ref, 13300u), SPO_OK);
    estimate(&ref, x_at, z_at);
    assert_int_equal(spo_advance(&ref, 20000u), SPO_OK);
    estimate(&ref, x_tick, z_tick);

    held(&o, SPO_CH_SLOW, ys, yos);
    ASSERT_NEAR(yos[0], row_dot(multinode_C1s, 0, 3, x_at), output_tol(2.0));
    ASSERT_NEAR(yos[1], row_dot(multinode_C1s, 1, 3, x_at), output_tol(2.0));
    /* sampling at the tick instead would be visibly different */
    assert_true(fabs(row_dot(multinode_C1s, 0, 3, x_tick) - row_dot(multinode_C1s, 0, 3, x_at)) >
                100.0 * output_tol(2.0));
    assert_int_equal(spo_node_age(&o, MN_SLOW_A, &age, &ex), SPO_OK);
    assert_int_equal(age, 20000u - 13300u);
}

/* The same event sequence started just before the 32-bit timer wraps and
 * far from it gives bit-identical results. */
static void run_wrap_sequence(spo_observer_t *o, uint32_t t0)
{
    const spo_real_t vf[1] = {to_real(0.4)};
    const spo_real_t vs[2] = {to_real(-0.2), to_real(0.3)};
    assert_int_equal(spo_init(o, &multinode_cfg, t0), SPO_OK);
    assert_int_equal(spo_advance(o, t0 + 2500u), SPO_OK);
    assert_int_equal(spo_receive(o, MN_FAST_A, t0 + 4000u, vf, 1u), SPO_OK);
    assert_int_equal(spo_receive(o, MN_SLOW_A, t0 + 7300u, vs, 2u), SPO_OK);
    assert_int_equal(spo_advance(o, t0 + 10000u), SPO_OK);
}

static void timer_wraparound_gives_same_result_as_unwrapped_timer(void **state)
{
    spo_observer_t w, n;
    const uint32_t t0w = UINT32_MAX - 4999u; /* wraps 5000 us after start */
    spo_diag_t dw, dn;
    uint32_t age;
    uint8_t ex;
    (void)state;
    run_wrap_sequence(&w, t0w);
    run_wrap_sequence(&n, 1000u);
    assert_memory_equal(w.w, n.w, sizeof w.w);
    assert_memory_equal(w.yos_hat, n.yos_hat, sizeof w.yos_hat);
    assert_memory_equal(w.yof_hat, n.yof_hat, sizeof w.yof_hat);
    dw = diag_of(&w);
    dn = diag_of(&n);
    assert_int_equal(dw.t_us, 5000u); /* t0w + 10000 mod 2^32 */
    assert_int_equal(dn.t_us, 11000u);
    assert_int_equal(dw.accepted, 2u);
    assert_int_equal(dw.rejected_stale, 0u);
    assert_int_equal(spo_node_age(&w, MN_SLOW_A, &age, &ex), SPO_OK);
    assert_int_equal(age, 2700u);
    assert_int_equal(spo_node_age(&w, MN_FAST_A, &age, &ex), SPO_OK);
    assert_int_equal(age, 6000u);
    /* and a time before the wrap is still "before" after it */
    assert_int_equal(spo_advance(&w, UINT32_MAX - 10u), SPO_ERR_STALE);
}

/* ------------------------------------------------------- queue and order */

static void full_queue_drops_packet_counts_it_and_keeps_queued_ones(void **state)
{
    spo_observer_t o, before;
    spo_real_t v[1];
    spo_diag_t d;
    double yf[SPO_MAX_NY], yof[SPO_MAX_NY];
    uint32_t i;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    for (i = 0; i < SPO_QUEUE_LEN; i++) {
        v[0] = to_real((double)i);
        assert_int_equal(spo_receive(&o, MN_FAST_A, 100u * (i + 1u), v, 1u), SPO_OK);
    }
    memcpy(&before, &o, sizeof o);
    v[0] = to_real(999.0);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 100u * (SPO_QUEUE_LEN + 1u), v, 1u),
                     SPO_ERR_QUEUE_FULL);
    assert_memory_equal(o.ring, before.ring, sizeof o.ring);
    assert_state_equal(&o, &before);
    d = diag_of(&o);
    assert_int_equal(d.queue_overflows, 1u);
    assert_int_equal(d.last_error, SPO_ERR_QUEUE_FULL);

    assert_int_equal(spo_advance(&o, 100u * (SPO_QUEUE_LEN + 1u)), SPO_OK);
    d = diag_of(&o);
    assert_int_equal(d.accepted, SPO_QUEUE_LEN);
    held(&o, SPO_CH_FAST, yf, yof);
    assert_true(yf[0] == (double)(SPO_QUEUE_LEN - 1u)); /* last queued, not the dropped one */
    assert_int_equal(spo_receive(&o, MN_FAST_A, 100u * (SPO_QUEUE_LEN + 2u), v, 1u), SPO_OK);
}

static void queued_packets_are_applied_in_timestamp_order(void **state)
{
    spo_observer_t o, ref;
    const spo_real_t late[1] = {to_real(1.0)};
    const spo_real_t early[1] = {to_real(-2.0)};
    const spo_real_t slow[2] = {to_real(0.5), to_real(0.5)};
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_init(&ref, &multinode_cfg, 0u), SPO_OK);
    /* queued out of order */
    assert_int_equal(spo_receive(&o, MN_FAST_A, 3000u, late, 1u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_SLOW_A, 2500u, slow, 2u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 2000u, early, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 4000u), SPO_OK);
    /* reference: each packet delivered exactly at its time */
    assert_int_equal(spo_advance(&ref, 2000u), SPO_OK);
    assert_int_equal(spo_receive(&ref, MN_FAST_A, 2000u, early, 1u), SPO_OK);
    assert_int_equal(spo_advance(&ref, 2500u), SPO_OK);
    assert_int_equal(spo_receive(&ref, MN_SLOW_A, 2500u, slow, 2u), SPO_OK);
    assert_int_equal(spo_advance(&ref, 3000u), SPO_OK);
    assert_int_equal(spo_receive(&ref, MN_FAST_A, 3000u, late, 1u), SPO_OK);
    assert_int_equal(spo_advance(&ref, 4000u), SPO_OK);
    assert_memory_equal(o.w, ref.w, sizeof o.w);
    assert_memory_equal(o.yf_hat, ref.yf_hat, sizeof o.yf_hat);
    assert_memory_equal(o.yof_hat, ref.yof_hat, sizeof o.yof_hat);
    assert_true(from_real(o.yf_hat[0]) == 1.0);
    assert_int_equal(diag_of(&o).accepted, 3u);
}

static void packet_stamped_after_advance_target_stays_queued(void **state)
{
    spo_observer_t o;
    const spo_real_t v[1] = {to_real(0.8)};
    uint32_t age;
    uint8_t ex;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_FAST_B, 8000u, v, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 5000u), SPO_OK);
    assert_int_equal(diag_of(&o).accepted, 0u);
    assert_true(o.yf_hat[1] == 0);
    assert_int_equal(spo_advance(&o, 9000u), SPO_OK);
    assert_int_equal(diag_of(&o).accepted, 1u);
    assert_true(from_real(o.yf_hat[1]) == from_real(v[0]));
    assert_int_equal(spo_node_age(&o, MN_FAST_B, &age, &ex), SPO_OK);
    assert_int_equal(age, 1000u);
}

/* ------------------------------------------------------ rejected inputs */

static void unknown_node_is_rejected_counted_and_state_untouched(void **state)
{
    spo_observer_t o, before;
    const spo_real_t v[2] = {to_real(1.0), to_real(1.0)};
    spo_diag_t d;
    (void)state;
    warm(&o);
    memcpy(&before, &o, sizeof o);
    assert_int_equal(spo_receive(&o, 5u, 51000u, v, 1u), SPO_ERR_NODE);
    assert_int_equal(spo_receive(&o, 255u, 51000u, v, 1u), SPO_ERR_NODE);
    assert_state_equal(&o, &before);
    d = diag_of(&o);
    assert_int_equal(d.rejected_node, 2u);
    assert_int_equal(d.rejected_length + d.rejected_nonfinite + d.queue_overflows, 0u);
    assert_int_equal(d.last_error, SPO_ERR_NODE);
}

static void wrong_length_is_rejected_counted_and_state_untouched(void **state)
{
    spo_observer_t o, before;
    const spo_real_t v[3] = {to_real(1.0), to_real(1.0), to_real(1.0)};
    spo_diag_t d;
    (void)state;
    warm(&o);
    memcpy(&before, &o, sizeof o);
    assert_int_equal(spo_receive(&o, MN_SLOW_A, 51000u, v, 1u), SPO_ERR_LENGTH); /* needs 2 */
    assert_int_equal(spo_receive(&o, MN_SLOW_A, 51000u, v, 3u), SPO_ERR_LENGTH);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 51000u, v, 0u), SPO_ERR_LENGTH);
    assert_state_equal(&o, &before);
    d = diag_of(&o);
    assert_int_equal(d.rejected_length, 3u);
    assert_int_equal(d.rejected_node, 0u);
    assert_int_equal(d.last_error, SPO_ERR_LENGTH);
}

static void nonfinite_value_is_rejected_counted_and_state_untouched(void **state)
{
#if SPO_TEST_FIXED
    (void)state;
    skip(); /* fixed-point values are always finite */
#else
    spo_observer_t o, before;
    const spo_real_t vnan[2] = {0.5f, (float)NAN};
    const spo_real_t vinf[1] = {-(float)INFINITY};
    spo_diag_t d;
    (void)state;
    warm(&o);
    memcpy(&before, &o, sizeof o);
    assert_int_equal(spo_receive(&o, MN_SLOW_A, 51000u, vnan, 2u), SPO_ERR_NONFINITE);
    assert_int_equal(spo_receive(&o, MN_FAST_B, 51000u, vinf, 1u), SPO_ERR_NONFINITE);
    assert_state_equal(&o, &before);
    d = diag_of(&o);
    assert_int_equal(d.rejected_nonfinite, 2u);
    assert_int_equal(d.last_error, SPO_ERR_NONFINITE);
#endif
}

static void null_values_are_rejected_and_state_untouched(void **state)
{
    spo_observer_t o, before;
    (void)state;
    warm(&o);
    memcpy(&before, &o, sizeof o);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 51000u, NULL, 1u), SPO_ERR_NULL);
    assert_state_equal(&o, &before);
    assert_int_equal(diag_of(&o).last_error, SPO_ERR_NULL);
}

static void stale_packet_is_rejected_counted_and_state_untouched(void **state)
{
    spo_observer_t o, ref;
    const spo_real_t v[1] = {to_real(5.0)};
    spo_diag_t d;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_init(&ref, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_advance(&o, 5000u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 4000u, v, 1u), SPO_OK); /* ISR cannot know */
    assert_int_equal(spo_advance(&o, 6000u), SPO_ERR_STALE);
    assert_int_equal(spo_advance(&ref, 5000u), SPO_OK);
    assert_int_equal(spo_advance(&ref, 6000u), SPO_OK);
    /* the packet had no effect: same as never receiving it */
    assert_memory_equal(o.w, ref.w, sizeof o.w);
    assert_memory_equal(o.yf_hat, ref.yf_hat, sizeof o.yf_hat);
    assert_memory_equal(o.age_us, ref.age_us, sizeof o.age_us);
    d = diag_of(&o);
    assert_int_equal(d.rejected_stale, 1u);
    assert_int_equal(d.accepted, 0u);
    assert_int_equal(d.t_us, 6000u);
    assert_int_equal(d.last_error, SPO_ERR_STALE);
}

static void advance_to_earlier_time_is_rejected_and_state_untouched(void **state)
{
    spo_observer_t o, before;
    spo_diag_t d;
    (void)state;
    warm(&o);
    memcpy(&before, &o, sizeof o);
    assert_int_equal(spo_advance(&o, 50999u), SPO_ERR_STALE);
    assert_state_equal(&o, &before);
    d = diag_of(&o);
    assert_int_equal(d.t_us, 51000u);
    assert_int_equal(d.rejected_stale, 0u); /* not a packet */
    assert_int_equal(d.last_error, SPO_ERR_STALE);
}

static void last_error_reports_the_most_recent_failure_of_either_context(void **state)
{
    spo_observer_t o;
    const spo_real_t v[1] = {0};
    (void)state;
    warm(&o);
    assert_int_equal(spo_advance(&o, 100u), SPO_ERR_STALE); /* main */
    assert_int_equal(diag_of(&o).last_error, SPO_ERR_STALE);
    assert_int_equal(spo_receive(&o, 9u, 51000u, v, 1u), SPO_ERR_NODE); /* receive */
    assert_int_equal(diag_of(&o).last_error, SPO_ERR_NODE);
    assert_int_equal(spo_advance(&o, 100u), SPO_ERR_STALE); /* main again */
    assert_int_equal(diag_of(&o).last_error, SPO_ERR_STALE);
    assert_int_equal(spo_advance(&o, 60000u), SPO_OK); /* success keeps the last error */
    assert_int_equal(diag_of(&o).last_error, SPO_ERR_STALE);
}

/* The receive error count only announces "a receive error happened since the main
 * context's last one"; it wraps. Saturating it (as it once did) made every
 * receive error after the 2^32 - 1st invisible to last_error. */
static void receive_error_after_error_count_wrap_is_still_the_newest(void **state)
{
    spo_observer_t o;
    const spo_real_t v[1] = {0};
    (void)state;
    warm(&o);
    o.rx[o.rx_ver & 1u].errors = UINT32_MAX; /* white box: 2^32 - 1 receive errors so far */
    assert_int_equal(spo_advance(&o, 100u), SPO_ERR_STALE); /* main, records UINT32_MAX */
    assert_int_equal(diag_of(&o).last_error, SPO_ERR_STALE);
    assert_int_equal(spo_receive(&o, 9u, 51000u, v, 1u), SPO_ERR_NODE); /* receive, newer */
    assert_int_equal(diag_of(&o).last_error, SPO_ERR_NODE);
    assert_int_equal(spo_advance(&o, 100u), SPO_ERR_STALE);
    assert_int_equal(diag_of(&o).last_error, SPO_ERR_STALE);
}

/* head - tail > SPO_QUEUE_LEN cannot happen with one producer (two ISRs
 * calling spo_receive can cause it): the queue is discarded, the status
 * says so, time still advances and the queue works again afterwards. */
static void impossible_queue_indices_are_discarded_and_reported(void **state)
{
    spo_observer_t o, ref;
    const spo_real_t v[1] = {to_real(0.5)};
    spo_diag_t d;
    (void)state;
    warm(&o);
    warm(&ref);
    o.head = (uint8_t)(o.tail + SPO_QUEUE_LEN + 1u); /* white box */
    assert_int_equal(spo_receive(&o, MN_FAST_A, 52000u, v, 1u), SPO_ERR_QUEUE_FULL);
    assert_int_equal(spo_advance(&o, 61000u), SPO_ERR_QUEUE_CORRUPT);
    assert_int_equal(spo_advance(&ref, 61000u), SPO_OK);
    d = diag_of(&o);
    assert_int_equal(d.t_us, 61000u);
    assert_int_equal(d.accepted, 0u);
    assert_int_equal(d.last_error, SPO_ERR_QUEUE_CORRUPT);
    assert_int_equal((uint8_t)(o.head - o.tail), 0u);
    assert_memory_equal(o.w, ref.w, sizeof o.w); /* no slot was applied */
    assert_memory_equal(o.yf_hat, ref.yf_hat, sizeof o.yf_hat);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 62000u, v, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 63000u), SPO_OK);
    assert_int_equal(diag_of(&o).accepted, 1u);
}

/* The ring indices are bytes counting mod 256: many more packets than 256
 * pass through, in bursts that fill the queue exactly, none lost. */
static void queue_indices_wrap_mod_256_without_losing_packets(void **state)
{
    spo_observer_t o;
    spo_real_t v[1];
    uint32_t i, t = 0u;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    for (i = 0; i < 1000u; i++) {
        v[0] = to_real((double)(i % 7u));
        t += 10u;
        assert_int_equal(spo_receive(&o, MN_FAST_A, t, v, 1u), SPO_OK);
        if (i % SPO_QUEUE_LEN == SPO_QUEUE_LEN - 1u) {
            assert_int_equal(spo_receive(&o, MN_FAST_A, t, v, 1u), SPO_ERR_QUEUE_FULL);
            assert_int_equal(spo_advance(&o, t), SPO_OK);
        }
    }
    assert_int_equal(spo_advance(&o, t), SPO_OK);
    assert_int_equal(diag_of(&o).accepted, 1000u);
    assert_int_equal(diag_of(&o).queue_overflows, 1000u / SPO_QUEUE_LEN);
    assert_true(from_real(o.yf_hat[0]) == (double)(999u % 7u));
}

/* ------------------------------------------------------ ages and MATI */

static void node_age_exceeding_channel_mati_sets_flag_until_reception(void **state)
{
    spo_observer_t o;
    const spo_real_t v[1] = {to_real(0.1)};
    uint32_t age;
    uint8_t ex;
    (void)state;
    assert_int_equal(spo_init(&o, &paper_cfg, 0u), SPO_OK);
    assert_int_equal(spo_advance(&o, 7000u), SPO_OK); /* fast MATI exactly */
    assert_int_equal(spo_node_age(&o, PAPER_NODE_FAST, &age, &ex), SPO_OK);
    assert_int_equal(age, 7000u);
    assert_int_equal(ex, 0u);
    assert_int_equal(spo_advance(&o, 7001u), SPO_OK);
    assert_int_equal(spo_node_age(&o, PAPER_NODE_FAST, &age, &ex), SPO_OK);
    assert_int_equal(ex, 1u);
    assert_int_equal(diag_of(&o).mati_exceeded_mask, 1u << PAPER_NODE_FAST);
    assert_int_equal(spo_receive(&o, PAPER_NODE_FAST, 7001u, v, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 150001u), SPO_OK);
    /* fast silent again for 143 ms, slow and input for 150.001 ms */
    assert_int_equal(diag_of(&o).mati_exceeded_mask, 0x7u);
    assert_int_equal(spo_node_age(&o, PAPER_NODE_SLOW, &age, &ex), SPO_OK);
    assert_int_equal(age, 150001u);
    assert_int_equal(spo_node_age(&o, PAPER_NODE_FAST, &age, &ex), SPO_OK);
    assert_int_equal(age, 143000u);
}

/* Round robin over a channel's two nodes, one packet per channel MATI: the
 * channel never goes a MATI without a packet, so its flag (the certificate's
 * assumption) stays clear, while each node is silent for two MATIs and its
 * per-node flag is set. The multinode configuration: slow nodes 0 and 3,
 * fast nodes 1 and 4 (MATI 100 ms, 5 ms), input node 2 (100 ms). */
static void round_robin_at_the_channel_mati_keeps_the_channel_flag_clear(void **state)
{
    spo_observer_t o;
    const spo_real_t v1[1] = {to_real(0.1)}, v2[2] = {to_real(0.1), to_real(-0.1)};
    const uint8_t fast[2] = {1u, 4u}, slow[2] = {0u, 3u};
    uint32_t t, k = 0u, node_flagged = 0u, slow_k = 0u;
    spo_diag_t d;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    for (t = 5000u; t <= 1000000u; t += 5000u, k++) {
        assert_int_equal(spo_receive(&o, fast[k % 2u], t, v1, 1u), SPO_OK);
        if (t % 100000u == 0u) {
            const uint8_t s = slow[slow_k++ % 2u];
            assert_int_equal(spo_receive(&o, s, t, v2, s == 0u ? 2u : 1u), SPO_OK);
            assert_int_equal(spo_receive(&o, 2u, t, v2, 2u), SPO_OK);
        }
        assert_int_equal(spo_advance(&o, t), SPO_OK);
        d = diag_of(&o);
        assert_int_equal(d.mati_channel_mask, 0u);
        /* one tick before the next packet: every channel at most its MATI old */
        assert_int_equal(spo_advance(&o, t + 4999u), SPO_OK);
        d = diag_of(&o);
        assert_int_equal(d.mati_channel_mask, 0u);
        if (t >= 10000u) {
            /* the fast node that did not just send is 9.999 ms old, beyond 5 ms */
            assert_true((d.mati_exceeded_mask & (1u << fast[(k + 1u) % 2u])) != 0u);
            node_flagged++;
        }
    }
    assert_int_equal(node_flagged, 199u);
    assert_int_equal(diag_of(&o).accepted, 200u + 2u * 10u);
}

/* A channel none of whose nodes sends: flagged exactly once its youngest
 * node is older than the channel's MATI, and cleared by one packet of any
 * of its nodes. */
static void silent_channel_sets_the_channel_flag(void **state)
{
    spo_observer_t o;
    const spo_real_t v1[1] = {to_real(0.1)};
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_receive(&o, 1u, 1000u, v1, 1u), SPO_OK);
    assert_int_equal(spo_receive(&o, 4u, 2000u, v1, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 7000u), SPO_OK); /* youngest fast node: 5 ms, the MATI */
    assert_int_equal(diag_of(&o).mati_channel_mask, 0u);
    assert_int_equal(diag_of(&o).mati_exceeded_mask, 1u << 1u); /* node 1: 6 ms */
    assert_int_equal(spo_advance(&o, 7001u), SPO_OK);
    assert_int_equal(diag_of(&o).mati_channel_mask, 1u << SPO_CH_FAST);
    assert_int_equal(spo_advance(&o, 100001u), SPO_OK); /* slow and input: 100.001 ms since t0 */
    assert_int_equal(diag_of(&o).mati_channel_mask, 0x7u);
    assert_int_equal(spo_receive(&o, 4u, 100001u, v1, 1u), SPO_OK);
    assert_int_equal(spo_advance(&o, 100001u), SPO_OK);
    assert_int_equal(diag_of(&o).mati_channel_mask, (1u << SPO_CH_SLOW) | (1u << SPO_CH_INPUT));
    assert_int_equal(diag_of(&o).mati_exceeded_mask, 0x1fu & ~(1u << 4u));
}

static const spo_node_cfg_t idle_nodes[] = {{SPO_CH_SLOW, 0, 1}};
static const spo_coef_t idle_zero[] = {SPO_COEF(0.0)};
static const spo_config_t idle_cfg =
    TEST_CFG_1X1(idle_nodes, idle_zero, idle_zero, idle_zero, idle_zero, idle_zero, idle_zero,
                 idle_zero, NULL, NULL, 1000000u, 150000u, SPO_Q_SIG, SPO_Q_COEF, SPO_REAL(100.0));

static void node_age_saturates_over_silences_longer_than_the_timer(void **state)
{
    spo_observer_t o;
    const uint32_t chunk = (uint32_t)INT32_MAX; /* largest single advance */
    uint32_t t = 123u, age;
    uint8_t ex;
    int k;
    (void)state;
    assert_int_equal(spo_init(&o, &idle_cfg, t), SPO_OK);
    for (k = 0; k < 3; k++) { /* 3 x (2^31 - 1) us > 2^32 us */
        t += chunk;
        assert_int_equal(spo_advance(&o, t), SPO_OK);
    }
    assert_int_equal(spo_node_age(&o, 0u, &age, &ex), SPO_OK);
    assert_int_equal(age, UINT32_MAX);
    assert_int_equal(ex, 1u);
    assert_int_equal(diag_of(&o).t_us, t);
}

static void counters_saturate_instead_of_wrapping(void **state)
{
    spo_observer_t o;
    const spo_real_t v[1] = {to_real(0.5)};
    spo_diag_t d;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    /* white box: start the counters one below the top */
    o.main.accepted = UINT32_MAX - 1u;
    o.rx[o.rx_ver & 1u].rejected_node = UINT32_MAX - 1u;
    assert_int_equal(spo_receive(&o, MN_FAST_A, 10u, v, 1u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 20u, v, 1u), SPO_OK);
    assert_int_equal(spo_receive(&o, MN_FAST_A, 30u, v, 1u), SPO_OK);
    assert_int_equal(spo_receive(&o, 9u, 30u, v, 1u), SPO_ERR_NODE);
    assert_int_equal(spo_receive(&o, 9u, 30u, v, 1u), SPO_ERR_NODE);
    assert_int_equal(spo_advance(&o, 100u), SPO_OK);
    d = diag_of(&o);
    assert_int_equal(d.accepted, UINT32_MAX);
    assert_int_equal(d.rejected_node, UINT32_MAX);
}

/* x' = 100 x from x = 1 leaves the Q20 range (+-2048) after ~76 ms: the
 * fixed build must clamp at the top of the range and count, not wrap; both
 * builds report the estimate beyond range_x (1500) as a divergence. */
static const spo_coef_t blow_A11[] = {SPO_COEF(100.0)};
static const spo_real_t blow_x0[] = {SPO_REAL(1.0)};
static const spo_config_t blow_cfg =
    TEST_CFG_1X1(idle_nodes, blow_A11, idle_zero, idle_zero, idle_zero, idle_zero, idle_zero,
                 idle_zero, blow_x0, NULL, 500u, 150000u, SPO_Q_SIG, SPO_Q_COEF, SPO_REAL(1500.0));

static void state_overflow_saturates_and_is_counted(void **state)
{
    spo_observer_t o;
    double x, z;
    spo_diag_t d;
    (void)state;
    assert_int_equal(spo_init(&o, &blow_cfg, 0u), SPO_OK);
    assert_int_equal(spo_advance(&o, 50000u), SPO_OK);
    estimate(&o, &x, &z);
    assert_true(x > 100.0 && x < 1500.0); /* (1 + 0.05)^100 = 131.5 */
    ASSERT_NEAR(x, pow(1.05, 100.0), 1e-3 * pow(1.05, 100.0));
    assert_int_equal(diag_of(&o).saturations, 0u);
    assert_int_equal(spo_advance(&o, 200000u), SPO_ERR_DIVERGED);
    d = diag_of(&o);
#if SPO_TEST_FIXED
    assert_int_equal(o.w[0], INT32_MAX); /* clamped, not wrapped negative */
    assert_true(d.saturations > 0u);
#else
    assert_true(o.w[0] > 1e8f); /* float has the range; nothing to saturate */
    assert_int_equal(d.saturations, 0u);
#endif
    assert_int_equal(d.diverged, 1u);
    assert_int_equal(d.divergences, 1u);
}

#if SPO_TEST_FIXED
/* Fixed point at the extremes of everything spo_init accepts: Q formats 1
 * and 30, every coefficient at INT32_MIN / INT32_MAX, signals at the
 * largest range INT32_MAX (so -INT32_MAX is the most negative value in
 * range), one advance of 2^31 - 1 us in 1 s sub-steps. Every intermediate
 * stays in its int64 / uint64 range (UBSan in the -san variants), results
 * clamp and are counted. Expected by hand: dx = A11 x + A12 z = (2^31 - 1)^2
 * + (2^31 - 1)^2 > 0 and dz = A21 x + A22 z < 0 push x to INT32_MAX and z to
 * INT32_MIN, beyond range: a divergence from the first advance on; after
 * the slow jump y_os = C1s x clamps to INT32_MAX, the innovation
 * -INT32_MAX - INT32_MAX clamps to INT32_MIN, and the forcings (+2^62 in
 * x, -2^62 in z) keep both at their clamps. */
static const spo_coef_t ext_max[] = {INT32_MAX};
static const spo_coef_t ext_min[] = {INT32_MIN};
static const spo_real_t ext_x0[] = {INT32_MAX};
static const spo_real_t ext_z0[] = {-INT32_MAX};

static void fixed_point_extremes_saturate_without_overflow(void **state)
{
    static const uint8_t q[2] = {1u, 30u};
    size_t i, j;
    (void)state;
    for (i = 0; i < 2u; i++) {
        for (j = 0; j < 2u; j++) {
            const spo_config_t c =
                TEST_CFG_1X1(idle_nodes, ext_max, ext_min, ext_min, ext_max, ext_max, ext_min,
                             ext_max, ext_x0, ext_z0, 1000000u, 150000u, q[i], q[j], INT32_MAX);
            const spo_real_t v[1] = {-INT32_MAX};
            spo_observer_t o;
            spo_real_t x, z, y, yo;
            spo_diag_t d;
            assert_null(spo_config_problem(&c));
            assert_int_equal(spo_init(&o, &c, 0u), SPO_OK);
            assert_int_equal(spo_advance(&o, (uint32_t)INT32_MAX), SPO_ERR_DIVERGED);
            assert_int_equal(spo_get_estimate(&o, &x, 1u, &z, 1u), SPO_ERR_DIVERGED);
            assert_int_equal(x, INT32_MAX);
            assert_int_equal(z, INT32_MIN);
            assert_int_equal(spo_receive(&o, 0u, (uint32_t)INT32_MAX, v, 1u), SPO_OK);
            assert_int_equal(spo_advance(&o, UINT32_MAX - 1u), SPO_ERR_DIVERGED); /* 2^31 - 1 us again */
            assert_int_equal(spo_get_estimate(&o, &x, 1u, &z, 1u), SPO_ERR_DIVERGED);
            assert_int_equal(spo_get_held(&o, SPO_CH_SLOW, &y, &yo, 1u), SPO_OK);
            assert_int_equal(y, -INT32_MAX);
            assert_int_equal(yo, INT32_MAX);
            assert_int_equal(x, INT32_MAX);
            assert_int_equal(z, INT32_MIN);
            d = diag_of(&o);
            assert_true(d.saturations > 2000u); /* every one of ~2147 steps clamps */
            assert_int_equal(d.accepted, 1u);
            assert_int_equal(d.divergences, 1u); /* one episode, sticky */
        }
    }
}
#endif

/* The harness includes spo.h from C++17, where the shared fields are
 * volatile; the library may be built with C11 _Atomic fields. Same layout. */
size_t spo_cxx_layout(size_t *offsets, size_t n);

static void cxx_view_of_the_instance_has_the_same_layout(void **state)
{
    const size_t c_view[] = {
        offsetof(spo_observer_t, cfg),  offsetof(spo_observer_t, w),
        offsetof(spo_observer_t, c),    offsetof(spo_observer_t, age_us),
        offsetof(spo_observer_t, main), offsetof(spo_observer_t, rx),
        offsetof(spo_observer_t, head), offsetof(spo_observer_t, tail),
        offsetof(spo_observer_t, ring),
    };
    size_t cxx_view[sizeof c_view / sizeof c_view[0]];
    const size_t n = sizeof c_view / sizeof c_view[0];
    (void)state;
    assert_int_equal(spo_cxx_layout(cxx_view, n), sizeof(spo_observer_t));
    assert_memory_equal(cxx_view, c_view, sizeof c_view);
}

/* ------------------------------------------------- instances, threads */

static void two_instances_do_not_interfere(void **state)
{
    spo_observer_t a, b, fresh;
    const spo_real_t v[2] = {to_real(0.3), to_real(-0.7)};
    spo_diag_t db;
    (void)state;
    assert_int_equal(spo_init(&a, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_init(&b, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_init(&fresh, &multinode_cfg, 0u), SPO_OK);
    assert_int_equal(spo_receive(&a, MN_SLOW_A, 1000u, v, 2u), SPO_OK);
    assert_int_equal(spo_receive(&a, 7u, 1000u, v, 2u), SPO_ERR_NODE);
    assert_int_equal(spo_advance(&a, 3000u), SPO_OK);
    assert_int_equal(spo_advance(&b, 3000u), SPO_OK);
    assert_int_equal(spo_advance(&fresh, 3000u), SPO_OK);
    assert_state_equal(&b, &fresh);
    db = diag_of(&b);
    assert_int_equal(db.accepted + db.rejected_node, 0u);
    assert_int_equal(db.last_error, SPO_OK);
    assert_int_equal(diag_of(&a).accepted, 1u);
    assert_memory_not_equal(a.w, b.w, sizeof a.w);
}

/* A producer thread plays the receive ISR; the test thread is the main
 * context. The producer publishes "now" only after the packet stamped
 * "now" is queued (as a real ISR, which runs to completion before main
 * reads the timer again), so no packet can legitimately be stale. */
typedef struct {
    spo_observer_t *obs;
    uint32_t n;
    volatile uint32_t now;
    volatile int done;
} spsc_ctx_t;

static void *producer(void *arg)
{
    spsc_ctx_t *c = (spsc_ctx_t *)arg;
    uint32_t i;
    for (i = 1; i <= c->n; i++) {
        const spo_real_t v[1] = {to_real((double)(i % 1000u))};
        while (spo_receive(c->obs, MN_FAST_A, 10u * i, v, 1u) == SPO_ERR_QUEUE_FULL) {
            /* main is behind: retry, as a device would resend; yielding lets main
             * run when the cores are shared with other work */
            (void)sched_yield();
        }
        __atomic_store_n(&c->now, 10u * i, __ATOMIC_RELEASE);
    }
    __atomic_store_n(&c->done, 1, __ATOMIC_RELEASE);
    return NULL;
}

static void concurrent_receive_and_advance_lose_no_packet(void **state)
{
    static spo_observer_t o;
    spsc_ctx_t c;
    pthread_t th;
    spo_diag_t d;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    c.obs = &o;
    c.n = 100000u;
    c.now = 0u;
    c.done = 0;
    assert_int_equal(pthread_create(&th, NULL, producer, &c), 0);
    while (!__atomic_load_n(&c.done, __ATOMIC_ACQUIRE)) {
        const uint32_t now = __atomic_load_n(&c.now, __ATOMIC_ACQUIRE);
        assert_int_equal(spo_advance(&o, now), SPO_OK);
        if (now == __atomic_load_n(&c.now, __ATOMIC_ACQUIRE)) {
            (void)sched_yield(); /* nothing new: let the producer run */
        }
    }
    assert_int_equal(pthread_join(th, NULL), 0);
    assert_int_equal(spo_advance(&o, 10u * c.n), SPO_OK);
    d = diag_of(&o);
    assert_int_equal(d.accepted, c.n);
    assert_int_equal(d.rejected_stale + d.rejected_node + d.rejected_length, 0u);
    assert_true(from_real(o.yf_hat[0]) == (double)(c.n % 1000u)); /* the last one */
}

/* A thread plays a receive ISR on another core that fails on purpose,
 * alternating unknown node and wrong length; the test thread reads
 * diagnostics meanwhile (test_isr.c does the single-core interleavings
 * deterministically). A
 * consistent snapshot has rejected_node - rejected_length in {0, 1} and
 * last_error NODE exactly when it is 1. Reading the counters one by one
 * (as spo_get_diag once did) mixes moments and breaks this. */
typedef struct {
    spo_observer_t *obs;
    uint32_t n;
    volatile int done;
} err_ctx_t;

static void *error_producer(void *arg)
{
    err_ctx_t *c = (err_ctx_t *)arg;
    const spo_real_t v[2] = {0, 0};
    uint32_t i;
    for (i = 0; i < c->n; i++) {
        volatile uint32_t spin;
        /* An interrupt rate, not a storm: spo_get_diag retries a bounded
         * number of times (SPO_SNAPSHOT_TRIES), so a producer failing
         * back to back on another core could outlast every attempt. */
        for (spin = 0u; spin < 1000u; spin++) {
        }
        if (i % 2u == 0u) {
            (void)spo_receive(c->obs, 200u, 0u, v, 1u); /* SPO_ERR_NODE */
        } else {
            (void)spo_receive(c->obs, MN_FAST_A, 0u, v, 2u); /* SPO_ERR_LENGTH */
        }
    }
    __atomic_store_n(&c->done, 1, __ATOMIC_RELEASE);
    return NULL;
}

static void diag_snapshot_is_consistent_while_receive_errors_interrupt_it(void **state)
{
    static spo_observer_t o;
    err_ctx_t c;
    pthread_t th;
    spo_diag_t d;
    uint32_t reads = 0u, bad = 0u;
    (void)state;
    assert_int_equal(spo_init(&o, &multinode_cfg, 0u), SPO_OK);
    c.obs = &o;
    c.n = 20000u;
    c.done = 0;
    assert_int_equal(pthread_create(&th, NULL, error_producer, &c), 0);
    while (!__atomic_load_n(&c.done, __ATOMIC_ACQUIRE)) {
        uint32_t diff;
        assert_int_equal(spo_get_diag(&o, &d), SPO_OK);
        reads++;
        diff = d.rejected_node - d.rejected_length;
        if (d.rejected_node == 0u && d.last_error == SPO_OK) {
            continue; /* before the first error */
        }
        if (diff > 1u || d.last_error != (diff == 1u ? SPO_ERR_NODE : SPO_ERR_LENGTH)) {
            if (bad == 0u) {
                print_error("inconsistent snapshot after %u reads: node %u length %u last %d\n",
                            reads, d.rejected_node, d.rejected_length, (int)d.last_error);
            }
            bad++;
        }
    }
    assert_int_equal(pthread_join(th, NULL), 0);
    d = diag_of(&o);
    assert_int_equal(d.rejected_node, c.n / 2u);
    assert_int_equal(d.rejected_length, c.n / 2u);
    assert_int_equal(d.last_error, SPO_ERR_LENGTH);
    assert_int_equal(bad, 0u);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(valid_configurations_have_no_config_problem),
        cmocka_unit_test(init_rejects_null_arguments),
        cmocka_unit_test(init_rejects_dimensions_beyond_capacity),
        cmocka_unit_test(init_rejects_nodes_that_do_not_partition_channels),
        cmocka_unit_test(init_rejects_bad_timing),
        cmocka_unit_test(init_rejects_missing_or_nonfinite_matrices),
        cmocka_unit_test(init_rejects_fixed_point_formats_out_of_range),
        cmocka_unit_test(init_sets_initial_estimate_time_and_zero_held_values),
        cmocka_unit_test(calls_on_uninitialised_instance_return_not_init),
        cmocka_unit_test(getters_reject_null_small_buffers_and_bad_indices),
        cmocka_unit_test(slow_jump_resets_only_its_block_to_received_and_C1s_x),
        cmocka_unit_test(fast_jump_resets_only_its_row_to_received_and_C2s_x_plus_C2f_z),
        cmocka_unit_test(input_jump_sets_only_held_input),
        cmocka_unit_test(euler_step_after_jumps_follows_observer_equation),
        cmocka_unit_test(euler_flow_error_against_closed_form_halves_with_step),
        cmocka_unit_test(packet_between_ticks_takes_effect_at_its_own_time),
        cmocka_unit_test(timer_wraparound_gives_same_result_as_unwrapped_timer),
        cmocka_unit_test(full_queue_drops_packet_counts_it_and_keeps_queued_ones),
        cmocka_unit_test(queued_packets_are_applied_in_timestamp_order),
        cmocka_unit_test(packet_stamped_after_advance_target_stays_queued),
        cmocka_unit_test(unknown_node_is_rejected_counted_and_state_untouched),
        cmocka_unit_test(wrong_length_is_rejected_counted_and_state_untouched),
        cmocka_unit_test(nonfinite_value_is_rejected_counted_and_state_untouched),
        cmocka_unit_test(null_values_are_rejected_and_state_untouched),
        cmocka_unit_test(stale_packet_is_rejected_counted_and_state_untouched),
        cmocka_unit_test(advance_to_earlier_time_is_rejected_and_state_untouched),
        cmocka_unit_test(last_error_reports_the_most_recent_failure_of_either_context),
        cmocka_unit_test(node_age_exceeding_channel_mati_sets_flag_until_reception),
        cmocka_unit_test(round_robin_at_the_channel_mati_keeps_the_channel_flag_clear),
        cmocka_unit_test(silent_channel_sets_the_channel_flag),
        cmocka_unit_test(node_age_saturates_over_silences_longer_than_the_timer),
        cmocka_unit_test(counters_saturate_instead_of_wrapping),
        cmocka_unit_test(state_overflow_saturates_and_is_counted),
#if SPO_TEST_FIXED
        cmocka_unit_test(fixed_point_extremes_saturate_without_overflow),
#endif
        cmocka_unit_test(cxx_view_of_the_instance_has_the_same_layout),
        cmocka_unit_test(two_instances_do_not_interfere),
        cmocka_unit_test(concurrent_receive_and_advance_lose_no_packet),
        cmocka_unit_test(diag_snapshot_is_consistent_while_receive_errors_interrupt_it),
        cmocka_unit_test(receive_error_after_error_count_wrap_is_still_the_newest),
        cmocka_unit_test(impossible_queue_indices_are_discarded_and_reported),
        cmocka_unit_test(queue_indices_wrap_mod_256_without_losing_packets),
    };
    return cmocka_run_group_tests_name(SPO_TEST_VARIANT, tests, NULL, NULL);
}
