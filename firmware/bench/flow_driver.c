/*
 * Host driver of the flow benchmark (tools/bench_flows.py): runs the real
 * library, built for the host with one generated configuration (spo_design),
 * over a workload file and prints the estimate at every record instant.
 *
 * Usage: flow_driver WORKLOAD [STEP_US]
 *   WORKLOAD  text lines "p t_us node value" (a packet, received and then
 *             applied by spo_advance at t_us) and "r t_us" (advance to t_us
 *             and print "t x... z..." in signal units);
 *   STEP_US   Euler only: replaces max_step_us (the Euler flow has no tables,
 *             so one build serves every step).
 * Exit status: 0, or 2 on a bad argument or a status other than SPO_OK.
 */
#include <stdio.h>
#include <stdlib.h>

#include "spo/spo.h"
#include "spo_design.h"

static spo_real_t to_real(double v, unsigned q)
{
#if defined(SPO_FIXED) && SPO_FIXED
    const double s = v * (double)(1LL << q);
    return (spo_real_t)(s >= 0 ? s + 0.5 : s - 0.5);
#else
    (void)q;
    return (spo_real_t)v;
#endif
}

static double from_real(spo_real_t v, unsigned q)
{
#if defined(SPO_FIXED) && SPO_FIXED
    return (double)v / (double)(1LL << q);
#else
    (void)q;
    return (double)v;
#endif
}

int main(int argc, char **argv)
{
    static spo_observer_t obs;
    spo_config_t cfg = spo_design;
    FILE *f;
    char kind;
    unsigned long t;
    if (argc < 2 || argc > 3) {
        fprintf(stderr, "usage: flow_driver WORKLOAD [STEP_US]\n");
        return 2;
    }
    if (argc == 3) {
        if (cfg.flow != (uint8_t)SPO_FLOW_EULER) {
            fprintf(stderr, "flow_driver: STEP_US only for an Euler configuration\n");
            return 2;
        }
        cfg.max_step_us = (uint32_t)strtoul(argv[2], NULL, 10);
    }
    if (spo_init(&obs, &cfg, 0u) != SPO_OK) {
        fprintf(stderr, "flow_driver: spo_init: %s\n", spo_config_problem(&cfg));
        return 2;
    }
    f = fopen(argv[1], "r");
    if (f == NULL) {
        fprintf(stderr, "flow_driver: cannot open %s\n", argv[1]);
        return 2;
    }
    while (fscanf(f, " %c %lu", &kind, &t) == 2) {
        if (kind == 'p') {
            unsigned node;
            double value;
            spo_real_t v[1];
            if (fscanf(f, "%u %lf", &node, &value) != 2) {
                return 2;
            }
            v[0] = to_real(value, cfg.q_sig);
            if (spo_receive(&obs, (uint8_t)node, (uint32_t)t, v, 1u) != SPO_OK ||
                spo_advance(&obs, (uint32_t)t) != SPO_OK) {
                fprintf(stderr, "flow_driver: packet at %lu refused\n", t);
                return 2;
            }
        } else {
            spo_real_t x[SPO_MAX_NX], z[SPO_MAX_NZ];
            unsigned i;
            if (spo_advance(&obs, (uint32_t)t) != SPO_OK ||
                spo_get_estimate(&obs, x, SPO_MAX_NX, z, SPO_MAX_NZ) != SPO_OK) {
                fprintf(stderr, "flow_driver: advance to %lu failed\n", t);
                return 2;
            }
            printf("%lu", t);
            for (i = 0; i < cfg.n_x; i++) {
                printf(" %.9g", from_real(x[i], cfg.q_sig));
            }
            for (i = 0; i < cfg.n_z; i++) {
                printf(" %.9g", from_real(z[i], cfg.q_sig));
            }
            printf("\n");
        }
    }
    fclose(f);
    return 0;
}
