/*
 * Seeded randomized (property) test of the observer runtime against an
 * independent reference model written here.
 *
 * Each seed builds a random valid configuration (dimensions, a random
 * partition of every channel into nodes listed in random order, random
 * Euler-stable flow matrices, random gains; in the fixed build random Q
 * formats) and drives the library with a long random sequence of
 * spo_receive / spo_advance calls: valid and invalid nodes and lengths,
 * NULL values, NaN/Inf (float build), timestamps in order, out of order
 * within a batch, equal, stale, in the future, bursts that overflow the
 * queue, advances that are zero-length, backwards, across the 2^32 us
 * wrap, and long silences up to the largest single advance (2^31 - 1 us).
 *
 * Every other configuration flows exactly (SPO_FLOW_EXACT, tables of its
 * own step computed by exact_ref.c); values beyond the configured range are
 * sent now and then (SPO_ERR_RANGE).
 *
 * The reference model is the documented semantics (docs/firmware.md) in
 * double precision: `eqn: observer` flowed with the same sub-step rule
 * (full max_step_us steps, then the remainder) or exactly, the jumps of `eqn: Update
 * rules - Observer`, a FIFO queue applied in stable timestamp order, and
 * the expected statuses, counters, ages, MATI flags and last_error. After
 * every call the library must match it: statuses, counters, ages, flags,
 * observer time and held received values exactly; estimates and held
 * observer outputs within the numeric bound below. A failure prints the
 * seed and step; SPO_PROP_SEED=<n> reruns one seed, SPO_PROP_SEEDS=<n>
 * changes how many seeds run.
 *
 * Numeric bound. The flow matrix of every configuration is diagonally
 * dominant, row i having |M_ii| = d_i and off-diagonal sum r_i <= 0.4 d_i,
 * so the flow contracts at rate >= 0.6 d_i on row i and h (d_i + r_i) <=
 * 1.5 makes the Euler map a contraction too: an error injected into a
 * state at rate q stays below about q / (0.6 d). The reference uses the
 * coefficients exactly as stored (float or Q(q_coef) values), so the
 * injected errors are the backend's rounding only. Float: relative 2^-24
 * on each of the <= 20 products and sums of a derivative (the state update
 * itself is Kahan-compensated), q <= 20 * 6e-8 * (d + r) |s|max, so
 * <= 3e-6 |s|max, and the held observer outputs carry the same relative
 * error. Fixed: the state tracks its exact Euler recurrence within half an
 * LSB, so a derivative sees <= 1 LSB of state error per state (q <= (d +
 * r) LSB, <= 2.4 LSB after the contraction), the observer outputs held at
 * jumps are rounded to half an LSB (forcing error <= |L| n_y LSB / 2 with
 * |L| <= 0.1 d, < 1 LSB in the state), and h is quantised to 2^-31 s
 * (relative <= 2^-32 s / 50 us = 4.7e-6 of each increment). Stated
 * bound, about 3x these: float 1e-5 (1 + |s|max), fixed 16 LSB + 5e-6
 * |s|max, with |s|max the largest reference state so far. The exact flow
 * has the same contraction (its e^{A h} is the flow's own) and its tables
 * are rounded like the Euler coefficients or finer (float relative 2^-24,
 * fixed a row format of >= 2^29 levels): the same bound applies. The largest
 * ratio deviation / bound over all seeds is printed (0.02 float, 0.15
 * fixed when written).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "exact_ref.h"
#include "spo_test_util.h"

#define PROP_DEFAULT_SEEDS 200u
#define PROP_STEPS 700

/* ------------------------------------------------------------- random */

typedef struct {
    uint64_t s;
} rng_t;

static uint32_t rng_u32(rng_t *r) /* splitmix64, top half */
{
    uint64_t z = (r->s += UINT64_C(0x9E3779B97F4A7C15));
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return (uint32_t)((z ^ (z >> 31)) >> 32);
}

static uint32_t rng_below(rng_t *r, uint32_t n) { return n == 0u ? 0u : rng_u32(r) % n; }

static double rng_uniform(rng_t *r, double lo, double hi)
{
    return lo + (hi - lo) * ((double)rng_u32(r) / 4294967296.0);
}

/* ----------------------------------------------- random configuration */

#define MAXN (SPO_MAX_NX + SPO_MAX_NZ)
#define PROP_RANGE 400.0

typedef struct {
    spo_config_t cfg;
    spo_node_cfg_t nodes[SPO_MAX_NODES];
    spo_coef_t A11[SPO_MAX_NX * SPO_MAX_NX], A12[SPO_MAX_NX * SPO_MAX_NZ];
    spo_coef_t A21[SPO_MAX_NZ * SPO_MAX_NX], A22[SPO_MAX_NZ * SPO_MAX_NZ];
    spo_coef_t B1[SPO_MAX_NX * SPO_MAX_NU], B2[SPO_MAX_NZ * SPO_MAX_NU];
    spo_coef_t C1s[SPO_MAX_NY * SPO_MAX_NX], C2s[SPO_MAX_NY * SPO_MAX_NX];
    spo_coef_t C2f[SPO_MAX_NY * SPO_MAX_NZ];
    spo_coef_t L1s[SPO_MAX_NX * SPO_MAX_NY], L1f[SPO_MAX_NX * SPO_MAX_NY];
    spo_coef_t L2s[SPO_MAX_NZ * SPO_MAX_NY], L2f[SPO_MAX_NZ * SPO_MAX_NY];
    spo_real_t x0[SPO_MAX_NX], z0[SPO_MAX_NZ];
    int long_silences; /* slow dynamics, max_step up to 1 s */
    double d_min;      /* smallest diagonal decay of the flow matrix */
    int exact;         /* SPO_FLOW_EXACT with the tables of xr */
    xr_config_t xr;
} rcfg_t;

