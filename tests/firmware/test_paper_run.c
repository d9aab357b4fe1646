/*
 * The paper's Section 6 example run for 20 s against an independent
 * double-precision implementation of the same observer equations
 * (`eqn: observer` with the per-node resets of `eqn: Update rules -
 * Observer`), written here from the paper's parameters, driven by a plant
 * (`eqn: plant`) simulated here with RK4; once with the Euler flow and once
 * with the exact flow.
 *
 * Scenario: u_s = t (the paper's ramp, scenario (i)) plus slow measurement
 * noise v1 = 0.04 sin(25 t) (scenario (ii)), x_p(0) = (0.1, 0.1),
 * z_p(0) = (-0.2, -0.2), observer at the origin. Network at the paper's
 * MATIs: the fast node every 7 ms (from 0.5 ms), the slow node every
 * 150 ms (from 2.1 ms), the input node every 150 ms (from 4.3 ms); these
 * offsets never coincide (slow and fast never transmit together). The main
 * loop ticks every 10 ms; packets are received before the tick that
 * follows them, so each takes effect at its own instant between ticks.
 *
 * Euler: the reference uses the same sub-step rule as the runtime (full
 * 500 us steps, then the remainder, split at every packet and tick), so the
 * comparison measures the arithmetic of the backend, not the Euler
 * discretisation (euler_flow_error_against_closed_form_halves_with_step in
 * test_spo.c covers that). Exact: the reference is the exact flow of every
 * interval in double (exact_ref.c: matrix exponentials computed here), the
 * firmware runs the tables of the same system rounded to its format.
 *
 * -DLONG_RUN builds the long version instead (make -C tests/firmware long):
 * 2 h with u_s = 100 + 50 sin(2 pi t / 600 s), a large operating point
 * whose slow error mode integrates any rounding bias, across the 32-bit
 * microsecond timer's wrap (71.6 min), starting 10 s before it.
 */
#include <string.h>

#include "exact_ref.h"
#include "paper_config.h"
#include "spo_test_util.h"

#ifdef LONG_RUN
#define T_END_US UINT64_C(7200000000) /* 2 h */
#define T0_US (UINT32_MAX - 10000000u)  /* the timer wraps 10 s in */
#else
#ifndef T_END_US
#define T_END_US UINT64_C(20000000) /* -D to try longer runs */
#endif
#define T0_US 0u
#endif
#define TICK_US 10000u
#define STEP_US 500u
#define PLANT_H_US 100u /* every packet instant is a multiple of 100 us */

typedef struct {
    double x[2], z[2];
} plant_t;

#ifdef LONG_RUN
static double input_u(double t) { return 100.0 + 50.0 * sin(2.0 * 3.14159265358979 * t / 600.0); }
#else
static double input_u(double t) { return t; }
#endif
static double noise_v1(double t) { return 0.04 * sin(25.0 * t); }

/* `eqn: plant` right-hand side with the paper's matrices written out. */
static void plant_rhs(const plant_t *p, double u, plant_t *d)
{
    d->x[0] = PAPER_A1 * p->x[0] + PAPER_A2 * p->z[0];
    d->x[1] = -PAPER_A5 * p->x[1] + u; /* B1 = (0, 1)^T */
    d->z[0] = (-PAPER_A2 * p->z[0]) / PAPER_EPS;
    d->z[1] = (PAPER_A3 * p->x[0] - PAPER_A2 * p->z[0] - PAPER_A4 * p->z[1]) / PAPER_EPS;
}

static void plant_step(plant_t *p, double t, double h)
{
    plant_t k1, k2, k3, k4, tmp;
    int i;
    plant_rhs(p, input_u(t), &k1);
    for (i = 0; i < 2; i++) {
        tmp.x[i] = p->x[i] + 0.5 * h * k1.x[i];
        tmp.z[i] = p->z[i] + 0.5 * h * k1.z[i];
    }
    plant_rhs(&tmp, input_u(t + 0.5 * h), &k2);
    for (i = 0; i < 2; i++) {
        tmp.x[i] = p->x[i] + 0.5 * h * k2.x[i];
        tmp.z[i] = p->z[i] + 0.5 * h * k2.z[i];
    }
    plant_rhs(&tmp, input_u(t + 0.5 * h), &k3);
    for (i = 0; i < 2; i++) {
        tmp.x[i] = p->x[i] + h * k3.x[i];
        tmp.z[i] = p->z[i] + h * k3.z[i];
    }
    plant_rhs(&tmp, input_u(t + h), &k4);
    for (i = 0; i < 2; i++) {
        p->x[i] += h / 6.0 * (k1.x[i] + 2.0 * k2.x[i] + 2.0 * k3.x[i] + k4.x[i]);
        p->z[i] += h / 6.0 * (k1.z[i] + 2.0 * k2.z[i] + 2.0 * k3.z[i] + k4.z[i]);
    }
}

