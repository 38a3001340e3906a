/* test-datapath — files clients name inside data_dir (daemon/datapath.c), against a hostile
 * user of data_dir: a directory of the path swapped for a symbolic link to a secret outside,
 * over and over while the daemon reads the file, must never yield the secret (the file is
 * opened relative to the directory the checks walked, not by its path again); and when the
 * daemon runs out of descriptors the error says so, as the server's failure. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "datapath.h"

#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

static char top[256], root[300];
static atomic_int stop;

static void put(const char *path, const char *text)
{
    FILE *f = fopen(path, "w");
    assert_non_null(f);
    fputs(text, f);
    fclose(f);
}

static void make_tree(void)
{
    char p[400];
    snprintf(top, sizeof top, "/tmp/test-datapath-XXXXXX");
    assert_non_null(mkdtemp(top));
    snprintf(root, sizeof root, "%s/data", top);
    assert_int_equal(mkdir(root, 0755), 0);
    snprintf(p, sizeof p, "%s/d", root);
    assert_int_equal(mkdir(p, 0755), 0);
    snprintf(p, sizeof p, "%s/d/f.json", root);
    put(p, "inside");
    snprintf(p, sizeof p, "%s/outside", top);
    assert_int_equal(mkdir(p, 0755), 0);
    snprintf(p, sizeof p, "%s/outside/f.json", top);
    put(p, "SECRET");
    snprintf(p, sizeof p, "%s/l", root);
    assert_int_equal(symlink("../outside", p), 0);
}

/* d and l trade places (renameat2 RENAME_EXCHANGE: never a moment without a d) */
static void *swapper(void *x)
{
    (void)x;
    int fd = open(root, O_RDONLY | O_DIRECTORY);
    while (!atomic_load(&stop))
        renameat2(fd, "d", fd, "l", RENAME_EXCHANGE);
    close(fd);
    return NULL;
}

static void test_a_swapped_in_link_is_never_followed(void **x)
{
    (void)x;
    make_tree();
    pthread_t th;
    pthread_create(&th, NULL, swapper, NULL);
    int inside = 0, refused = 0;
    for (int i = 0; i < 20000; i++) {
        char buf[64] = "", why[300] = "";
        ssize_t len = datapath_read(root, "d/f.json", buf, sizeof buf, why, sizeof why);
        if (len >= 0) {
            if (strcmp(buf, "inside"))
                fprintf(stderr, "read %s after %d reads\n", buf, i);
            assert_string_equal(buf, "inside");
            inside++;
        } else {
            assert_int_equal(len, DATAPATH_BAD);
            assert_true(why[0] != 0);
            refused++;
        }
    }
    atomic_store(&stop, 1);
    pthread_join(th, NULL);
    fprintf(stderr, "%d reads of the real file, %d refused while a link stood there\n", inside, refused);
    assert_true(inside > 0);
    /* a link where the file is, outright, is refused too */
    char p[400], buf[64], why[300] = "";
    snprintf(p, sizeof p, "%s/ln.json", root);
    assert_int_equal(symlink("../outside/f.json", p), 0);
    assert_int_equal(datapath_read(root, "ln.json", buf, sizeof buf, why, sizeof why), DATAPATH_BAD);
    assert_non_null(strstr(why, "symbolic link"));
}

static void test_out_of_descriptors_is_named(void **x)
{
    (void)x;
    struct rlimit was;
    getrlimit(RLIMIT_NOFILE, &was);
    int lowest = open("/dev/null", O_RDONLY);
    close(lowest);
    const char *paths[] = {"d/f.json", "top.json"};
    char p[400];
    snprintf(p, sizeof p, "%s/top.json", root);
    put(p, "top");
    for (int i = 0; i < 2; i++) {
        /* room for data_dir's own descriptor and no more */
        struct rlimit tight = {(rlim_t)lowest + 1, was.rlim_max};
        assert_int_equal(setrlimit(RLIMIT_NOFILE, &tight), 0);
        char buf[64], why[300] = "";
        ssize_t len = datapath_read(root, paths[i], buf, sizeof buf, why, sizeof why);
        setrlimit(RLIMIT_NOFILE, &was);
        fprintf(stderr, "%s: %zd, %s\n", paths[i], len, why);
        assert_int_equal(len, DATAPATH_SERVER);
        assert_non_null(strstr(why, strerror(EMFILE)));
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_a_swapped_in_link_is_never_followed),
        cmocka_unit_test(test_out_of_descriptors_is_named),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