/* Stored coefficient/signal <-> double, with the configuration's formats. */
static double coef_d(const rcfg_t *rc, spo_coef_t c)
{
#if SPO_TEST_FIXED
    return (double)c / (double)(1LL << rc->cfg.q_coef);
#else
    (void)rc;
    return (double)c;
#endif
}

static spo_coef_t coef_q(const rcfg_t *rc, double v)
{
#if SPO_TEST_FIXED
    return (spo_coef_t)llround(v * (double)(1LL << rc->cfg.q_coef));
#else
    (void)rc;
    return (spo_coef_t)v;
#endif
}

static double sig_d(const rcfg_t *rc, spo_real_t v)
{
#if SPO_TEST_FIXED
    return (double)v / (double)(1LL << rc->cfg.q_sig);
#else
    (void)rc;
    return (double)v;
#endif
}

static spo_real_t sig_q(const rcfg_t *rc, double v)
{
#if SPO_TEST_FIXED
    return (spo_real_t)llround(v * (double)(1LL << rc->cfg.q_sig));
#else
    (void)rc;
    return (spo_real_t)v;
#endif
}

#if SPO_TEST_FIXED
static double sig_lsb(const rcfg_t *rc) { return 1.0 / (double)(1LL << rc->cfg.q_sig); }
#endif

/* Split `rows` rows of channel `ch` into contiguous nodes of 1..3 rows. */
static void add_channel_nodes(rng_t *r, rcfg_t *rc, uint8_t ch, uint8_t rows)
{
    uint8_t first = 0u;
    while (first < rows) {
        uint8_t cnt = (uint8_t)(1u + rng_below(r, 3u));
        if (cnt > rows - first) {
            cnt = (uint8_t)(rows - first);
        }
        rc->nodes[rc->cfg.n_nodes].channel = ch;
        rc->nodes[rc->cfg.n_nodes].first = first;
        rc->nodes[rc->cfg.n_nodes].count = cnt;
        rc->cfg.n_nodes++;
        first = (uint8_t)(first + cnt);
    }
}

