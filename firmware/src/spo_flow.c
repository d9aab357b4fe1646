/*
 * spo — the flow of `eqn: observer` between receptions and the jumps of
 * `eqn: Update rules - Observer`: the Euler and exact kernels over the linear
 * flow w' = A w + M v, the forcing from the held values, and the per-node
 * zero-order-hold reset.
 */
#ifndef SPO_UNITY
#error "a part of spo.c's translation unit: compile spo.c, which includes it"
#endif

/* ----------------------------------------------------- the flow kernels */

/* Empty blocks (n_u = 0, ...) may be NULL: never form NULL + 0. */
static spo_acc_t spo_dot_block(spo_num_t *num, spo_acc_t acc, const spo_coef_t *m, size_t row,
                               size_t cols, const spo_real_t *v)
{
    return (cols == 0u) ? acc : spo_s_dot_sat(num, acc, m + row * cols, v, cols);
}

/* Row i of M v, M = [[B1, L1s, L1f], [B2_e, L2s_e, L2f_e]] (`eqn: observer`;
 * the _e rows carry the 1/eps), the forcing of w' = A w + M v. */
static spo_acc_t spo_rowM(const spo_config_t *c, spo_num_t *num, spo_acc_t acc, size_t i,
                          const spo_real_t *v)
{
    const size_t nu = c->n_u, nys = c->n_ys, nyf = c->n_yf;
    if (i < c->n_x) {
        acc = spo_dot_block(num, acc, c->B1, i, nu, v);            /* B1 u_hat */
        acc = spo_dot_block(num, acc, c->L1s, i, nys, v + nu);     /* L1s r_s */
        return spo_dot_block(num, acc, c->L1f, i, nyf, v + nu + nys); /* L1f r_f */
    }
    i -= c->n_x;
    acc = spo_dot_block(num, acc, c->B2_e, i, nu, v);             /* B2/eps u_hat */
    acc = spo_dot_block(num, acc, c->L2s_e, i, nys, v + nu);      /* L2s/eps r_s */
    return spo_dot_block(num, acc, c->L2f_e, i, nyf, v + nu + nys); /* L2f/eps r_f */
}

/* Row i of a matrix stored as two row-major blocks: rows [0, split) in pa,
 * rows [split, ...) in pb (the x and z rows of the Euler flow). */
static const spo_coef_t *spo_row2(const spo_coef_t *pa, const spo_coef_t *pb, size_t split,
                                  size_t cols, size_t i)
{
    return (i < split) ? pa + i * cols : pb + (i - split) * cols;
}

/* d = d0 + [P | Q] [x; z] for n rows, P and Q each split at row `split`
 * between two arrays (Pa/Pb n_p wide, Qa/Qb n_q wide; n_q may be 0), four
 * rows per pass through spo_s_dot4. */
static void spo_matvec(spo_num_t *num, spo_acc_t *d, const spo_acc_t *d0, size_t n, size_t split,
                       const spo_coef_t *Pa, const spo_coef_t *Pb, size_t np, const spo_real_t *x,
                       const spo_coef_t *Qa, const spo_coef_t *Qb, size_t nq, const spo_real_t *z,
                       int sat)
{
    size_t i = 0;
    for (; i + 4u <= n; i += 4u) {
        spo_s_dot4(num, d + i, d0 + i, spo_row2(Pa, Pb, split, np, i),
                   spo_row2(Pa, Pb, split, np, i + 1u), spo_row2(Pa, Pb, split, np, i + 2u),
                   spo_row2(Pa, Pb, split, np, i + 3u), x, np, sat);
        if (nq != 0u) {
            spo_s_dot4(num, d + i, d + i, spo_row2(Qa, Qb, split, nq, i),
                       spo_row2(Qa, Qb, split, nq, i + 1u), spo_row2(Qa, Qb, split, nq, i + 2u),
                       spo_row2(Qa, Qb, split, nq, i + 3u), z, nq, sat);
        }
    }
    for (; i < n; i++) {
        spo_acc_t a = spo_s_dot1(num, d0[i], spo_row2(Pa, Pb, split, np, i), x, np, sat);
        if (nq != 0u) {
            a = spo_s_dot1(num, a, spo_row2(Qa, Qb, split, nq, i), z, nq, sat);
        }
        d[i] = a;
    }
}

