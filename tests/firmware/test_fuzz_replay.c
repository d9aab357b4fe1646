/*
 * The libFuzzer target (firmware/fuzz/fuzz_spo.c) run inside `make test`:
 * its LLVMFuzzerTestOneInput, compiled by the test compiler (so under
 * ASan+UBSan in the -san variants), on seeded pseudo-random inputs. Every
 * array the target hands the library is heap-allocated at exactly the
 * claimed size, so an out-of-bounds access is an ASan report; the target
 * abort()s on a broken invariant (see its header). Coverage-guided fuzzing
 * is `make -C firmware fuzz`; this keeps the same hostile configurations and
 * call sequences in every build of the suite. On a failure the seed is
 * printed; SPO_FUZZ_SEED=<n> replays one input.
 */
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#include "spo_test_util.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
extern unsigned long spo_fuzz_inits_ok, spo_fuzz_exact_ok;

#define REPLAY_INPUTS 24000u
#define REPLAY_MAX_LEN 2048u

static volatile uint32_t g_seed;

static void on_abort(int sig)
{
    char msg[80];
    const int n = snprintf(msg, sizeof msg, "fuzz invariant broken: SPO_FUZZ_SEED=%u\n", g_seed);
    if (n > 0) {
        (void)!write(2, msg, (size_t)n);
    }
    signal(sig, SIG_DFL);
    raise(sig);
}

static uint64_t mix(uint64_t *s) /* splitmix64 */
{
    uint64_t z = (*s += UINT64_C(0x9E3779B97F4A7C15));
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

static void run_one(uint32_t seed, uint8_t *buf)
{
    uint64_t s = seed;
    const size_t len = (size_t)(mix(&s) % REPLAY_MAX_LEN);
    size_t i;
    for (i = 0; i < len; i++) {
        buf[i] = (uint8_t)mix(&s);
    }
    /* Mostly plausible dimensions, partitions, timing and ranges (the first
     * byte picks raw or plausible decoding per group): keep a third of the
     * inputs raw. */
    if (len > 0u && seed % 3u != 0u) {
        buf[0] |= 0x55u;
    }
    g_seed = seed;
    assert_int_equal(LLVMFuzzerTestOneInput(buf, len), 0);
}

static void seeded_hostile_inputs_keep_the_fuzz_invariants(void **state)
{
    static uint8_t buf[REPLAY_MAX_LEN];
    const char *one = getenv("SPO_FUZZ_SEED");
    uint32_t seed;
    (void)state;
    signal(SIGABRT, on_abort);
    if (one != NULL) {
        run_one((uint32_t)strtoul(one, NULL, 10), buf);
        return;
    }
    spo_fuzz_inits_ok = 0u;
    spo_fuzz_exact_ok = 0u;
    for (seed = 1u; seed <= REPLAY_INPUTS; seed++) {
        run_one(seed, buf);
    }
    print_message("%u inputs, %lu valid configurations (%lu with the exact flow) driven through "
                  "call sequences\n",
                  REPLAY_INPUTS, spo_fuzz_inits_ok, spo_fuzz_exact_ok);
    /* not vacuous: a good share reaches the call sequence, both flows */
    assert_true(spo_fuzz_inits_ok > REPLAY_INPUTS / 50u);
    assert_true(spo_fuzz_exact_ok > REPLAY_INPUTS / 1000u);
    signal(SIGABRT, SIG_DFL);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(seeded_hostile_inputs_keep_the_fuzz_invariants),
    };
    return cmocka_run_group_tests_name(SPO_TEST_VARIANT, tests, NULL, NULL);
}