static void make_config(rng_t *r, rcfg_t *rc)
{
    double M[MAXN][MAXN];
    double dscale;
    size_t n, i, j;
    spo_config_t *c = &rc->cfg;

    memset(rc, 0, sizeof *rc);
    c->abi = (spo_abi_t)SPO_ABI_INIT;
    c->flow = (uint8_t)SPO_FLOW_EULER;
    c->n_x = (uint8_t)(1u + rng_below(r, 4u));
    c->n_z = (uint8_t)(1u + rng_below(r, 3u));
    c->n_ys = (uint8_t)rng_below(r, 5u);
    c->n_yf = (uint8_t)rng_below(r, 4u);
    c->n_u = (uint8_t)rng_below(r, 3u);
    if (c->n_ys + c->n_yf + c->n_u == 0u) {
        c->n_ys = 1u;
    }
#if SPO_TEST_FIXED
    c->q_sig = (uint8_t)(14u + rng_below(r, 9u));  /* 14..22: range >= +-512 */
    c->q_coef = (uint8_t)(16u + rng_below(r, 9u)); /* 16..24: range >= +-128 */
#else
    c->q_sig = 0u; /* ignored by the float build */
    c->q_coef = 0u;
#endif
    add_channel_nodes(r, rc, SPO_CH_SLOW, c->n_ys);
    add_channel_nodes(r, rc, SPO_CH_FAST, c->n_yf);
    add_channel_nodes(r, rc, SPO_CH_INPUT, c->n_u);
    for (i = c->n_nodes; i > 1u; i--) { /* any order is valid */
        const size_t k = rng_below(r, (uint32_t)i);
        const spo_node_cfg_t t = rc->nodes[i - 1u];
        rc->nodes[i - 1u] = rc->nodes[k];
        rc->nodes[k] = t;
    }
    c->nodes = rc->nodes;

    /* Flow matrix [A11 A12; A21_e A22_e]: diagonal -d_i, off-diagonal row
     * sum <= 0.4 d_i; slow rows decay at d in [0.5, 2] dscale, fast rows
     * at [5, 30] dscale. */
    rc->long_silences = (rng_below(r, 3u) == 0u);
    dscale = rc->long_silences ? 0.03 : 1.0;
    n = (size_t)c->n_x + c->n_z;
    rc->d_min = 1e9;
    for (i = 0; i < n; i++) {
        const double d = (i < c->n_x ? rng_uniform(r, 0.5, 2.0) : rng_uniform(r, 5.0, 30.0)) *
                         dscale;
        double w[MAXN], sum = 0.0, budget = rng_uniform(r, 0.0, 0.4) * d;
        for (j = 0; j < n; j++) {
            w[j] = (j == i) ? 0.0 : rng_uniform(r, -1.0, 1.0);
            sum += fabs(w[j]);
        }
        for (j = 0; j < n; j++) {
            M[i][j] = (j == i) ? -d : (sum > 0.0 ? w[j] / sum * budget * 0.999 : 0.0);
        }
        if (d < rc->d_min) {
            rc->d_min = d;
        }
    }
    {
        /* h (d + r) <= 1.5 for every row: largest admissible step. */
        double hmax = 1.0;
        uint32_t step_max;
        for (i = 0; i < n; i++) {
            const double h = 1.5 / (1.4 * -M[i][i]);
            if (h < hmax) {
                hmax = h;
            }
        }
        step_max = (uint32_t)(hmax * 1e6);
        if (step_max > 1000000u) {
            step_max = 1000000u;
        }
        c->max_step_us = rc->long_silences ? step_max / 2u + rng_below(r, step_max / 2u)
                                           : 50u + rng_below(r, 950u);
        if (c->max_step_us > step_max) {
            c->max_step_us = step_max;
        }
    }
    for (i = 0; i < c->n_x; i++) {
        for (j = 0; j < c->n_x; j++) rc->A11[i * c->n_x + j] = coef_q(rc, M[i][j]);
        for (j = 0; j < c->n_z; j++) rc->A12[i * c->n_z + j] = coef_q(rc, M[i][c->n_x + j]);
        for (j = 0; j < c->n_u; j++) rc->B1[i * c->n_u + j] = coef_q(rc, rng_uniform(r, -0.5, 0.5) * -M[i][i]);
        for (j = 0; j < c->n_ys; j++) rc->L1s[i * c->n_ys + j] = coef_q(rc, rng_uniform(r, -0.1, 0.1) * -M[i][i]);
        for (j = 0; j < c->n_yf; j++) rc->L1f[i * c->n_yf + j] = coef_q(rc, rng_uniform(r, -0.1, 0.1) * -M[i][i]);
        rc->x0[i] = sig_q(rc, rng_uniform(r, -2.0, 2.0));
    }
    for (i = 0; i < c->n_z; i++) {
        const size_t ri = c->n_x + i;
        for (j = 0; j < c->n_x; j++) rc->A21[i * c->n_x + j] = coef_q(rc, M[ri][j]);
        for (j = 0; j < c->n_z; j++) rc->A22[i * c->n_z + j] = coef_q(rc, M[ri][c->n_x + j]);
        for (j = 0; j < c->n_u; j++) rc->B2[i * c->n_u + j] = coef_q(rc, rng_uniform(r, -0.5, 0.5) * -M[ri][ri]);
        for (j = 0; j < c->n_ys; j++) rc->L2s[i * c->n_ys + j] = coef_q(rc, rng_uniform(r, -0.1, 0.1) * -M[ri][ri]);
        for (j = 0; j < c->n_yf; j++) rc->L2f[i * c->n_yf + j] = coef_q(rc, rng_uniform(r, -0.1, 0.1) * -M[ri][ri]);
        rc->z0[i] = sig_q(rc, rng_uniform(r, -2.0, 2.0));
    }
    for (i = 0; i < c->n_ys; i++)
        for (j = 0; j < c->n_x; j++) rc->C1s[i * c->n_x + j] = coef_q(rc, rng_uniform(r, -1.0, 1.0));
    for (i = 0; i < c->n_yf; i++) {
        for (j = 0; j < c->n_x; j++) rc->C2s[i * c->n_x + j] = coef_q(rc, rng_uniform(r, -1.0, 1.0));
        for (j = 0; j < c->n_z; j++) rc->C2f[i * c->n_z + j] = coef_q(rc, rng_uniform(r, -1.0, 1.0));
    }
    c->A11 = rc->A11; c->A12 = rc->A12; c->A21_e = rc->A21; c->A22_e = rc->A22;
    c->B1 = rc->B1; c->B2_e = rc->B2; c->C1s = rc->C1s; c->C2s = rc->C2s; c->C2f = rc->C2f;
    c->L1s = rc->L1s; c->L1f = rc->L1f; c->L2s_e = rc->L2s; c->L2f_e = rc->L2f;
    c->x0 = (rng_below(r, 4u) == 0u) ? NULL : rc->x0;
    c->z0 = (rng_below(r, 4u) == 0u) ? NULL : rc->z0;
    c->mati_us[SPO_CH_SLOW] = c->n_ys ? 1000u + rng_below(r, 200000u) : rng_below(r, 2u);
    c->mati_us[SPO_CH_FAST] = c->n_yf ? 100u + rng_below(r, 20000u) : rng_below(r, 2u);
    c->mati_us[SPO_CH_INPUT] = c->n_u ? 1000u + rng_below(r, 200000u) : rng_below(r, 2u);
    /* far above every value and state of these runs (|values| <= 4, stable
     * flows); values beyond it are sent on purpose (random_values) */
    c->range_x = c->range_z = c->range_ys = c->range_yf = c->range_u = sig_q(rc, PROP_RANGE);
    /* every other configuration flows exactly, with tables of its own step */
    rc->exact = (rng_below(r, 2u) == 0u);
    if (rc->exact) {
        xr_system_t sys;
        xr_system_of(c, &sys);
        if (xr_make(c, &sys, c->max_step_us, &rc->xr) == 0) {
            c->flow = rc->xr.cfg.flow;
            c->n_pow = rc->xr.cfg.n_pow;
            c->Psi = rc->xr.cfg.Psi;
            c->G = rc->xr.cfg.G;
            c->Psi_pow = rc->xr.cfg.Psi_pow;
            c->G_pow = rc->xr.cfg.G_pow;
            c->q_rows = rc->xr.cfg.q_rows;
        } else {
            rc->exact = 0;
        }
    }
}

