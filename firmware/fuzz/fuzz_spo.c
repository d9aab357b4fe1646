/*
 * libFuzzer target over the byte-level API surface of the spo runtime
 * (`make -C firmware fuzz`; clang, -fsanitize=fuzzer,address,undefined).
 *
 * The input is decoded into (1) a configuration, from plausible to hostile:
 * raw dimension and node bytes or a valid partition, NULL or present
 * matrices whose entries are raw bit patterns (NaN, Inf, subnormals in the
 * float build; INT32_MIN/MAX in fixed point) or small values, raw or
 * plausible max_step_us / mati_us / Q formats; then (2) a sequence of
 * spo_receive / spo_advance / getter calls with raw node indices, counts,
 * channels, buffer sizes and timestamps.
 *
 * Every array handed to the library is heap-allocated at exactly the size
 * the configuration or the call claims, so any read or write past what a
 * configuration that passed validation implies is an ASan report.
 *
 * The configuration also gets signal ranges (raw bits, small, or wide;
 * wide when bit 6 of the first byte is set), a flow
 * (raw byte, Euler, or exact) and, for the exact flow, tables that are
 * either consistent (computed in double by tests/firmware/exact_ref.c for
 * the decoded system and step) or raw bit patterns, and the call sequence
 * includes spo_recover and spo_node_applied.
 *
 * Invariants checked (abort on violation, so libFuzzer reports them):
 *  - spo_init accepts exactly the configurations spo_config_problem accepts,
 *    and every accepted one passes an independent re-check of the bounds
 *    the runtime's array accesses rely on (bounds_hold);
 *    a rejected spo_init leaves the instance byte-identical;
 *  - every status is a member of spo_status_t;
 *  - packets accepted by spo_receive are conserved: accepted + stale +
 *    queued == OK receives, and the queue never holds more than its length;
 *  - the observer time is the last target that was not behind it;
 *  - without the divergence flag the estimate is finite and within its
 *    ranges; the flag is raised only by a flow (spo_advance then returns
 *    SPO_ERR_DIVERGED), cleared only by a successful spo_recover, and the
 *    divergence counter never decreases;
 *  - the per-node applied counts add up to the accepted packets.
 * Work per input is bounded by a budget of Euler sub-steps (an advance of
 * dt costs dt / max_step_us of them), so slow-but-correct inputs do not
 * time out.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "exact_ref.h"
#include "spo/spo.h"

#define FUZZ_STEP_BUDGET 20000u
#define FUZZ_MAX_OPS 400u

typedef struct {
    const uint8_t *p;
    size_t n;
} rd_t;

static uint8_t rd_u8(rd_t *r)
{
    uint8_t v = 0u;
    if (r->n > 0u) {
        v = *r->p++;
        r->n--;
    }
    return v;
}

static uint32_t rd_u32(rd_t *r)
{
    uint32_t v = 0u;
    int i;
    for (i = 0; i < 4; i++) {
        v = (v << 8) | rd_u8(r);
    }
    return v;
}

static void check(int ok)
{
    if (!ok) {
        abort();
    }
}

/* A coefficient or signal: raw bits, or a small value. */
static spo_real_t rd_scalar(rd_t *r, int raw)
{
#if defined(SPO_FIXED) && SPO_FIXED
    if (raw) {
        return (spo_real_t)rd_u32(r);
    }
    return (spo_real_t)((int32_t)(int8_t)rd_u8(r) * 65536);
#else
    if (raw) {
        const uint32_t bits = rd_u32(r);
        float f;
        memcpy(&f, &bits, sizeof f);
        return f;
    }
    return (float)(int8_t)rd_u8(r) / 16.0f;
#endif
}

/* Exactly n entries, or NULL; fill from the input. */
static spo_real_t *rd_array(rd_t *r, size_t n, int allow_null)
{
    const uint8_t mode = rd_u8(r);
    spo_real_t *a;
    size_t i;
    if (allow_null && (mode & 0x0Fu) == 0u) {
        return NULL;
    }
    a = (spo_real_t *)malloc(n == 0u ? 1u : n * sizeof *a);
    check(a != NULL);
    for (i = 0; i < n; i++) {
        a[i] = rd_scalar(r, (mode & 0x30u) == 0x30u);
    }
    return a;
}