/* Reference observer, double precision. */
typedef struct {
    double x[2], z[2];
    double ys, yos, yf, yof, u; /* held values, one row each */
    uint64_t t;
} ref_obs_t;

static void ref_euler(ref_obs_t *o, double h)
{
    const double rs = o->ys - o->yos, rf = o->yf - o->yof;
    double dx[2], dz[2];
    /* x_o' = A11 x + A12 z + B1 u + L1s r_s + L1f r_f */
    dx[0] = PAPER_A1 * o->x[0] + PAPER_A2 * o->z[0] + PAPER_N1 * rs;
    dx[1] = -PAPER_A5 * o->x[1] + o->u + PAPER_N3 * rf;
    /* eps z_o' = A21 x + A22 z + B2 u + L2s r_s + L2f r_f */
    dz[0] = (-PAPER_A2 * o->z[0] - PAPER_N2 * rs) / PAPER_EPS;
    dz[1] = (PAPER_A3 * o->x[0] - PAPER_A2 * o->z[0] - PAPER_A4 * o->z[1] - PAPER_N2 * rs) /
            PAPER_EPS;
    o->x[0] += h * dx[0];
    o->x[1] += h * dx[1];
    o->z[0] += h * dz[0];
    o->z[1] += h * dz[1];
}

static xr_config_t g_exact; /* tables of the exact-flow run (large: static) */
static int g_use_exact;

static void ref_exact(ref_obs_t *o, uint32_t dt)
{
    double w[4] = {o->x[0], o->x[1], o->z[0], o->z[1]};
    const double v[3] = {o->u, o->ys - o->yos, o->yf - o->yof};
    xr_flow_ref(&g_exact, w, v, dt);
    o->x[0] = w[0];
    o->x[1] = w[1];
    o->z[0] = w[2];
    o->z[1] = w[3];
}

static void ref_flow_to(ref_obs_t *o, uint64_t t)
{
    if (g_use_exact) {
        if (t > o->t) {
            ref_exact(o, (uint32_t)(t - o->t));
            o->t = t;
        }
        return;
    }
    while (o->t < t) {
        const uint64_t h = (t - o->t < STEP_US) ? (t - o->t) : STEP_US;
        ref_euler(o, (double)h * 1e-6);
        o->t += h;
    }
}

typedef struct {
    uint64_t t;
    uint8_t node;
} event_t;

/* Next transmission instant strictly after `after`, and its node. */
static event_t next_event(uint64_t after)
{
    static const uint64_t offset[3] = {2100u, 500u, 4300u};
    static const uint64_t period[3] = {150000u, 7000u, 150000u};
    event_t best = {UINT64_MAX, 0u};
    uint8_t n;
    for (n = 0; n < 3; n++) {
        uint64_t t = offset[n];
        if (after >= offset[n]) {
            t = offset[n] + ((after - offset[n]) / period[n] + 1u) * period[n];
        }
        if (t < best.t) {
            best.t = t;
            best.node = n;
        }
    }
    return best;
}

typedef struct {
    double max_err_x, max_err_z, max_abs_ref;
    uint32_t saturations, accepted;
} run_result_t;

static run_result_t run_paper(int exact)
{
    spo_observer_t obs;
    ref_obs_t ref;
    plant_t plant = {{0.1, 0.1}, {-0.2, -0.2}};
    uint64_t t_plant = 0u, tick;
    uint32_t n_packets = 0u;
    event_t ev = next_event(0u);
    run_result_t r = {0.0, 0.0, 0.0, 0u, 0u};
    const spo_config_t *cfg = &paper_cfg;
    spo_diag_t d;

    g_use_exact = exact;
    if (exact) {
        xr_system_t sys;
        xr_system_of(&paper_cfg, &sys);
        assert_int_equal(xr_make(&paper_cfg, &sys, 2048u, &g_exact), 0);
        cfg = &g_exact.cfg;
    }
    memset(&ref, 0, sizeof ref);
    assert_int_equal(spo_init(&obs, cfg, T0_US), SPO_OK);
    for (tick = TICK_US; tick <= T_END_US; tick += TICK_US) {
        double x[2], z[2];
        spo_real_t xr[2], zr[2];
        int i;
        while (ev.t <= tick) {
            double y;
            spo_real_t v[1];
            while (t_plant < ev.t) {
                plant_step(&plant, (double)t_plant * 1e-6, (double)PLANT_H_US * 1e-6);
                t_plant += PLANT_H_US;
            }
            ref_flow_to(&ref, ev.t);
            if (ev.node == PAPER_NODE_SLOW) {
                y = PAPER_C1 * plant.x[0] + PAPER_C2 * plant.x[1] + noise_v1((double)ev.t * 1e-6);
                ref.ys = y;
                ref.yos = PAPER_C1 * ref.x[0] + PAPER_C2 * ref.x[1];
            } else if (ev.node == PAPER_NODE_FAST) {
                y = -plant.x[0] - plant.z[1];
                ref.yf = y;
                ref.yof = -ref.x[0] - ref.z[1];
            } else {
                y = input_u((double)ev.t * 1e-6);
                ref.u = y;
            }
            v[0] = to_real(y);
            assert_int_equal(spo_receive(&obs, ev.node, (uint32_t)(T0_US + ev.t), v, 1u), SPO_OK);
            n_packets++;
            ev = next_event(ev.t);
        }
        assert_int_equal(spo_advance(&obs, (uint32_t)(T0_US + tick)), SPO_OK);
        ref_flow_to(&ref, tick);
        assert_int_equal(spo_get_estimate(&obs, xr, 2u, zr, 2u), SPO_OK);
        for (i = 0; i < 2; i++) {
            x[i] = from_real(xr[i]);
            z[i] = from_real(zr[i]);
            r.max_err_x = fmax(r.max_err_x, fabs(x[i] - ref.x[i]));
            r.max_err_z = fmax(r.max_err_z, fabs(z[i] - ref.z[i]));
            r.max_abs_ref = fmax(r.max_abs_ref, fmax(fabs(ref.x[i]), fabs(ref.z[i])));
        }
    }
    assert_int_equal(spo_get_diag(&obs, &d), SPO_OK);
    assert_int_equal(d.accepted, n_packets);
    assert_int_equal(d.mati_exceeded_mask, 0u);
    assert_int_equal(d.diverged, 0u);
    r.saturations = d.saturations;
    r.accepted = d.accepted;
    return r;
}

