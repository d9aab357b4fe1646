/* Configurations for the tests. Coefficients are written once with
 * SPO_COEF/SPO_REAL, which give float literals in the float build and
 * rounded Q(SPO_Q_COEF)/Q(SPO_Q_SIG) integers in the fixed build.
 *
 * Paper example (`Section Example - Observer`). Decisions (docs/README.md): the
 * paper does not print B1, B2; we use B1 = (0, 1)^T, B2 = (0, 0)^T.
 * Fast rows are stored divided by eps = 0.016 (spo_config_t contract).
 *
 * Fixed-point formats for this example: q_coef = 22 gives coefficients in
 * [-512, 512) with resolution 2.4e-7; the largest coefficient is
 * |A22/eps| = a4/eps = 306.25 (headroom 1.67x) and the smallest non-zero
 * one a1 = 1e-3 is represented to 2.4e-4 relative. q_sig = 20 gives signals
 * in [-2048, 2048) with resolution 9.5e-7: the estimates of a 20 s run with
 * the ramp input u = t stay below 20 and the paper's longer ramp runs
 * (u = t up to ~200) still fit 10x over. The accumulator is then Q42 in an
 * int64, range +/-2^21 = 2.1e6, above the largest derivative a fast row can
 * produce at full signal range (306.25 * 2048 + 68.75 * 2048 = 7.7e5).
 */
#include "paper_config.h"

#define EPS PAPER_EPS

static const spo_node_cfg_t paper_nodes[] = {
    {SPO_CH_SLOW, 0, 1},
    {SPO_CH_FAST, 0, 1},
    {SPO_CH_INPUT, 0, 1},
};

static const spo_coef_t paper_A11[] = {SPO_COEF(PAPER_A1), SPO_COEF(0.0), SPO_COEF(0.0),
                                       SPO_COEF(-PAPER_A5)};
static const spo_coef_t paper_A12[] = {SPO_COEF(PAPER_A2), SPO_COEF(0.0), SPO_COEF(0.0),
                                       SPO_COEF(0.0)};
static const spo_coef_t paper_A21_e[] = {SPO_COEF(0.0), SPO_COEF(0.0), SPO_COEF(PAPER_A3 / EPS),
                                         SPO_COEF(0.0)};
static const spo_coef_t paper_A22_e[] = {SPO_COEF(-PAPER_A2 / EPS), SPO_COEF(0.0),
                                         SPO_COEF(-PAPER_A2 / EPS), SPO_COEF(-PAPER_A4 / EPS)};
static const spo_coef_t paper_B1[] = {SPO_COEF(0.0), SPO_COEF(1.0)};
static const spo_coef_t paper_B2_e[] = {SPO_COEF(0.0), SPO_COEF(0.0)};
static const spo_coef_t paper_C1s[] = {SPO_COEF(PAPER_C1), SPO_COEF(PAPER_C2)};
static const spo_coef_t paper_C2s[] = {SPO_COEF(-1.0), SPO_COEF(0.0)};
static const spo_coef_t paper_C2f[] = {SPO_COEF(0.0), SPO_COEF(-1.0)};
static const spo_coef_t paper_L1s[] = {SPO_COEF(PAPER_N1), SPO_COEF(0.0)};
static const spo_coef_t paper_L1f[] = {SPO_COEF(0.0), SPO_COEF(PAPER_N3)};
static const spo_coef_t paper_L2s_e[] = {SPO_COEF(-PAPER_N2 / EPS), SPO_COEF(-PAPER_N2 / EPS)};
static const spo_coef_t paper_L2f_e[] = {SPO_COEF(0.0), SPO_COEF(0.0)};

const spo_config_t paper_cfg = {
    .abi = SPO_ABI_INIT,
    .n_x = 2, .n_z = 2, .n_ys = 1, .n_yf = 1, .n_u = 1,
    .n_nodes = 3,
    .nodes = paper_nodes,
    .A11 = paper_A11,
    .A12 = paper_A12,
    .A21_e = paper_A21_e,
    .A22_e = paper_A22_e,
    .B1 = paper_B1,
    .B2_e = paper_B2_e,
    .C1s = paper_C1s,
    .C2s = paper_C2s,
    .C2f = paper_C2f,
    .L1s = paper_L1s,
    .L1f = paper_L1f,
    .L2s_e = paper_L2s_e,
    .L2f_e = paper_L2f_e,
    .x0 = NULL, /* x0 = 0: the paper starts the observer at the origin */
    .z0 = NULL, /* z0 = 0 */
    .max_step_us = 500u, /* max Euler step: h |A22/eps| = 0.15 < 2 (stable) */
    .mati_us = {150000u, 7000u, 150000u}, /* MATI slow 150 ms, fast 7 ms, input 150 ms */
    .q_sig = SPO_Q_SIG,
    .q_coef = SPO_Q_COEF,
    /* ranges: the 200 s ramp run reaches 166; Q20 holds +-2048 */
    .range_x = SPO_REAL(PAPER_RANGE), .range_z = SPO_REAL(PAPER_RANGE),
    .range_ys = SPO_REAL(PAPER_RANGE), .range_yf = SPO_REAL(PAPER_RANGE),
    .range_u = SPO_REAL(PAPER_RANGE),
    .flow = (uint8_t)SPO_FLOW_EULER,
};

