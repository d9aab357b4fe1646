#include "exact_ref.h"

#include <math.h>
#include <string.h>

#define XR_AUG (2 * XR_MAXN)

static double coef_d(const spo_config_t *c, spo_coef_t v)
{
#if defined(SPO_FIXED) && SPO_FIXED
    return (double)v / (double)(1LL << c->q_coef);
#else
    (void)c;
    return (double)v;
#endif
}

static void block(const spo_config_t *c, const spo_coef_t *m, size_t rows, size_t cols,
                  size_t r0, size_t c0, double *dst, size_t ld)
{
    size_t i, j;
    for (i = 0; i < rows; i++) {
        for (j = 0; j < cols; j++) {
            dst[(r0 + i) * ld + c0 + j] = coef_d(c, m[i * cols + j]);
        }
    }
}

void xr_system_of(const spo_config_t *c, xr_system_t *s)
{
    const size_t nx = c->n_x, nz = c->n_z, nu = c->n_u, nys = c->n_ys, nyf = c->n_yf;
    memset(s, 0, sizeof *s);
    s->n = nx + nz;
    s->m = nu + nys + nyf;
    block(c, c->A11, nx, nx, 0, 0, &s->A[0][0], XR_MAXN);
    block(c, c->A12, nx, nz, 0, nx, &s->A[0][0], XR_MAXN);
    block(c, c->A21_e, nz, nx, nx, 0, &s->A[0][0], XR_MAXN);
    block(c, c->A22_e, nz, nz, nx, nx, &s->A[0][0], XR_MAXN);
    if (nu) {
        block(c, c->B1, nx, nu, 0, 0, &s->M[0][0], XR_MAXM);
        block(c, c->B2_e, nz, nu, nx, 0, &s->M[0][0], XR_MAXM);
    }
    if (nys) {
        block(c, c->L1s, nx, nys, 0, nu, &s->M[0][0], XR_MAXM);
        block(c, c->L2s_e, nz, nys, nx, nu, &s->M[0][0], XR_MAXM);
    }
    if (nyf) {
        block(c, c->L1f, nx, nyf, 0, nu + nys, &s->M[0][0], XR_MAXM);
        block(c, c->L2f_e, nz, nyf, nx, nu + nys, &s->M[0][0], XR_MAXM);
    }
}

static void mul(size_t n, double a[XR_AUG][XR_AUG], double b[XR_AUG][XR_AUG],
                double out[XR_AUG][XR_AUG])
{
    double t[XR_AUG][XR_AUG];
    size_t i, j, k;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            double acc = 0.0;
            for (k = 0; k < n; k++) {
                acc += a[i][k] * b[k][j];
            }
            t[i][j] = acc;
        }
    }
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            out[i][j] = t[i][j];
        }
    }
}

/* e^X by scaling and squaring: X / 2^s with |X / 2^s|_inf <= 1/2, Taylor to
 * 24 terms (truncation below 2^-24 / 24! relative), then s squarings. */
static void expm(size_t n, double x[XR_AUG][XR_AUG], double out[XR_AUG][XR_AUG])
{
    double term[XR_AUG][XR_AUG], sum[XR_AUG][XR_AUG], sc[XR_AUG][XR_AUG];
    double norm = 0.0;
    int s = 0, k;
    size_t i, j;
    for (i = 0; i < n; i++) {
        double r = 0.0;
        for (j = 0; j < n; j++) {
            r += fabs(x[i][j]);
        }
        norm = fmax(norm, r);
    }
    while (norm > 0.5) {
        norm *= 0.5;
        s++;
    }
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            sc[i][j] = ldexp(x[i][j], -s);
            term[i][j] = (i == j) ? 1.0 : 0.0;
            sum[i][j] = term[i][j];
        }
    }
    for (k = 1; k <= 24; k++) {
        mul(n, term, sc, term);
        for (i = 0; i < n; i++) {
            for (j = 0; j < n; j++) {
                term[i][j] /= (double)k;
                sum[i][j] += term[i][j];
            }
        }
    }
    for (; s > 0; s--) {
        mul(n, sum, sum, sum);
    }
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            out[i][j] = sum[i][j];
        }
    }
}

void xr_flow(const xr_system_t *s, double h, double gamma[XR_MAXN][XR_MAXN],
             double phi[XR_MAXN][XR_MAXN])
{
    static double aug[XR_AUG][XR_AUG], e[XR_AUG][XR_AUG];
    const size_t n = s->n;
    size_t i, j;
    memset(aug, 0, sizeof aug);
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            aug[i][j] = s->A[i][j] * h;
        }
        aug[i][n + i] = h;
    }
    expm(2 * n, aug, e);
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            gamma[i][j] = e[i][n + j];
            phi[i][j] = e[i][j];
        }
    }
}

