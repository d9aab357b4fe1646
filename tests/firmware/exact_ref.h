/* Exact-flow tables for the firmware tests, computed here in double
 * precision (independently of host_design's scipy code): a Taylor series
 * with scaling and squaring for the matrix exponential of the augmented
 * matrix [[A h, I h], [0, 0]], whose top-right block is Gamma(h) =
 * int_0^h e^{A s} ds; then Psi(h) = A Gamma(h) and G(h) = Gamma(h) M as the
 * spo_config_t contract defines them, rounded to the build's coefficient
 * type (fixed point: one Q format per row, the most fractional bits with
 * the row's absolute sum below 2^31, as docs/firmware.md states). */
#ifndef SPO_TEST_EXACT_REF_H
#define SPO_TEST_EXACT_REF_H

#include <stddef.h>
#include <stdint.h>

#include "spo/spo.h"

#define XR_MAXN SPO_MAX_N
#define XR_MAXM SPO_MAX_M

/* A (n x n) and M (n x m) of w' = A w + M v in double, from a configuration's
 * blocks (A11, A12, A21_e, A22_e; B1, L1s, L1f; B2_e, L2s_e, L2f_e). */
typedef struct {
    size_t n, m;
    double A[XR_MAXN][XR_MAXN];
    double M[XR_MAXN][XR_MAXM];
} xr_system_t;

void xr_system_of(const spo_config_t *c, xr_system_t *s);

/* Gamma(h) and Phi(h) = e^{A h} for h seconds. */
void xr_flow(const xr_system_t *s, double h, double gamma[XR_MAXN][XR_MAXN],
             double phi[XR_MAXN][XR_MAXN]);

/* Tables of an exact-flow configuration and the configuration itself: a copy
 * of `base` with flow = SPO_FLOW_EXACT, max_step_us = step_us and the tables
 * of `s` (which need not be base's system: tests build mismatched ones). */
typedef struct {
    spo_config_t cfg;
    spo_coef_t psi[XR_MAXN * XR_MAXN];
    spo_coef_t g[XR_MAXN * XR_MAXM];
    spo_coef_t psi_pow[SPO_MAX_POW * XR_MAXN * XR_MAXN];
    spo_coef_t g_pow[SPO_MAX_POW * XR_MAXN * XR_MAXM];
    uint8_t q_rows[(SPO_MAX_POW + 1u) * XR_MAXN];
    /* the same tables in double, full step last: [n_pow + 1] */
    double dpsi[SPO_MAX_POW + 1u][XR_MAXN][XR_MAXN];
    double dg[SPO_MAX_POW + 1u][XR_MAXN][XR_MAXM];
} xr_config_t;

/* Returns 0, or -1 if a table does not fit the build's format. */
int xr_make(const spo_config_t *base, const xr_system_t *s, uint32_t step_us, xr_config_t *out);

/* The exact flow of dt_us microseconds in double, w <- Phi(dt) w + Gamma(dt) M v,
 * composed from the double tables exactly as the runtime composes its pieces
 * (full steps, then one piece per set bit): the reference of a run. */
void xr_flow_ref(const xr_config_t *x, double *w, const double *v, uint32_t dt_us);

#endif
