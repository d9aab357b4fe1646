/*
 * The ABI guard across translation units: configurations compiled with
 * another SPO_MAX_NODES and with the other numeric backend are linked with
 * this library and refused by spo_init (SPO_ERR_ABI, named by
 * spo_config_problem) before it writes the instance, whose layout the
 * configuration's unit would see differently; the same source compiled with
 * the library's settings is accepted.
 */
#include <string.h>

#include "spo_test_util.h"

extern const spo_config_t abi_cfg_same, abi_cfg_other_nodes, abi_cfg_other_backend;

static void refused(const spo_config_t *c)
{
    spo_observer_t o, before;
    const char *p = spo_config_problem(c);
    memset(&o, 0x3C, sizeof o);
    memcpy(&before, &o, sizeof o);
    assert_non_null(p);
    assert_non_null(strstr(p, "abi"));
    assert_int_equal(spo_init(&o, c, 0u), SPO_ERR_ABI);
    assert_memory_equal(&o, &before, sizeof o);
}

static void configuration_built_with_the_library_settings_is_accepted(void **state)
{
    spo_observer_t o;
    (void)state;
    assert_null(spo_config_problem(&abi_cfg_same));
    assert_int_equal(spo_init(&o, &abi_cfg_same, 0u), SPO_OK);
}

static void configuration_built_with_other_capacities_is_refused(void **state)
{
    (void)state;
    assert_int_equal(abi_cfg_other_nodes.abi.max_nodes, 8u);
    refused(&abi_cfg_other_nodes);
}

static void configuration_built_for_the_other_backend_is_refused(void **state)
{
    (void)state;
    assert_int_not_equal(abi_cfg_other_backend.abi.backend, SPO_BACKEND);
    refused(&abi_cfg_other_backend);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(configuration_built_with_the_library_settings_is_accepted),
        cmocka_unit_test(configuration_built_with_other_capacities_is_refused),
        cmocka_unit_test(configuration_built_for_the_other_backend_is_refused),
    };
    return cmocka_run_group_tests_name(SPO_TEST_VARIANT, tests, NULL, NULL);
}
