/* test-portlock — drivers/portlock.h: a shutter's safe() never waits for the call that holds
 * its port, and the close it asked for is run, exactly once, by that call's thread on its way
 * out. Deterministic: the test thread holds the port itself while another thread calls safe(),
 * so no timing is assumed.
 */
#include "portlock.h"

#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

struct fake {
    struct portlock pl;
    int closes;
    pthread_t closer; /* the thread that ran the last close */
};

static void close_locked(void *arg)
{
    struct fake *f = arg;
    f->closes++;
    f->closer = pthread_self();
}

static void *call_safe(void *arg)
{
    portlock_safe(&((struct fake *)arg)->pl); /* would deadlock the join below if it waited */
    return NULL;
}

static void test_safe_does_not_wait_for_the_holder(void **x)
{
    (void)x;
    struct fake f = {.closes = 0};
    portlock_init(&f.pl, close_locked, &f);
    portlock_lock(&f.pl); /* a call in progress on the port: this thread */
    pthread_t t;
    assert_int_equal(pthread_create(&t, NULL, call_safe, &f), 0);
    assert_int_equal(pthread_join(t, NULL), 0); /* safe() returned with the port still held */
    assert_int_equal(f.closes, 0);              /* and did not touch the port meanwhile */
    portlock_unlock(&f.pl);                      /* the holder closes it on its way out */
    assert_int_equal(f.closes, 1);
    assert_true(pthread_equal(f.closer, pthread_self()));
    portlock_lock(&f.pl); /* the request was consumed: no second close */
    portlock_unlock(&f.pl);
    assert_int_equal(f.closes, 1);
    portlock_destroy(&f.pl);
}

static void test_safe_on_a_free_port_closes_at_once(void **x)
{
    (void)x;
    struct fake f = {.closes = 0};
    portlock_init(&f.pl, close_locked, &f);
    portlock_safe(&f.pl);
    assert_int_equal(f.closes, 1);
    portlock_safe(&f.pl); /* every safe() closes: closing twice costs nothing */
    assert_int_equal(f.closes, 2);
    portlock_destroy(&f.pl);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_safe_does_not_wait_for_the_holder),
        cmocka_unit_test(test_safe_on_a_free_port_closes_at_once),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