/* `count` explicit Euler steps of `eqn: observer` with the held values
 * frozen, w <- w + h (A w + c), c = M v: every derivative is formed from the
 * old w before any state moves. Rows go four at a time through spo_s_dot4
 * (each group's x and z parts), with the row pointers found once. */
static void spo_euler_steps(const spo_config_t *c, spo_num_t *num, spo_real_t *w, spo_real_t *wc,
                            const spo_acc_t *force, spo_step_t h, uint32_t count, int sat)
{
    const size_t nx = c->n_x, nz = c->n_z, n = nx + nz, n4 = n & ~(size_t)3u;
    const spo_coef_t *P[SPO_MAX_N], *Q[SPO_MAX_N];
    size_t i;
    for (i = 0; i < n; i++) {
        P[i] = spo_row2(c->A11, c->A21_e, nx, nx, i);
        Q[i] = spo_row2(c->A12, c->A22_e, nx, nz, i);
    }
    for (; count > 0u; count--) {
        spo_acc_t d[SPO_MAX_N];
        for (i = 0; i < n4; i += 4u) {
            spo_s_dot4(num, d + i, force + i, P[i], P[i + 1u], P[i + 2u], P[i + 3u], w, nx, sat);
            spo_s_dot4(num, d + i, d + i, Q[i], Q[i + 1u], Q[i + 2u], Q[i + 3u], w + nx, nz, sat);
        }
        for (; i < n; i++) {
            d[i] = spo_s_dot1(num, spo_s_dot1(num, force[i], P[i], w, nx, sat), Q[i], w + nx, nz,
                              sat);
        }
        for (i = 0; i < n4; i += 4u) {
            w[i] = spo_s_euler(num, w[i], &wc[i], d[i], h);
            w[i + 1u] = spo_s_euler(num, w[i + 1u], &wc[i + 1u], d[i + 1u], h);
            w[i + 2u] = spo_s_euler(num, w[i + 2u], &wc[i + 2u], d[i + 2u], h);
            w[i + 3u] = spo_s_euler(num, w[i + 3u], &wc[i + 3u], d[i + 3u], h);
        }
        for (; i < n; i++) {
            w[i] = spo_s_euler(num, w[i], &wc[i], d[i], h);
        }
    }
}

/* One exact piece of `eqn: observer`, w <- w + T w + F v for a table pair
 * (T = Psi(h), F = G(h), row formats q). The sums need no saturation checks
 * (rows bounded by spo_init, spo_s_dot). */
static void spo_exact_rows(const spo_config_t *c, spo_num_t *num, spo_real_t *w, spo_real_t *wc,
                           const spo_real_t *v, const spo_coef_t *T, const spo_coef_t *F,
                           const uint8_t *q)
{
    static const spo_acc_t zero[SPO_MAX_N] = {0};
    const size_t n = spo_n(c), m = spo_m(c);
    spo_acc_t d[SPO_MAX_N];
    size_t i;
    spo_matvec(num, d, zero, n, n, F, F, m, v, T, T, n, w, 0);
    for (i = 0; i < n; i++) {
        w[i] = spo_s_inc(num, w[i], &wc[i], d[i], (q != NULL) ? q[i] : 0u);
    }
}

/* `count` full exact steps w <- w + Psi w + g with the forcing g = G v
 * computed at the last jump. All increments are formed from the old w
 * (kept in d) before any state moves; the updates go four at a time. */
