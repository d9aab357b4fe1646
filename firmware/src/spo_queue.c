/*
 * spo — the packet queue between the receive context (an interrupt handler,
 * or another core) and the main context, and the error counters each context
 * owns: spo_receive is the single producer, spo_advance the single consumer.
 * Indices and counters are published with release/acquire pairs (spo_port.h),
 * so neither context ever waits for the other.
 */
#ifndef SPO_UNITY
#error "a part of spo.c's translation unit: compile spo.c, which includes it"
#endif

/* Consistent copy of the receive-side counters, taken by the main context
 * while the receive context may interrupt it or run on another core. */
typedef struct {
    uint32_t rejected_node, rejected_length, rejected_nonfinite, queue_overflows, rejected_range;
    uint32_t errors, last_error;
} spo_rx_snap_t;

/* Attempts before spo_rx_snapshot settles for a copy that receive errors
 * overwrote meanwhile. An attempt fails only if two receive errors complete
 * during it (the first publishes the other copy, the second rewrites the
 * one being read), so a stalled receive context cannot block the main
 * context; the bound keeps an error storm from stalling it either. */
#define SPO_SNAPSHOT_TRIES 16u

static void spo_rx_copy(const spo_rx_counters_t *c, spo_rx_snap_t *s)
{
    s->rejected_node = SPO_LOAD_RLX(&c->rejected_node);
    s->rejected_length = SPO_LOAD_RLX(&c->rejected_length);
    s->rejected_nonfinite = SPO_LOAD_RLX(&c->rejected_nonfinite);
    s->queue_overflows = SPO_LOAD_RLX(&c->queue_overflows);
    s->rejected_range = SPO_LOAD_RLX(&c->rejected_range);
    s->errors = SPO_LOAD_RLX(&c->errors);
    s->last_error = SPO_LOAD_RLX(&c->last_error);
}

static void spo_rx_snapshot(const spo_observer_t *obs, spo_rx_snap_t *s)
{
    uint32_t tries;
    for (tries = 0u; tries < SPO_SNAPSHOT_TRIES; tries++) {
        /* Acquire: the copy published with this version is visible. */
        const uint32_t ver = SPO_LOAD_ACQ(&obs->rx_ver);
        spo_rx_copy(&obs->rx[ver & 1u], s);
        /* The loads above may not move after the re-read of the version
         * (pairs with the release fence of spo_rx_error). */
        SPO_FENCE_ACQ();
        if (SPO_LOAD_RLX(&obs->rx_ver) == ver) {
            return; /* no update was published meanwhile */
        }
    }
}

/* Main-context error record: remembers how many receive-side errors had
 * happened, so spo_get_diag can tell which context failed last without
 * either context writing the other's fields. */
static spo_status_t spo_main_error(spo_observer_t *obs, spo_status_t st)
{
    spo_rx_snap_t s;
    spo_rx_snapshot(obs, &s);
    obs->main.last_error = st;
    obs->main.rx_errors_seen = s.errors;
    obs->main.has_error = 1u;
    return st;
}

/* Which receive counter an error increments. */
enum { SPO_RX_NONE, SPO_RX_NODE, SPO_RX_LENGTH, SPO_RX_NONFINITE, SPO_RX_OVERFLOW, SPO_RX_RANGE };

static uint32_t spo_rx_next(const spo_shared_u32_t *field, int bump)
{
    const uint32_t v = SPO_LOAD_RLX(field);
    return bump ? spo_sat_inc_u32(v) : v;
}

/* Receive-context error record (ISR), single writer of rx_ver and rx[]:
 * writes the updated counters into the unpublished copy, then publishes
 * it. `errors` wraps instead of saturating: it is only compared for
 * equality with rx_errors_seen, and a saturated count could no longer
 * announce a newer receive error. */
