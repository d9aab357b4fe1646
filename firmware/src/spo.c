/*
 * spo — observer runtime. Implements `eqn: observer` of the paper with the
 * per-node zero-order-hold resets of `eqn: Update rules - Observer`.
 *
 * Between receptions the held values (ys_hat, yos_hat, yf_hat, yof_hat,
 * u_hat) are constant, so the observer flows with the plant's own matrices
 * plus a constant forcing (wx, wz) that is recomputed at every jump; each
 * explicit Euler sub-step is then s <- s + h (M s + w).
 *
 * One source for both numeric builds: all arithmetic goes through the
 * spo_s_* operations of spo_arith.h. No heap, no static mutable state.
 */
#include "spo/spo.h"

#include <string.h>

#include "spo_arith.h"
#include "spo_port.h"

#define SPO_MAGIC UINT32_C(0x53504F31) /* "SPO1" */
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

/* Consistent copy of the receive-side counters, taken by the main context
 * while the receive context may interrupt it or run on another core. */
typedef struct {
    uint32_t rejected_node, rejected_length, rejected_nonfinite, queue_overflows;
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
enum { SPO_RX_NONE, SPO_RX_NODE, SPO_RX_LENGTH, SPO_RX_NONFINITE, SPO_RX_OVERFLOW };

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
    SPO_STORE_RLX(&nxt->errors, SPO_LOAD_RLX(&cur->errors) + 1u);
    SPO_STORE_RLX(&nxt->last_error, (uint32_t)st);
    SPO_STORE_REL(&obs->rx_ver, ver + 1u); /* publish the updated copy */
    return st;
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

static const char *spo_vec_problem(const spo_real_t *v, size_t n, const char *if_nonfinite)
{
    size_t i;
    for (i = 0; v != NULL && i < n; i++) { /* NULL initial estimate means zero */
        if (!spo_s_is_finite(v[i])) {
            return if_nonfinite;
        }
    }
    return NULL;
}

#define SPO_CHECK_MAT(field, n)                                                              \
    do {                                                                                     \
        const char *p_ = spo_mat_problem(c->field, (n), SPO_CFG_MSG(#field " is NULL"),      \
                                         SPO_CFG_MSG(#field " has a NaN or infinite entry")); \
        if (p_ != NULL) {                                                                    \
            return p_;                                                                       \
        }                                                                                    \
    } while (0)

const char *spo_config_problem(const spo_config_t *c)
{
    uint32_t covered[SPO_N_CHANNELS] = {0u, 0u, 0u};
    uint8_t has_nodes[SPO_N_CHANNELS] = {0u, 0u, 0u};
    size_t nx, nz, nys, nyf, nu;
    uint8_t j, ch;

    if (c == NULL) {
        return SPO_CFG_MSG("cfg is NULL");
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
    if (spo_vec_problem(c->x0, nx, SPO_CFG_MSG("x0 has a NaN or infinite entry")) != NULL) {
        return SPO_CFG_MSG("x0 has a NaN or infinite entry");
    }
    return spo_vec_problem(c->z0, nz, SPO_CFG_MSG("z0 has a NaN or infinite entry"));
}

/* ------------------------------------------------------------ the observer */

/* acc + M[row, :] v for a row-major M with `cols` columns. */
static spo_acc_t spo_row_mac(spo_num_t *num, spo_acc_t acc, const spo_coef_t *m, size_t row,
                             size_t cols, const spo_real_t *v)
{
    const spo_coef_t *r;
    size_t k;
    if (cols == 0u) {
        return acc; /* empty block: m may be NULL, do not form m + 0 */
    }
    r = m + row * cols;
    for (k = 0; k < cols; k++) {
        acc = spo_s_mac(num, acc, r[k], v[k]);
    }
    return acc;
}

/* Constant forcing of `eqn: observer` for the current held values:
 *   wx = B1 u_hat + L1s (ys_hat - yos_hat) + L1f (yf_hat - yof_hat)
 *   wz = B2_e u_hat + L2s_e (ys_hat - yos_hat) + L2f_e (yf_hat - yof_hat)
 * (the _e matrices carry the 1/eps of the fast equation). */
static void spo_update_forcing(spo_observer_t *obs, spo_num_t *num)
{
    const spo_config_t *c = obs->cfg;
    spo_real_t rs[SPO_MAX_NY];
    spo_real_t rf[SPO_MAX_NY];
    size_t i;

    /* innovations r_s = ys_hat - yos_hat, r_f = yf_hat - yof_hat */
    for (i = 0; i < c->n_ys; i++) {
        rs[i] = spo_s_sub(num, obs->ys_hat[i], obs->yos_hat[i]);
    }
    for (i = 0; i < c->n_yf; i++) {
        rf[i] = spo_s_sub(num, obs->yf_hat[i], obs->yof_hat[i]);
    }
    for (i = 0; i < c->n_x; i++) {
        spo_acc_t w = spo_s_acc_zero();
        w = spo_row_mac(num, w, c->B1, i, c->n_u, obs->u_hat);   /* B1 u_hat */
        w = spo_row_mac(num, w, c->L1s, i, c->n_ys, rs);        /* L1s r_s */
        w = spo_row_mac(num, w, c->L1f, i, c->n_yf, rf);        /* L1f r_f */
        obs->wx[i] = w;
    }
    for (i = 0; i < c->n_z; i++) {
        spo_acc_t w = spo_s_acc_zero();
        w = spo_row_mac(num, w, c->B2_e, i, c->n_u, obs->u_hat); /* B2/eps u_hat */
        w = spo_row_mac(num, w, c->L2s_e, i, c->n_ys, rs);      /* L2s/eps r_s */
        w = spo_row_mac(num, w, c->L2f_e, i, c->n_yf, rf);      /* L2f/eps r_f */
        obs->wz[i] = w;
    }
}

/* One explicit Euler step of `eqn: observer` with the held values frozen:
 *   x <- x + h (A11 x + A12 z + wx)
 *   z <- z + h (A21/eps x + A22/eps z + wz)
 * Both derivatives are evaluated at the old (x, z) before either moves. */
static void spo_euler_step(spo_observer_t *obs, spo_num_t *num, spo_step_t h)
{
    const spo_config_t *c = obs->cfg;
    spo_acc_t dx[SPO_MAX_NX];
    spo_acc_t dz[SPO_MAX_NZ];
    size_t i;

    for (i = 0; i < c->n_x; i++) {
        spo_acc_t d = obs->wx[i];
        d = spo_row_mac(num, d, c->A11, i, c->n_x, obs->x);
        d = spo_row_mac(num, d, c->A12, i, c->n_z, obs->z);
        dx[i] = d;
    }
    for (i = 0; i < c->n_z; i++) {
        spo_acc_t d = obs->wz[i];
        d = spo_row_mac(num, d, c->A21_e, i, c->n_x, obs->x);
        d = spo_row_mac(num, d, c->A22_e, i, c->n_z, obs->z);
        dz[i] = d;
    }
    for (i = 0; i < c->n_x; i++) {
        obs->x[i] = spo_s_euler(num, obs->x[i], &obs->xc[i], dx[i], h);
    }
    for (i = 0; i < c->n_z; i++) {
        obs->z[i] = spo_s_euler(num, obs->z[i], &obs->zc[i], dz[i], h);
    }
}

/* Flow of `eqn: observer` between jumps for dt_us ticks, in sub-steps of at
 * most max_step_us (full steps, then the remainder), so the flow ends
 * exactly at the requested instant. Node ages grow with saturation. */
static void spo_flow(spo_observer_t *obs, spo_num_t *num, uint32_t dt_us)
{
    const uint32_t max_step = obs->cfg->max_step_us;
    uint32_t left = dt_us;
    uint8_t j;

    if (left >= max_step) {
        /* The full step in seconds is the same for every full sub-step:
         * convert it once, not on every step. */
        const spo_step_t h_full = spo_s_step(max_step);
        do {
            spo_euler_step(obs, num, h_full);
            left -= max_step;
        } while (left >= max_step);
    }
    if (left > 0u) {
        spo_euler_step(obs, num, spo_s_step(left));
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
    size_t k;

    for (k = 0; k < nd->count; k++) {
        const size_t r = (size_t)nd->first + k;
        if (nd->channel == SPO_CH_SLOW) {
            const spo_acc_t y = spo_row_mac(num, spo_s_acc_zero(), c->C1s, r, c->n_x, obs->x);
            obs->ys_hat[r] = p->values[k];
            obs->yos_hat[r] = spo_s_acc_to_real(num, y);
        } else if (nd->channel == SPO_CH_FAST) {
            spo_acc_t y = spo_row_mac(num, spo_s_acc_zero(), c->C2s, r, c->n_x, obs->x);
            y = spo_row_mac(num, y, c->C2f, r, c->n_z, obs->z);
            obs->yf_hat[r] = p->values[k];
            obs->yof_hat[r] = spo_s_acc_to_real(num, y);
        } else {
            obs->u_hat[r] = p->values[k];
        }
    }
    obs->age_us[p->node] = 0u;
    spo_update_forcing(obs, num);
}

/* ---------------------------------------------------------------- the API */

spo_status_t spo_init(spo_observer_t *obs, const spo_config_t *cfg, uint32_t t0_us)
{
    spo_num_t num;
    size_t i;

    if (obs == NULL || cfg == NULL) {
        return SPO_ERR_NULL;
    }
    if (spo_config_problem(cfg) != NULL) {
        return SPO_ERR_CONFIG; /* instance left exactly as it was */
    }
    memset(obs, 0, sizeof *obs);
    obs->cfg = cfg;
    obs->t_us = t0_us;
    /* memset gave all-zero bits: 0 in both numeric builds. */
    for (i = 0; cfg->x0 != NULL && i < cfg->n_x; i++) {
        obs->x[i] = cfg->x0[i];
    }
    for (i = 0; cfg->z0 != NULL && i < cfg->n_z; i++) {
        obs->z[i] = cfg->z0[i];
    }
    SPO_SHARED_INIT(&obs->head, (uint8_t)0u);
    SPO_SHARED_INIT(&obs->tail, (uint8_t)0u);
    SPO_SHARED_INIT(&obs->rx_ver, 0u);
    for (i = 0; i < 2u; i++) {
        SPO_SHARED_INIT(&obs->rx[i].rejected_node, 0u);
        SPO_SHARED_INIT(&obs->rx[i].rejected_length, 0u);
        SPO_SHARED_INIT(&obs->rx[i].rejected_nonfinite, 0u);
        SPO_SHARED_INIT(&obs->rx[i].queue_overflows, 0u);
        SPO_SHARED_INIT(&obs->rx[i].errors, 0u);
        SPO_SHARED_INIT(&obs->rx[i].last_error, (uint32_t)SPO_OK);
    }
    /* Held values start at zero, so the forcing does too. */
    num.q_sig = cfg->q_sig;
    num.q_coef = cfg->q_coef;
    num.sat = 0u;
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
    for (k = 0; k < count; k++) {
        if (!spo_s_is_finite(values[k])) {
            return spo_rx_error(obs, SPO_RX_NONFINITE, SPO_ERR_NONFINITE);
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
    num.q_sig = obs->cfg->q_sig;
    num.q_coef = obs->cfg->q_coef;
    num.sat = 0u;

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
    memcpy(x, obs->x, obs->cfg->n_x * sizeof *x);
    memcpy(z, obs->z, obs->cfg->n_z * sizeof *z);
    return SPO_OK;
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

spo_status_t spo_node_age(const spo_observer_t *obs, uint8_t node, uint32_t *age_us,
                          uint8_t *mati_exceeded)
{
    if (obs == NULL || age_us == NULL || mati_exceeded == NULL) {
        return SPO_ERR_NULL;
    }
    if (!spo_is_init(obs)) {
        return SPO_ERR_NOT_INIT;
    }
    if (node >= obs->cfg->n_nodes) {
        return SPO_ERR_NODE;
    }
    *age_us = obs->age_us[node];
    *mati_exceeded = spo_mati_exceeded(obs, node);
    return SPO_OK;
}
