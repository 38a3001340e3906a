/* test-register — image registration (daemon/register.c) on sizes at and past its edges, run
 * under ASan: every image is a heap block of exactly w x h pixels, so a read past it is a
 * report. Tiny and degenerate sizes (0, 1, 7, negative, one side only) are refused with the
 * side and its value, never read; the smallest accepted sizes register a known shift; a burn's
 * side larger than the image is refused too. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "register.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* A w x h image of smooth texture moved by (dx, dy): b(x) = a(x - d). */
static float *texture(int w, int h, double dx, double dy)
{
    float *img = malloc((size_t)(w > 0 ? w : 1) * (size_t)(h > 0 ? h : 1) * sizeof *img);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            double u = x - dx, v = y - dy;
            img[(size_t)y * w + x] = (float)(100 + 20 * sin(0.9 * u) * cos(0.7 * v) + 15 * sin(0.5 * u + 1.3 * v)
                                             + 10 * cos(1.7 * u - 0.4 * v));
        }
    return img;
}

static void test_tiny_sizes_are_refused_not_read(void **x)
{
    (void)x;
    const int sizes[] = {-5, -1, 0, 1, 2, 3, 7};
    for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; i++)
        for (int other = 0; other < 2; other++) {
            int w = sizes[i], h = other ? 64 : sizes[i];
            float *a = texture(w, h, 0, 0), *b = texture(w, h, 1, 0);
            double d[2] = {42, 42};
            char err[128] = "";
            assert_int_equal(register_check_size(w, h, err, sizeof err), REGISTER_E_SIZE);
            char want[64];
            snprintf(want, sizeof want, "image width: %d px", w);
            assert_non_null(strstr(err, want));
            assert_int_equal(register_size(w, h), 0);
            assert_int_equal(register_shift(a, b, w, h, d), REGISTER_E_SIZE);
            assert_true(d[0] == 42 && d[1] == 42);
            /* the other way round names the height */
            assert_int_equal(register_check_size(h, w, err, sizeof err), REGISTER_E_SIZE);
            snprintf(want, sizeof want, "image %s: %d px", other ? "height" : "width", w);
            assert_non_null(strstr(err, want));
            assert_int_equal(register_shift(a, b, h, w, d), REGISTER_E_SIZE);
            struct register_spot sp;
            assert_int_equal(register_spot(a, b, w, h, 2, &sp), REGISTER_E_SIZE);
            assert_int_equal(register_spot(a, b, h, w, 2, &sp), REGISTER_E_SIZE);
            free(a), free(b);
        }
    char err[128];
    assert_int_equal(register_check_size(1 << 20, 1 << 20, err, sizeof err), REGISTER_E_SIZE);
    assert_non_null(strstr(err, "1048576 x 1048576"));
}

/* The smallest sizes taken, and ones that are not powers of two: in bounds and about right. */
static void test_small_sizes_register(void **x)
{
    (void)x;
    const int sizes[][2] = {{8, 8}, {9, 8}, {8, 13}, {15, 9}, {17, 33}, {300, 20}};
    for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; i++) {
        int w = sizes[i][0], h = sizes[i][1];
        char err[128];
        assert_int_equal(register_check_size(w, h, err, sizeof err), 0);
        int n = register_size(w, h);
        assert_true(n >= REGISTER_MIN_PX && n <= w && n <= h && (n & (n - 1)) == 0);
        float *a = texture(w, h, 0, 0), *b = texture(w, h, 0.6, -0.4);
        double d[2];
        assert_int_equal(register_shift(a, b, w, h, d), 0);
        assert_true(isfinite(d[0]) && isfinite(d[1]));
        assert_true(fabs(d[0]) < n / 2.0 && fabs(d[1]) < n / 2.0);
        if (n >= 16) /* enough texture to measure (an 8 px crop is only checked for bounds) */
            assert_true(fabs(d[0] - 0.6) < 0.3 && fabs(d[1] + 0.4) < 0.3);
        free(a), free(b);
    }
}

/* A burn's side that is not a number of pixels the image can hold is refused. */
static void test_spot_side_is_checked(void **x)
{
    (void)x;
    int w = 12, h = 9;
    float *a = texture(w, h, 0, 0), *b = texture(w, h, 0, 0);
    b[4 * w + 5] -= 50;
    struct register_spot sp;
    const double bad[] = {-1, 9.5, 1e300, NAN, INFINITY};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++)
        assert_int_equal(register_spot(a, b, w, h, bad[i], &sp), REGISTER_E_SIZE);
    for (double side = 0; side <= 9; side += 1.5) {
        assert_int_equal(register_spot(a, b, w, h, side, &sp), 0);
        assert_true(sp.at[0] >= 0 && sp.at[0] <= w && sp.at[1] >= 0 && sp.at[1] <= h);
    }
    free(a), free(b);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_tiny_sizes_are_refused_not_read),
        cmocka_unit_test(test_small_sizes_register),
        cmocka_unit_test(test_spot_side_is_checked),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