/*
 * Bound. The reference and the runtime take the same Euler steps, so the
 * difference is arithmetic only. T = 20 s, S = max |state| ~ 16, the slow
 * error mode is nearly undamped (eigenvalue -0.0022, docs/design.md) so any
 * persistent perturbation of the derivative integrates over T:
 *  - update rounding: compensated (Kahan / 2^-31-LSB residue, spo_arith.h),
 *    so it does not accumulate: the state is within half an LSB of the
 *    exact recurrence (fixed 2^-21 = 4.8e-7; float 2^-24 S = 1e-6).
 *  - derivative evaluated at the rounded state: |A row| LSB/2 per unit
 *    time, integrated: T (a1 + a2) 2^-21 = 3.5e-6 (fixed), T 1.2 2^-24 S
 *    = 2.3e-5 worst case (float).
 *  - coefficient quantisation: fixed |dA| <= 2^-23, T |dA| S = 3.8e-5;
 *    float relative 2^-24: T 2^-24 1.2 S = 2.3e-5.
 *  - received values and held outputs rounded to 2^-21, through gains
 *    <= 0.18: T 0.18 2^-21 = 1.7e-6.
 * The sum of these worst cases is below 7e-5 for either backend; the test
 * asserts 1e-4. (Before compensated updates were introduced the fixed
 * build drifted by 4e-3 over this run: sub-LSB increments of the slow
 * state were rounded away with the same sign every step.)
 */
#define PAPER_RUN_BOUND 1e-4

#ifdef LONG_RUN
/* Measured, not bounded: the long run prints its figures (the integrator's
 * record of what compensated updates keep over 2 h) and checks they stay
 * within the 20 s bound scaled by the duration (linear growth). */
#define RUN_BOUND (PAPER_RUN_BOUND * 360.0)
#else
#define RUN_BOUND PAPER_RUN_BOUND
#endif

static void check_run(const char *flow, const run_result_t r)
{
    print_message("%s: %s flow, %.0f s paper run, %u packets, max |state| %.3f, max err x %.3g "
                  "z %.3g, saturations %u\n",
                  SPO_TEST_VARIANT, flow, (double)T_END_US * 1e-6, r.accepted, r.max_abs_ref,
                  r.max_err_x, r.max_err_z, r.saturations);
    assert_true(r.max_abs_ref > 10.0); /* the run exercises the states */
    assert_true(r.max_err_x <= RUN_BOUND);
    assert_true(r.max_err_z <= RUN_BOUND);
    assert_int_equal(r.saturations, 0u);
}

static void paper_example_20s_stays_within_bound_of_double_reference(void **state)
{
    (void)state;
    check_run("Euler", run_paper(0));
}

/* The exact flow's reference is the exact observer; the difference is the
 * rounding of tables and states (the same terms as the bound above, with
 * the Euler step's coefficient rounding replaced by the tables': float
 * relative 2^-24, fixed per-row formats of >= 2^29 levels). */
static void paper_example_20s_exact_flow_stays_within_bound_of_exact_observer(void **state)
{
    (void)state;
    check_run("exact", run_paper(1));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(paper_example_20s_stays_within_bound_of_double_reference),
        cmocka_unit_test(paper_example_20s_exact_flow_stays_within_bound_of_exact_observer),
    };
    return cmocka_run_group_tests_name(SPO_TEST_VARIANT, tests, NULL, NULL);
}
