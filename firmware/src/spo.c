/*
 * spo — observer runtime. Implements `eqn: observer` of the paper with the
 * per-node zero-order-hold resets of `eqn: Update rules - Observer`.
 *
 * Between receptions the held values (ys_hat, yos_hat, yf_hat, yof_hat,
 * u_hat) are constant, so the observer is the linear flow w' = A w + M v
 * with w = (x_o, z_o) and the held vector v = (u_hat, r_s, r_f) constant;
 * its forcing is recomputed at every jump. Two flows (spo_config_t.flow):
 *  - Euler: sub-steps w <- w + h (A w + M v);
 *  - exact: w <- w + Psi(h) w + G(h) v with the tables of e^{A h} that
 *    host_design generates, for the full step and for powers of two of
 *    microseconds, so that any flow length is composed exactly.
 * Both update the state by a compensated addition of the increment.
 *
 * One source for both numeric builds: all arithmetic goes through the
 * spo_s_* operations of spo_arith.h. No heap, no static mutable state.
 */
#include "spo/spo.h"

#include <string.h>

#include "spo_arith.h"
#include "spo_port.h"

#define SPO_MAGIC UINT32_C(0x53504F32) /* "SPO2" */
#define SPO_QUEUE_MASK (SPO_QUEUE_LEN - 1u)

/* C99 compile-time checks (negative array size on failure). */
typedef char spo_check_queue_pow2[((SPO_QUEUE_LEN & SPO_QUEUE_MASK) == 0u && SPO_QUEUE_LEN > 0u)
                                      ? 1
                                      : -1];
/* The ring indices are bytes counting mod 256: head - tail must stay
 * unambiguous (<= SPO_QUEUE_LEN <= 128) and slots must divide 256. */
typedef char spo_check_queue_fits_u8[(SPO_QUEUE_LEN <= 128u) ? 1 : -1];
/* Row masks are uint32 and built as (1 << rows) - 1: rows must stay below 32. */
typedef char spo_check_rows_fit_mask[(SPO_MAX_NY < 32u && SPO_MAX_NU < 32u) ? 1 : -1];
typedef char spo_check_nodes_fit_mask[(SPO_MAX_NODES <= 32u) ? 1 : -1];
typedef char spo_check_u8_dims[(SPO_MAX_NX <= 255u && SPO_MAX_NZ <= 255u && SPO_MAX_NY <= 255u &&
                                SPO_MAX_NU <= 255u && SPO_MAX_NODES <= 255u &&
                                SPO_MAX_NODE_LEN <= 255u)
                                   ? 1
                                   : -1];
/* Both shared-field paths must give the C++/C99 view of the struct. */
/* Exact-flow remainders below max_step_us <= SPO_MAX_STEP_LIMIT_US need
 * bit_length(SPO_MAX_STEP_LIMIT_US - 1) power-of-two tables. */
typedef char spo_check_max_pow[((UINT32_C(1) << SPO_MAX_POW) > SPO_MAX_STEP_LIMIT_US - 1u) ? 1 : -1];
typedef char spo_check_n_fits_u8[(SPO_MAX_N <= 255u && SPO_MAX_M <= 255u) ? 1 : -1];
typedef char spo_check_shared_size[(sizeof(spo_shared_u32_t) == sizeof(uint32_t) &&
                                    sizeof(spo_shared_u8_t) == sizeof(uint8_t))
                                       ? 1
                                       : -1];

/* ---------------------------------------------------------------- helpers */

static uint32_t spo_sat_add_u32(uint32_t a, uint32_t b)
{
    return (a > UINT32_MAX - b) ? UINT32_MAX : a + b;
}

static uint32_t spo_sat_inc_u32(uint32_t a) { return (a == UINT32_MAX) ? a : a + 1u; }

/* Wrap-safe signed distance from b to a in timer ticks. Valid while the two
 * instants are less than 2^31 us (35 min) apart. */
static int32_t spo_tdiff(uint32_t a, uint32_t b)
{
    const uint32_t d = a - b;
    /* Conversion of values above INT32_MAX is implementation-defined in
     * C99; do it explicitly so the result is portable. */
    return (d <= (uint32_t)INT32_MAX) ? (int32_t)d : -(int32_t)(UINT32_MAX - d) - 1;
}

static int spo_is_init(const spo_observer_t *obs)
{
    return obs->magic == SPO_MAGIC && obs->cfg != NULL;
}

static uint8_t spo_channel_rows(const spo_config_t *cfg, uint8_t channel)
{
    switch (channel) {
    case SPO_CH_SLOW:
        return cfg->n_ys;
    case SPO_CH_FAST:
        return cfg->n_yf;
    case SPO_CH_INPUT:
        return cfg->n_u;
    default:
        return 0u;
    }
}

static spo_real_t spo_channel_range(const spo_config_t *cfg, uint8_t channel)
{
    switch (channel) {
    case SPO_CH_SLOW:
        return cfg->range_ys;
    case SPO_CH_FAST:
        return cfg->range_yf;
    default:
        return cfg->range_u;
    }
}

/* n = n_x + n_z rows of w, m = n_u + n_ys + n_yf rows of v. */
static size_t spo_n(const spo_config_t *c) { return (size_t)c->n_x + c->n_z; }
static size_t spo_m(const spo_config_t *c) { return (size_t)c->n_u + c->n_ys + c->n_yf; }

static void spo_num_init(spo_num_t *num, const spo_config_t *c)
{
    num->q_sig = c->q_sig;
    num->q_coef = c->q_coef;
    num->sat = 0u;
}

/* Consistent copy of the receive-side counters, taken by the main context
 * while the receive context may interrupt it or run on another core. */
typedef struct {
    uint32_t rejected_node, rejected_length, rejected_nonfinite, queue_overflows, rejected_range;
    uint32_t errors, last_error;
} spo_rx_snap_t;

/* Attempts before spo_rx_snapshot settles for a copy that receive errors
 * overwrote meanwhile. An attempt fails only if two receive errors complete
 * during it (the first publishes the other copy, the second rewrites the
 * one being read), so a stalled receive context cannot block the main
 * context; the bound keeps an error storm from stalling it either. */
#define SPO_SNAPSHOT_TRIES 16u

static void spo_rx_copy(const spo_rx_counters_t *c, spo_rx_snap_t *s)
{
    s->rejected_node = SPO_LOAD_RLX(&c->rejected_node);
    s->rejected_length = SPO_LOAD_RLX(&c->rejected_length);
    s->rejected_nonfinite = SPO_LOAD_RLX(&c->rejected_nonfinite);
    s->queue_overflows = SPO_LOAD_RLX(&c->queue_overflows);
    s->rejected_range = SPO_LOAD_RLX(&c->rejected_range);
    s->errors = SPO_LOAD_RLX(&c->errors);
    s->last_error = SPO_LOAD_RLX(&c->last_error);
}

static void spo_rx_snapshot(const spo_observer_t *obs, spo_rx_snap_t *s)
{
    uint32_t tries;
    for (tries = 0u; tries < SPO_SNAPSHOT_TRIES; tries++) {
        /* Acquire: the copy published with this version is visible. */
        const uint32_t ver = SPO_LOAD_ACQ(&obs->rx_ver);
        spo_rx_copy(&obs->rx[ver & 1u], s);
        /* The loads above may not move after the re-read of the version
         * (pairs with the release fence of spo_rx_error). */
        SPO_FENCE_ACQ();
        if (SPO_LOAD_RLX(&obs->rx_ver) == ver) {
            return; /* no update was published meanwhile */
        }
    }
}

/* Main-context error record: remembers how many receive-side errors had
 * happened, so spo_get_diag can tell which context failed last without
 * either context writing the other's fields. */
static spo_status_t spo_main_error(spo_observer_t *obs, spo_status_t st)
{
    spo_rx_snap_t s;
    spo_rx_snapshot(obs, &s);
    obs->main.last_error = st;
    obs->main.rx_errors_seen = s.errors;
    obs->main.has_error = 1u;
    return st;
}

/* Which receive counter an error increments. */
enum { SPO_RX_NONE, SPO_RX_NODE, SPO_RX_LENGTH, SPO_RX_NONFINITE, SPO_RX_OVERFLOW, SPO_RX_RANGE };

static uint32_t spo_rx_next(const spo_shared_u32_t *field, int bump)
{
    const uint32_t v = SPO_LOAD_RLX(field);
    return bump ? spo_sat_inc_u32(v) : v;
}

