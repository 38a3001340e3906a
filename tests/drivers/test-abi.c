/* test-abi — the driver ABI is frozen: table layouts, versions, and the option parser.
 *
 * Modules built against fesla-driver.h must keep working with hosts built later, so the
 * layout of every structure a module and the host share is pinned here; a change that moves
 * a member breaks this test before it breaks someone's driver. On x86-64 (LP64).
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fesla-driver-util.h"

#include <string.h>

static void test_versions_first(void **st)
{
    (void)st;
    assert_int_equal(offsetof(struct fesla_module, abi_version), 0);
    assert_int_equal(offsetof(struct fesla_factory, version), 0);
    assert_int_equal(offsetof(struct fesla_stage_ops, version), 0);
    assert_int_equal(offsetof(struct fesla_shutter_ops, version), 0);
    assert_int_equal(offsetof(struct fesla_gate_ops, version), 0);
    assert_int_equal(offsetof(struct fesla_camera_ops, version), 0);
    assert_int_equal(offsetof(struct fesla_stage, ops), 0);
    assert_int_equal(offsetof(struct fesla_camera, ops), 0);
    assert_int_equal(FESLA_DRIVER_ABI_VERSION, 1);
}

static void test_layout_frozen(void **st)
{
    (void)st;
    /* ABI 1, LP64 */
    assert_int_equal(sizeof(struct fesla_module), 40);
    assert_int_equal(sizeof(struct fesla_factory), 32);
    assert_int_equal(sizeof(struct fesla_option_spec), 64);
    assert_int_equal(sizeof(struct fesla_derr), 260);
    assert_int_equal(sizeof(struct fesla_host), 24);
    assert_int_equal(sizeof(struct fesla_stage_ops), 96);
    assert_int_equal(sizeof(struct fesla_shutter_ops), 56);
    assert_int_equal(sizeof(struct fesla_gate_ops), 48);
    assert_int_equal(sizeof(struct fesla_camera_ops), 72);
    assert_int_equal(sizeof(struct fesla_stage_status), 104);
    assert_int_equal(sizeof(struct fesla_stage_limits), 72);
    assert_int_equal(sizeof(struct fesla_trace_sample), 64);
    assert_int_equal(sizeof(struct fesla_wave), 24);
    assert_int_equal(sizeof(struct fesla_frame), 80);
    assert_int_equal(sizeof(struct fesla_camera_settings), 56);
    assert_int_equal(sizeof(struct fesla_pulse), 40);
    assert_int_equal(offsetof(struct fesla_stage_ops, clear_fault), 88);
    assert_int_equal(offsetof(struct fesla_camera_ops, read_frame), 64);
    assert_int_equal(offsetof(struct fesla_frame, stage_um), 56);
}

struct opts {
    double d;
    int64_t i;
    int b, e;
    char s[FESLA_OPT_STRLEN];
};
static const char *const choices[] = {"red", "green", NULL};
static const struct fesla_option_spec spec[] = {
    {"d", FESLA_OPT_DOUBLE, offsetof(struct opts, d), "1.5", 0, 10, NULL, "a number"},
    {"i", FESLA_OPT_INT, offsetof(struct opts, i), "3", 1, 5, NULL, "a count"},
    {"b", FESLA_OPT_BOOL, offsetof(struct opts, b), "false", 0, 0, NULL, "a switch"},
    {"e", FESLA_OPT_ENUM, offsetof(struct opts, e), "green", 0, 0, choices, "a choice"},
    {"s", FESLA_OPT_STRING, offsetof(struct opts, s), "x", 0, 0, NULL, "a name"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};

static int parse(const char *k, const char *v, struct opts *o, struct fesla_derr *err)
{
    struct fesla_option item = {k, v};
    struct fesla_options opts = {k ? 1 : 0, &item};
    memset(o, 0, sizeof *o);
    memset(err, 0, sizeof *err);
    return fesla_options_parse(spec, &opts, o, "dev", err);
}

static void test_options(void **st)
{
    (void)st;
    struct opts o;
    struct fesla_derr e;
    assert_int_equal(parse(NULL, NULL, &o, &e), FESLA_OK);
    assert_float_equal(o.d, 1.5, 0);
    assert_int_equal(o.i, 3);
    assert_int_equal(o.e, 1);
    assert_string_equal(o.s, "x");
    assert_int_equal(parse("d", " 2.5", &o, &e), FESLA_OK);
    assert_float_equal(o.d, 2.5, 0);
    assert_int_equal(parse("b", "Yes", &o, &e), FESLA_OK);
    assert_int_equal(o.b, 1);
    assert_int_equal(parse("e", "RED", &o, &e), FESLA_OK);
    assert_int_equal(o.e, 0);
    const char *bad[][3] = {
        {"colour", "red", "dev: colour: unknown option (got red; known: d, i, b, e, s)"},
        {"d", "abc", "dev: d: must be a number (got abc)"},
        {"d", "11", "dev: d: must be in [0, 10] (got 11)"},
        {"d", "nan", "dev: d: must be a number (got nan)"},
        {"i", "2.5", "dev: i: must be a whole number (got 2.5)"},
        {"i", "9", "dev: i: must be in [1, 5] (got 9)"},
        {"b", "maybe", "dev: b: must be true or false (got maybe)"},
        {"e", "blue", "dev: e: must be one of red, green (got blue)"},
    };
    for (size_t k = 0; k < sizeof bad / sizeof *bad; k++) {
        assert_int_equal(parse(bad[k][0], bad[k][1], &o, &e), FESLA_E_INVALID);
        assert_int_equal(e.code, FESLA_E_INVALID);
        assert_string_equal(e.message, bad[k][2]);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_versions_first),
        cmocka_unit_test(test_layout_frozen),
        cmocka_unit_test(test_options),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