/* Psi = A Gamma, G = Gamma M. */
static void pair(const xr_system_t *s, double h, double psi[XR_MAXN][XR_MAXN],
                 double g[XR_MAXN][XR_MAXM])
{
    double gamma[XR_MAXN][XR_MAXN], phi[XR_MAXN][XR_MAXN];
    size_t i, j, k;
    xr_flow(s, h, gamma, phi);
    for (i = 0; i < s->n; i++) {
        for (j = 0; j < s->n; j++) {
            double acc = 0.0;
            for (k = 0; k < s->n; k++) {
                acc += s->A[i][k] * gamma[k][j];
            }
            psi[i][j] = acc;
        }
        for (j = 0; j < s->m; j++) {
            double acc = 0.0;
            for (k = 0; k < s->n; k++) {
                acc += gamma[i][k] * s->M[k][j];
            }
            g[i][j] = acc;
        }
    }
}

static int quantise(const xr_system_t *s, double psi[XR_MAXN][XR_MAXN],
                    double g[XR_MAXN][XR_MAXM], spo_coef_t *qpsi, spo_coef_t *qg, uint8_t *qrow)
{
    size_t i, j;
    for (i = 0; i < s->n; i++) {
        int q = 0;
#if defined(SPO_FIXED) && SPO_FIXED
        double l1 = 0.0;
        for (j = 0; j < s->n; j++) {
            l1 += fabs(psi[i][j]);
        }
        for (j = 0; j < s->m; j++) {
            l1 += fabs(g[i][j]);
        }
        {
            const double qd = (l1 == 0.0) ? 62.0 : ceil(31.0 - log2(l1)) - 1.0; /* l1 2^q < 2^31 */
            if (!(qd >= 1.0)) {
                return -1; /* too large a row (or not finite) */
            }
            q = (qd > 62.0) ? 62 : (int)qd;
        }
#endif
        qrow[i] = (uint8_t)q;
        for (j = 0; j < s->n + s->m; j++) {
            const double x = (j < s->n) ? psi[i][j] : g[i][j - s->n];
            spo_coef_t *dst = (j < s->n) ? &qpsi[i * s->n + j] : &qg[i * s->m + j - s->n];
#if defined(SPO_FIXED) && SPO_FIXED
            const double y = ldexp(x, q);
            if (!(fabs(y) < 2147483647.0)) {
                return -1; /* not representable (or not finite) */
            }
            *dst = (spo_coef_t)llround(y);
#else
            if (!(fabs(x) <= 3.0e38)) {
                return -1; /* beyond float32, or not finite */
            }
            *dst = (spo_coef_t)x;
#endif
        }
    }
    return 0;
}

int xr_make(const spo_config_t *base, const xr_system_t *s, uint32_t step_us, xr_config_t *out)
{
    const size_t n = s->n, m = s->m;
    uint8_t n_pow = 0u, k;
    uint32_t v = step_us - 1u;
    while (v != 0u) {
        n_pow++;
        v >>= 1;
    }
    memset(out, 0, sizeof *out);
    out->cfg = *base;
    out->cfg.flow = (uint8_t)SPO_FLOW_EXACT;
    out->cfg.max_step_us = step_us;
    out->cfg.n_pow = n_pow;
    for (k = 0; k <= n_pow; k++) {
        const double h = (k == n_pow) ? (double)step_us * 1e-6 : ldexp(1e-6, k);
        spo_coef_t *qp = (k == n_pow) ? out->psi : out->psi_pow + (size_t)k * n * n;
        spo_coef_t *qg = (k == n_pow) ? out->g : out->g_pow + (size_t)k * n * m;
        pair(s, h, out->dpsi[k], out->dg[k]);
        if (quantise(s, out->dpsi[k], out->dg[k], qp, qg, out->q_rows + (size_t)k * n) != 0) {
            return -1;
        }
    }
    out->cfg.Psi = out->psi;
    out->cfg.G = out->g;
    out->cfg.Psi_pow = n_pow ? out->psi_pow : NULL;
    out->cfg.G_pow = n_pow ? out->g_pow : NULL;
    out->cfg.q_rows = out->q_rows;
    return 0;
}

static void piece(const xr_config_t *x, size_t k, double *w, const double *v)
{
    const size_t n = (size_t)x->cfg.n_x + x->cfg.n_z;
    const size_t m = (size_t)x->cfg.n_u + x->cfg.n_ys + x->cfg.n_yf;
    double inc[XR_MAXN];
    size_t i, j;
    for (i = 0; i < n; i++) {
        double a = 0.0;
        for (j = 0; j < n; j++) {
            a += x->dpsi[k][i][j] * w[j];
        }
        for (j = 0; j < m; j++) {
            a += x->dg[k][i][j] * v[j];
        }
        inc[i] = a;
    }
    for (i = 0; i < n; i++) {
        w[i] += inc[i];
    }
}

void xr_flow_ref(const xr_config_t *x, double *w, const double *v, uint32_t dt_us)
{
    const uint32_t step = x->cfg.max_step_us;
    uint32_t left = dt_us;
    size_t k;
    while (left >= step) {
        piece(x, x->cfg.n_pow, w, v);
        left -= step;
    }
    for (k = 0; left != 0u; k++, left >>= 1) {
        if (left & 1u) {
            piece(x, k, w, v);
        }
    }
}
