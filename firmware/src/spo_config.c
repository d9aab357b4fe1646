/*
 * spo — validation of a spo_config_t before spo_init accepts it: the ABI,
 * every dimension and pointer, finiteness and ranges, and the consistency of the
 * exact-flow tables with the matrices they were generated from. Each refusal
 * names the field (spo_config_problem).
 */
#ifndef SPO_UNITY
#error "a part of spo.c's translation unit: compile spo.c, which includes it"
#endif

/* ------------------------------------------------------ config validation */

/* Configuration messages name the offending field. -DSPO_CONFIG_MESSAGES=0
 * replaces them all by one string, to save the flash the messages take. */
#ifndef SPO_CONFIG_MESSAGES
#define SPO_CONFIG_MESSAGES 1
#endif
#if SPO_CONFIG_MESSAGES
#define SPO_CFG_MSG(text) (text)
#else
#define SPO_CFG_MSG(text) ("invalid spo configuration")
#endif

/* The library's own ABI (const, in flash). */
static const spo_abi_t spo_lib_abi = SPO_ABI_INIT;

static int spo_abi_matches(const spo_abi_t *a)
{
    const spo_abi_t *b = &spo_lib_abi;
    return a->version == b->version && a->backend == b->backend && a->max_nx == b->max_nx &&
           a->max_nz == b->max_nz && a->max_ny == b->max_ny && a->max_nu == b->max_nu &&
           a->max_nodes == b->max_nodes && a->max_node_len == b->max_node_len &&
           a->queue_len == b->queue_len && a->observer_size == b->observer_size;
}

/* NULL when the matrix is usable, else why not. */
static const char *spo_mat_problem(const spo_coef_t *m, size_t n, const char *if_null,
                                   const char *if_nonfinite)
{
    size_t i;
    if (n == 0u) {
        return NULL; /* empty block: may be NULL */
    }
    if (m == NULL) {
        return if_null;
    }
    for (i = 0; i < n; i++) {
        if (!spo_s_is_finite(m[i])) {
            return if_nonfinite;
        }
    }
    return NULL;
}

/* NULL initial estimate means zero. */
static int spo_vec_ok(const spo_real_t *v, size_t n, spo_real_t range)
{
    size_t i;
    for (i = 0; v != NULL && i < n; i++) {
        if (!spo_s_is_finite(v[i]) || !spo_s_within(v[i], range)) {
            return 0;
        }
    }
    return 1;
}

static int spo_range_ok(spo_real_t r)
{
    return spo_s_is_finite(r) && r > 0;
}