/* Multi-node configuration (values arbitrary, stable, for jump tests). */
static const spo_node_cfg_t mn_nodes[] = {
    {SPO_CH_SLOW, 0, 2}, {SPO_CH_FAST, 0, 1}, {SPO_CH_INPUT, 0, 2},
    {SPO_CH_SLOW, 2, 1}, {SPO_CH_FAST, 1, 1},
};
#define C(x) SPO_COEF(x)
static const spo_coef_t mn_A11[] = {C(-1.0), C(0.2), C(0.0), C(0.1), C(-0.5), C(0.3),
                                    C(0.0), C(-0.2), C(-0.8)};
static const spo_coef_t mn_A12[] = {C(0.5), C(0.0), C(0.0), C(0.4), C(0.1), C(0.1)};
static const spo_coef_t mn_A21_e[] = {C(2.0), C(0.0), C(1.0), C(0.0), C(3.0), C(-1.0)};
static const spo_coef_t mn_A22_e[] = {C(-20.0), C(1.0), C(0.0), C(-30.0)};
static const spo_coef_t mn_B1[] = {C(1.0), C(0.0), C(0.0), C(0.5), C(0.2), C(0.0)};
static const spo_coef_t mn_B2_e[] = {C(0.0), C(1.0), C(2.0), C(0.0)};
const double multinode_C1s[] = {1.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.25, -0.5, 1.0};
const double multinode_C2s[] = {0.3, 0.0, 0.0, 0.0, 0.0, -0.4};
const double multinode_C2f[] = {1.0, 0.5, 0.0, 1.0};
static const spo_coef_t mn_C1s[] = {C(1.0), C(0.0), C(0.5), C(0.0), C(1.0), C(0.0),
                                    C(0.25), C(-0.5), C(1.0)};
static const spo_coef_t mn_C2s[] = {C(0.3), C(0.0), C(0.0), C(0.0), C(0.0), C(-0.4)};
static const spo_coef_t mn_C2f[] = {C(1.0), C(0.5), C(0.0), C(1.0)};
static const spo_coef_t mn_L1s[] = {C(0.5), C(0.0), C(0.1), C(0.0), C(0.4), C(0.0),
                                    C(0.0), C(0.0), C(0.3)};
static const spo_coef_t mn_L1f[] = {C(0.2), C(0.0), C(0.0), C(0.1), C(0.0), C(0.0)};
static const spo_coef_t mn_L2s_e[] = {C(1.0), C(0.0), C(0.0), C(0.0), C(2.0), C(0.5)};
static const spo_coef_t mn_L2f_e[] = {C(5.0), C(0.0), C(0.0), C(4.0)};
static const spo_real_t mn_x0[] = {SPO_REAL(0.5), SPO_REAL(-0.25), SPO_REAL(1.0)};
static const spo_real_t mn_z0[] = {SPO_REAL(0.75), SPO_REAL(-0.5)};

const spo_config_t multinode_cfg = {
    .abi = SPO_ABI_INIT,
    .n_x = 3, .n_z = 2, .n_ys = 3, .n_yf = 2, .n_u = 2,
    .n_nodes = 5,
    .nodes = mn_nodes,
    .A11 = mn_A11, .A12 = mn_A12, .A21_e = mn_A21_e, .A22_e = mn_A22_e,
    .B1 = mn_B1, .B2_e = mn_B2_e,
    .C1s = mn_C1s, .C2s = mn_C2s, .C2f = mn_C2f,
    .L1s = mn_L1s, .L1f = mn_L1f, .L2s_e = mn_L2s_e, .L2f_e = mn_L2f_e,
    .x0 = mn_x0, .z0 = mn_z0,
    .max_step_us = 250u,
    .mati_us = {100000u, 5000u, 100000u},
    .q_sig = SPO_Q_SIG,
    .q_coef = SPO_Q_COEF,
    .range_x = SPO_REAL(MN_RANGE), .range_z = SPO_REAL(MN_RANGE),
    .range_ys = SPO_REAL(MN_RANGE), .range_yf = SPO_REAL(MN_RANGE),
    .range_u = SPO_REAL(MN_RANGE),
    .flow = (uint8_t)SPO_FLOW_EULER,
};