/* Receive-context error record (ISR), single writer of rx_ver and rx[]:
 * writes the updated counters into the unpublished copy, then publishes
 * it. `errors` wraps instead of saturating: it is only compared for
 * equality with rx_errors_seen, and a saturated count could no longer
 * announce a newer receive error. */
static spo_status_t spo_rx_error(spo_observer_t *obs, int which, spo_status_t st)
{
    const uint32_t ver = SPO_LOAD_RLX(&obs->rx_ver);
    const spo_rx_counters_t *cur = &obs->rx[ver & 1u];
    spo_rx_counters_t *nxt = &obs->rx[(ver + 1u) & 1u];
    /* A reader that sees any store below into the copy it is reading also
     * sees the version published before, so it retries. */
    SPO_FENCE_REL();
    SPO_STORE_RLX(&nxt->rejected_node, spo_rx_next(&cur->rejected_node, which == SPO_RX_NODE));
    SPO_STORE_RLX(&nxt->rejected_length,
                  spo_rx_next(&cur->rejected_length, which == SPO_RX_LENGTH));
    SPO_STORE_RLX(&nxt->rejected_nonfinite,
                  spo_rx_next(&cur->rejected_nonfinite, which == SPO_RX_NONFINITE));
    SPO_STORE_RLX(&nxt->queue_overflows,
                  spo_rx_next(&cur->queue_overflows, which == SPO_RX_OVERFLOW));
    SPO_STORE_RLX(&nxt->rejected_range, spo_rx_next(&cur->rejected_range, which == SPO_RX_RANGE));
    SPO_STORE_RLX(&nxt->errors, SPO_LOAD_RLX(&cur->errors) + 1u);
    SPO_STORE_RLX(&nxt->last_error, (uint32_t)st);
    SPO_STORE_REL(&obs->rx_ver, ver + 1u); /* publish the updated copy */
    return st;
}

/* ----------------------------------------------------- the flow kernels */

/* Empty blocks (n_u = 0, ...) may be NULL: never form NULL + 0. */
static spo_acc_t spo_dot_block(spo_num_t *num, spo_acc_t acc, const spo_coef_t *m, size_t row,
                               size_t cols, const spo_real_t *v)
{
    return (cols == 0u) ? acc : spo_s_dot_sat(num, acc, m + row * cols, v, cols);
}

/* Row i of M v, M = [[B1, L1s, L1f], [B2_e, L2s_e, L2f_e]] (`eqn: observer`;
 * the _e rows carry the 1/eps), the forcing of w' = A w + M v. */
static spo_acc_t spo_rowM(const spo_config_t *c, spo_num_t *num, spo_acc_t acc, size_t i,
                          const spo_real_t *v)
{
    const size_t nu = c->n_u, nys = c->n_ys, nyf = c->n_yf;
    if (i < c->n_x) {
        acc = spo_dot_block(num, acc, c->B1, i, nu, v);            /* B1 u_hat */
        acc = spo_dot_block(num, acc, c->L1s, i, nys, v + nu);     /* L1s r_s */
        return spo_dot_block(num, acc, c->L1f, i, nyf, v + nu + nys); /* L1f r_f */
    }
    i -= c->n_x;
    acc = spo_dot_block(num, acc, c->B2_e, i, nu, v);             /* B2/eps u_hat */
    acc = spo_dot_block(num, acc, c->L2s_e, i, nys, v + nu);      /* L2s/eps r_s */
    return spo_dot_block(num, acc, c->L2f_e, i, nyf, v + nu + nys); /* L2f/eps r_f */
}

/* Row i of a matrix stored as two row-major blocks: rows [0, split) in pa,
 * rows [split, ...) in pb (the x and z rows of the Euler flow). */
static const spo_coef_t *spo_row2(const spo_coef_t *pa, const spo_coef_t *pb, size_t split,
                                  size_t cols, size_t i)
{
    return (i < split) ? pa + i * cols : pb + (i - split) * cols;
}

/* d = d0 + [P | Q] [x; z] for n rows, P and Q each split at row `split`
 * between two arrays (Pa/Pb n_p wide, Qa/Qb n_q wide; n_q may be 0), four
 * rows per pass through spo_s_dot4. */
static void spo_matvec(spo_num_t *num, spo_acc_t *d, const spo_acc_t *d0, size_t n, size_t split,
                       const spo_coef_t *Pa, const spo_coef_t *Pb, size_t np, const spo_real_t *x,
                       const spo_coef_t *Qa, const spo_coef_t *Qb, size_t nq, const spo_real_t *z,
                       int sat)
{
    size_t i = 0;
    for (; i + 4u <= n; i += 4u) {
        spo_s_dot4(num, d + i, d0 + i, spo_row2(Pa, Pb, split, np, i),
                   spo_row2(Pa, Pb, split, np, i + 1u), spo_row2(Pa, Pb, split, np, i + 2u),
                   spo_row2(Pa, Pb, split, np, i + 3u), x, np, sat);
        if (nq != 0u) {
            spo_s_dot4(num, d + i, d + i, spo_row2(Qa, Qb, split, nq, i),
                       spo_row2(Qa, Qb, split, nq, i + 1u), spo_row2(Qa, Qb, split, nq, i + 2u),
                       spo_row2(Qa, Qb, split, nq, i + 3u), z, nq, sat);
        }
    }
    for (; i < n; i++) {
        spo_acc_t a = spo_s_dot1(num, d0[i], spo_row2(Pa, Pb, split, np, i), x, np, sat);
        if (nq != 0u) {
            a = spo_s_dot1(num, a, spo_row2(Qa, Qb, split, nq, i), z, nq, sat);
        }
        d[i] = a;
    }
}

/* `count` explicit Euler steps of `eqn: observer` with the held values
 * frozen, w <- w + h (A w + c), c = M v: every derivative is formed from the
 * old w before any state moves. Rows go four at a time through spo_s_dot4
 * (each group's x and z parts), with the row pointers found once. */
static void spo_euler_steps(const spo_config_t *c, spo_num_t *num, spo_real_t *w, spo_real_t *wc,
                            const spo_acc_t *force, spo_step_t h, uint32_t count, int sat)
{
    const size_t nx = c->n_x, nz = c->n_z, n = nx + nz, n4 = n & ~(size_t)3u;
    const spo_coef_t *P[SPO_MAX_N], *Q[SPO_MAX_N];
    size_t i;
    for (i = 0; i < n; i++) {
        P[i] = spo_row2(c->A11, c->A21_e, nx, nx, i);
        Q[i] = spo_row2(c->A12, c->A22_e, nx, nz, i);
    }
    for (; count > 0u; count--) {
        spo_acc_t d[SPO_MAX_N];
        for (i = 0; i < n4; i += 4u) {
            spo_s_dot4(num, d + i, force + i, P[i], P[i + 1u], P[i + 2u], P[i + 3u], w, nx, sat);
            spo_s_dot4(num, d + i, d + i, Q[i], Q[i + 1u], Q[i + 2u], Q[i + 3u], w + nx, nz, sat);
        }
        for (; i < n; i++) {
            d[i] = spo_s_dot1(num, spo_s_dot1(num, force[i], P[i], w, nx, sat), Q[i], w + nx, nz,
                              sat);
        }
        for (i = 0; i < n4; i += 4u) {
            w[i] = spo_s_euler(num, w[i], &wc[i], d[i], h);
            w[i + 1u] = spo_s_euler(num, w[i + 1u], &wc[i + 1u], d[i + 1u], h);
            w[i + 2u] = spo_s_euler(num, w[i + 2u], &wc[i + 2u], d[i + 2u], h);
            w[i + 3u] = spo_s_euler(num, w[i + 3u], &wc[i + 3u], d[i + 3u], h);
        }
        for (; i < n; i++) {
            w[i] = spo_s_euler(num, w[i], &wc[i], d[i], h);
        }
    }
}

/* One exact piece of `eqn: observer`, w <- w + T w + F v for a table pair
 * (T = Psi(h), F = G(h), row formats q). The sums need no saturation checks
 * (rows bounded by spo_init, spo_s_dot). */