#define SPO_CHECK_MAT(field, n)                                                              \
    do {                                                                                     \
        const char *p_ = spo_mat_problem(c->field, (n), SPO_CFG_MSG(#field " is NULL"),      \
                                         SPO_CFG_MSG(#field " has a NaN or infinite entry")); \
        if (p_ != NULL) {                                                                    \
            return p_;                                                                       \
        }                                                                                    \
    } while (0)

/* Bits needed for every remainder below max_step_us. */
static uint8_t spo_bit_length(uint32_t v)
{
    uint8_t b = 0u;
    while (v != 0u) {
        b++;
        v >>= 1;
    }
    return b;
}

#if defined(SPO_FIXED) && SPO_FIXED
/* Row formats in range and every table row bounded: sum |T_ij| + sum |F_ij|
 * <= 2^32 - 1 (integers), so that spo_s_dot cannot overflow. */
static const char *spo_table_rows_problem(const spo_config_t *c, const spo_coef_t *T,
                                          const spo_coef_t *F, const uint8_t *q)
{
    const size_t n = spo_n(c), m = spo_m(c);
    size_t i, j;
    for (i = 0; i < n; i++) {
        uint64_t l1 = 0u;
        if (q[i] < 1u || q[i] > SPO_MAX_Q_TABLE) {
            return SPO_CFG_MSG("q_rows: a row format is not 1..62");
        }
        for (j = 0; j < n; j++) {
            l1 += spo_s_mag(T[i * n + j]);
        }
        for (j = 0; j < m; j++) {
            l1 += spo_s_mag(F[i * m + j]);
        }
        if (l1 > UINT32_MAX) {
            return SPO_CFG_MSG("Psi/G: a table row's integer sum |row| exceeds 2^32 - 1");
        }
    }
    return NULL;
}
#endif

/* One exact piece of table pair k (k = n_pow: the full step) applied to a
 * scratch state s (no carried rounding), for the table checks. */
static void spo_piece_apply(const spo_config_t *c, spo_num_t *num, spo_real_t *s,
                            const spo_real_t *v, size_t k)
{
    spo_real_t sc[SPO_MAX_N];
    const size_t n = spo_n(c), nn = n * n, nm = n * spo_m(c);
    const spo_coef_t *T = (k == c->n_pow) ? c->Psi : c->Psi_pow + k * nn;
    const spo_coef_t *F = (k == c->n_pow) ? c->G : c->G_pow + k * nm;
    memset(sc, 0, sizeof sc);
    spo_exact_rows(c, num, s, sc, v, T, F, spo_qrows(c, k));
}

static void spo_diff(const spo_config_t *c, spo_num_t *num, const spo_real_t *a,
                     const spo_real_t *b, spo_real_t *out)
{
    size_t i;
    for (i = 0; i < spo_n(c); i++) {
        out[i] = spo_s_sub(num, a[i], b[i]);
    }
}

/* |x|, saturating in fixed point (|INT32_MIN| -> INT32_MAX). */
static spo_real_t spo_abs(spo_num_t *num, spo_real_t x)
{
    return (x < 0) ? spo_s_sub(num, 0, x) : x;
}

/* The test point flowed without overflow: every value finite (float) and
 * no saturation (fixed point). */
static int spo_representable(const spo_config_t *c, const spo_num_t *num, const spo_real_t *a,
                             const spo_real_t *b)
{
    size_t i;
    for (i = 0; i < spo_n(c); i++) {
        if (!spo_s_is_finite(a[i]) || !spo_s_is_finite(b[i])) {
            return 0;
        }
    }
    return num->sat == 0u;
}

#define SPO_MSG_OVERFLOW                                                                  \
    SPO_CFG_MSG("Psi/G: a flow of the tables overflows at half the configured ranges "  \
                "(tables or ranges too large to be represented)")

/* |d| <= (|a| + |b|) / 2^rel_shift + extra + abs_tol, elementwise, where
 * extra is given per element (or NULL). */
static int spo_close(const spo_config_t *c, spo_num_t *num, const spo_real_t *d,
                     const spo_real_t *a, const spo_real_t *b, const spo_real_t *extra,
                     unsigned rel_shift, spo_real_t abs_tol)
{
    size_t i;
    for (i = 0; i < spo_n(c); i++) {
        spo_real_t tol = spo_s_add(num, spo_abs(num, a[i]), spo_abs(num, b[i]));
#if defined(SPO_FIXED) && SPO_FIXED
        tol = (spo_real_t)(tol >> rel_shift); /* tol >= 0 */
#else
        tol = tol / (float)(1u << rel_shift);
#endif
        tol = spo_s_add(num, tol, abs_tol);
        if (extra != NULL) {
            tol = spo_s_add(num, tol, extra[i]);
        }
        if (!(spo_abs(num, d[i]) <= tol)) {
            return 0;
        }
    }
    return 1;
}

/* Do the tables describe flows of 2^k us and of max_step_us of one linear
 * system, the one of A and M? Checked at the test point w = v = half the
 * configured ranges (large, in range) with the runtime's own arithmetic:
 *  - chain: one piece of 2^(k+1) us equals two pieces of 2^k us;
 *  - full step: one full step equals the pieces of max_step_us - 1 us,
 *    then one of 1 us;
 *  - base: the 1 us piece equals one Euler sub-step b = h (A w + M v) of
 *    1 us plus its second-order term s2 = h A b / 2, within (|a|+|b|)/16 +
 *    2 |s2| (the higher orders; the check is weak where h |A| >= 1, i.e.
 *    |A| >= 10^6 /s).
 * The tolerances (2^-10 relative and a few LSB per piece) are far above
 * the rounding of correct tables and far below the error of tables made
 * for another step, time unit or system. */
static const char *spo_tables_consistent(const spo_config_t *c)
{
    spo_num_t num;
    spo_real_t w[SPO_MAX_N], v[SPO_MAX_M], a[SPO_MAX_N], b[SPO_MAX_N], s[SPO_MAX_N];
    spo_real_t d[SPO_MAX_N];
    const size_t n = spo_n(c), m = spo_m(c);
    size_t i, k;
    uint32_t left;
#if defined(SPO_FIXED) && SPO_FIXED
    const spo_real_t lsb = 1;
#else
    spo_real_t lsb = 0.0f;
#endif
    spo_num_init(&num, c);
    for (i = 0; i < n; i++) { /* half the ranges: room for the increments */
        w[i] = spo_s_half((i < c->n_x) ? c->range_x : c->range_z);
#if !(defined(SPO_FIXED) && SPO_FIXED)
        lsb = (w[i] > lsb) ? w[i] : lsb;
#endif
    }
    for (i = 0; i < m; i++) {
        v[i] = spo_s_half((i < c->n_u) ? c->range_u
                                       : (i < (size_t)c->n_u + c->n_ys) ? c->range_ys : c->range_yf);
    }
#if !(defined(SPO_FIXED) && SPO_FIXED)
    lsb *= 1.2e-7f; /* one float32 ulp of the largest state */
#endif
    for (k = 0; k + 1u < c->n_pow; k++) { /* chain */
        memcpy(s, w, n * sizeof *s);
        spo_piece_apply(c, &num, s, v, k + 1u);
        spo_diff(c, &num, s, w, a);
        memcpy(s, w, n * sizeof *s);
        spo_piece_apply(c, &num, s, v, k);
        spo_piece_apply(c, &num, s, v, k);
        spo_diff(c, &num, s, w, b);
        spo_diff(c, &num, a, b, d);
        if (!spo_representable(c, &num, a, b)) {
            return SPO_MSG_OVERFLOW;
        }
        if (!spo_close(c, &num, d, a, b, NULL, 10u, 8 * lsb)) {
            return SPO_CFG_MSG("Psi_pow/G_pow: table k+1 is not twice table k (not 2^k us of one system)");
        }
    }
    if (c->n_pow > 0u) { /* full step (with n_pow = 0 it is the 1 us table itself) */
        memcpy(s, w, n * sizeof *s);
        spo_piece_apply(c, &num, s, v, c->n_pow);
        spo_diff(c, &num, s, w, a);
        memcpy(s, w, n * sizeof *s);
        for (k = 0, left = c->max_step_us - 1u; left != 0u; k++, left >>= 1) {
            if ((left & 1u) != 0u) {
                spo_piece_apply(c, &num, s, v, k);
            }
        }
        spo_piece_apply(c, &num, s, v, 0u);
        spo_diff(c, &num, s, w, b);
        spo_diff(c, &num, a, b, d);
        if (!spo_representable(c, &num, a, b)) {
            return SPO_MSG_OVERFLOW;
        }
        if (!spo_close(c, &num, d, a, b, NULL, 10u, (spo_real_t)(4u * (c->n_pow + 2u)) * lsb)) {
            return SPO_CFG_MSG("Psi/G: the full-step table is not max_step_us of the power-of-two tables");
        }
    }
    { /* base */
        spo_acc_t force[SPO_MAX_N] = {0}, zero[SPO_MAX_N] = {0};
        spo_real_t sc[SPO_MAX_N], s2[SPO_MAX_N];
        const spo_step_t h1 = spo_s_step(1u);
        memcpy(s, w, n * sizeof *s);
        spo_piece_apply(c, &num, s, v, (c->n_pow > 0u) ? 0u : c->n_pow); /* 1 us */
        spo_diff(c, &num, s, w, a);
        for (i = 0; i < n; i++) {
            force[i] = spo_rowM(c, &num, spo_s_acc_zero(), i, v);
            zero[i] = spo_s_acc_zero();
        }
        memcpy(s, w, n * sizeof *s);
        memset(sc, 0, sizeof sc);
        spo_euler_steps(c, &num, s, sc, force, h1, 1u, 1);
        spo_diff(c, &num, s, w, b);
        memcpy(s, b, n * sizeof *s); /* s2 = h A b / 2 */
        memset(sc, 0, sizeof sc);
        spo_euler_steps(c, &num, s, sc, zero, h1, 1u, 1);
        spo_diff(c, &num, s, b, s2);
        if (!spo_representable(c, &num, a, b) || !spo_representable(c, &num, s2, s2)) {
            return SPO_MSG_OVERFLOW;
        }
        for (i = 0; i < n; i++) {
#if defined(SPO_FIXED) && SPO_FIXED
            s2[i] = (spo_real_t)(s2[i] / 2);
#else
            s2[i] = s2[i] * 0.5f;
#endif
            d[i] = spo_s_sub(&num, spo_s_sub(&num, a[i], b[i]), s2[i]);
            s2[i] = spo_s_add(&num, spo_abs(&num, s2[i]), spo_abs(&num, s2[i]));
        }
        if (!spo_close(c, &num, d, a, b, s2, 4u, 8 * lsb)) {
            return SPO_CFG_MSG("Psi_pow: the 1 us table is not 1 us of the flow of A and M (other system or time unit)");
        }
    }
    return NULL;
}

/* The exact-flow fields: presence, sizes for the step, formats, bounds and
 * the consistency of the tables. */
static const char *spo_exact_problem(const spo_config_t *c)
{
    const size_t n = spo_n(c), m = spo_m(c);
    size_t k;
    if (c->n_pow != spo_bit_length(c->max_step_us - 1u)) {
        return SPO_CFG_MSG("n_pow must be the bit length of max_step_us - 1 (tables for another step?)");
    }
    SPO_CHECK_MAT(Psi, n * n);
    SPO_CHECK_MAT(G, n * m);
    SPO_CHECK_MAT(Psi_pow, c->n_pow * n * n);
    SPO_CHECK_MAT(G_pow, c->n_pow * n * m);
#if defined(SPO_FIXED) && SPO_FIXED
    if (c->q_rows == NULL) {
        return SPO_CFG_MSG("q_rows is NULL");
    }
    for (k = 0; k <= c->n_pow; k++) {
        const spo_coef_t *T = (k == c->n_pow) ? c->Psi : c->Psi_pow + k * n * n;
        const spo_coef_t *F = (k == c->n_pow) ? c->G : c->G_pow + k * n * m;
        const char *p = spo_table_rows_problem(c, T, F, spo_qrows(c, k));
        if (p != NULL) {
            return p;
        }
    }
#else
    (void)k;
#endif
    return spo_tables_consistent(c);
}

/* Why spo_init would refuse c, and with which status. */
static const char *spo_config_check(const spo_config_t *c, spo_status_t *st)
{
    uint32_t covered[SPO_N_CHANNELS] = {0u, 0u, 0u};
    uint8_t has_nodes[SPO_N_CHANNELS] = {0u, 0u, 0u};
    size_t nx, nz, nys, nyf, nu;
    uint8_t j, ch;

    *st = SPO_ERR_CONFIG;
    if (c == NULL) {
        return SPO_CFG_MSG("cfg is NULL");
    }
    if (!spo_abi_matches(&c->abi)) {
        *st = SPO_ERR_ABI;
        return SPO_CFG_MSG("abi: the configuration was compiled with another SPO_FIXED, "
                           "SPO_MAX_* or SPO_QUEUE_LEN than the library (or lacks .abi = SPO_ABI_INIT)");
    }
    nx = c->n_x;
    nz = c->n_z;
    nys = c->n_ys;
    nyf = c->n_yf;
    nu = c->n_u;
    if (c->n_x < 1u || c->n_x > SPO_MAX_NX) {
        return SPO_CFG_MSG("n_x must be 1..SPO_MAX_NX");
    }
    if (c->n_z < 1u || c->n_z > SPO_MAX_NZ) {
        return SPO_CFG_MSG("n_z must be 1..SPO_MAX_NZ");
    }
    if (c->n_ys > SPO_MAX_NY || c->n_yf > SPO_MAX_NY) {
        return SPO_CFG_MSG("n_ys and n_yf must be at most SPO_MAX_NY");
    }
    if (c->n_u > SPO_MAX_NU) {
        return SPO_CFG_MSG("n_u must be at most SPO_MAX_NU");
    }
    if (c->n_nodes < 1u || c->n_nodes > SPO_MAX_NODES) {
        return SPO_CFG_MSG("n_nodes must be 1..SPO_MAX_NODES");
    }
    if (c->nodes == NULL) {
        return SPO_CFG_MSG("nodes is NULL");
    }
    if (c->max_step_us < 1u || c->max_step_us > SPO_MAX_STEP_LIMIT_US) {
        return SPO_CFG_MSG("max_step_us must be 1..1000000");
    }
#if defined(SPO_FIXED) && SPO_FIXED
    if (c->q_sig < 1u || c->q_sig > 30u) {
        return SPO_CFG_MSG("q_sig must be 1..30");
    }
    if (c->q_coef < 1u || c->q_coef > 30u) {
        return SPO_CFG_MSG("q_coef must be 1..30");
    }
#endif
    /* Nodes must partition each channel: every row owned by exactly one. */
    for (j = 0; j < c->n_nodes; j++) {
        const spo_node_cfg_t *nd = &c->nodes[j];
        uint32_t mask;
        if (nd->channel >= SPO_N_CHANNELS) {
            return SPO_CFG_MSG("a node's channel is not SLOW, FAST or INPUT");
        }
        if (nd->count < 1u || nd->count > SPO_MAX_NODE_LEN) {
            return SPO_CFG_MSG("a node's count must be 1..SPO_MAX_NODE_LEN");
        }
        if ((unsigned)nd->first + nd->count > spo_channel_rows(c, nd->channel)) {
            return SPO_CFG_MSG("a node's rows run past the end of its channel");
        }
        mask = ((UINT32_C(1) << nd->count) - 1u) << nd->first; /* first + count <= 32 */
        if ((covered[nd->channel] & mask) != 0u) {
            return SPO_CFG_MSG("two nodes own the same row of a channel");
        }
        covered[nd->channel] |= mask;
        has_nodes[nd->channel] = 1u;
    }
    for (ch = 0; ch < SPO_N_CHANNELS; ch++) {
        const uint8_t rows = spo_channel_rows(c, ch);
        if (covered[ch] != ((UINT32_C(1) << rows) - 1u)) {
            return SPO_CFG_MSG("a row of a channel is owned by no node");
        }
        if (has_nodes[ch] && c->mati_us[ch] == 0u) {
            return SPO_CFG_MSG("mati_us is 0 for a channel that has nodes");
        }
    }
    SPO_CHECK_MAT(A11, nx * nx);
    SPO_CHECK_MAT(A12, nx * nz);
    SPO_CHECK_MAT(A21_e, nz * nx);
    SPO_CHECK_MAT(A22_e, nz * nz);
    SPO_CHECK_MAT(B1, nx * nu);
    SPO_CHECK_MAT(B2_e, nz * nu);
    SPO_CHECK_MAT(C1s, nys * nx);
    SPO_CHECK_MAT(C2s, nyf * nx);
    SPO_CHECK_MAT(C2f, nyf * nz);
    SPO_CHECK_MAT(L1s, nx * nys);
    SPO_CHECK_MAT(L1f, nx * nyf);
    SPO_CHECK_MAT(L2s_e, nz * nys);
    SPO_CHECK_MAT(L2f_e, nz * nyf);
    if (!spo_range_ok(c->range_x) || !spo_range_ok(c->range_z)) {
        return SPO_CFG_MSG("range_x and range_z must be positive (and finite)");
    }
    if (!spo_range_ok(c->range_ys) || !spo_range_ok(c->range_yf) || !spo_range_ok(c->range_u)) {
        return SPO_CFG_MSG("range_ys, range_yf and range_u must be positive (and finite)");
    }
    if (!spo_vec_ok(c->x0, nx, c->range_x)) {
        return SPO_CFG_MSG("x0 has a NaN or infinite entry, or one beyond range_x");
    }
    if (!spo_vec_ok(c->z0, nz, c->range_z)) {
        return SPO_CFG_MSG("z0 has a NaN or infinite entry, or one beyond range_z");
    }
    if (c->flow == (uint8_t)SPO_FLOW_EXACT) {
        const char *p = spo_exact_problem(c);
        if (p != NULL) {
            return p;
        }
    } else if (c->flow != (uint8_t)SPO_FLOW_EULER) {
        return SPO_CFG_MSG("flow must be SPO_FLOW_EULER or SPO_FLOW_EXACT");
    }
    *st = SPO_OK;
    return NULL;
}

const char *spo_config_problem(const spo_config_t *c)
{
    spo_status_t st;
    return spo_config_check(c, &st);
}