static spo_status_t spo_rx_error(spo_observer_t *obs, int which, spo_status_t st)
{
    const uint32_t ver = SPO_LOAD_RLX(&obs->rx_ver);
    const spo_rx_counters_t *cur = &obs->rx[ver & 1u];
    spo_rx_counters_t *nxt = &obs->rx[(ver + 1u) & 1u];
    /* A reader that sees any store below into the copy it is reading also
     * sees the version published before, so it retries. */
    SPO_FENCE_REL();
    SPO_STORE_RLX(&nxt->rejected_node, spo_rx_next(&cur->rejected_node, which == SPO_RX_NODE));
    SPO_STORE_RLX(&nxt->rejected_length,
                  spo_rx_next(&cur->rejected_length, which == SPO_RX_LENGTH));
    SPO_STORE_RLX(&nxt->rejected_nonfinite,
                  spo_rx_next(&cur->rejected_nonfinite, which == SPO_RX_NONFINITE));
    SPO_STORE_RLX(&nxt->queue_overflows,
                  spo_rx_next(&cur->queue_overflows, which == SPO_RX_OVERFLOW));
    SPO_STORE_RLX(&nxt->rejected_range, spo_rx_next(&cur->rejected_range, which == SPO_RX_RANGE));
    SPO_STORE_RLX(&nxt->errors, SPO_LOAD_RLX(&cur->errors) + 1u);
    SPO_STORE_RLX(&nxt->last_error, (uint32_t)st);
    SPO_STORE_REL(&obs->rx_ver, ver + 1u); /* publish the updated copy */
    return st;
}

spo_status_t spo_receive(spo_observer_t *obs, uint8_t node, uint32_t t_us,
                         const spo_real_t *values, uint8_t count)
{
    const spo_config_t *c;
    spo_packet_t *slot;
    spo_real_t range;
    uint8_t head, tail, k;

    if (obs == NULL) {
        return SPO_ERR_NULL;
    }
    if (!spo_is_init(obs)) {
        return SPO_ERR_NOT_INIT; /* no counters to trust in foreign memory */
    }
    c = obs->cfg;
    if (values == NULL) {
        return spo_rx_error(obs, SPO_RX_NONE, SPO_ERR_NULL);
    }
    if (node >= c->n_nodes) {
        return spo_rx_error(obs, SPO_RX_NODE, SPO_ERR_NODE);
    }
    if (count != c->nodes[node].count) {
        return spo_rx_error(obs, SPO_RX_LENGTH, SPO_ERR_LENGTH);
    }
    range = spo_channel_range(c, c->nodes[node].channel);
    for (k = 0; k < count; k++) {
        if (!spo_s_is_finite(values[k])) {
            return spo_rx_error(obs, SPO_RX_NONFINITE, SPO_ERR_NONFINITE);
        }
    }
    for (k = 0; k < count; k++) {
        if (!spo_s_within(values[k], range)) {
            return spo_rx_error(obs, SPO_RX_RANGE, SPO_ERR_RANGE);
        }
    }
    head = SPO_LOAD_RLX(&obs->head); /* own index */
    tail = SPO_LOAD_ACQ8(&obs->tail); /* slot reuse only after the consumer is done */
    if ((uint8_t)(head - tail) >= SPO_QUEUE_LEN) { /* also if > LEN: never overwrite */
        return spo_rx_error(obs, SPO_RX_OVERFLOW, SPO_ERR_QUEUE_FULL);
    }
    slot = &obs->ring[head & SPO_QUEUE_MASK];
    slot->t_us = t_us;
    slot->node = node;
    slot->count = count;
    for (k = 0; k < count; k++) {
        slot->values[k] = values[k];
    }
    SPO_STORE_REL8(&obs->head, (uint8_t)(head + 1u)); /* publish the filled slot */
    return SPO_OK;
}

/* Stable insertion sort of the consumer-owned ring slots [tail, tail + n)
 * by wrap-safe time relative to `base`. The producer never writes these
 * slots until tail moves past them, so reordering them in place is safe.
 * The batch is normally in order already (one ISR stamping a monotonic
 * timer), which makes this a single pass. */
static void spo_sort_batch(spo_observer_t *obs, uint32_t tail, uint32_t n, uint32_t base)
{
    uint32_t i;
    for (i = 1u; i < n; i++) {
        spo_packet_t key = obs->ring[(tail + i) & SPO_QUEUE_MASK];
        const int32_t kt = spo_tdiff(key.t_us, base);
        uint32_t j = i;
        while (j > 0u && spo_tdiff(obs->ring[(tail + j - 1u) & SPO_QUEUE_MASK].t_us, base) > kt) {
            obs->ring[(tail + j) & SPO_QUEUE_MASK] = obs->ring[(tail + j - 1u) & SPO_QUEUE_MASK];
            j--;
        }
        obs->ring[(tail + j) & SPO_QUEUE_MASK] = key;
    }
}
