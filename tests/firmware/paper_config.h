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

#endif