static void spo_exact_steps(const spo_config_t *c, spo_num_t *num, spo_real_t *w, spo_real_t *wc,
                            const spo_acc_t *g, const uint8_t *q, uint32_t count)
{
    static const uint8_t q0[SPO_MAX_N] = {0};
    const size_t n = spo_n(c), n4 = n & ~(size_t)3u;
    const spo_coef_t *T = c->Psi;
    const uint8_t *qr = (q != NULL) ? q : q0;
    for (; count > 0u; count--) {
        spo_acc_t d[SPO_MAX_N];
        size_t i;
        for (i = 0; i < n4; i += 4u) {
            const spo_coef_t *r = T + i * n;
            spo_s_dot4(num, d + i, g + i, r, r + n, r + 2u * n, r + 3u * n, w, n, 0);
        }
        for (; i < n; i++) {
            d[i] = spo_s_dot1(num, g[i], T + i * n, w, n, 0);
        }
        for (i = 0; i < n4; i += 4u) {
            w[i] = spo_s_inc(num, w[i], &wc[i], d[i], qr[i]);
            w[i + 1u] = spo_s_inc(num, w[i + 1u], &wc[i + 1u], d[i + 1u], qr[i + 1u]);
            w[i + 2u] = spo_s_inc(num, w[i + 2u], &wc[i + 2u], d[i + 2u], qr[i + 2u]);
            w[i + 3u] = spo_s_inc(num, w[i + 3u], &wc[i + 3u], d[i + 3u], qr[i + 3u]);
        }
        for (; i < n; i++) {
            w[i] = spo_s_inc(num, w[i], &wc[i], d[i], qr[i]);
        }
    }
}

#if defined(SPO_S_FLOW4)
/* `count` Euler steps of a 4-state observer by the register-resident
 * kernel (spo_arith.h), the rows of [A11 A12; A21_e A22_e] gathered first.
 * Kept out of spo_euler_steps so that the general loops and their stack
 * stay as they are for every other size. */
static void spo_euler_steps4(const spo_config_t *c, spo_num_t *num, spo_real_t *w, spo_real_t *wc,
                             const spo_acc_t *force, spo_step_t h, uint32_t count)
{
    const size_t nx = c->n_x, nz = c->n_z;
    spo_coef_t t[16];
    size_t i, j;
    for (i = 0; i < 4u; i++) {
        const spo_coef_t *p = spo_row2(c->A11, c->A21_e, nx, nx, i);
        const spo_coef_t *q = spo_row2(c->A12, c->A22_e, nx, nz, i);
        for (j = 0; j < nx; j++) t[4u * i + j] = p[j];
        for (j = 0; j < nz; j++) t[4u * i + nx + j] = q[j];
    }
    spo_s_flow4(num, w, wc, force, t, 1, h, count);
}
#endif

/* Row formats of table pair k (k = n_pow: the full step); NULL in float. */
static const uint8_t *spo_qrows(const spo_config_t *c, size_t k)
{
#if defined(SPO_FIXED) && SPO_FIXED
    return c->q_rows + k * spo_n(c);
#else
    (void)c;
    (void)k;
    return NULL;
#endif
}

/* Flow of dt_us ticks with the held forcing v (and its precomputed c) from
 * w: full steps of max_step_us, then
 *  - Euler: one sub-step of the remainder (so the flow ends exactly at the
 *    requested instant);
 *  - exact: one piece per set bit of the remainder, each the exact flow of
 *    2^k us; the pieces commute (functions of the same A), so the result is
 *    the exact flow of dt_us whatever their order. */
