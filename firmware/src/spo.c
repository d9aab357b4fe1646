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
 *
 * This file is the runtime's one translation unit: it holds the public API
 * and includes the parts below, whose functions are all static. One unit
 * lets the compiler inline the kernels into spo_advance across the parts,
 * keeps every helper out of the linker's namespace, and lets one scan of
 * one object prove that the library has no mutable static data (and, in the
 * fixed-point build, no floating point):
 *   spo_common.c  helpers every part uses
 *   spo_queue.c   the packet queue and the counters of each context
 *   spo_flow.c    the flow kernels and the jumps
 *   spo_config.c  configuration validation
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
/* Exact-flow remainders below max_step_us <= SPO_MAX_STEP_LIMIT_US need
 * bit_length(SPO_MAX_STEP_LIMIT_US - 1) power-of-two tables. */
typedef char spo_check_max_pow[((UINT32_C(1) << SPO_MAX_POW) > SPO_MAX_STEP_LIMIT_US - 1u) ? 1 : -1];
typedef char spo_check_n_fits_u8[(SPO_MAX_N <= 255u && SPO_MAX_M <= 255u) ? 1 : -1];
/* Both shared-field paths must give the C++/C99 view of the struct. */
typedef char spo_check_shared_size[(sizeof(spo_shared_u32_t) == sizeof(uint32_t) &&
                                    sizeof(spo_shared_u8_t) == sizeof(uint8_t))
                                       ? 1
                                       : -1];

#define SPO_UNITY 1
#include "spo_common.c"
#include "spo_queue.c"
#include "spo_flow.c"
#include "spo_config.c"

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