static void spo_exact_rows(const spo_config_t *c, spo_num_t *num, spo_real_t *w, spo_real_t *wc,
                           const spo_real_t *v, const spo_coef_t *T, const spo_coef_t *F,
                           const uint8_t *q)
{
    static const spo_acc_t zero[SPO_MAX_N] = {0};
    const size_t n = spo_n(c), m = spo_m(c);
    spo_acc_t d[SPO_MAX_N];
    size_t i;
    spo_matvec(num, d, zero, n, n, F, F, m, v, T, T, n, w, 0);
    for (i = 0; i < n; i++) {
        w[i] = spo_s_inc(num, w[i], &wc[i], d[i], (q != NULL) ? q[i] : 0u);
    }
}

/* `count` full exact steps w <- w + Psi w + g with the forcing g = G v
 * computed at the last jump. All increments are formed from the old w
 * (kept in d) before any state moves; the updates go four at a time. */
static void spo_exact_steps(const spo_config_t *c, spo_num_t *num, spo_real_t *w, spo_real_t *wc,
                            const spo_acc_t *g, const uint8_t *q, uint32_t count)
{
    static const uint8_t q0[SPO_MAX_N] = {0};
    const size_t n = spo_n(c), n4 = n & ~(size_t)3u;
    const spo_coef_t *T = c->Psi;
    const uint8_t *qr = (q != NULL) ? q : q0;
    for (; count > 0u; count--) {
        spo_acc_t d[SPO_MAX_N];
        size_t i;
        for (i = 0; i < n4; i += 4u) {
            const spo_coef_t *r = T + i * n;
            spo_s_dot4(num, d + i, g + i, r, r + n, r + 2u * n, r + 3u * n, w, n, 0);
        }
        for (; i < n; i++) {
            d[i] = spo_s_dot1(num, g[i], T + i * n, w, n, 0);
        }
        for (i = 0; i < n4; i += 4u) {
            w[i] = spo_s_inc(num, w[i], &wc[i], d[i], qr[i]);
            w[i + 1u] = spo_s_inc(num, w[i + 1u], &wc[i + 1u], d[i + 1u], qr[i + 1u]);
            w[i + 2u] = spo_s_inc(num, w[i + 2u], &wc[i + 2u], d[i + 2u], qr[i + 2u]);
            w[i + 3u] = spo_s_inc(num, w[i + 3u], &wc[i + 3u], d[i + 3u], qr[i + 3u]);
        }
        for (; i < n; i++) {
            w[i] = spo_s_inc(num, w[i], &wc[i], d[i], qr[i]);
        }
    }
}

#if defined(SPO_S_FLOW4)
/* `count` Euler steps of a 4-state observer by the register-resident
 * kernel (spo_arith.h), the rows of [A11 A12; A21_e A22_e] gathered first.
 * Kept out of spo_euler_steps so that the general loops and their stack
 * stay as they are for every other size. */
static void spo_euler_steps4(const spo_config_t *c, spo_num_t *num, spo_real_t *w, spo_real_t *wc,
                             const spo_acc_t *force, spo_step_t h, uint32_t count)
{
    const size_t nx = c->n_x, nz = c->n_z;
    spo_coef_t t[16];
    size_t i, j;
    for (i = 0; i < 4u; i++) {
        const spo_coef_t *p = spo_row2(c->A11, c->A21_e, nx, nx, i);
        const spo_coef_t *q = spo_row2(c->A12, c->A22_e, nx, nz, i);
        for (j = 0; j < nx; j++) t[4u * i + j] = p[j];
        for (j = 0; j < nz; j++) t[4u * i + nx + j] = q[j];
    }
    spo_s_flow4(num, w, wc, force, t, 1, h, count);
}
#endif

/* Row formats of table pair k (k = n_pow: the full step); NULL in float. */
static const uint8_t *spo_qrows(const spo_config_t *c, size_t k)
{
#if defined(SPO_FIXED) && SPO_FIXED
    return c->q_rows + k * spo_n(c);
#else
    (void)c;
    (void)k;
    return NULL;
#endif
}

/* Flow of dt_us ticks with the held forcing v (and its precomputed c) from
 * w: full steps of max_step_us, then
 *  - Euler: one sub-step of the remainder (so the flow ends exactly at the
 *    requested instant);
 *  - exact: one piece per set bit of the remainder, each the exact flow of
 *    2^k us; the pieces commute (functions of the same A), so the result is
 *    the exact flow of dt_us whatever their order. */
static void spo_flow_state(const spo_config_t *c, spo_num_t *num, spo_real_t *w, spo_real_t *wc,
                           const spo_real_t *v, const spo_acc_t *force, uint32_t dt_us, int sat)
{
    const uint32_t max_step = c->max_step_us;
    uint32_t left = dt_us;
    if (c->flow == (uint8_t)SPO_FLOW_EXACT) {
        const size_t nn = spo_n(c) * spo_n(c), nm = spo_n(c) * spo_m(c);
        uint32_t full = 0u;
        uint8_t k;
        while (left >= max_step) {
            left -= max_step;
            full++;
        }
#if defined(SPO_S_FLOW4)
        if (full > 0u && spo_n(c) == 4u) {
            spo_s_flow4(num, w, wc, force, c->Psi, 0, 0.0f, full);
        } else
#endif
        {
            spo_exact_steps(c, num, w, wc, force, spo_qrows(c, c->n_pow), full);
        }
        for (k = 0u; left != 0u; k++, left >>= 1) {
            if ((left & 1u) != 0u) {
                spo_exact_rows(c, num, w, wc, v, c->Psi_pow + k * nn, c->G_pow + k * nm,
                               spo_qrows(c, k));
            }
        }
        return;
    }
    {
        uint32_t full = 0u;
        while (left >= max_step) {
            left -= max_step;
            full++;
        }
        if (full > 0u) {
            /* the full step in seconds is converted once, not per step */
#if defined(SPO_S_FLOW4)
            /* One step is no cheaper by the kernel (its rows are gathered
             * first); from two on, each costs a third. */
            if (full >= 2u && spo_n(c) == 4u) {
                spo_euler_steps4(c, num, w, wc, force, spo_s_step(max_step), full);
            } else
#endif
            {
                spo_euler_steps(c, num, w, wc, force, spo_s_step(max_step), full, sat);
            }
        }
        if (left > 0u) {
            spo_euler_steps(c, num, w, wc, force, spo_s_step(left), 1u, sat);
        }
    }
}

/* The held forcing of `eqn: observer` for the current held values:
 * v = (u_hat, ys_hat - yos_hat, yf_hat - yof_hat), and the constant part of
 * the flow recomputed from it: Euler c = M v (the derivative's forcing),
 * exact c = G(max_step_us) v (the full step's increment). */
static void spo_forcing(const spo_config_t *c, spo_num_t *num, spo_real_t *v, spo_acc_t *force,
                        const spo_real_t *u, const spo_real_t *ys, const spo_real_t *yos,
                        const spo_real_t *yf, const spo_real_t *yof)
{
    const size_t n = spo_n(c), m = spo_m(c);
    size_t i;
    for (i = 0; i < c->n_u; i++) {
        v[i] = u[i];
    }
    for (i = 0; i < c->n_ys; i++) {
        v[c->n_u + i] = spo_s_sub(num, ys[i], yos[i]); /* r_s */
    }
    for (i = 0; i < c->n_yf; i++) {
        v[c->n_u + c->n_ys + i] = spo_s_sub(num, yf[i], yof[i]); /* r_f */
    }
    for (i = 0; i < n; i++) {
        force[i] = (c->flow == (uint8_t)SPO_FLOW_EXACT)
                       ? spo_s_dot(num, spo_s_acc_zero(), c->G + i * m, v, m)
                       : spo_rowM(c, num, spo_s_acc_zero(), i, v);
    }
}

static void spo_update_forcing(spo_observer_t *obs, spo_num_t *num)
{
    spo_forcing(obs->cfg, num, obs->v, obs->c, obs->u_hat, obs->ys_hat, obs->yos_hat,
                obs->yf_hat, obs->yof_hat);
    if (obs->euler_bounded) {
        size_t i;
        for (i = 0; i < spo_n(obs->cfg); i++) {
            obs->c[i] = spo_s_acc_clamp62(num, obs->c[i]);
        }
    }
}

/* Fixed point, Euler: can the derivative rows be summed without saturation
 * checks? Every row of [A11 A12] / [A21_e A22_e] with integer sum < 2^31
 * makes |A w| < 2^62 for any int32 state, and the forcing is clamped to
 * 2^62, so the sum stays below 2^63. */