static int valid_status(spo_status_t s)
{
    return (int)s >= (int)SPO_OK && (int)s <= (int)SPO_ERR_ABI;
}

static uint8_t rd_dim(rd_t *r, int raw, unsigned max)
{
    const uint8_t b = rd_u8(r);
    return (uint8_t)(raw ? b : b % (max + 2u)); /* mostly in range, sometimes one past */
}

/* Partition of `rows` rows into contiguous nodes of 1..max_len rows (valid
 * when max_len <= SPO_MAX_NODE_LEN); returns the new node count. */
static uint8_t partition(rd_t *r, spo_node_cfg_t *nodes, uint8_t n, uint8_t ch, uint8_t rows,
                         unsigned max_len)
{
    uint8_t first = 0u;
    while (first < rows && n < SPO_MAX_NODES) {
        uint8_t cnt = (uint8_t)(1u + rd_u8(r) % max_len);
        if (cnt > rows - first) {
            cnt = (uint8_t)(rows - first);
        }
        nodes[n].channel = ch;
        nodes[n].first = first;
        nodes[n].count = cnt;
        n++;
        first = (uint8_t)(first + cnt);
    }
    return n;
}

/* Independent re-check of what the runtime's array accesses rely on, for a
 * configuration that spo_init accepted: capacities, node blocks inside
 * their channel and their packet, every row owned exactly once, no NULL
 * matrix of non-zero size, a usable step and (fixed) Q formats. */
static int bounds_hold(const spo_config_t *c)
{
    unsigned owned[SPO_N_CHANNELS][32];
    const unsigned rows[SPO_N_CHANNELS] = {c->n_ys, c->n_yf, c->n_u};
    const size_t nx = c->n_x, nz = c->n_z, nys = c->n_ys, nyf = c->n_yf, nu = c->n_u;
    const void *m[13] = {c->A11, c->A12, c->A21_e, c->A22_e, c->B1,  c->B2_e, c->C1s,
                         c->C2s, c->C2f, c->L1s,   c->L1f,   c->L2s_e, c->L2f_e};
    const size_t sz[13] = {nx * nx, nx * nz, nz * nx, nz * nz, nx * nu, nz * nu, nys * nx,
                           nyf * nx, nyf * nz, nx * nys, nx * nyf, nz * nys, nz * nyf};
    unsigned j, k;
    if (c->n_x < 1u || c->n_x > SPO_MAX_NX || c->n_z < 1u || c->n_z > SPO_MAX_NZ ||
        c->n_ys > SPO_MAX_NY || c->n_yf > SPO_MAX_NY || c->n_u > SPO_MAX_NU ||
        c->n_nodes < 1u || c->n_nodes > SPO_MAX_NODES || c->nodes == NULL ||
        c->max_step_us < 1u || c->max_step_us > 1000000u) {
        return 0;
    }
#if defined(SPO_FIXED) && SPO_FIXED
    if (c->q_sig < 1u || c->q_sig > 30u || c->q_coef < 1u || c->q_coef > 30u) {
        return 0;
    }
#endif
    memset(owned, 0, sizeof owned);
    for (j = 0; j < c->n_nodes; j++) {
        const spo_node_cfg_t *nd = &c->nodes[j];
        if (nd->channel >= SPO_N_CHANNELS || nd->count < 1u || nd->count > SPO_MAX_NODE_LEN ||
            (unsigned)nd->first + nd->count > rows[nd->channel]) {
            return 0;
        }
        for (k = nd->first; k < (unsigned)nd->first + nd->count; k++) {
            owned[nd->channel][k]++;
        }
    }
    for (j = 0; j < SPO_N_CHANNELS; j++) {
        for (k = 0; k < rows[j]; k++) {
            if (owned[j][k] != 1u) {
                return 0;
            }
        }
    }
    for (j = 0; j < 13u; j++) {
        if (sz[j] > 0u && m[j] == NULL) {
            return 0;
        }
    }
    if (c->flow == (uint8_t)SPO_FLOW_EXACT) {
        /* the tables the exact flow reads: n_pow pieces cover every remainder */
        unsigned bits = 0u;
        uint32_t v = c->max_step_us - 1u;
        for (; v != 0u; v >>= 1) {
            bits++;
        }
        if (c->n_pow != bits || c->n_pow > SPO_MAX_POW || c->Psi == NULL || c->G == NULL ||
            (c->n_pow > 0u && (c->Psi_pow == NULL || c->G_pow == NULL))) {
            return 0;
        }
#if defined(SPO_FIXED) && SPO_FIXED
        if (c->q_rows == NULL) {
            return 0;
        }
        for (j = 0; j < (c->n_pow + 1u) * (nx + nz); j++) {
            if (c->q_rows[j] < 1u || c->q_rows[j] > 62u) {
                return 0;
            }
        }
#endif
    } else if (c->flow != (uint8_t)SPO_FLOW_EULER) {
        return 0;
    }
    return 1;
}

