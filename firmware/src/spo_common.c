/*
 * spo — helpers every part of the runtime uses: saturating counters, wrap-safe
 * time differences, the channel tables of a configuration, the numeric context.
 */
#ifndef SPO_UNITY
#error "a part of spo.c's translation unit: compile spo.c, which includes it"
#endif

/* ---------------------------------------------------------------- helpers */

static uint32_t spo_sat_add_u32(uint32_t a, uint32_t b)
{
    return (a > UINT32_MAX - b) ? UINT32_MAX : a + b;
}

static uint32_t spo_sat_inc_u32(uint32_t a) { return (a == UINT32_MAX) ? a : a + 1u; }

/* Wrap-safe signed distance from b to a in timer ticks. Valid while the two
 * instants are less than 2^31 us (35 min) apart. */
static int32_t spo_tdiff(uint32_t a, uint32_t b)
{
    const uint32_t d = a - b;
    /* Conversion of values above INT32_MAX is implementation-defined in
     * C99; do it explicitly so the result is portable. */
    return (d <= (uint32_t)INT32_MAX) ? (int32_t)d : -(int32_t)(UINT32_MAX - d) - 1;
}

static int spo_is_init(const spo_observer_t *obs)
{
    return obs->magic == SPO_MAGIC && obs->cfg != NULL;
}

static uint8_t spo_channel_rows(const spo_config_t *cfg, uint8_t channel)
{
    switch (channel) {
    case SPO_CH_SLOW:
        return cfg->n_ys;
    case SPO_CH_FAST:
        return cfg->n_yf;
    case SPO_CH_INPUT:
        return cfg->n_u;
    default:
        return 0u;
    }
}

static spo_real_t spo_channel_range(const spo_config_t *cfg, uint8_t channel)
{
    switch (channel) {
    case SPO_CH_SLOW:
        return cfg->range_ys;
    case SPO_CH_FAST:
        return cfg->range_yf;
    default:
        return cfg->range_u;
    }
}

/* n = n_x + n_z rows of w, m = n_u + n_ys + n_yf rows of v. */
static size_t spo_n(const spo_config_t *c) { return (size_t)c->n_x + c->n_z; }
static size_t spo_m(const spo_config_t *c) { return (size_t)c->n_u + c->n_ys + c->n_yf; }

static void spo_num_init(spo_num_t *num, const spo_config_t *c)
{
    num->q_sig = c->q_sig;
    num->q_coef = c->q_coef;
    num->sat = 0u;
}