static uint8_t spo_euler_rows_bounded(const spo_config_t *c)
{
#if defined(SPO_FIXED) && SPO_FIXED
    const size_t nx = c->n_x, nz = c->n_z;
    size_t i, j;
    if (c->flow != (uint8_t)SPO_FLOW_EULER) {
        return 0u;
    }
    for (i = 0; i < nx + nz; i++) {
        const spo_coef_t *p = (i < nx) ? c->A11 + i * nx : c->A21_e + (i - nx) * nx;
        const spo_coef_t *q = (i < nx) ? c->A12 + i * nz : c->A22_e + (i - nx) * nz;
        uint64_t l1 = 0u;
        for (j = 0; j < nx; j++) {
            l1 += spo_s_mag(p[j]);
        }
        for (j = 0; j < nz; j++) {
            l1 += spo_s_mag(q[j]);
        }
        if (l1 >= (UINT64_C(1) << 31)) {
            return 0u;
        }
    }
    return 1u;
#else
    (void)c;
    return 0u;
#endif
}

/* The estimate is usable: finite and within range_x / range_z. */
static int spo_state_ok(const spo_config_t *c, const spo_real_t *w)
{
    size_t i;
    for (i = 0; i < spo_n(c); i++) {
        if (!spo_s_within(w[i], (i < c->n_x) ? c->range_x : c->range_z)) {
            return 0;
        }
    }
    return 1;
}

/* ------------------------------------------------------ config validation */

/* Configuration messages name the offending field. -DSPO_CONFIG_MESSAGES=0
 * replaces them all by one string, to save about 1 KiB of flash. */
#ifndef SPO_CONFIG_MESSAGES
#define SPO_CONFIG_MESSAGES 1
#endif
#if SPO_CONFIG_MESSAGES
#define SPO_CFG_MSG(text) (text)
#else
#define SPO_CFG_MSG(text) ("invalid spo configuration")
#endif

/* The library's own ABI (const, in flash). */
static const spo_abi_t spo_lib_abi = SPO_ABI_INIT;

static int spo_abi_matches(const spo_abi_t *a)
{
    const spo_abi_t *b = &spo_lib_abi;
    return a->version == b->version && a->backend == b->backend && a->max_nx == b->max_nx &&
           a->max_nz == b->max_nz && a->max_ny == b->max_ny && a->max_nu == b->max_nu &&
           a->max_nodes == b->max_nodes && a->max_node_len == b->max_node_len &&
           a->queue_len == b->queue_len && a->observer_size == b->observer_size;
}

/* NULL when the matrix is usable, else why not. */
static const char *spo_mat_problem(const spo_coef_t *m, size_t n, const char *if_null,
                                   const char *if_nonfinite)
{
    size_t i;
    if (n == 0u) {
        return NULL; /* empty block: may be NULL */
    }
    if (m == NULL) {
        return if_null;
    }
    for (i = 0; i < n; i++) {
        if (!spo_s_is_finite(m[i])) {
            return if_nonfinite;
        }
    }
    return NULL;
}

/* NULL initial estimate means zero. */
static int spo_vec_ok(const spo_real_t *v, size_t n, spo_real_t range)
{
    size_t i;
    for (i = 0; v != NULL && i < n; i++) {
        if (!spo_s_is_finite(v[i]) || !spo_s_within(v[i], range)) {
            return 0;
        }
    }
    return 1;
}

static int spo_range_ok(spo_real_t r)
{
    return spo_s_is_finite(r) && r > 0;
}

