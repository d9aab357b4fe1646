/*
 * The paper's Section 6 example as a const configuration (what host_design
 * generates; this copy lets `make -C firmware cross` link the example on its
 * own). B1 = (0, 1)^T, B2 = 0 as decided in docs/README.md; fast rows divided by
 * eps = 0.016. Fixed point: q_sig = 20, q_coef = 22 (tests/firmware/paper_config.c
 * explains the choice).
 */
#include "spo/spo.h"

#define EPS 0.016
static const spo_node_cfg_t nodes[] = {{SPO_CH_SLOW, 0, 1}, {SPO_CH_FAST, 0, 1}, {SPO_CH_INPUT, 0, 1}};
static const spo_coef_t A11[] = {SPO_COEF(1e-3), SPO_COEF(0.0), SPO_COEF(0.0), SPO_COEF(-1.2)};
static const spo_coef_t A12[] = {SPO_COEF(0.37), SPO_COEF(0.0), SPO_COEF(0.0), SPO_COEF(0.0)};
static const spo_coef_t A21_e[] = {SPO_COEF(0.0), SPO_COEF(0.0), SPO_COEF(1.1 / EPS), SPO_COEF(0.0)};
static const spo_coef_t A22_e[] = {SPO_COEF(-0.37 / EPS), SPO_COEF(0.0), SPO_COEF(-0.37 / EPS),
                                   SPO_COEF(-4.9 / EPS)};
static const spo_coef_t B1[] = {SPO_COEF(0.0), SPO_COEF(1.0)};
static const spo_coef_t B2_e[] = {SPO_COEF(0.0), SPO_COEF(0.0)};
static const spo_coef_t C1s[] = {SPO_COEF(-0.03), SPO_COEF(1.9)};
static const spo_coef_t C2s[] = {SPO_COEF(-1.0), SPO_COEF(0.0)};
static const spo_coef_t C2f[] = {SPO_COEF(0.0), SPO_COEF(-1.0)};
static const spo_coef_t L1s[] = {SPO_COEF(0.02), SPO_COEF(0.0)};
static const spo_coef_t L1f[] = {SPO_COEF(0.0), SPO_COEF(0.18)};
static const spo_coef_t L2s_e[] = {SPO_COEF(-0.01 / EPS), SPO_COEF(-0.01 / EPS)};
static const spo_coef_t L2f_e[] = {SPO_COEF(0.0), SPO_COEF(0.0)};

const spo_config_t spo_design = {
    .abi = SPO_ABI_INIT,
    .n_x = 2, .n_z = 2, .n_ys = 1, .n_yf = 1, .n_u = 1, .n_nodes = 3, .nodes = nodes,
    .A11 = A11, .A12 = A12, .A21_e = A21_e, .A22_e = A22_e, .B1 = B1, .B2_e = B2_e,
    .C1s = C1s, .C2s = C2s, .C2f = C2f, .L1s = L1s, .L1f = L1f, .L2s_e = L2s_e, .L2f_e = L2f_e,
    .x0 = NULL, .z0 = NULL,
    .max_step_us = 500u,
    .mati_us = {150000u, 7000u, 150000u},
    .q_sig = SPO_Q_SIG,
    .q_coef = SPO_Q_COEF,
    .range_x = SPO_REAL(256.0), .range_z = SPO_REAL(256.0), .range_ys = SPO_REAL(256.0),
    .range_yf = SPO_REAL(256.0), .range_u = SPO_REAL(256.0),
    .flow = (uint8_t)SPO_FLOW_EULER,
};