static void spo_flow_state(const spo_config_t *c, spo_num_t *num, spo_real_t *w, spo_real_t *wc,
                           const spo_real_t *v, const spo_acc_t *force, uint32_t dt_us, int sat)
{
    const uint32_t max_step = c->max_step_us;
    uint32_t left = dt_us;
    if (c->flow == (uint8_t)SPO_FLOW_EXACT) {
        const size_t nn = spo_n(c) * spo_n(c), nm = spo_n(c) * spo_m(c);
        uint32_t full = 0u;
        uint8_t k;
        while (left >= max_step) {
            left -= max_step;
            full++;
        }
#if defined(SPO_S_FLOW4)
        if (full > 0u && spo_n(c) == 4u) {
            spo_s_flow4(num, w, wc, force, c->Psi, 0, 0.0f, full);
        } else
#endif
        {
            spo_exact_steps(c, num, w, wc, force, spo_qrows(c, c->n_pow), full);
        }
        for (k = 0u; left != 0u; k++, left >>= 1) {
            if ((left & 1u) != 0u) {
                spo_exact_rows(c, num, w, wc, v, c->Psi_pow + k * nn, c->G_pow + k * nm,
                               spo_qrows(c, k));
            }
        }
        return;
    }
    {
        uint32_t full = 0u;
        while (left >= max_step) {
            left -= max_step;
            full++;
        }
        if (full > 0u) {
            /* the full step in seconds is converted once, not per step */
#if defined(SPO_S_FLOW4)
            /* One step is no cheaper by the kernel (its rows are gathered
             * first); from two on, each costs a third. */
            if (full >= 2u && spo_n(c) == 4u) {
                spo_euler_steps4(c, num, w, wc, force, spo_s_step(max_step), full);
            } else
#endif
            {
                spo_euler_steps(c, num, w, wc, force, spo_s_step(max_step), full, sat);
            }
        }
        if (left > 0u) {
            spo_euler_steps(c, num, w, wc, force, spo_s_step(left), 1u, sat);
        }
    }
}

/* The held forcing of `eqn: observer` for the current held values:
 * v = (u_hat, ys_hat - yos_hat, yf_hat - yof_hat), and the constant part of
 * the flow recomputed from it: Euler c = M v (the derivative's forcing),
 * exact c = G(max_step_us) v (the full step's increment). */
static void spo_forcing(const spo_config_t *c, spo_num_t *num, spo_real_t *v, spo_acc_t *force,
                        const spo_real_t *u, const spo_real_t *ys, const spo_real_t *yos,
                        const spo_real_t *yf, const spo_real_t *yof)
{
    const size_t n = spo_n(c), m = spo_m(c);
    size_t i;
    for (i = 0; i < c->n_u; i++) {
        v[i] = u[i];
    }
    for (i = 0; i < c->n_ys; i++) {
        v[c->n_u + i] = spo_s_sub(num, ys[i], yos[i]); /* r_s */
    }
    for (i = 0; i < c->n_yf; i++) {
        v[c->n_u + c->n_ys + i] = spo_s_sub(num, yf[i], yof[i]); /* r_f */
    }
    for (i = 0; i < n; i++) {
        force[i] = (c->flow == (uint8_t)SPO_FLOW_EXACT)
                       ? spo_s_dot(num, spo_s_acc_zero(), c->G + i * m, v, m)
                       : spo_rowM(c, num, spo_s_acc_zero(), i, v);
    }
}

static void spo_update_forcing(spo_observer_t *obs, spo_num_t *num)
{
    spo_forcing(obs->cfg, num, obs->v, obs->c, obs->u_hat, obs->ys_hat, obs->yos_hat,
                obs->yf_hat, obs->yof_hat);
    if (obs->euler_bounded) {
        size_t i;
        for (i = 0; i < spo_n(obs->cfg); i++) {
            obs->c[i] = spo_s_acc_clamp62(num, obs->c[i]);
        }
    }
}

/* Fixed point, Euler: can the derivative rows be summed without saturation
 * checks? Every row of [A11 A12] / [A21_e A22_e] with integer sum < 2^31
 * makes |A w| < 2^62 for any int32 state, and the forcing is clamped to
 * 2^62, so the sum stays below 2^63. */