/* ------------------------------------------------------ reference model */

typedef struct {
    uint32_t t_us;
    uint8_t node;
    double v[SPO_MAX_NODE_LEN];
} ref_pkt_t;

typedef struct {
    const rcfg_t *rc;
    uint32_t t;
    double x[SPO_MAX_NX], z[SPO_MAX_NZ];
    double ys[SPO_MAX_NY], yos[SPO_MAX_NY], yf[SPO_MAX_NY], yof[SPO_MAX_NY], u[SPO_MAX_NU];
    double wx[SPO_MAX_NX], wz[SPO_MAX_NZ];
    uint64_t age[SPO_MAX_NODES]; /* unsaturated; compared as min(age, 2^32 - 1) */
    ref_pkt_t q[SPO_QUEUE_LEN];  /* in the order the library will consider them */
    unsigned nq;
    uint32_t accepted, rej_node, rej_len, rej_nonfinite, rej_stale, overflows, rej_range;
    uint32_t applied[SPO_MAX_NODES];
    uint32_t applied_t[SPO_MAX_NODES];
    spo_status_t last_error;
    double smax; /* largest |state| seen, for the bound */
} ref_t;

static int32_t ref_tdiff(uint32_t a, uint32_t b) { return (int32_t)(a - b); }

/* M[row,:] v with the stored coefficients. */
static double ref_dot(const rcfg_t *rc, const spo_coef_t *m, size_t row, size_t cols,
                      const double *v)
{
    double s = 0.0;
    size_t k;
    for (k = 0; k < cols; k++) {
        s += coef_d(rc, m[row * cols + k]) * v[k];
    }
    return s;
}

/* wx = B1 u + L1s (ys - yos) + L1f (yf - yof); wz likewise (`eqn: observer`). */
static void ref_forcing(ref_t *m)
{
    const rcfg_t *rc = m->rc;
    const spo_config_t *c = &rc->cfg;
    double rs[SPO_MAX_NY], rf[SPO_MAX_NY];
    size_t i;
    for (i = 0; i < c->n_ys; i++) rs[i] = m->ys[i] - m->yos[i];
    for (i = 0; i < c->n_yf; i++) rf[i] = m->yf[i] - m->yof[i];
    for (i = 0; i < c->n_x; i++)
        m->wx[i] = ref_dot(rc, c->B1, i, c->n_u, m->u) + ref_dot(rc, c->L1s, i, c->n_ys, rs) +
                   ref_dot(rc, c->L1f, i, c->n_yf, rf);
    for (i = 0; i < c->n_z; i++)
        m->wz[i] = ref_dot(rc, c->B2_e, i, c->n_u, m->u) + ref_dot(rc, c->L2s_e, i, c->n_ys, rs) +
                   ref_dot(rc, c->L2f_e, i, c->n_yf, rf);
}

static void ref_euler(ref_t *m, double h)
{
    const rcfg_t *rc = m->rc;
    const spo_config_t *c = &rc->cfg;
    double dx[SPO_MAX_NX], dz[SPO_MAX_NZ];
    size_t i;
    for (i = 0; i < c->n_x; i++)
        dx[i] = ref_dot(rc, c->A11, i, c->n_x, m->x) + ref_dot(rc, c->A12, i, c->n_z, m->z) + m->wx[i];
    for (i = 0; i < c->n_z; i++)
        dz[i] = ref_dot(rc, c->A21_e, i, c->n_x, m->x) + ref_dot(rc, c->A22_e, i, c->n_z, m->z) + m->wz[i];
    for (i = 0; i < c->n_x; i++) {
        m->x[i] += h * dx[i];
        if (fabs(m->x[i]) > m->smax) m->smax = fabs(m->x[i]);
    }
    for (i = 0; i < c->n_z; i++) {
        m->z[i] += h * dz[i];
        if (fabs(m->z[i]) > m->smax) m->smax = fabs(m->z[i]);
    }
}

/* The exact flow of dt us in double (exact_ref.c): w <- e^{A dt} w +
 * Gamma(dt) M v with the held v = (u, ys - yos, yf - yof). */
static void ref_exact(ref_t *m, uint32_t dt)
{
    const spo_config_t *c = &m->rc->cfg;
    double w[MAXN], v[SPO_MAX_M];
    size_t i, k = 0;
    for (i = 0; i < c->n_x; i++) w[i] = m->x[i];
    for (i = 0; i < c->n_z; i++) w[c->n_x + i] = m->z[i];
    for (i = 0; i < c->n_u; i++) v[k++] = m->u[i];
    for (i = 0; i < c->n_ys; i++) v[k++] = m->ys[i] - m->yos[i];
    for (i = 0; i < c->n_yf; i++) v[k++] = m->yf[i] - m->yof[i];
    xr_flow_ref(&m->rc->xr, w, v, dt);
    for (i = 0; i < c->n_x; i++) {
        m->x[i] = w[i];
        if (fabs(m->x[i]) > m->smax) m->smax = fabs(m->x[i]);
    }
    for (i = 0; i < c->n_z; i++) {
        m->z[i] = w[c->n_x + i];
        if (fabs(m->z[i]) > m->smax) m->smax = fabs(m->z[i]);
    }
}

