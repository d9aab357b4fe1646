/*
 * Drives the firmware observer with a generated configuration (spo_design)
 * through a deterministic packet schedule and prints the estimates every
 * 10 ms as "t x... z..." in real units. Built once as float and once with
 * SPO_FIXED=1; test_codegen.py compares the two trajectories.
 *
 * Schedule: slow nodes in round robin every 0.9 MATI_s (the input is sent
 * with each slow packet, 1 us later), fast nodes in round robin every
 * 0.6 MATI_f, offset so that no two packets share an instant. Measured
 * values are smooth test signals of the row index.
 */
#include <math.h>
#include <stdio.h>

#include "spo/spo.h"
#include "spo_design.h"

static spo_real_t to_real(double v, unsigned q) {
#if defined(SPO_FIXED) && SPO_FIXED
    return (spo_real_t)lround(v * (double)(1L << q));
#else
    (void)q;
    return (spo_real_t)v;
#endif
}

static double from_real(spo_real_t v, unsigned q) {
#if defined(SPO_FIXED) && SPO_FIXED
    return (double)v / (double)(1L << q);
#else
    (void)q;
    return (double)v;
#endif
}

static double signal(unsigned channel, unsigned row, double t) {
    double r = (double)row;
    if (channel == (unsigned)SPO_CH_SLOW) return 0.5 * sin(0.5 * t + r);
    if (channel == (unsigned)SPO_CH_FAST) return 0.3 * cos(0.7 * t + r) + 0.05 * sin(9.0 * t);
    return 0.5 + 0.1 * r;
}

static int send(spo_observer_t *obs, unsigned node, uint32_t t_us) {
    const spo_node_cfg_t *n = &spo_design.nodes[node];
    spo_real_t v[SPO_MAX_NODE_LEN];
    unsigned i;
    for (i = 0; i < n->count; i++) {
        v[i] = to_real(signal(n->channel, n->first + i, 1e-6 * (double)t_us), spo_design.q_sig);
    }
    if (spo_advance(obs, t_us) != SPO_OK) return 1;
    if (spo_receive(obs, (uint8_t)node, t_us, v, n->count) != SPO_OK) return 1;
    return spo_advance(obs, t_us) != SPO_OK;
}

int main(void) {
    static spo_observer_t obs;
    unsigned slow[SPO_MAX_NODES], fast[SPO_MAX_NODES], input[SPO_MAX_NODES];
    unsigned ns = 0, nf = 0, nu = 0, k, i, rr = 0, rf = 0;
    uint32_t ps = spo_design.mati_us[0] / 10u * 9u, pf = spo_design.mati_us[1] / 10u * 6u;
    uint32_t next_s = 7u, next_f = 3u, t_end = 2000000u, t_print = 0u;
    spo_real_t x[SPO_MAX_NX], z[SPO_MAX_NZ];
    if (spo_init(&obs, &spo_design, 0u) != SPO_OK) return 2;
    for (k = 0; k < spo_design.n_nodes; k++) {
        unsigned ch = spo_design.nodes[k].channel;
        if (ch == (unsigned)SPO_CH_SLOW) slow[ns++] = k;
        else if (ch == (unsigned)SPO_CH_FAST) fast[nf++] = k;
        else input[nu++] = k;
    }
    if (pf < 4u) pf = 4u;
    for (k = 0; t_print <= t_end; k++) {
        uint32_t t_next = next_s < next_f ? next_s : next_f;
        while (t_print <= t_end && t_print < t_next) {
            if (spo_advance(&obs, t_print) != SPO_OK) return 3;
            if (spo_get_estimate(&obs, x, spo_design.n_x, z, spo_design.n_z) != SPO_OK) return 4;
            printf("%.6f", 1e-6 * (double)t_print);
            for (i = 0; i < spo_design.n_x; i++) printf(" %.9g", from_real(x[i], spo_design.q_sig));
            for (i = 0; i < spo_design.n_z; i++) printf(" %.9g", from_real(z[i], spo_design.q_sig));
            printf("\n");
            t_print += 10000u;
        }
        if (t_print > t_end) break;
        if (next_s <= next_f) {
            if (send(&obs, slow[rr % ns], next_s)) return 5;
            for (i = 0; i < nu; i++) {
                if (send(&obs, input[i], next_s + 1u + i)) return 6;
            }
            rr++;
            next_s += ps;
            if (next_s == next_f || next_s == next_f + 1u) next_s += 2u;
        } else {
            if (send(&obs, fast[rf % nf], next_f)) return 7;
            rf++;
            next_f += pf;
            if (next_f >= next_s && next_f <= next_s + nu + 1u) next_f = next_s + nu + 2u;
        }
    }
    return 0;
}