/* Exact-flow tables for c: consistent ones (exact_ref.c, for the decoded
 * system, when its blocks are present and n_x + n_z <= 6, with one of a few
 * steps from 1 us to 20 ms: larger ones cost time, not coverage), or raw
 * values of the sizes n_pow claims (NULL sometimes). Storage is static. */
static xr_config_t g_xr;
unsigned long spo_fuzz_consistent; /* consistent tables built */
static spo_coef_t g_raw[4][SPO_MAX_POW * SPO_MAX_N * SPO_MAX_M];
static uint8_t g_rawq[(SPO_MAX_POW + 1u) * SPO_MAX_N];

static void exact_tables(rd_t *r, spo_config_t *c, int consistent, int raw_npow)
{
    const size_t n = (size_t)c->n_x + c->n_z, m = (size_t)c->n_u + c->n_ys + c->n_yf;
    const int dims_ok = c->n_x >= 1u && c->n_x <= SPO_MAX_NX && c->n_z >= 1u &&
                        c->n_z <= SPO_MAX_NZ && c->n_ys <= SPO_MAX_NY && c->n_yf <= SPO_MAX_NY &&
                        c->n_u <= SPO_MAX_NU
#if defined(SPO_FIXED) && SPO_FIXED
                        && c->q_coef >= 1u && c->q_coef <= 30u && c->q_sig >= 1u && c->q_sig <= 30u
#endif
        ;
    const int blocks = c->A11 && c->A12 && c->A21_e && c->A22_e && (!c->n_u || (c->B1 && c->B2_e)) &&
                       (!c->n_ys || (c->L1s && c->L2s_e)) && (!c->n_yf || (c->L1f && c->L2f_e));
    size_t k, i;
    if (consistent && dims_ok && blocks && n <= 6u) {
        static const uint32_t steps[8] = {1u, 2u, 7u, 64u, 250u, 1000u, 4096u, 20000u};
        xr_system_t s;
        c->max_step_us = steps[rd_u8(r) % 8u];
        xr_system_of(c, &s);
        if (xr_make(c, &s, c->max_step_us, &g_xr) == 0) {
            spo_fuzz_consistent++;
            c->n_pow = g_xr.cfg.n_pow;
            c->Psi = g_xr.cfg.Psi;
            c->G = g_xr.cfg.G;
            c->Psi_pow = g_xr.cfg.Psi_pow;
            c->G_pow = g_xr.cfg.G_pow;
            c->q_rows = g_xr.cfg.q_rows;
            if (rd_u8(r) == 0x5Au && c->n_pow > 0u) { /* one entry corrupted */
                g_xr.psi_pow[rd_u8(r) % (n * n)] = rd_scalar(r, 1);
            }
            return;
        }
    }
    c->n_pow = raw_npow ? rd_u8(r) : (uint8_t)(rd_u8(r) % (SPO_MAX_POW + 1u));
    for (k = 0; k < 4u; k++) {
        for (i = 0; i < sizeof g_raw[k] / sizeof g_raw[k][0]; i++) {
            g_raw[k][i] = (i < 64u) ? rd_scalar(r, (k & 1u) != 0u) : 0;
        }
    }
    for (i = 0; i < sizeof g_rawq; i++) {
        g_rawq[i] = (uint8_t)(i < 16u ? rd_u8(r) : 30u);
    }
    (void)m;
    c->Psi = (rd_u8(r) == 0u) ? NULL : g_raw[0];
    c->G = g_raw[1];
    c->Psi_pow = g_raw[2];
    c->G_pow = g_raw[3];
    c->q_rows = (rd_u8(r) == 0u) ? NULL : g_rawq;
}