/* Flow of dt us: Euler, floor(dt / max_step) full steps, then the
 * remainder; exact, the exact flow of dt. */
static void ref_flow(ref_t *m, uint32_t dt)
{
    const uint32_t hs = m->rc->cfg.max_step_us;
    uint32_t k, full = dt / hs, rem = dt % hs;
    if (m->rc->exact) {
        ref_exact(m, dt);
    } else {
        for (k = 0; k < full; k++) ref_euler(m, (double)hs * 1e-6);
        if (rem) ref_euler(m, (double)rem * 1e-6);
    }
    for (k = 0; k < m->rc->cfg.n_nodes; k++) m->age[k] += dt;
    m->t += dt;
}

static void ref_jump(ref_t *m, const ref_pkt_t *p)
{
    const rcfg_t *rc = m->rc;
    const spo_config_t *c = &rc->cfg;
    const spo_node_cfg_t *nd = &c->nodes[p->node];
    size_t k;
    for (k = 0; k < nd->count; k++) {
        const size_t row = (size_t)nd->first + k;
        if (nd->channel == SPO_CH_SLOW) {
            m->ys[row] = p->v[k];
            m->yos[row] = ref_dot(rc, c->C1s, row, c->n_x, m->x);
        } else if (nd->channel == SPO_CH_FAST) {
            m->yf[row] = p->v[k];
            m->yof[row] = ref_dot(rc, c->C2s, row, c->n_x, m->x) + ref_dot(rc, c->C2f, row, c->n_z, m->z);
        } else {
            m->u[row] = p->v[k];
        }
    }
    m->age[p->node] = 0u;
    m->applied[p->node]++;
    m->applied_t[p->node] = m->t;
    ref_forcing(m);
}

static void ref_init(ref_t *m, const rcfg_t *rc, uint32_t t0)
{
    const spo_config_t *c = &rc->cfg;
    size_t i;
    memset(m, 0, sizeof *m);
    m->rc = rc;
    m->t = t0;
    for (i = 0; i < c->n_x; i++) m->x[i] = c->x0 ? sig_d(rc, c->x0[i]) : 0.0;
    for (i = 0; i < c->n_z; i++) m->z[i] = c->z0 ? sig_d(rc, c->z0[i]) : 0.0;
    m->last_error = SPO_OK;
}

/* Expected status of spo_receive; checks in the documented order. */
static spo_status_t ref_receive(ref_t *m, uint8_t node, uint32_t t, const spo_real_t *v, uint8_t count)
{
    const spo_config_t *c = &m->rc->cfg;
    spo_status_t st = SPO_OK;
    uint8_t k;
    if (v == NULL) {
        st = SPO_ERR_NULL;
    } else if (node >= c->n_nodes) {
        st = SPO_ERR_NODE;
        m->rej_node++;
    } else if (count != c->nodes[node].count) {
        st = SPO_ERR_LENGTH;
        m->rej_len++;
    } else {
        for (k = 0; k < count; k++) {
#if !SPO_TEST_FIXED
            if (!isfinite(v[k])) {
                st = SPO_ERR_NONFINITE;
                m->rej_nonfinite++;
                break;
            }
#endif
        }
        for (k = 0; st == SPO_OK && k < count; k++) {
            if (fabs(sig_d(m->rc, v[k])) > PROP_RANGE) {
                st = SPO_ERR_RANGE;
                m->rej_range++;
            }
        }
        if (st == SPO_OK && m->nq == SPO_QUEUE_LEN) {
            st = SPO_ERR_QUEUE_FULL;
            m->overflows++;
        }
    }
    if (st != SPO_OK) {
        m->last_error = st;
        return st;
    }
    m->q[m->nq].t_us = t;
    m->q[m->nq].node = node;
    for (k = 0; k < count; k++) m->q[m->nq].v[k] = sig_d(m->rc, v[k]);
    m->nq++;
    return SPO_OK;
}

/* Expected status of spo_advance. Packets are taken earliest first (ties in
 * arrival order), stale ones dropped, those after the target kept. */
static spo_status_t ref_advance(ref_t *m, uint32_t target)
{
    ref_pkt_t sorted[SPO_QUEUE_LEN];
    unsigned used[SPO_QUEUE_LEN] = {0};
    unsigned i, n = m->nq, ns = 0, stale = 0, keep = 0;
    if (ref_tdiff(target, m->t) < 0) {
        m->last_error = SPO_ERR_STALE;
        return SPO_ERR_STALE;
    }
    for (ns = 0; ns < n; ns++) { /* selection of the earliest, first arrival wins ties */
        unsigned best = n;
        for (i = 0; i < n; i++) {
            if (!used[i] && (best == n || ref_tdiff(m->q[i].t_us, m->t) < ref_tdiff(m->q[best].t_us, m->t))) {
                best = i;
            }
        }
        used[best] = 1u;
        sorted[ns] = m->q[best];
    }
    for (i = 0; i < n; i++) {
        const ref_pkt_t *p = &sorted[i];
        if (ref_tdiff(p->t_us, m->t) < 0) {
            stale++;
            continue;
        }
        if (ref_tdiff(p->t_us, target) > 0) {
            break;
        }
        ref_flow(m, (uint32_t)ref_tdiff(p->t_us, m->t));
        ref_jump(m, p);
        m->accepted++;
    }
    for (; i < n; i++) m->q[keep++] = sorted[i];
    m->nq = keep;
    ref_flow(m, (uint32_t)ref_tdiff(target, m->t));
    if (stale) {
        m->rej_stale += stale;
        m->last_error = SPO_ERR_STALE;
        return SPO_ERR_STALE;
    }
    return SPO_OK;
}

