/* Hand-written configuration of the paper's Section 6 example (`Section
 * Example - Observer`) for the firmware tests, plus the same example in
 * double precision for the independent references. */
#ifndef SPO_TEST_PAPER_CONFIG_H
#define SPO_TEST_PAPER_CONFIG_H

#include "spo/spo.h"

/* Plant parameters printed in the paper. */
#define PAPER_A1 1e-3
#define PAPER_A2 0.37
#define PAPER_A3 1.1
#define PAPER_A4 4.9
#define PAPER_A5 1.2
#define PAPER_C1 (-0.03)
#define PAPER_C2 1.9
#define PAPER_EPS 0.016
/* Observer gains printed in the paper. */
#define PAPER_N1 0.02
#define PAPER_N2 0.01
#define PAPER_N3 0.18

/* Signal ranges of the test configurations (both builds: Q20 holds +-2048). */
#define PAPER_RANGE 1000.0
#define MN_RANGE 1000.0

/* Node indices of the paper configuration. */
enum { PAPER_NODE_SLOW = 0, PAPER_NODE_FAST = 1, PAPER_NODE_INPUT = 2 };

extern const spo_config_t paper_cfg;

/* The multi-node configuration of the jump tests: n_x = 3, n_z = 2,
 * slow rows {0,1} node 0 and {2} node 3, fast rows {0} node 1 and {1}
 * node 4, input rows {0,1} node 2. */
enum { MN_SLOW_A = 0, MN_FAST_A = 1, MN_INPUT = 2, MN_SLOW_B = 3, MN_FAST_B = 4 };
extern const spo_config_t multinode_cfg;
extern const double multinode_C1s[3 * 3];
extern const double multinode_C2s[2 * 3];
extern const double multinode_C2f[2 * 2];

/* One slow state, one fast state, one slow output owned by one slow node
 * (nodes: {SLOW, 0, 1}); the other blocks are empty (NULL). */
#define TEST_CFG_1X1(nodes_, a11, a12, a21, a22, c1s, l1s, l2s, x0_, z0_, step, mati_s, qs, qc,  \
                     range)                                                                     \
    {                                                                                           \
        .abi = SPO_ABI_INIT, .n_x = 1, .n_z = 1, .n_ys = 1, .n_yf = 0, .n_u = 0, .n_nodes = 1,  \
        .nodes = (nodes_), .A11 = (a11), .A12 = (a12), .A21_e = (a21), .A22_e = (a22),         \
        .C1s = (c1s), .L1s = (l1s), .L2s_e = (l2s), .x0 = (x0_), .z0 = (z0_),                  \
        .max_step_us = (step), .mati_us = {(mati_s), 0u, 0u}, .q_sig = (qs), .q_coef = (qc),    \
        .range_x = (range), .range_z = (range), .range_ys = (range), .range_yf = (range),       \
        .range_u = (range), .flow = (uint8_t)SPO_FLOW_EULER                                     \
    }

#endif
