/* test-loader — finding modules and refusing the wrong ones, with messages that say why.
 *
 * FESLA_PLUGIN_DIR points at the build tree's drivers/; FESLA_TEST_MODULES at this folder's
 * build, which holds a module claiming a future ABI and a shared object that is no driver.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fesla-driver-util.h"
#include "loader.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void test_scan_finds_sim(void **st)
{
    (void)st;
    struct fesla_loader *l = fesla_loader_new();
    struct fesla_derr e = {0, ""};
    int n = fesla_loader_scan(l, getenv("FESLA_PLUGIN_DIR"), &e);
    assert_true(n >= 1);
    const struct fesla_module *m = fesla_loader_find(l, "sim");
    assert_non_null(m);
    char line[512];
    fesla_loader_describe(m, line, sizeof line);
    assert_non_null(strstr(line, "sim stage shutter gate camera \u2014 "));
    fesla_loader_free(l);
}

static void test_refusals(void **st)
{
    (void)st;
    struct fesla_loader *l = fesla_loader_new();
    struct fesla_derr e = {0, ""};
    char p[1024];
    snprintf(p, sizeof p, "%s/fesla-bad-abi.so", getenv("FESLA_TEST_MODULES"));
    assert_int_equal(fesla_loader_load(l, p, &e), FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "fesla-bad-abi.so: built for driver ABI 99, this host speaks 1"));
    snprintf(p, sizeof p, "%s/fesla-no-entry.so", getenv("FESLA_TEST_MODULES"));
    assert_int_equal(fesla_loader_load(l, p, &e), FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "not a fesla driver (no fesla_driver_entry symbol)"));
    assert_int_equal(fesla_loader_load(l, "/nonexistent/fesla-x.so", &e), FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "fesla-x.so: cannot load"));
    assert_int_equal(fesla_loader_count(l), 0);
    assert_int_equal(fesla_loader_scan(l, "/nonexistent-dir", &e), -1);
    assert_non_null(strstr(e.message, "/nonexistent-dir"));
    /* a scan loads the good modules and keeps a message for each bad one */
    int n = fesla_loader_scan(l, getenv("FESLA_TEST_MODULES"), &e);
    assert_int_equal(n, 0);
    assert_int_equal(fesla_loader_failures(l), 2);
    fesla_loader_free(l);
}

static void test_create_errors(void **st)
{
    (void)st;
    struct fesla_loader *l = fesla_loader_new();
    struct fesla_derr e = {0, ""};
    assert_true(fesla_loader_scan(l, getenv("FESLA_PLUGIN_DIR"), &e) >= 1);
    struct fesla_host host = {FESLA_HOST_VERSION, NULL, NULL};
    void *dev = NULL;
    assert_int_equal(fesla_loader_create(l, "nope", FESLA_KIND_STAGE, &host, "stage", NULL, &dev, &e),
                     FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "stage: driver: no such driver module; have: "));
    assert_non_null(strstr(strstr(e.message, "have: "), "sim")); /* the list names what there is */
    struct fesla_option bad = {"speed", "11"};
    struct fesla_options opts = {1, &bad};
    assert_int_equal(fesla_loader_create(l, "sim", FESLA_KIND_STAGE, &host, "stage", &opts, &dev, &e),
                     FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "stage: speed: unknown option (got 11; known: world"));
    struct fesla_option worse = {"zeta", "-3"};
    struct fesla_options o2 = {1, &worse};
    assert_int_equal(fesla_loader_create(l, "sim", FESLA_KIND_STAGE, &host, "stage", &o2, &dev, &e),
                     FESLA_E_INVALID);
    assert_string_equal(e.message, "stage: zeta: must be in [0, 5] (got -3)");
    /* a good one, and its table version checked */
    struct fesla_option w = {"world", "loader-test"};
    struct fesla_options o3 = {1, &w};
    assert_int_equal(fesla_loader_create(l, "sim", FESLA_KIND_GATE, &host, "gate", &o3, &dev, &e),
                     FESLA_OK);
    struct fesla_gate *g = dev;
    assert_int_equal(g->ops->version, FESLA_GATE_OPS_VERSION);
    g->ops->safe(g);
    g->ops->safe(g); /* idempotent */
    g->ops->destroy(g);
    fesla_loader_free(l);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_scan_finds_sim),
        cmocka_unit_test(test_refusals),
        cmocka_unit_test(test_create_errors),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