/* Estimate finite and within its ranges. */
static int estimate_in_range(const spo_observer_t *o, const spo_config_t *c)
{
    spo_real_t x[SPO_MAX_NX], z[SPO_MAX_NZ];
    const spo_status_t st = spo_get_estimate(o, x, SPO_MAX_NX, z, SPO_MAX_NZ);
    size_t i;
    if (st != SPO_OK) {
        return 0;
    }
    for (i = 0; i < c->n_x; i++) {
#if defined(SPO_FIXED) && SPO_FIXED
        if ((x[i] < 0 ? -(int64_t)x[i] : (int64_t)x[i]) > (int64_t)c->range_x) {
#else
        if (!(x[i] <= c->range_x && x[i] >= -c->range_x)) {
#endif
            return 0;
        }
    }
    for (i = 0; i < c->n_z; i++) {
#if defined(SPO_FIXED) && SPO_FIXED
        if ((z[i] < 0 ? -(int64_t)z[i] : (int64_t)z[i]) > (int64_t)c->range_z) {
#else
        if (!(z[i] <= c->range_z && z[i] >= -c->range_z)) {
#endif
            return 0;
        }
    }
    return 1;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* Inputs whose configuration spo_init accepted (read by the CMocka replay,
 * tests/firmware/test_fuzz_replay.c, to show that the call sequences ran). */
unsigned long spo_fuzz_inits_ok;
unsigned long spo_fuzz_exact_ok; /* of which with the exact flow */

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    rd_t r = {data, size};
    spo_config_t c;
    spo_node_cfg_t *nodes;
    spo_real_t *mats[13];
    const uint8_t mode = rd_u8(&r);
    const int raw_dims = (mode & 0x03u) == 0u;
    const int raw_nodes = (mode & 0x0Cu) == 0u;
    const int raw_timing = (mode & 0x30u) == 0u;
    static spo_observer_t obs, before; /* static: ~1.2 KiB each, keep the fuzzer stack small */
    spo_status_t st;
    const char *problem;
    uint32_t t, budget = FUZZ_STEP_BUDGET, ok_receives = 0u, ops;
    size_t i;

    memset(&c, 0, sizeof c);
    {
        const spo_abi_t abi = SPO_ABI_INIT;
        c.abi = abi;
    }
    c.n_x = rd_dim(&r, raw_dims, SPO_MAX_NX);
    c.n_z = rd_dim(&r, raw_dims, SPO_MAX_NZ);
    c.n_ys = rd_dim(&r, raw_dims, SPO_MAX_NY);
    c.n_yf = rd_dim(&r, raw_dims, SPO_MAX_NY);
    c.n_u = rd_dim(&r, raw_dims, SPO_MAX_NU);
    if (raw_nodes) {
        c.n_nodes = rd_u8(&r);
        nodes = (spo_node_cfg_t *)malloc(c.n_nodes == 0u ? 1u : c.n_nodes * sizeof *nodes);
        check(nodes != NULL);
        for (i = 0; i < c.n_nodes; i++) {
            nodes[i].channel = (uint8_t)(rd_u8(&r) % 5u);
            nodes[i].first = rd_u8(&r) % 12u;
            nodes[i].count = rd_u8(&r) % 10u;
        }
    } else {
        spo_node_cfg_t tmp[SPO_MAX_NODES];
        uint8_t n = 0u;
        /* sometimes blocks longer than a packet can carry */
        const unsigned max_len = (mode & 0x0Cu) == 0x04u ? SPO_MAX_NODE_LEN + 4u : SPO_MAX_NODE_LEN;
        n = partition(&r, tmp, n, SPO_CH_SLOW, c.n_ys, max_len);
        n = partition(&r, tmp, n, SPO_CH_FAST, c.n_yf, max_len);
        n = partition(&r, tmp, n, SPO_CH_INPUT, c.n_u, max_len);
        c.n_nodes = n;
        nodes = (spo_node_cfg_t *)malloc(n == 0u ? 1u : n * sizeof *nodes);
        check(nodes != NULL);
        memcpy(nodes, tmp, n * sizeof *nodes);
    }
    c.nodes = (rd_u8(&r) == 0xFFu) ? NULL : nodes;
    {
        const size_t nx = c.n_x, nz = c.n_z, nys = c.n_ys, nyf = c.n_yf, nu = c.n_u;
        const size_t sizes[13] = {nx * nx, nx * nz, nz * nx, nz * nz, nx * nu, nz * nu, nys * nx,
                                  nyf * nx, nyf * nz, nx * nys, nx * nyf, nz * nys, nz * nyf};
        for (i = 0; i < 13u; i++) {
            mats[i] = rd_array(&r, sizes[i], 1);
        }
    }
    c.A11 = mats[0];
    c.A12 = mats[1];
    c.A21_e = mats[2];
    c.A22_e = mats[3];
    c.B1 = mats[4];
    c.B2_e = mats[5];
    c.C1s = mats[6];
    c.C2s = mats[7];
    c.C2f = mats[8];
    c.L1s = mats[9];
    c.L1f = mats[10];
    c.L2s_e = mats[11];
    c.L2f_e = mats[12];
    c.x0 = rd_array(&r, c.n_x, 1);
    c.z0 = rd_array(&r, c.n_z, 1);
    if (raw_timing) {
        c.max_step_us = rd_u32(&r);
        for (i = 0; i < SPO_N_CHANNELS; i++) {
            c.mati_us[i] = rd_u32(&r);
        }
        c.q_sig = rd_u8(&r);
        c.q_coef = rd_u8(&r);
    } else {
        c.max_step_us = 1u + (uint32_t)rd_u8(&r) * 4000u;
        for (i = 0; i < SPO_N_CHANNELS; i++) {
            c.mati_us[i] = (uint32_t)rd_u8(&r) * 1000u;
        }
        c.q_sig = (uint8_t)(rd_u8(&r) % 32u);
        c.q_coef = (uint8_t)(rd_u8(&r) % 32u);
    }
    /* ranges: raw bits (zero, negative, NaN, subnormal...), a plausible range
     * that signals may exceed, or wide */
    {
        const uint8_t rk = (mode & 0x40u) ? 0x02u : rd_u8(&r); /* bit 6 of mode: wide */
        spo_real_t *const rg[5] = {&c.range_x, &c.range_z, &c.range_ys, &c.range_yf, &c.range_u};
        for (i = 0; i < 5u; i++) {
            if ((rk & 0x07u) == 0u) {
                *rg[i] = rd_scalar(&r, 1);
            } else if ((rk & 0x07u) == 1u) { /* small and positive: signals will exceed it */
                const spo_real_t v = rd_scalar(&r, 0);
                *rg[i] = (v < 0 ? -v : v) + (spo_real_t)1;
            } else {
#if defined(SPO_FIXED) && SPO_FIXED
                *rg[i] = INT32_MAX;
#else
                *rg[i] = (spo_real_t)1e6; /* the largest range a plant file may declare */
#endif
            }
        }
    }
    /* flow: raw, Euler, or exact with consistent or raw tables */
    {
        const uint8_t fk = rd_u8(&r);
        c.flow = (fk & 0x0Fu) == 0u   ? rd_u8(&r)
                 : (fk & 0x0Fu) < 8u ? (uint8_t)SPO_FLOW_EULER
                                      : (uint8_t)SPO_FLOW_EXACT;
        if (c.flow == (uint8_t)SPO_FLOW_EXACT) {
            exact_tables(&r, &c, (fk & 0x30u) != 0u, (fk & 0x40u) != 0u);
        }
    }

    /* (1) validation and init agree; a rejected init writes nothing */
    problem = spo_config_problem(&c);
    t = rd_u32(&r);
    memset(&obs, 0x5A, sizeof obs);
    memcpy(&before, &obs, sizeof obs);
    st = spo_init(&obs, &c, t);
    check(valid_status(st));
    check((problem == NULL) == (st == SPO_OK));
    if (st != SPO_OK) {
        check(st == SPO_ERR_CONFIG || st == SPO_ERR_ABI);
        check(memcmp(&obs, &before, sizeof obs) == 0);
        goto out;
    }

    check(bounds_hold(&c));
    check(estimate_in_range(&obs, &c)); /* x0, z0 validated against the ranges */
    spo_fuzz_inits_ok++;
    if (c.flow == (uint8_t)SPO_FLOW_EXACT) {
        spo_fuzz_exact_ok++;
    }
    /* (2) the call sequence */
    for (ops = 0u; ops < FUZZ_MAX_OPS && r.n > 0u; ops++) {
        const uint8_t op = rd_u8(&r);
        spo_diag_t d, d_before;
        check(spo_get_diag(&obs, &d_before) == SPO_OK);
        switch (op % 10u) {
        case 0:
        case 1:
        case 2: { /* receive */
            const uint8_t nb = rd_u8(&r), cb = rd_u8(&r), tb = rd_u8(&r);
            const uint8_t node = (uint8_t)((nb & 0x80u) ? nb : nb % c.n_nodes);
            const uint8_t count = (uint8_t)(((cb & 0x80u) || node >= c.n_nodes) ? cb : c.nodes[node].count);
            uint32_t ts;
            spo_real_t *v = NULL;
            if ((cb & 0x40u) == 0u) {
                v = (spo_real_t *)malloc(count == 0u ? 1u : count * sizeof *v);
                check(v != NULL);
                for (i = 0; i < count; i++) {
                    v[i] = rd_scalar(&r, (tb & 0x80u) != 0u);
                }
            }
            switch (tb % 4u) {
            case 0: ts = t; break;
            case 1: ts = t + rd_u8(&r) * 97u; break;
            case 2: ts = t - rd_u8(&r) * 97u; break;
            default: ts = rd_u32(&r); break;
            }
            st = spo_receive(&obs, node, ts, v, count);
            check(valid_status(st));
            ok_receives += (st == SPO_OK);
            free(v);
            break;
        }
        case 3:
        case 4: { /* advance */
            const uint8_t kb = rd_u8(&r);
            uint32_t target, dt;
            switch (kb % 4u) {
            case 0: target = t + (uint32_t)rd_u8(&r) * 131u; break;
            case 1: target = t; break;
            case 2: target = t - 1u - rd_u8(&r); break;
            default: target = rd_u32(&r); break;
            }
            dt = target - t;
            if (dt <= (uint32_t)INT32_MAX) {
                /* forward: charge the sub-steps (and the exact flow's pieces),
                 * clamp to the budget */
                uint32_t steps = dt / c.max_step_us + 1u + c.n_pow;
                if (steps > budget) {
                    dt = (budget == 0u) ? 0u : (budget - 1u) * c.max_step_us;
                    target = t + dt;
                    steps = budget;
                }
                budget -= steps;
            }
            st = spo_advance(&obs, target);
            check(valid_status(st));
            if (dt <= (uint32_t)INT32_MAX) {
                t = target;
                check(spo_get_diag(&obs, &d) == SPO_OK);
                /* the flag, raised by the flow, is what the status says (a discarded
                 * corrupt queue takes precedence) */
                check(st == SPO_ERR_QUEUE_CORRUPT || (st == SPO_ERR_DIVERGED) == (d.diverged != 0u));
            } else {
                check(st == SPO_ERR_STALE);
            }
            break;
        }
        case 8: { /* recovery: to x0/z0, or to a given (checked) estimate */
            const uint8_t kb = rd_u8(&r);
            spo_real_t x[SPO_MAX_NX], z[SPO_MAX_NZ];
            for (i = 0; i < SPO_MAX_NX; i++) {
                x[i] = rd_scalar(&r, (kb & 0x10u) != 0u);
            }
            for (i = 0; i < SPO_MAX_NZ; i++) {
                z[i] = rd_scalar(&r, (kb & 0x20u) != 0u);
            }
            st = spo_recover(&obs, (kb & 1u) ? x : NULL, (kb & 2u) ? z : NULL);
            check(st == SPO_OK || st == SPO_ERR_RANGE || st == SPO_ERR_NONFINITE);
            check(spo_get_diag(&obs, &d) == SPO_OK);
            if (st == SPO_OK) {
                check(d.diverged == 0u && estimate_in_range(&obs, &c));
            } else {
                check(d.diverged == d_before.diverged);
            }
            break;
        }
        case 9: { /* applied counts add up to the accepted packets */
            uint32_t sum = 0u, at, cnt;
            uint8_t j;
            check(spo_get_diag(&obs, &d) == SPO_OK);
            for (j = 0; j < c.n_nodes; j++) {
                check(spo_node_applied(&obs, j, &at, &cnt) == SPO_OK);
                sum += cnt;
            }
            check(sum == d.accepted);
            check(spo_node_applied(&obs, c.n_nodes, &at, &cnt) == SPO_ERR_NODE);
            break;
        }
        case 5: { /* estimate with claimed buffer sizes */
            const size_t nx = rd_u8(&r) % (SPO_MAX_NX + 2u), nz = rd_u8(&r) % (SPO_MAX_NZ + 2u);
            spo_real_t *x = (spo_real_t *)malloc(nx == 0u ? 1u : nx * sizeof *x);
            spo_real_t *z = (spo_real_t *)malloc(nz == 0u ? 1u : nz * sizeof *z);
            check(x != NULL && z != NULL);
            check(spo_get_diag(&obs, &d) == SPO_OK);
            st = spo_get_estimate(&obs, x, nx, z, nz);
            check(st == ((nx >= c.n_x && nz >= c.n_z) ? (d.diverged ? SPO_ERR_DIVERGED : SPO_OK)
                                                      : SPO_ERR_ARG));
            free(x);
            free(z);
            break;
        }
        case 6: { /* held values of a channel */
            const uint8_t ch = rd_u8(&r) % 5u;
            const size_t n = rd_u8(&r) % (SPO_MAX_NY + 2u);
            const int with_yo = (op & 0x80u) != 0u;
            spo_real_t *y = (spo_real_t *)malloc(n == 0u ? 1u : n * sizeof *y);
            spo_real_t *yo = with_yo ? (spo_real_t *)malloc(n == 0u ? 1u : n * sizeof *yo) : NULL;
            check(y != NULL && (!with_yo || yo != NULL));
            st = spo_get_held(&obs, ch, y, yo, n);
            check(valid_status(st));
            free(y);
            free(yo);
            break;
        }
        default: { /* diagnostics and ages */
            uint32_t age;
            uint8_t ex;
            st = spo_node_age(&obs, rd_u8(&r), &age, &ex);
            check(st == SPO_OK || st == SPO_ERR_NODE);
            break;
        }
        }
        /* invariants after every call */
        check(spo_get_diag(&obs, &d) == SPO_OK);
        check(valid_status(d.last_error));
        check(d.t_us == t);
        check(d.divergences >= d_before.divergences);
        check(d.diverged <= 1u);
        check(d.diverged || estimate_in_range(&obs, &c));
        if (d.diverged && !d_before.diverged) {
            check(op % 10u == 3u || op % 10u == 4u); /* only a flow raises the flag */
        }
        if (!d.diverged && d_before.diverged) {
            check(op % 10u == 8u); /* only spo_recover clears it */
        }
        {
            const uint32_t queued = (uint8_t)(obs.head - obs.tail);
            check(queued <= SPO_QUEUE_LEN);
            check(d.accepted + d.rejected_stale + queued == ok_receives);
        }
    }

out:
    for (i = 0; i < 13u; i++) {
        free(mats[i]);
    }
    free((void *)c.x0);
    free((void *)c.z0);
    free(nodes);
    return 0;
}