/* -------------------------------------------------------------- checks */

typedef struct {
    uint32_t seed;
    int step;
    const char *what;
    double worst_ratio; /* largest deviation / bound over the run */
} ctx_t;

#define PCHECK(cx, cond, ...)                                                          \
    do {                                                                               \
        if (!(cond)) {                                                                 \
            print_error("seed %u step %d (%s): ", (cx)->seed, (cx)->step, (cx)->what); \
            print_error(__VA_ARGS__);                                                  \
            print_error("\n  rerun: SPO_PROP_SEED=%u\n", (cx)->seed);                  \
            fail();                                                                    \
        }                                                                              \
    } while (0)

static double bound(const ref_t *m)
{
#if SPO_TEST_FIXED
    return 16.0 * sig_lsb(m->rc) + 5e-6 * m->smax;
#else
    return 1e-5 * (1.0 + m->smax);
#endif
}

static void check_near(ctx_t *cx, const ref_t *m, const char *name, size_t i, double got, double want)
{
    const double b = bound(m), dev = fabs(got - want);
    if (dev / b > cx->worst_ratio) cx->worst_ratio = dev / b;
    PCHECK(cx, dev <= b, "%s[%zu] = %.9g, reference %.9g, deviation %.3g > bound %.3g", name, i,
           got, want, dev, b);
}

static void check_all(ctx_t *cx, const spo_observer_t *o, const ref_t *m)
{
    const rcfg_t *rc = m->rc;
    const spo_config_t *c = &rc->cfg;
    spo_real_t x[SPO_MAX_NX], z[SPO_MAX_NZ], y[SPO_MAX_NY], yo[SPO_MAX_NY];
    spo_diag_t d;
    uint32_t mask = 0u;
    size_t i;
    uint8_t j;

    PCHECK(cx, spo_get_diag(o, &d) == SPO_OK, "spo_get_diag failed");
    PCHECK(cx, d.t_us == m->t, "t_us %u, expected %u", d.t_us, m->t);
    PCHECK(cx, d.accepted == m->accepted, "accepted %u, expected %u", d.accepted, m->accepted);
    PCHECK(cx, d.rejected_node == m->rej_node, "rejected_node %u, expected %u", d.rejected_node, m->rej_node);
    PCHECK(cx, d.rejected_length == m->rej_len, "rejected_length %u, expected %u", d.rejected_length, m->rej_len);
    PCHECK(cx, d.rejected_nonfinite == m->rej_nonfinite, "rejected_nonfinite %u, expected %u",
           d.rejected_nonfinite, m->rej_nonfinite);
    PCHECK(cx, d.rejected_stale == m->rej_stale, "rejected_stale %u, expected %u", d.rejected_stale, m->rej_stale);
    PCHECK(cx, d.queue_overflows == m->overflows, "queue_overflows %u, expected %u", d.queue_overflows, m->overflows);
    PCHECK(cx, d.rejected_range == m->rej_range, "rejected_range %u, expected %u", d.rejected_range, m->rej_range);
    PCHECK(cx, d.diverged == 0u && d.divergences == 0u, "divergence %u/%u in a stable run", d.diverged,
           d.divergences);
    PCHECK(cx, d.saturations == 0u, "saturations %u, expected 0", d.saturations);
    PCHECK(cx, d.last_error == m->last_error, "last_error %d, expected %d", (int)d.last_error, (int)m->last_error);
    for (j = 0; j < c->n_nodes; j++) {
        const uint32_t want = m->age[j] > UINT32_MAX ? UINT32_MAX : (uint32_t)m->age[j];
        const uint8_t ex_want = want > c->mati_us[c->nodes[j].channel];
        uint32_t age;
        uint8_t ex;
        PCHECK(cx, spo_node_age(o, j, &age, &ex) == SPO_OK, "spo_node_age(%u) failed", j);
        PCHECK(cx, age == want, "age of node %u = %u, expected %u", j, age, want);
        PCHECK(cx, ex == ex_want, "mati_exceeded of node %u = %u, expected %u", j, ex, ex_want);
        {
            uint32_t at, cnt;
            PCHECK(cx, spo_node_applied(o, j, &at, &cnt) == SPO_OK, "spo_node_applied(%u) failed", j);
            PCHECK(cx, cnt == m->applied[j], "applied count of node %u = %u, expected %u", j, cnt,
                   m->applied[j]);
            PCHECK(cx, cnt == 0u || at == m->applied_t[j], "applied stamp of node %u = %u, expected %u",
                   j, at, m->applied_t[j]);
        }
        if (ex_want) mask |= UINT32_C(1) << j;
    }
    PCHECK(cx, d.mati_exceeded_mask == mask, "mati mask 0x%x, expected 0x%x", d.mati_exceeded_mask, mask);
    {
        /* the channel flag: the youngest node of the channel older than its MATI */
        uint32_t ch_mask = 0u;
        unsigned ch;
        for (ch = 0; ch < SPO_N_CHANNELS; ch++) {
            uint64_t youngest = UINT64_MAX;
            for (j = 0; j < c->n_nodes; j++) {
                if (c->nodes[j].channel == ch && m->age[j] < youngest) youngest = m->age[j];
            }
            if (youngest != UINT64_MAX && (youngest > UINT32_MAX ? UINT32_MAX : youngest) > c->mati_us[ch]) {
                ch_mask |= UINT32_C(1) << ch;
            }
        }
        PCHECK(cx, d.mati_channel_mask == ch_mask, "channel mati mask 0x%x, expected 0x%x", d.mati_channel_mask,
               ch_mask);
    }

    PCHECK(cx, spo_get_estimate(o, x, c->n_x, z, c->n_z) == SPO_OK, "spo_get_estimate failed");
    for (i = 0; i < c->n_x; i++) check_near(cx, m, "x", i, sig_d(rc, x[i]), m->x[i]);
    for (i = 0; i < c->n_z; i++) check_near(cx, m, "z", i, sig_d(rc, z[i]), m->z[i]);
    PCHECK(cx, spo_get_held(o, SPO_CH_SLOW, y, yo, c->n_ys) == SPO_OK, "spo_get_held slow failed");
    for (i = 0; i < c->n_ys; i++) {
        PCHECK(cx, sig_d(rc, y[i]) == m->ys[i], "ys_hat[%zu] = %.9g, expected %.9g", i, sig_d(rc, y[i]), m->ys[i]);
        check_near(cx, m, "yos_hat", i, sig_d(rc, yo[i]), m->yos[i]);
    }
    PCHECK(cx, spo_get_held(o, SPO_CH_FAST, y, yo, c->n_yf) == SPO_OK, "spo_get_held fast failed");
    for (i = 0; i < c->n_yf; i++) {
        PCHECK(cx, sig_d(rc, y[i]) == m->yf[i], "yf_hat[%zu] = %.9g, expected %.9g", i, sig_d(rc, y[i]), m->yf[i]);
        check_near(cx, m, "yof_hat", i, sig_d(rc, yo[i]), m->yof[i]);
    }
    PCHECK(cx, spo_get_held(o, SPO_CH_INPUT, y, NULL, c->n_u) == SPO_OK, "spo_get_held input failed");
    for (i = 0; i < c->n_u; i++) {
        PCHECK(cx, sig_d(rc, y[i]) == m->u[i], "u_hat[%zu] = %.9g, expected %.9g", i, sig_d(rc, y[i]), m->u[i]);
    }
}