static uint8_t spo_euler_rows_bounded(const spo_config_t *c)
{
#if defined(SPO_FIXED) && SPO_FIXED
    const size_t nx = c->n_x, nz = c->n_z;
    size_t i, j;
    if (c->flow != (uint8_t)SPO_FLOW_EULER) {
        return 0u;
    }
    for (i = 0; i < nx + nz; i++) {
        const spo_coef_t *p = (i < nx) ? c->A11 + i * nx : c->A21_e + (i - nx) * nx;
        const spo_coef_t *q = (i < nx) ? c->A12 + i * nz : c->A22_e + (i - nx) * nz;
        uint64_t l1 = 0u;
        for (j = 0; j < nx; j++) {
            l1 += spo_s_mag(p[j]);
        }
        for (j = 0; j < nz; j++) {
            l1 += spo_s_mag(q[j]);
        }
        if (l1 >= (UINT64_C(1) << 31)) {
            return 0u;
        }
    }
    return 1u;
#else
    (void)c;
    return 0u;
#endif
}

/* The estimate is usable: finite and within range_x / range_z. */
static int spo_state_ok(const spo_config_t *c, const spo_real_t *w)
{
    size_t i;
    for (i = 0; i < spo_n(c); i++) {
        if (!spo_s_within(w[i], (i < c->n_x) ? c->range_x : c->range_z)) {
            return 0;
        }
    }
    return 1;
}

/* ------------------------------------------------------------ the observer */

/* Flow of `eqn: observer` between jumps for dt_us ticks (spo_flow_state),
 * then the state check: an estimate that is non-finite or beyond its range
 * raises the sticky divergence flag (counted once per episode). Node ages
 * grow with saturation. */
static void spo_flow(spo_observer_t *obs, spo_num_t *num, uint32_t dt_us)
{
    uint8_t j;
    if (dt_us > 0u) {
        spo_flow_state(obs->cfg, num, obs->w, obs->wc, obs->v, obs->c, dt_us,
                       !obs->euler_bounded);
    }
    if (!obs->main.diverged && !spo_state_ok(obs->cfg, obs->w)) {
        obs->main.diverged = 1u;
        obs->main.divergences = spo_sat_inc_u32(obs->main.divergences);
    }
    for (j = 0; j < obs->cfg->n_nodes; j++) {
        obs->age_us[j] = spo_sat_add_u32(obs->age_us[j], dt_us);
    }
    obs->t_us += dt_us;
}

/* Jump of node j at the current observer time (`eqn: Update rules -
 * Observer`): only node j's block of the held output and of the held
 * observer output is reset, the latter to the observer output at this
 * instant, y_os = C1s x_o (slow) or y_of = C2s x_o + C2f z_o (fast). An
 * input node resets its block of u_hat. All other held values stay. */
static void spo_jump(spo_observer_t *obs, spo_num_t *num, const spo_packet_t *p)
{
    const spo_config_t *c = obs->cfg;
    const spo_node_cfg_t *nd = &c->nodes[p->node];
    const spo_real_t *x = obs->w, *z = obs->w + c->n_x;
    size_t k;

    for (k = 0; k < nd->count; k++) {
        const size_t r = (size_t)nd->first + k;
        if (nd->channel == SPO_CH_SLOW) {
            const spo_acc_t y = spo_s_dot_sat(num, spo_s_acc_zero(), c->C1s + r * c->n_x, x, c->n_x);
            obs->ys_hat[r] = p->values[k];
            obs->yos_hat[r] = spo_s_acc_to_real(num, y);
        } else if (nd->channel == SPO_CH_FAST) {
            spo_acc_t y = spo_s_dot_sat(num, spo_s_acc_zero(), c->C2s + r * c->n_x, x, c->n_x);
            y = spo_s_dot_sat(num, y, c->C2f + r * c->n_z, z, c->n_z);
            obs->yf_hat[r] = p->values[k];
            obs->yof_hat[r] = spo_s_acc_to_real(num, y);
        } else {
            obs->u_hat[r] = p->values[k];
        }
    }
    obs->age_us[p->node] = 0u;
    obs->applied_us[p->node] = obs->t_us;
    obs->applied_seq[p->node]++; /* a sequence number: wraps mod 2^32 */
    spo_update_forcing(obs, num);
}
