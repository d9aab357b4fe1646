/*
 * Deterministic interrupt interleavings on the port-hook path. spo.c is
 * built with SPO_PORT_BARRIER() = spo_test_isr_hook() (tests/firmware/
 * Makefile), so each barrier of spo_get_diag / spo_advance is a point where
 * a receive "interrupt" can run to completion, as on a single-core MCU. For
 * every such point in turn the test fires one interrupt there and checks
 * what the main-context call saw:
 *  - spo_get_diag returns the receive counters and last_error of one
 *    moment: all from before the interrupt or all from after it;
 *  - a packet published by an interrupt during spo_advance is applied
 *    exactly once (in this advance or the next), never lost or doubled.
 * The library is the real one: only the barrier is instrumented.
 */
#include <string.h>

#include "isr_hook.h"
#include "paper_config.h"
#include "spo_test_util.h"

typedef void (*isr_fn_t)(void);

static unsigned g_barriers;  /* barriers passed since arming */
static unsigned g_fire_at;   /* fire the ISR at this barrier (1-based), 0 = never */
static int g_in_isr;
static isr_fn_t g_isr;

void spo_test_isr_hook(void)
{
    __asm__ volatile("" ::: "memory");
    if (g_in_isr || g_fire_at == 0u) {
        return;
    }
    if (++g_barriers == g_fire_at) {
        g_in_isr = 1;
        g_isr();
        g_in_isr = 0;
    }
}

static void arm(unsigned at, isr_fn_t isr)
{
    g_barriers = 0u;
    g_fire_at = at;
    g_isr = isr;
}

static spo_observer_t g_obs;
static uint32_t g_now; /* the timer as the interrupt reads it */

/* Two failing packets in one interrupt: the second update rewrites the
 * copy of the counters that the first one had unpublished. */
static void isr_two_errors(void)
{
    const spo_real_t v[2] = {0, 0};
    assert_int_equal(spo_receive(&g_obs, 200u, 0u, v, 1u), SPO_ERR_NODE);
    assert_int_equal(spo_receive(&g_obs, MN_FAST_A, 0u, v, 2u), SPO_ERR_LENGTH);
}

static void isr_fast_packet(void)
{
    const spo_real_t v[1] = {to_real(0.25)};
    assert_int_equal(spo_receive(&g_obs, MN_FAST_A, g_now, v, 1u), SPO_OK);
}

static int same_rx_view(const spo_diag_t *a, const spo_diag_t *b)
{
    return a->rejected_node == b->rejected_node && a->rejected_length == b->rejected_length &&
           a->rejected_nonfinite == b->rejected_nonfinite &&
           a->queue_overflows == b->queue_overflows && a->last_error == b->last_error;
}

static void diag_interrupted_at_any_barrier_is_a_snapshot_of_one_moment(void **state)
{
    const spo_real_t v[2] = {0, 0};
    spo_diag_t before, mid, after, got;
    unsigned k, n_barriers;
    (void)state;
    assert_int_equal(spo_init(&g_obs, &multinode_cfg, 0u), SPO_OK);
    /* a main error first, so that last_error has to switch context */
    assert_int_equal(spo_advance(&g_obs, 1000u), SPO_OK);
    assert_int_equal(spo_advance(&g_obs, 10u), SPO_ERR_STALE);
    assert_int_equal(spo_receive(&g_obs, MN_FAST_A, 0u, v, 2u), SPO_ERR_LENGTH);
    assert_int_equal(spo_advance(&g_obs, 20u), SPO_ERR_STALE);

    arm(UINT32_MAX, isr_two_errors); /* count the barriers of one call */
    assert_int_equal(spo_get_diag(&g_obs, &before), SPO_OK);
    n_barriers = g_barriers;
    assert_true(n_barriers >= 1u);
    for (k = 1u; k <= n_barriers; k++) {
        arm(0u, isr_two_errors);
        assert_int_equal(spo_get_diag(&g_obs, &before), SPO_OK);
        arm(k, isr_two_errors);
        assert_int_equal(spo_get_diag(&g_obs, &got), SPO_OK);
        arm(0u, isr_two_errors);
        assert_int_equal(spo_get_diag(&g_obs, &after), SPO_OK);
        assert_int_equal(after.rejected_node, before.rejected_node + 1u); /* it did fire */
        assert_int_equal(after.rejected_length, before.rejected_length + 1u);
        assert_int_equal(after.last_error, SPO_ERR_LENGTH);
        mid = before; /* between the two errors of the interrupt */
        mid.rejected_node++;
        mid.last_error = SPO_ERR_NODE;
        if (!same_rx_view(&got, &before) && !same_rx_view(&got, &mid) &&
            !same_rx_view(&got, &after)) {
            print_error("interrupt at barrier %u of %u: rejected_node %u length %u last_error %d "
                        "(before %u %u %d, after %u %u %d)\n",
                        k, n_barriers, got.rejected_node, got.rejected_length,
                        (int)got.last_error, before.rejected_node, before.rejected_length,
                        (int)before.last_error, after.rejected_node, after.rejected_length,
                        (int)after.last_error);
            fail();
        }
        /* and the main context's error is again the newest one */
        assert_int_equal(spo_advance(&g_obs, 30u), SPO_ERR_STALE);
    }
    arm(0u, isr_two_errors);
}

static void packet_published_at_any_barrier_of_advance_is_applied_once(void **state)
{
    unsigned k, n_barriers;
    uint32_t t = 1000u, expected = 0u;
    (void)state;
    assert_int_equal(spo_init(&g_obs, &multinode_cfg, 0u), SPO_OK);
    {
        const spo_real_t v[1] = {to_real(0.5)};
        assert_int_equal(spo_receive(&g_obs, MN_FAST_B, 500u, v, 1u), SPO_OK); /* one queued */
        expected++;
    }
    arm(UINT32_MAX, isr_fast_packet);
    assert_int_equal(spo_advance(&g_obs, t), SPO_OK);
    n_barriers = g_barriers;
    arm(0u, isr_fast_packet);
    assert_true(n_barriers >= 2u);
    for (k = 1u; k <= n_barriers + 1u; k++) {
        const spo_real_t v[1] = {to_real(0.5)};
        arm(0u, isr_fast_packet);
        assert_int_equal(spo_receive(&g_obs, MN_FAST_B, t, v, 1u), SPO_OK);
        expected++;
        arm(k, isr_fast_packet); /* k > n_barriers: does not fire */
        t += 1000u;
        g_now = t; /* main read the timer, then the interrupt came */
        assert_int_equal(spo_advance(&g_obs, t), SPO_OK);
        expected += (k <= n_barriers) ? 1u : 0u;
        arm(0u, isr_fast_packet);
        t += 1000u;
        assert_int_equal(spo_advance(&g_obs, t), SPO_OK); /* picks up a late one */
        {
            spo_diag_t d;
            assert_int_equal(spo_get_diag(&g_obs, &d), SPO_OK);
            if (d.accepted != expected || d.rejected_stale != 0u) {
                print_error("interrupt at barrier %u of spo_advance: accepted %u, expected %u, "
                            "stale %u\n", k, d.accepted, expected, d.rejected_stale);
                fail();
            }
        }
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(diag_interrupted_at_any_barrier_is_a_snapshot_of_one_moment),
        cmocka_unit_test(packet_published_at_any_barrier_of_advance_is_applied_once),
    };
    return cmocka_run_group_tests_name(SPO_TEST_VARIANT, tests, NULL, NULL);
}
