/* test-trail — the stage's trail of measured positions (daemon/trail.c): lookups against a
 * known path, the edges (before the start, after the end, across a hole), entries out of
 * order, the ring's wrap, and one writer racing a reader the way the motion and camera threads
 * do, where every answer must lie on the path that was written. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "trail.h"

#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdlib.h>

static struct trail T;

/* x = t in ms / 10 (a straight path), y = -x, z = 7 */
static void at(int64_t t_ns, double p[3])
{
    p[0] = (double)t_ns * 1e-7;
    p[1] = -p[0];
    p[2] = 7;
}

static void add(int64_t t_ns)
{
    double p[3];
    at(t_ns, p);
    trail_add(&T, t_ns, p, 0);
}

static void test_lookups_and_edges(void **x)
{
    (void)x;
    atomic_store(&T.n, 0);
    double p[3] = {-1, -1, -1};
    assert_int_equal(trail_at(&T, 5, 1000, p), -1); /* empty */
    for (int64_t t = 1000000; t <= 100000000; t += 1000000) /* 1 ms .. 100 ms */
        add(t);
    assert_int_equal(trail_at(&T, 500000, 2000000, p), -1); /* before the first */
    assert_int_equal(trail_at(&T, 50500000, 2000000, p), 0); /* between two: interpolated */
    assert_true(fabs(p[0] - 5.05) < 1e-12 && fabs(p[1] + 5.05) < 1e-12 && p[2] == 7);
    assert_int_equal(trail_at(&T, 20000000, 2000000, p), 0); /* on one */
    assert_true(fabs(p[0] - 2.0) < 1e-12);
    assert_int_equal(trail_at(&T, 101000000, 2000000, p), 0); /* just after the last: at rest */
    assert_true(fabs(p[0] - 10.0) < 1e-12);
    assert_int_equal(trail_at(&T, 103000000, 2000000, p), -1); /* too long after */
    double before[3] = {p[0], p[1], p[2]};
    add(50000000); /* older than the last: ignored */
    assert_int_equal(trail_at(&T, 100000000, 2000000, p), 0);
    assert_true(p[0] == before[0]);
    add(200000000); /* a hole of 100 ms: no guessing across it */
    assert_int_equal(trail_at(&T, 150000000, 2000000, p), -1);
}

static void test_wrap(void **x)
{
    (void)x;
    atomic_store(&T.n, 0);
    for (int64_t i = 1; i <= 3 * TRAIL_N + 17; i++)
        add(i * 1000000);
    double p[3];
    int64_t last = (3 * TRAIL_N + 17) * 1000000LL;
    assert_int_equal(trail_at(&T, last - 500000, 2000000, p), 0);
    assert_true(fabs(p[0] - (double)(last - 500000) * 1e-7) < 1e-9);
    assert_int_equal(trail_at(&T, last - (int64_t)(TRAIL_N / 2 - 100) * 1000000, 2000000, p), 0);
    assert_int_equal(trail_at(&T, last - (int64_t)TRAIL_N * 1000000, 2000000, p), -1); /* gone */
}

/* A stage at rest stays where it was until it departs, however long the gap. */
static void test_rest_until_departure(void **x)
{
    (void)x;
    atomic_store(&T.n, 0);
    double here[3] = {100, 50, 20}, p[3];
    trail_add(&T, 1000000000, here, 1);
    assert_int_equal(trail_at(&T, 5000000000, 25000000, p), 0); /* 4 s later, still at rest */
    assert_true(p[0] == 100 && p[1] == 50 && p[2] == 20);
    trail_depart(&T, 6000000000); /* a move is commanded */
    assert_int_equal(trail_at(&T, 5999000000, 25000000, p), 0);
    assert_true(p[0] == 100);
    assert_int_equal(trail_at(&T, 6100000000, 25000000, p), -1); /* moving, nothing since */
    double there[3] = {110, 50, 20};
    trail_add(&T, 6020000000, there, 0);
    assert_int_equal(trail_at(&T, 6010000000, 25000000, p), 0); /* motion: interpolated */
    assert_true(fabs(p[0] - 105) < 1e-9);
    trail_add(&T, 6200000000, there, 1); /* a hole of 180 ms while moving: no guess */
    assert_int_equal(trail_at(&T, 6100000000, 25000000, p), -1);
    assert_int_equal(trail_at(&T, 9000000000, 25000000, p), 0); /* at rest again */
    assert_true(p[0] == 110);
    trail_depart(&T, 9500000000);
    trail_depart(&T, 9600000000); /* twice: the second adds nothing */
    assert_int_equal((int)(atomic_load(&T.n)), 5);
}

static atomic_int stop;

static void *writer(void *arg)
{
    (void)arg;
    for (int64_t i = 1; !atomic_load(&stop); i++)
        add(i * 1000);
    return NULL;
}

/* Behind: the newest entry is motion older than the time asked for (the recorder will get
 * there); never at rest, nor once the trail has passed the time. */
static void test_behind(void **x)
{
    (void)x;
    atomic_store(&T.n, 0);
    assert_false(trail_behind(&T, 1000));
    for (int64_t t = 0; t <= 10000000; t += 1000000)
        add(t);
    assert_true(trail_behind(&T, 40000000));
    assert_false(trail_behind(&T, 10000000));
    assert_false(trail_behind(&T, 5000000));
    double p[3] = {1, 2, 3};
    trail_add(&T, 20000000, p, 1); /* at rest: nothing more will come to wait for */
    assert_false(trail_behind(&T, 40000000));
}

static void test_writer_races_reader(void **x)
{
    (void)x;
    atomic_store(&T.n, 0);
    atomic_store(&stop, 0);
    pthread_t w;
    assert_int_equal(pthread_create(&w, NULL, writer, NULL), 0);
    long answered = 0;
    /* as many lookups as it takes, not a count that a busy machine may not fit in: the
     * writer may be descheduled for a while, the reader too */
    for (long k = 0; k < 200000 || answered < 1000; k++) {
        unsigned long long n = atomic_load(&T.n);
        if (n < 100) {
            sched_yield();
            continue;
        }
        int64_t t = (int64_t)(n - 50) * 1000 + 500; /* recent, between two entries */
        double p[3];
        if (trail_at(&T, t, 2000, p) == 0) {
            double want[3];
            at(t, want);
            assert_true(fabs(p[0] - want[0]) < 1e-9 && fabs(p[1] - want[1]) < 1e-9 && p[2] == 7);
            answered++;
        }
    }
    atomic_store(&stop, 1);
    pthread_join(w, NULL);
    assert_true(answered >= 1000);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_lookups_and_edges),
        cmocka_unit_test(test_wrap),
        cmocka_unit_test(test_rest_until_departure),
        cmocka_unit_test(test_behind),
        cmocka_unit_test(test_writer_races_reader),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
