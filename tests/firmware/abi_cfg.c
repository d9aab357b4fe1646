/* One configuration compiled three times by tests/firmware/Makefile: with the
 * library's settings, with another SPO_MAX_NODES, and with the other numeric
 * backend (ABI_CFG_NAME names each). Its .abi records the settings of this
 * translation unit, as a generated spo_design.c does. */
#include "spo/spo.h"

static const spo_node_cfg_t nodes[] = {{SPO_CH_SLOW, 0, 1}};
static const spo_coef_t one[] = {SPO_COEF(-1.0)};
static const spo_coef_t zero[] = {SPO_COEF(0.0)};

const spo_config_t ABI_CFG_NAME = {
    .abi = SPO_ABI_INIT,
    .n_x = 1, .n_z = 1, .n_ys = 1, .n_nodes = 1, .nodes = nodes,
    .A11 = one, .A12 = zero, .A21_e = zero, .A22_e = one,
    .C1s = one, .L1s = zero, .L2s_e = zero,
    .max_step_us = 1000u, .mati_us = {100000u, 0u, 0u},
    .q_sig = SPO_Q_SIG, .q_coef = SPO_Q_COEF,
    .range_x = SPO_REAL(10.0), .range_z = SPO_REAL(10.0), .range_ys = SPO_REAL(10.0),
    .range_yf = SPO_REAL(10.0), .range_u = SPO_REAL(10.0),
    .flow = (uint8_t)SPO_FLOW_EULER,
};