#define SPO_CHECK_MAT(field, n)                                                              \
    do {                                                                                     \
        const char *p_ = spo_mat_problem(c->field, (n), SPO_CFG_MSG(#field " is NULL"),      \
                                         SPO_CFG_MSG(#field " has a NaN or infinite entry")); \
        if (p_ != NULL) {                                                                    \
            return p_;                                                                       \
        }                                                                                    \
    } while (0)

/* Bits needed for every remainder below max_step_us. */
static uint8_t spo_bit_length(uint32_t v)
{
    uint8_t b = 0u;
    while (v != 0u) {
        b++;
        v >>= 1;
    }
    return b;
}

#if defined(SPO_FIXED) && SPO_FIXED
/* Row formats in range and every table row bounded: sum |T_ij| + sum |F_ij|
 * <= 2^32 - 1 (integers), so that spo_s_dot cannot overflow. */
static const char *spo_table_rows_problem(const spo_config_t *c, const spo_coef_t *T,
                                          const spo_coef_t *F, const uint8_t *q)
{
    const size_t n = spo_n(c), m = spo_m(c);
    size_t i, j;
    for (i = 0; i < n; i++) {
        uint64_t l1 = 0u;
        if (q[i] < 1u || q[i] > SPO_MAX_Q_TABLE) {
            return SPO_CFG_MSG("q_rows: a row format is not 1..62");
        }
        for (j = 0; j < n; j++) {
            l1 += spo_s_mag(T[i * n + j]);
        }
        for (j = 0; j < m; j++) {
            l1 += spo_s_mag(F[i * m + j]);
        }
        if (l1 > UINT32_MAX) {
            return SPO_CFG_MSG("Psi/G: a table row's integer sum |row| exceeds 2^32 - 1");
        }
    }
    return NULL;
}
#endif

/* One exact piece of table pair k (k = n_pow: the full step) applied to a
 * scratch state s (no carried rounding), for the table checks. */
static void spo_piece_apply(const spo_config_t *c, spo_num_t *num, spo_real_t *s,
                            const spo_real_t *v, size_t k)
{
    spo_real_t sc[SPO_MAX_N];
    const size_t n = spo_n(c), nn = n * n, nm = n * spo_m(c);
    const spo_coef_t *T = (k == c->n_pow) ? c->Psi : c->Psi_pow + k * nn;
    const spo_coef_t *F = (k == c->n_pow) ? c->G : c->G_pow + k * nm;
    memset(sc, 0, sizeof sc);
    spo_exact_rows(c, num, s, sc, v, T, F, spo_qrows(c, k));
}

static void spo_diff(const spo_config_t *c, spo_num_t *num, const spo_real_t *a,
                     const spo_real_t *b, spo_real_t *out)
{
    size_t i;
    for (i = 0; i < spo_n(c); i++) {
        out[i] = spo_s_sub(num, a[i], b[i]);
    }
}

/* |x|, saturating in fixed point (|INT32_MIN| -> INT32_MAX). */
static spo_real_t spo_abs(spo_num_t *num, spo_real_t x)
{
    return (x < 0) ? spo_s_sub(num, 0, x) : x;
}

/* The test point flowed without overflow: every value finite (float) and
 * no saturation (fixed point). */
static int spo_representable(const spo_config_t *c, const spo_num_t *num, const spo_real_t *a,
                             const spo_real_t *b)
{
    size_t i;
    for (i = 0; i < spo_n(c); i++) {
        if (!spo_s_is_finite(a[i]) || !spo_s_is_finite(b[i])) {
            return 0;
        }
    }
    return num->sat == 0u;
}

#define SPO_MSG_OVERFLOW                                                                  \
    SPO_CFG_MSG("Psi/G: a flow of the tables overflows at half the configured ranges "  \
                "(tables or ranges too large to be represented)")

/* |d| <= (|a| + |b|) / 2^rel_shift + extra + abs_tol, elementwise, where
 * extra is given per element (or NULL). */
static int spo_close(const spo_config_t *c, spo_num_t *num, const spo_real_t *d,
                     const spo_real_t *a, const spo_real_t *b, const spo_real_t *extra,
                     unsigned rel_shift, spo_real_t abs_tol)
{
    size_t i;
    for (i = 0; i < spo_n(c); i++) {
        spo_real_t tol = spo_s_add(num, spo_abs(num, a[i]), spo_abs(num, b[i]));
#if defined(SPO_FIXED) && SPO_FIXED
        tol = (spo_real_t)(tol >> rel_shift); /* tol >= 0 */
#else
        tol = tol / (float)(1u << rel_shift);
#endif
        tol = spo_s_add(num, tol, abs_tol);
        if (extra != NULL) {
            tol = spo_s_add(num, tol, extra[i]);
        }
        if (!(spo_abs(num, d[i]) <= tol)) {
            return 0;
        }
    }
    return 1;
}

/* Do the tables describe flows of 2^k us and of max_step_us of one linear
 * system, the one of A and M? Checked at the test point w = v = half the
 * configured ranges (large, in range) with the runtime's own arithmetic:
 *  - chain: one piece of 2^(k+1) us equals two pieces of 2^k us;
 *  - full step: one full step equals the pieces of max_step_us - 1 us,
 *    then one of 1 us;
 *  - base: the 1 us piece equals one Euler sub-step b = h (A w + M v) of
 *    1 us plus its second-order term s2 = h A b / 2, within (|a|+|b|)/16 +
 *    2 |s2| (the higher orders; the check is weak where h |A| >= 1, i.e.
 *    |A| >= 10^6 /s).
 * The tolerances (2^-10 relative and a few LSB per piece) are far above
 * the rounding of correct tables and far below the error of tables made
 * for another step, time unit or system. */
static const char *spo_tables_consistent(const spo_config_t *c)
{
    spo_num_t num;
    spo_real_t w[SPO_MAX_N], v[SPO_MAX_M], a[SPO_MAX_N], b[SPO_MAX_N], s[SPO_MAX_N];
    spo_real_t d[SPO_MAX_N];
    const size_t n = spo_n(c), m = spo_m(c);
    size_t i, k;
    uint32_t left;
#if defined(SPO_FIXED) && SPO_FIXED
    const spo_real_t lsb = 1;
#else
    spo_real_t lsb = 0.0f;
#endif
    spo_num_init(&num, c);
    for (i = 0; i < n; i++) { /* half the ranges: room for the increments */
        w[i] = spo_s_half((i < c->n_x) ? c->range_x : c->range_z);
#if !(defined(SPO_FIXED) && SPO_FIXED)
        lsb = (w[i] > lsb) ? w[i] : lsb;
#endif
    }
    for (i = 0; i < m; i++) {
        v[i] = spo_s_half((i < c->n_u) ? c->range_u
                                       : (i < (size_t)c->n_u + c->n_ys) ? c->range_ys : c->range_yf);
    }
#if !(defined(SPO_FIXED) && SPO_FIXED)
    lsb *= 1.2e-7f; /* one float32 ulp of the largest state */
#endif
    for (k = 0; k + 1u < c->n_pow; k++) { /* chain */
        memcpy(s, w, n * sizeof *s);
        spo_piece_apply(c, &num, s, v, k + 1u);
        spo_diff(c, &num, s, w, a);
        memcpy(s, w, n * sizeof *s);
        spo_piece_apply(c, &num, s, v, k);
        spo_piece_apply(c, &num, s, v, k);
        spo_diff(c, &num, s, w, b);
        spo_diff(c, &num, a, b, d);
        if (!spo_representable(c, &num, a, b)) {
            return SPO_MSG_OVERFLOW;
        }
        if (!spo_close(c, &num, d, a, b, NULL, 10u, 8 * lsb)) {
            return SPO_CFG_MSG("Psi_pow/G_pow: table k+1 is not twice table k (not 2^k us of one system)");
        }
    }
    if (c->n_pow > 0u) { /* full step (with n_pow = 0 it is the 1 us table itself) */
        memcpy(s, w, n * sizeof *s);
        spo_piece_apply(c, &num, s, v, c->n_pow);
        spo_diff(c, &num, s, w, a);
        memcpy(s, w, n * sizeof *s);
        for (k = 0, left = c->max_step_us - 1u; left != 0u; k++, left >>= 1) {
            if ((left & 1u) != 0u) {
                spo_piece_apply(c, &num, s, v, k);
            }
        }
        spo_piece_apply(c, &num, s, v, 0u);
        spo_diff(c, &num, s, w, b);
        spo_diff(c, &num, a, b, d);
        if (!spo_representable(c, &num, a, b)) {
            return SPO_MSG_OVERFLOW;
        }
        if (!spo_close(c, &num, d, a, b, NULL, 10u, (spo_real_t)(4u * (c->n_pow + 2u)) * lsb)) {
            return SPO_CFG_MSG("Psi/G: the full-step table is not max_step_us of the power-of-two tables");
        }
    }
    { /* base */
        spo_acc_t force[SPO_MAX_N] = {0}, zero[SPO_MAX_N] = {0};
        spo_real_t sc[SPO_MAX_N], s2[SPO_MAX_N];
        const spo_step_t h1 = spo_s_step(1u);
        memcpy(s, w, n * sizeof *s);
        spo_piece_apply(c, &num, s, v, (c->n_pow > 0u) ? 0u : c->n_pow); /* 1 us */
        spo_diff(c, &num, s, w, a);
        for (i = 0; i < n; i++) {
            force[i] = spo_rowM(c, &num, spo_s_acc_zero(), i, v);
            zero[i] = spo_s_acc_zero();
        }
        memcpy(s, w, n * sizeof *s);
        memset(sc, 0, sizeof sc);
        spo_euler_steps(c, &num, s, sc, force, h1, 1u, 1);
        spo_diff(c, &num, s, w, b);
        memcpy(s, b, n * sizeof *s); /* s2 = h A b / 2 */
        memset(sc, 0, sizeof sc);
        spo_euler_steps(c, &num, s, sc, zero, h1, 1u, 1);
        spo_diff(c, &num, s, b, s2);
        if (!spo_representable(c, &num, a, b) || !spo_representable(c, &num, s2, s2)) {
            return SPO_MSG_OVERFLOW;
        }
        for (i = 0; i < n; i++) {
#if defined(SPO_FIXED) && SPO_FIXED
            s2[i] = (spo_real_t)(s2[i] / 2);
#else
            s2[i] = s2[i] * 0.5f;
#endif
            d[i] = spo_s_sub(&num, spo_s_sub(&num, a[i], b[i]), s2[i]);
            s2[i] = spo_s_add(&num, spo_abs(&num, s2[i]), spo_abs(&num, s2[i]));
        }
        if (!spo_close(c, &num, d, a, b, s2, 4u, 8 * lsb)) {
            return SPO_CFG_MSG("Psi_pow: the 1 us table is not 1 us of the flow of A and M (other system or time unit)");
        }
    }
    return NULL;
}

/* The exact-flow fields: presence, sizes for the step, formats, bounds and
 * the consistency of the tables. */
static const char *spo_exact_problem(const spo_config_t *c)
{
    const size_t n = spo_n(c), m = spo_m(c);
    size_t k;
    if (c->n_pow != spo_bit_length(c->max_step_us - 1u)) {
        return SPO_CFG_MSG("n_pow must be the bit length of max_step_us - 1 (tables for another step?)");
    }
    SPO_CHECK_MAT(Psi, n * n);
    SPO_CHECK_MAT(G, n * m);
    SPO_CHECK_MAT(Psi_pow, c->n_pow * n * n);
    SPO_CHECK_MAT(G_pow, c->n_pow * n * m);
#if defined(SPO_FIXED) && SPO_FIXED
    if (c->q_rows == NULL) {
        return SPO_CFG_MSG("q_rows is NULL");
    }
    for (k = 0; k <= c->n_pow; k++) {
        const spo_coef_t *T = (k == c->n_pow) ? c->Psi : c->Psi_pow + k * n * n;
        const spo_coef_t *F = (k == c->n_pow) ? c->G : c->G_pow + k * n * m;
        const char *p = spo_table_rows_problem(c, T, F, spo_qrows(c, k));
        if (p != NULL) {
            return p;
        }
    }
#else
    (void)k;
#endif
    return spo_tables_consistent(c);
}

/* Why spo_init would refuse c, and with which status. */
static const char *spo_config_check(const spo_config_t *c, spo_status_t *st)
{
    uint32_t covered[SPO_N_CHANNELS] = {0u, 0u, 0u};
    uint8_t has_nodes[SPO_N_CHANNELS] = {0u, 0u, 0u};
    size_t nx, nz, nys, nyf, nu;
    uint8_t j, ch;

    *st = SPO_ERR_CONFIG;
    if (c == NULL) {
        return SPO_CFG_MSG("cfg is NULL");
    }
    if (!spo_abi_matches(&c->abi)) {
        *st = SPO_ERR_ABI;
        return SPO_CFG_MSG("abi: the configuration was compiled with another SPO_FIXED, "
                           "SPO_MAX_* or SPO_QUEUE_LEN than the library (or lacks .abi = SPO_ABI_INIT)");
    }
    nx = c->n_x;
    nz = c->n_z;
    nys = c->n_ys;
    nyf = c->n_yf;
    nu = c->n_u;
    if (c->n_x < 1u || c->n_x > SPO_MAX_NX) {
        return SPO_CFG_MSG("n_x must be 1..SPO_MAX_NX");
    }
    if (c->n_z < 1u || c->n_z > SPO_MAX_NZ) {
        return SPO_CFG_MSG("n_z must be 1..SPO_MAX_NZ");
    }
    if (c->n_ys > SPO_MAX_NY || c->n_yf > SPO_MAX_NY) {
        return SPO_CFG_MSG("n_ys and n_yf must be at most SPO_MAX_NY");
    }
    if (c->n_u > SPO_MAX_NU) {
        return SPO_CFG_MSG("n_u must be at most SPO_MAX_NU");
    }
    if (c->n_nodes < 1u || c->n_nodes > SPO_MAX_NODES) {
        return SPO_CFG_MSG("n_nodes must be 1..SPO_MAX_NODES");
    }
    if (c->nodes == NULL) {
        return SPO_CFG_MSG("nodes is NULL");
    }
    if (c->max_step_us < 1u || c->max_step_us > SPO_MAX_STEP_LIMIT_US) {
        return SPO_CFG_MSG("max_step_us must be 1..1000000");
    }
#if defined(SPO_FIXED) && SPO_FIXED
    if (c->q_sig < 1u || c->q_sig > 30u) {
        return SPO_CFG_MSG("q_sig must be 1..30");
    }
    if (c->q_coef < 1u || c->q_coef > 30u) {
        return SPO_CFG_MSG("q_coef must be 1..30");
    }
#endif
    /* Nodes must partition each channel: every row owned by exactly one. */
    for (j = 0; j < c->n_nodes; j++) {
        const spo_node_cfg_t *nd = &c->nodes[j];
        uint32_t mask;
        if (nd->channel >= SPO_N_CHANNELS) {
            return SPO_CFG_MSG("a node's channel is not SLOW, FAST or INPUT");
        }
        if (nd->count < 1u || nd->count > SPO_MAX_NODE_LEN) {
            return SPO_CFG_MSG("a node's count must be 1..SPO_MAX_NODE_LEN");
        }
        if ((unsigned)nd->first + nd->count > spo_channel_rows(c, nd->channel)) {
            return SPO_CFG_MSG("a node's rows run past the end of its channel");
        }
        mask = ((UINT32_C(1) << nd->count) - 1u) << nd->first; /* first + count <= 32 */
        if ((covered[nd->channel] & mask) != 0u) {
            return SPO_CFG_MSG("two nodes own the same row of a channel");
        }
        covered[nd->channel] |= mask;
        has_nodes[nd->channel] = 1u;
    }
    for (ch = 0; ch < SPO_N_CHANNELS; ch++) {
        const uint8_t rows = spo_channel_rows(c, ch);
        if (covered[ch] != ((UINT32_C(1) << rows) - 1u)) {
            return SPO_CFG_MSG("a row of a channel is owned by no node");
        }
        if (has_nodes[ch] && c->mati_us[ch] == 0u) {
            return SPO_CFG_MSG("mati_us is 0 for a channel that has nodes");
        }
    }
    SPO_CHECK_MAT(A11, nx * nx);
    SPO_CHECK_MAT(A12, nx * nz);
    SPO_CHECK_MAT(A21_e, nz * nx);
    SPO_CHECK_MAT(A22_e, nz * nz);
    SPO_CHECK_MAT(B1, nx * nu);
    SPO_CHECK_MAT(B2_e, nz * nu);
    SPO_CHECK_MAT(C1s, nys * nx);
    SPO_CHECK_MAT(C2s, nyf * nx);
    SPO_CHECK_MAT(C2f, nyf * nz);
    SPO_CHECK_MAT(L1s, nx * nys);
    SPO_CHECK_MAT(L1f, nx * nyf);
    SPO_CHECK_MAT(L2s_e, nz * nys);
    SPO_CHECK_MAT(L2f_e, nz * nyf);
    if (!spo_range_ok(c->range_x) || !spo_range_ok(c->range_z)) {
        return SPO_CFG_MSG("range_x and range_z must be positive (and finite)");
    }
    if (!spo_range_ok(c->range_ys) || !spo_range_ok(c->range_yf) || !spo_range_ok(c->range_u)) {
        return SPO_CFG_MSG("range_ys, range_yf and range_u must be positive (and finite)");
    }
    if (!spo_vec_ok(c->x0, nx, c->range_x)) {
        return SPO_CFG_MSG("x0 has a NaN or infinite entry, or one beyond range_x");
    }
    if (!spo_vec_ok(c->z0, nz, c->range_z)) {
        return SPO_CFG_MSG("z0 has a NaN or infinite entry, or one beyond range_z");
    }
    if (c->flow == (uint8_t)SPO_FLOW_EXACT) {
        const char *p = spo_exact_problem(c);
        if (p != NULL) {
            return p;
        }
    } else if (c->flow != (uint8_t)SPO_FLOW_EULER) {
        return SPO_CFG_MSG("flow must be SPO_FLOW_EULER or SPO_FLOW_EXACT");
    }
    *st = SPO_OK;
    return NULL;
}

const char *spo_config_problem(const spo_config_t *c)
{
    spo_status_t st;
    return spo_config_check(c, &st);
}

/* ------------------------------------------------------------ the observer */

/* Flow of `eqn: observer` between jumps for dt_us ticks (spo_flow_state),
 * then the state check: an estimate that is non-finite or beyond its range
 * raises the sticky divergence flag (counted once per episode). Node ages
 * grow with saturation. */
static void spo_flow(spo_observer_t *obs, spo_num_t *num, uint32_t dt_us)
{
    uint8_t j;
    if (dt_us > 0u) {
        spo_flow_state(obs->cfg, num, obs->w, obs->wc, obs->v, obs->c, dt_us,
                       !obs->euler_bounded);
    }
    if (!obs->main.diverged && !spo_state_ok(obs->cfg, obs->w)) {
        obs->main.diverged = 1u;
        obs->main.divergences = spo_sat_inc_u32(obs->main.divergences);
    }
    for (j = 0; j < obs->cfg->n_nodes; j++) {
        obs->age_us[j] = spo_sat_add_u32(obs->age_us[j], dt_us);
    }
    obs->t_us += dt_us;
}

/* Jump of node j at the current observer time (`eqn: Update rules -
 * Observer`): only node j's block of the held output and of the held
 * observer output is reset, the latter to the observer output at this
 * instant, y_os = C1s x_o (slow) or y_of = C2s x_o + C2f z_o (fast). An
 * input node resets its block of u_hat. All other held values stay. */
static void spo_jump(spo_observer_t *obs, spo_num_t *num, const spo_packet_t *p)
{
    const spo_config_t *c = obs->cfg;
    const spo_node_cfg_t *nd = &c->nodes[p->node];
    const spo_real_t *x = obs->w, *z = obs->w + c->n_x;
    size_t k;

    for (k = 0; k < nd->count; k++) {
        const size_t r = (size_t)nd->first + k;
        if (nd->channel == SPO_CH_SLOW) {
            const spo_acc_t y = spo_s_dot_sat(num, spo_s_acc_zero(), c->C1s + r * c->n_x, x, c->n_x);
            obs->ys_hat[r] = p->values[k];
            obs->yos_hat[r] = spo_s_acc_to_real(num, y);
        } else if (nd->channel == SPO_CH_FAST) {
            spo_acc_t y = spo_s_dot_sat(num, spo_s_acc_zero(), c->C2s + r * c->n_x, x, c->n_x);
            y = spo_s_dot_sat(num, y, c->C2f + r * c->n_z, z, c->n_z);
            obs->yf_hat[r] = p->values[k];
            obs->yof_hat[r] = spo_s_acc_to_real(num, y);
        } else {
            obs->u_hat[r] = p->values[k];
        }
    }
    obs->age_us[p->node] = 0u;
    obs->applied_us[p->node] = obs->t_us;
    obs->applied_seq[p->node]++; /* a sequence number: wraps mod 2^32 */
    spo_update_forcing(obs, num);
}

/* ---------------------------------------------------------------- the API */

spo_status_t spo_init(spo_observer_t *obs, const spo_config_t *cfg, uint32_t t0_us)
{
    spo_num_t num;
    spo_status_t st;
    size_t i;

    if (obs == NULL || cfg == NULL) {
        return SPO_ERR_NULL;
    }
    if (spo_config_check(cfg, &st) != NULL) {
        return st; /* instance left exactly as it was */
    }
    memset(obs, 0, sizeof *obs);
    obs->cfg = cfg;
    obs->t_us = t0_us;
    /* memset gave all-zero bits: 0 in both numeric builds. */
    for (i = 0; cfg->x0 != NULL && i < cfg->n_x; i++) {
        obs->w[i] = cfg->x0[i];
    }
    for (i = 0; cfg->z0 != NULL && i < cfg->n_z; i++) {
        obs->w[cfg->n_x + i] = cfg->z0[i];
    }
    SPO_SHARED_INIT(&obs->head, (uint8_t)0u);
    SPO_SHARED_INIT(&obs->tail, (uint8_t)0u);
    SPO_SHARED_INIT(&obs->rx_ver, 0u);
    for (i = 0; i < 2u; i++) {
        SPO_SHARED_INIT(&obs->rx[i].rejected_node, 0u);
        SPO_SHARED_INIT(&obs->rx[i].rejected_length, 0u);
        SPO_SHARED_INIT(&obs->rx[i].rejected_nonfinite, 0u);
        SPO_SHARED_INIT(&obs->rx[i].queue_overflows, 0u);
        SPO_SHARED_INIT(&obs->rx[i].rejected_range, 0u);
        SPO_SHARED_INIT(&obs->rx[i].errors, 0u);
        SPO_SHARED_INIT(&obs->rx[i].last_error, (uint32_t)SPO_OK);
    }
    obs->euler_bounded = spo_euler_rows_bounded(cfg);
    /* Held values start at zero, so the forcing does too. */
    spo_num_init(&num, cfg);
    spo_update_forcing(obs, &num);
    /* Set last. spo_init must complete before the receive interrupt is
     * enabled (docs/firmware.md), so no fence is needed here. */
    obs->magic = SPO_MAGIC;
    return SPO_OK;
}

spo_status_t spo_receive(spo_observer_t *obs, uint8_t node, uint32_t t_us,
                         const spo_real_t *values, uint8_t count)
{
    const spo_config_t *c;
    spo_packet_t *slot;
    spo_real_t range;
    uint8_t head, tail, k;

    if (obs == NULL) {
        return SPO_ERR_NULL;
    }
    if (!spo_is_init(obs)) {
        return SPO_ERR_NOT_INIT; /* no counters to trust in foreign memory */
    }
    c = obs->cfg;
    if (values == NULL) {
        return spo_rx_error(obs, SPO_RX_NONE, SPO_ERR_NULL);
    }
    if (node >= c->n_nodes) {
        return spo_rx_error(obs, SPO_RX_NODE, SPO_ERR_NODE);
    }
    if (count != c->nodes[node].count) {
        return spo_rx_error(obs, SPO_RX_LENGTH, SPO_ERR_LENGTH);
    }
    range = spo_channel_range(c, c->nodes[node].channel);
    for (k = 0; k < count; k++) {
        if (!spo_s_is_finite(values[k])) {
            return spo_rx_error(obs, SPO_RX_NONFINITE, SPO_ERR_NONFINITE);
        }
    }
    for (k = 0; k < count; k++) {
        if (!spo_s_within(values[k], range)) {
            return spo_rx_error(obs, SPO_RX_RANGE, SPO_ERR_RANGE);
        }
    }
    head = SPO_LOAD_RLX(&obs->head); /* own index */
    tail = SPO_LOAD_ACQ8(&obs->tail); /* slot reuse only after the consumer is done */
    if ((uint8_t)(head - tail) >= SPO_QUEUE_LEN) { /* also if > LEN: never overwrite */
        return spo_rx_error(obs, SPO_RX_OVERFLOW, SPO_ERR_QUEUE_FULL);
    }
    slot = &obs->ring[head & SPO_QUEUE_MASK];
    slot->t_us = t_us;
    slot->node = node;
    slot->count = count;
    for (k = 0; k < count; k++) {
        slot->values[k] = values[k];
    }
    SPO_STORE_REL8(&obs->head, (uint8_t)(head + 1u)); /* publish the filled slot */
    return SPO_OK;
}

/* Stable insertion sort of the consumer-owned ring slots [tail, tail + n)
 * by wrap-safe time relative to `base`. The producer never writes these
 * slots until tail moves past them, so reordering them in place is safe.
 * The batch is normally in order already (one ISR stamping a monotonic
 * timer), which makes this a single pass. */
static void spo_sort_batch(spo_observer_t *obs, uint32_t tail, uint32_t n, uint32_t base)
{
    uint32_t i;
    for (i = 1u; i < n; i++) {
        spo_packet_t key = obs->ring[(tail + i) & SPO_QUEUE_MASK];
        const int32_t kt = spo_tdiff(key.t_us, base);
        uint32_t j = i;
        while (j > 0u && spo_tdiff(obs->ring[(tail + j - 1u) & SPO_QUEUE_MASK].t_us, base) > kt) {
            obs->ring[(tail + j) & SPO_QUEUE_MASK] = obs->ring[(tail + j - 1u) & SPO_QUEUE_MASK];
            j--;
        }
        obs->ring[(tail + j) & SPO_QUEUE_MASK] = key;
    }
}

spo_status_t spo_advance(spo_observer_t *obs, uint32_t t_us)
{
    spo_num_t num;
    spo_status_t st = SPO_OK;
    uint8_t head, tail;
    uint32_t n, used;
    uint32_t stale = 0u, accepted = 0u;

    if (obs == NULL) {
        return SPO_ERR_NULL;
    }
    if (!spo_is_init(obs)) {
        return SPO_ERR_NOT_INIT;
    }
    if (spo_tdiff(t_us, obs->t_us) < 0) {
        return spo_main_error(obs, SPO_ERR_STALE); /* cannot flow backwards */
    }
    spo_num_init(&num, obs->cfg);

    head = SPO_LOAD_ACQ8(&obs->head); /* packets published up to here */
    tail = SPO_LOAD_RLX(&obs->tail);  /* own index */
    n = (uint8_t)(head - tail);
    if (n > SPO_QUEUE_LEN) {
        /* Impossible with one producer (e.g. two ISRs both calling
         * spo_receive, or memory corruption): the slots cannot be trusted.
         * Discard them all and resynchronise, then flow as usual. */
        SPO_STORE_REL8(&obs->tail, head);
        spo_flow(obs, &num, (uint32_t)spo_tdiff(t_us, obs->t_us));
        obs->main.saturations = spo_sat_add_u32(obs->main.saturations, num.sat);
        return spo_main_error(obs, SPO_ERR_QUEUE_CORRUPT);
    }
    spo_sort_batch(obs, tail, n, obs->t_us);

    for (used = 0u; used < n; used++) {
        const spo_packet_t *p = &obs->ring[(tail + used) & SPO_QUEUE_MASK];
        const int32_t since = spo_tdiff(p->t_us, obs->t_us);
        if (since < 0) {
            /* Stamped before time already processed: the jump would have
             * to happen in the past. Rejected, state untouched. */
            stale++;
            continue;
        }
        if (spo_tdiff(p->t_us, t_us) > 0) {
            break; /* later than this advance: stays queued, in order */
        }
        spo_flow(obs, &num, (uint32_t)since); /* flow exactly to the packet's instant */
        spo_jump(obs, &num, p);
        accepted++;
    }
    SPO_STORE_REL8(&obs->tail, (uint8_t)(tail + used)); /* hand the consumed slots back */

    spo_flow(obs, &num, (uint32_t)spo_tdiff(t_us, obs->t_us));

    obs->main.accepted = spo_sat_add_u32(obs->main.accepted, accepted);
    obs->main.saturations = spo_sat_add_u32(obs->main.saturations, num.sat);
    if (stale > 0u) {
        obs->main.rejected_stale = spo_sat_add_u32(obs->main.rejected_stale, stale);
        st = spo_main_error(obs, SPO_ERR_STALE);
    }
    if (obs->main.diverged) {
        st = spo_main_error(obs, SPO_ERR_DIVERGED);
    }
    return st;
}

spo_status_t spo_get_estimate(const spo_observer_t *obs, spo_real_t *x, size_t nx,
                              spo_real_t *z, size_t nz)
{
    if (obs == NULL || x == NULL || z == NULL) {
        return SPO_ERR_NULL;
    }
    if (!spo_is_init(obs)) {
        return SPO_ERR_NOT_INIT;
    }
    if (nx < obs->cfg->n_x || nz < obs->cfg->n_z) {
        return SPO_ERR_ARG;
    }
    memcpy(x, obs->w, obs->cfg->n_x * sizeof *x);
    memcpy(z, obs->w + obs->cfg->n_x, obs->cfg->n_z * sizeof *z);
    return obs->main.diverged ? SPO_ERR_DIVERGED : SPO_OK;
}

spo_status_t spo_get_held(const spo_observer_t *obs, uint8_t channel, spo_real_t *y_hat,
                          spo_real_t *yo_hat, size_t n)
{
    const spo_real_t *y, *yo;
    size_t rows;

    if (obs == NULL || y_hat == NULL) {
        return SPO_ERR_NULL;
    }
    if (!spo_is_init(obs)) {
        return SPO_ERR_NOT_INIT;
    }
    if (channel >= SPO_N_CHANNELS) {
        return SPO_ERR_ARG;
    }
    rows = spo_channel_rows(obs->cfg, channel);
    if (n < rows) {
        return SPO_ERR_ARG;
    }
    if (channel == SPO_CH_SLOW) {
        y = obs->ys_hat;
        yo = obs->yos_hat;
    } else if (channel == SPO_CH_FAST) {
        y = obs->yf_hat;
        yo = obs->yof_hat;
    } else {
        y = obs->u_hat;
        yo = NULL;
    }
    memcpy(y_hat, y, rows * sizeof *y_hat);
    if (yo_hat != NULL) {
        if (yo != NULL) {
            memcpy(yo_hat, yo, rows * sizeof *yo_hat);
        } else {
            memset(yo_hat, 0, rows * sizeof *yo_hat); /* input has no observer output */
        }
    }
    return SPO_OK;
}

static uint8_t spo_mati_exceeded(const spo_observer_t *obs, uint8_t node)
{
    const spo_node_cfg_t *nd = &obs->cfg->nodes[node];
    return (uint8_t)(obs->age_us[node] > obs->cfg->mati_us[nd->channel]);
}

/* The certificate bounds the time between two transmissions of a channel
 * (`eqn: Stefan timer - Observer`), whichever node sends: the channel's age
 * is the youngest of its nodes' ages. A channel without nodes is never
 * flagged. */
static uint32_t spo_mati_channel_mask(const spo_observer_t *obs)
{
    uint32_t age[SPO_N_CHANNELS] = {UINT32_MAX, UINT32_MAX, UINT32_MAX};
    uint8_t has[SPO_N_CHANNELS] = {0u, 0u, 0u};
    uint32_t mask = 0u;
    uint8_t j;

    for (j = 0; j < obs->cfg->n_nodes; j++) {
        const uint8_t ch = obs->cfg->nodes[j].channel;
        has[ch] = 1u;
        if (obs->age_us[j] < age[ch]) {
            age[ch] = obs->age_us[j];
        }
    }
    for (j = 0; j < SPO_N_CHANNELS; j++) {
        if (has[j] && age[j] > obs->cfg->mati_us[j]) {
            mask |= UINT32_C(1) << j;
        }
    }
    return mask;
}

spo_status_t spo_get_diag(const spo_observer_t *obs, spo_diag_t *diag)
{
    spo_rx_snap_t rx;
    uint32_t mask = 0u;
    uint8_t j;

    if (obs == NULL || diag == NULL) {
        return SPO_ERR_NULL;
    }
    if (!spo_is_init(obs)) {
        return SPO_ERR_NOT_INIT;
    }
    for (j = 0; j < obs->cfg->n_nodes; j++) {
        if (spo_mati_exceeded(obs, j)) {
            mask |= UINT32_C(1) << j;
        }
    }
    diag->t_us = obs->t_us;
    diag->accepted = obs->main.accepted;
    /* One consistent copy of the receive side, even if spo_receive
     * interrupts this call (counters and last_error of the same moment). */
    spo_rx_snapshot(obs, &rx);
    diag->rejected_node = rx.rejected_node;
    diag->rejected_length = rx.rejected_length;
    diag->rejected_nonfinite = rx.rejected_nonfinite;
    diag->rejected_stale = obs->main.rejected_stale;
    diag->queue_overflows = rx.queue_overflows;
    diag->saturations = obs->main.saturations;
    diag->mati_exceeded_mask = mask;
    diag->rejected_range = rx.rejected_range;
    diag->divergences = obs->main.divergences;
    diag->diverged = obs->main.diverged;
    diag->mati_channel_mask = spo_mati_channel_mask(obs);
    /* A receive error newer than the main context's last one wins. */
    if (rx.errors != obs->main.rx_errors_seen) {
        diag->last_error = (spo_status_t)rx.last_error;
    } else if (obs->main.has_error) {
        diag->last_error = obs->main.last_error;
    } else {
        diag->last_error = SPO_OK;
    }
    return SPO_OK;
}

/* The checks every per-node query makes after its NULL checks, in the order the API documents. */
static spo_status_t spo_node_query(const spo_observer_t *obs, uint8_t node)
{
    if (!spo_is_init(obs)) {
        return SPO_ERR_NOT_INIT;
    }
    if (node >= obs->cfg->n_nodes) {
        return SPO_ERR_NODE;
    }
    return SPO_OK;
}

spo_status_t spo_node_age(const spo_observer_t *obs, uint8_t node, uint32_t *age_us,
                          uint8_t *mati_exceeded)
{
    spo_status_t st;

    if (obs == NULL || age_us == NULL || mati_exceeded == NULL) {
        return SPO_ERR_NULL;
    }
    st = spo_node_query(obs, node);
    if (st != SPO_OK) {
        return st;
    }
    *age_us = obs->age_us[node];
    *mati_exceeded = spo_mati_exceeded(obs, node);
    return SPO_OK;
}

spo_status_t spo_node_applied(const spo_observer_t *obs, uint8_t node, uint32_t *t_us,
                              uint32_t *count)
{
    spo_status_t st;

    if (obs == NULL || t_us == NULL || count == NULL) {
        return SPO_ERR_NULL;
    }
    st = spo_node_query(obs, node);
    if (st != SPO_OK) {
        return st;
    }
    *t_us = obs->applied_us[node];
    *count = obs->applied_seq[node];
    return SPO_OK;
}

spo_status_t spo_recover(spo_observer_t *obs, const spo_real_t *x, const spo_real_t *z)
{
    const spo_config_t *c;
    spo_num_t num;
    size_t i;

    if (obs == NULL) {
        return SPO_ERR_NULL;
    }
    if (!spo_is_init(obs)) {
        return SPO_ERR_NOT_INIT;
    }
    c = obs->cfg;
    for (i = 0; x != NULL && i < c->n_x; i++) {
        if (!spo_s_is_finite(x[i])) {
            return spo_main_error(obs, SPO_ERR_NONFINITE);
        }
    }
    for (i = 0; z != NULL && i < c->n_z; i++) {
        if (!spo_s_is_finite(z[i])) {
            return spo_main_error(obs, SPO_ERR_NONFINITE);
        }
    }
    if ((x != NULL && !spo_vec_ok(x, c->n_x, c->range_x)) ||
        (z != NULL && !spo_vec_ok(z, c->n_z, c->range_z))) {
        return spo_main_error(obs, SPO_ERR_RANGE);
    }
    if (x == NULL) {
        x = c->x0;
    }
    if (z == NULL) {
        z = c->z0;
    }
    for (i = 0; i < c->n_x; i++) {
        obs->w[i] = (x != NULL) ? x[i] : 0;
    }
    for (i = 0; i < c->n_z; i++) {
        obs->w[c->n_x + i] = (z != NULL) ? z[i] : 0;
    }
    memset(obs->wc, 0, sizeof obs->wc);
    /* zero innovations until each node's next packet */
    memcpy(obs->yos_hat, obs->ys_hat, sizeof obs->yos_hat);
    memcpy(obs->yof_hat, obs->yf_hat, sizeof obs->yof_hat);
    spo_num_init(&num, c);
    spo_update_forcing(obs, &num);
    obs->main.saturations = spo_sat_add_u32(obs->main.saturations, num.sat);
    obs->main.diverged = 0u;
    return SPO_OK;
}