/* ----------------------------------------------------------- the driver */

/* Values of a packet: usually valid, sometimes beyond the range, sometimes
 * NaN/Inf (float build). */
static void random_values(rng_t *r, const rcfg_t *rc, spo_real_t *v, uint8_t count)
{
    uint8_t k;
    for (k = 0; k < count; k++) v[k] = sig_q(rc, rng_uniform(r, -4.0, 4.0));
    if (count > 0u && rng_below(r, 30u) == 0u) {
        v[rng_below(r, count)] = sig_q(rc, (rng_below(r, 2u) ? 1.0 : -1.0) *
                                               (PROP_RANGE + rng_uniform(r, 1e-3, 100.0)));
    }
#if !SPO_TEST_FIXED
    if (count > 0u && rng_below(r, 25u) == 0u) {
        const uint32_t kind = rng_below(r, 3u);
        v[rng_below(r, count)] = kind == 0u ? (float)NAN : kind == 1u ? (float)INFINITY : -(float)INFINITY;
    }
#endif
}

static uint32_t run_seed(uint32_t seed, double *worst)
{
    static rcfg_t rc;
    static spo_observer_t o;
    static ref_t m;
    rng_t r;
    ctx_t cx;
    uint32_t now, last_stamp;
    int step;
    const uint32_t t0_kind = seed % 3u;

    r.s = UINT64_C(0x53504F) ^ ((uint64_t)seed << 32);
    make_config(&r, &rc);
    cx.seed = seed;
    cx.step = -1;
    cx.what = "init";
    cx.worst_ratio = 0.0;
    PCHECK(&cx, spo_config_problem(&rc.cfg) == NULL, "random configuration rejected: %s",
           spo_config_problem(&rc.cfg));
    /* start just before the 32-bit wrap, anywhere, or at 0 */
    now = t0_kind == 0u ? UINT32_MAX - rng_below(&r, 200000u) : t0_kind == 1u ? rng_u32(&r) : 0u;
    PCHECK(&cx, spo_init(&o, &rc.cfg, now) == SPO_OK, "spo_init failed");
    ref_init(&m, &rc, now);
    check_all(&cx, &o, &m);
    last_stamp = now;

    for (step = 0; step < PROP_STEPS; step++) {
        const uint32_t action = rng_below(&r, 100u);
        cx.step = step;
        now += rng_below(&r, rc.long_silences ? 200000u : 2000u); /* time passes */
        if (action < 55u) {
            /* receive: a burst of 1..3 packets, sometimes a long burst */
            const uint32_t burst = rng_below(&r, 12u) == 0u ? SPO_QUEUE_LEN + rng_below(&r, 6u)
                                                            : 1u + rng_below(&r, 3u);
            uint32_t b;
            for (b = 0; b < burst; b++) {
                spo_real_t v[SPO_MAX_NODE_LEN + 4u];
                const uint32_t nk = rng_below(&r, 100u), tk = rng_below(&r, 100u);
                uint8_t node = (uint8_t)rng_below(&r, rc.cfg.n_nodes);
                uint8_t count = rc.nodes[node].count;
                const spo_real_t *vp = v;
                uint32_t t;
                spo_status_t got, want;
                if (nk < 4u) {
                    node = (uint8_t)(rc.cfg.n_nodes + rng_below(&r, 256u - rc.cfg.n_nodes)); /* unknown */
                } else if (nk < 8u) {
                    count = (uint8_t)(count + 1u + rng_below(&r, 4u)); /* too long */
                } else if (nk < 11u) {
                    count = (uint8_t)rng_below(&r, count); /* too short, 0 included */
                } else if (nk < 12u) {
                    vp = NULL;
                }
                if (tk < 50u) {
                    t = now; /* in order */
                } else if (tk < 65u) {
                    t = now - rng_below(&r, now - m.t + 1u); /* out of order, not stale */
                } else if (tk < 72u) {
                    t = m.t; /* exactly the observer time: not stale */
                } else if (tk < 80u) {
                    t = last_stamp; /* equal to the previous stamp */
                } else if (tk < 84u) {
                    t = m.t - 1u - rng_below(&r, 100000u); /* stale */
                } else if (tk < 88u) {
                    t = m.t - 1u; /* stale by one tick */
                } else {
                    t = now + 1u + rng_below(&r, 30000u); /* after the next target */
                }
                random_values(&r, &rc, v, count <= SPO_MAX_NODE_LEN + 4u ? count : 0u);
                if (count > SPO_MAX_NODE_LEN + 4u) {
                    count = SPO_MAX_NODE_LEN + 4u;
                }
                cx.what = "spo_receive";
                want = ref_receive(&m, node, t, vp, count);
                got = spo_receive(&o, node, t, vp, count);
                PCHECK(&cx, got == want, "status %d, expected %d (node %u count %u t %u)", (int)got,
                       (int)want, node, count, t);
                last_stamp = t;
            }
        } else {
            const uint32_t ak = rng_below(&r, 100u);
            uint32_t target;
            spo_status_t got, want;
            if (ak < 70u) {
                target = now;
            } else if (ak < 80u) {
                target = m.t; /* zero-length advance */
            } else if (ak < 84u) {
                target = m.t - 1u - rng_below(&r, 1000000u); /* backwards */
            } else if (ak < 88u) {
                /* to the instant a node's age reaches its MATI, or one tick past */
                const uint8_t j = (uint8_t)rng_below(&r, rc.cfg.n_nodes);
                const uint64_t mati = rc.cfg.mati_us[rc.nodes[j].channel];
                const uint64_t to = (mati > m.age[j] ? mati - m.age[j] : 0u) + rng_below(&r, 2u);
                target = m.t + (uint32_t)(to < 1000000u ? to : 1000000u);
                if (ref_tdiff(target, now) > 0) {
                    now = target;
                }
            } else {
                /* long silence: up to the largest single advance, 2^31 - 1 us,
                 * for slow configurations; a few hundred steps otherwise */
                const uint32_t room = (uint32_t)INT32_MAX - (now - m.t);
                const uint32_t span = rc.long_silences ? room : rc.cfg.max_step_us * 300u;
                now += (rc.long_silences && rng_below(&r, 4u) == 0u)
                           ? room
                           : rng_below(&r, span < room ? span : room);
                target = now;
            }
            cx.what = "spo_advance";
            want = ref_advance(&m, target);
            got = spo_advance(&o, target);
            PCHECK(&cx, got == want, "status %d, expected %d (target %u, observer %u)", (int)got,
                   (int)want, target, m.t);
            if (ref_tdiff(now, m.t) < 0) {
                now = m.t;
            }
        }
        check_all(&cx, &o, &m);
    }
    /* drain: everything queued is applied or stale by the end */
    cx.what = "final spo_advance";
    now += 40000u;
    PCHECK(&cx, spo_advance(&o, now) == ref_advance(&m, now), "final status differs");
    check_all(&cx, &o, &m);
    *worst = cx.worst_ratio;
    return m.accepted;
}

static void random_call_sequences_match_the_reference_model(void **state)
{
    const char *one = getenv("SPO_PROP_SEED");
    const char *many = getenv("SPO_PROP_SEEDS");
    uint32_t first = 1u, n = PROP_DEFAULT_SEEDS, s, accepted = 0u;
    double worst = 0.0;
    (void)state;
    if (one != NULL) {
        first = (uint32_t)strtoul(one, NULL, 10);
        n = 1u;
    } else if (many != NULL) {
        n = (uint32_t)strtoul(many, NULL, 10);
    }
    for (s = first; s < first + n; s++) {
        double w = 0.0;
        accepted += run_seed(s, &w);
        if (w > worst) worst = w;
    }
    print_message("%u seeds x %d calls, %u packets applied, largest deviation / bound = %.3g\n",
                  n, PROP_STEPS, accepted, worst);
    assert_true(accepted > 0u);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(random_call_sequences_match_the_reference_model),
    };
    return cmocka_run_group_tests_name(SPO_TEST_VARIANT, tests, NULL, NULL);
}
