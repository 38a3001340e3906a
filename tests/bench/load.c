/* tests/bench/load — feslad under many clients: `status` latency beside libzmq's own floor,
 * and the daemon's memory over time.
 *
 * Starts feslad --sim (its camera streaming to an HDF5 file with previews, so the event bus is
 * busy) on temporary ipc:// endpoints. Then, in one run, in ROUNDS turns (so that both phases
 * see the same machine, however its load changes):
 *   1. the floor: an echo server in this process (a ROUTER answering every request with the
 *      bytes of a real `status` reply) under the same clients, so that what libzmq, the kernel
 *      and this machine cost is measured beside the daemon, not guessed;
 *   2. the daemon: CLIENTS DEALER clients, each sending `status` and waiting for its reply, a
 *      think time apart, while SLOW subscribers take every topic and read one message every
 *      200 ms (they fall behind; the daemon must not wait for them); the daemon's RSS is
 *      sampled every second.
 * Printed: requests, p50/p99/p99.9/max per phase, the p99 ratio, the replies lost, the
 * daemon's CPU time per status request (its CPU while asked, less its CPU while the echo
 * server was asked), and RSS over time with its growth over the second half. Goal (issue
 * 14): status p99 <= 3 ms.
 *
 *   load [FESLAD] [--seconds S] [--clients N] [--slow N] [--think-ms T] [--rounds R] [--no-camera]
 *   (FESLAD default build-release/daemon/feslad; S default 60 for the daemon, S/3 the floor)
 */
#include "simd.h"

#include <jansson.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

static void *ctx;
static char dir[256], cmd_ep[512], ev_ep[512], echo_ep[512];
static atomic_int stop_all;
static char status_reply[1 << 16];
static size_t status_len;

static int64_t mono_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

static void sleep_us(long us)
{
    struct timespec t = {us / 1000000, (us % 1000000) * 1000};
    nanosleep(&t, NULL);
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

struct lat {
    double *v;
    size_t n, cap;
    long lost;
};

static void lat_add(struct lat *l, double ms)
{
    if (l->n == l->cap) {
        l->cap = l->cap ? 2 * l->cap : 4096;
        l->v = realloc(l->v, l->cap * sizeof *l->v);
    }
    l->v[l->n++] = ms;
}

struct client {
    const char *ep;
    int64_t end_ns;
    long think_us;
    struct lat lat;
    pthread_t th;
};

/* Request, reply, think; a reply not back in 5 s is lost. */
static void *client_main(void *arg)
{
    struct client *c = arg;
    void *s = zmq_socket(ctx, ZMQ_DEALER);
    int z = 0;
    zmq_setsockopt(s, ZMQ_LINGER, &z, sizeof z);
    zmq_connect(s, c->ep);
    char buf[1 << 16];
    for (unsigned id = 1; mono_ns() < c->end_ns; id++) {
        char req[80];
        int n = snprintf(req, sizeof req, "{\"id\":%u,\"cmd\":\"status\"}", id);
        int64_t t0 = mono_ns();
        zmq_send(s, req, (size_t)n, 0);
        zmq_pollitem_t it = {s, 0, ZMQ_POLLIN, 0};
        if (zmq_poll(&it, 1, 5000) <= 0) {
            c->lat.lost++;
            continue;
        }
        zmq_recv(s, buf, sizeof buf, 0);
        lat_add(&c->lat, (mono_ns() - t0) * 1e-6);
        sleep_us(c->think_us);
    }
    zmq_close(s);
    return NULL;
}

static void *slow_main(void *arg)
{
    long *got = arg;
    void *s = zmq_socket(ctx, ZMQ_SUB);
    int hwm = 100, z = 0, to = 100;
    zmq_setsockopt(s, ZMQ_RCVHWM, &hwm, sizeof hwm);
    zmq_setsockopt(s, ZMQ_LINGER, &z, sizeof z);
    zmq_setsockopt(s, ZMQ_RCVTIMEO, &to, sizeof to);
    zmq_setsockopt(s, ZMQ_SUBSCRIBE, "", 0);
    zmq_connect(s, ev_ep);
    char buf[1 << 16];
    while (!atomic_load(&stop_all)) {
        if (zmq_recv(s, buf, sizeof buf, 0) >= 0)
            ++*got;
        sleep_us(200000);
    }
    zmq_close(s);
    return NULL;
}

/* The floor: answers every request with a real status reply's bytes. */
static void *echo_main(void *arg)
{
    (void)arg;
    void *s = zmq_socket(ctx, ZMQ_ROUTER);
    int z = 0, to = 100;
    zmq_setsockopt(s, ZMQ_LINGER, &z, sizeof z);
    zmq_setsockopt(s, ZMQ_RCVTIMEO, &to, sizeof to);
    zmq_bind(s, echo_ep);
    char id[256], buf[1 << 16];
    while (!atomic_load(&stop_all)) {
        int n = zmq_recv(s, id, sizeof id, 0);
        if (n < 0)
            continue;
        zmq_recv(s, buf, sizeof buf, 0);
        zmq_send(s, id, (size_t)n, ZMQ_SNDMORE);
        zmq_send(s, status_reply, status_len, 0);
    }
    zmq_close(s);
    return NULL;
}

static void run_clients(const char *ep, int n, double seconds, long think_us, struct lat *all)
{
    struct client *c = calloc((size_t)n, sizeof *c);
    int64_t end = mono_ns() + (int64_t)(seconds * 1e9);
    for (int i = 0; i < n; i++) {
        c[i] = (struct client){ep, end, think_us, {0}, 0};
        pthread_create(&c[i].th, NULL, client_main, &c[i]);
    }
    for (int i = 0; i < n; i++) {
        pthread_join(c[i].th, NULL);
        for (size_t k = 0; k < c[i].lat.n; k++)
            lat_add(all, c[i].lat.v[k]);
        all->lost += c[i].lat.lost;
        free(c[i].lat.v);
    }
    free(c);
}

/* The daemon's CPU time so far (user + system, all threads), in seconds. */
static double cpu_s(pid_t pid)
{
    char p[64], buf[2048];
    snprintf(p, sizeof p, "/proc/%d/stat", (int)pid);
    FILE *f = fopen(p, "r");
    size_t n = f ? fread(buf, 1, sizeof buf - 1, f) : 0;
    if (f)
        fclose(f);
    buf[n] = 0;
    char *c = strrchr(buf, ')'); /* then: state ppid ... utime (14th) stime (15th) */
    unsigned long ut = 0, st = 0;
    if (!c || sscanf(c + 2, "%*c %*d %*d %*d %*d %*d %*u %*u %*u %*u %*u %lu %lu", &ut, &st) != 2)
        return 0;
    return (double)(ut + st) / (double)sysconf(_SC_CLK_TCK);
}

/* The two phases in turns, ROUNDS slices each, so that both see the same machine (a loaded
 * one changes from second to second); the daemon's CPU time is taken over each. */
struct run_args {
    pid_t pid;
    int n, rounds;
    double floor_s, seconds;
    long think_us;
    struct lat *floor, *all;
    double cpu_floor, cpu_status; /* the daemon's CPU seconds during each phase */
};

static void *run_main(void *arg)
{
    struct run_args *a = arg;
    for (int r = 0; r < a->rounds; r++) {
        double c0 = cpu_s(a->pid);
        run_clients(echo_ep, a->n, a->floor_s / a->rounds, a->think_us, a->floor);
        double c1 = cpu_s(a->pid);
        run_clients(cmd_ep, a->n, a->seconds / a->rounds, a->think_us, a->all);
        a->cpu_floor += c1 - c0, a->cpu_status += cpu_s(a->pid) - c1;
    }
    return NULL;
}

static double pct(const struct lat *l, double p)
{
    return l->n ? l->v[(size_t)(p * (double)(l->n - 1) + 0.5)] : 0;
}

static void report(const char *name, struct lat *l, double seconds)
{
    qsort(l->v, l->n, sizeof *l->v, cmp);
    printf("%-28s %9zu %8.0f/s %8.3f %8.3f %8.3f %8.3f %6ld\n", name, l->n, l->n / seconds,
           pct(l, 0.5), pct(l, 0.99), pct(l, 0.999), l->n ? l->v[l->n - 1] : 0, l->lost);
}

static long rss_kb(pid_t pid)
{
    char p[64], line[256];
    snprintf(p, sizeof p, "/proc/%d/status", (int)pid);
    FILE *f = fopen(p, "r");
    long kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (!strncmp(line, "VmRSS:", 6))
            kb = atol(line + 6);
    if (f)
        fclose(f);
    return kb;
}

/* One request on a fresh socket: the reply's text into status_reply (0), or -1. */
static int ask(const char *req, int timeout_ms)
{
    void *s = zmq_socket(ctx, ZMQ_DEALER);
    int z = 0;
    zmq_setsockopt(s, ZMQ_LINGER, &z, sizeof z);
    zmq_connect(s, cmd_ep);
    zmq_send(s, req, strlen(req), 0);
    zmq_pollitem_t it = {s, 0, ZMQ_POLLIN, 0};
    int rc = -1;
    if (zmq_poll(&it, 1, timeout_ms) > 0) {
        int n = zmq_recv(s, status_reply, sizeof status_reply - 1, 0);
        if (n > 0) {
            status_len = (size_t)n < sizeof status_reply - 1 ? (size_t)n : sizeof status_reply - 1;
            status_reply[status_len] = 0;
            rc = strstr(status_reply, "\"ok\":true") ? 0 : -1;
        }
    }
    zmq_close(s);
    return rc;
}

static pid_t start_daemon(const char *feslad)
{
    char log[512];
    pid_t pid = simd_spawn(feslad, dir, cmd_ep, ev_ep, log, sizeof log);
    if (pid < 0)
        return -1;
    for (int i = 0; i < 200; i++)
        if (ask("{\"id\":1,\"cmd\":\"status\"}", 200) == 0)
            return pid;
    kill(pid, SIGKILL);
    return -1;
}

int main(int argc, char **argv)
{
    const char *feslad = "build-release/daemon/feslad";
    double seconds = 60;
    int nclients = 50, nslow = 10;
    long think_us = 20000;
    int camera = 1, rounds = 6;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--seconds") && i + 1 < argc)
            seconds = atof(argv[++i]);
        else if (!strcmp(argv[i], "--clients") && i + 1 < argc)
            nclients = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--slow") && i + 1 < argc)
            nslow = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--rounds") && i + 1 < argc)
            rounds = atoi(argv[++i]) > 0 ? atoi(argv[i]) : 1;
        else if (!strcmp(argv[i], "--no-camera"))
            camera = 0;
        else if (!strcmp(argv[i], "--think-ms") && i + 1 < argc)
            think_us = (long)(atof(argv[++i]) * 1000);
        else
            feslad = argv[i];
    }
    snprintf(dir, sizeof dir, "/tmp/fesla-load-XXXXXX");
    if (!mkdtemp(dir))
        return 1;
    snprintf(cmd_ep, sizeof cmd_ep, "ipc://%s/command", dir);
    snprintf(ev_ep, sizeof ev_ep, "ipc://%s/events", dir);
    snprintf(echo_ep, sizeof echo_ep, "ipc://%s/echo", dir);
    ctx = zmq_ctx_new();
    pid_t pid = start_daemon(feslad);
    if (pid < 0) {
        fprintf(stderr, "load: %s did not start (log in %s)\n", feslad, dir);
        return 1;
    }
    /* the camera streams all along: frames to disk, previews and progress on the bus */
    if (camera && ask("{\"id\":2,\"cmd\":\"acquire.start\",\"args\":{\"path\":\"load\",\"interval_s\":0.02,"
            "\"exposure_ms\":5,\"roi\":[0,0,256,256],\"preview_hz\":10,\"ring_frames\":64}}",
            5000))
        fprintf(stderr, "load: acquire.start failed: %s\n", status_reply);
    ask("{\"id\":3,\"cmd\":\"status\"}", 5000); /* a real reply for the echo to send */
    printf("feslad %s, %d clients (think %.0f ms), %d slow subscribers, status reply %zu bytes\n",
           feslad, nclients, think_us / 1000.0, nslow, status_len);
    printf("%-28s %9s %10s %8s %8s %8s %8s %6s\n", "phase", "requests", "rate", "p50 ms", "p99 ms",
           "p99.9 ms", "max ms", "lost");
    pthread_t echo;
    pthread_create(&echo, NULL, echo_main, NULL);
    struct lat floor_lat = {0}, d_lat = {0};
    double floor_s = seconds / 3 < 5 ? 5 : seconds / 3;
    pthread_t *slow = calloc((size_t)nslow, sizeof *slow);
    long *got = calloc((size_t)nslow, sizeof *got);
    for (int i = 0; i < nslow; i++)
        pthread_create(&slow[i], NULL, slow_main, &got[i]);
    /* the clients in a thread of their own; this one samples the daemon's memory */
    struct run_args ra = {pid, nclients, rounds, floor_s, seconds, think_us, &floor_lat, &d_lat, 0, 0};
    pthread_t runner;
    pthread_create(&runner, NULL, run_main, &ra);
    int nsamples = (int)(seconds + floor_s) + 1;
    long *rss = calloc((size_t)nsamples + 1, sizeof *rss);
    int ns = 0;
    for (int64_t t0 = mono_ns(); ns < nsamples && mono_ns() - t0 < (int64_t)((seconds + floor_s) * 1e9); ns++) {
        rss[ns] = rss_kb(pid);
        sleep_us(1000000);
    }
    pthread_join(runner, NULL);
    report("libzmq echo (floor)", &floor_lat, floor_s);
    report("feslad status", &d_lat, seconds);
    atomic_store(&stop_all, 1);
    long total = 0;
    for (int i = 0; i < nslow; i++)
        pthread_join(slow[i], NULL), total += got[i];
    pthread_join(echo, NULL);
    double p99f = pct(&floor_lat, 0.99), p99d = pct(&d_lat, 0.99);
    printf("status p99 %.3f ms = %.2f x the echo floor's %.3f ms (goal <= 3 ms)\n", p99d,
           p99f > 0 ? p99d / p99f : 0, p99f);
    /* what the daemon spends on status: its CPU while asked, less its CPU meanwhile (camera,
     * previews, events) as measured while the echo server was asked instead */
    double busy = ra.cpu_status - ra.cpu_floor * seconds / floor_s;
    printf("feslad CPU: %.2f s while asked status, %.2f s while idle (per second alike); "
           "%.1f us per status request\n", ra.cpu_status, ra.cpu_floor,
           d_lat.n ? busy / (double)d_lat.n * 1e6 : 0);
    printf("slow subscribers read %ld messages in all (each 5/s at most)\n", total);
    printf("feslad RSS (MB), every %d s:", ns > 20 ? ns / 20 : 1);
    for (int i = 0; i < ns; i += ns > 20 ? ns / 20 : 1)
        printf(" %.1f", rss[i] / 1024.0);
    if (ns >= 4)
        printf("\nRSS growth over the second half: %+.1f MB (%.1f -> %.1f)\n",
               (rss[ns - 1] - rss[ns / 2]) / 1024.0, rss[ns / 2] / 1024.0, rss[ns - 1] / 1024.0);
    ask("{\"id\":4,\"cmd\":\"acquire.stop\"}", 10000);
    kill(pid, SIGTERM);
    waitpid(pid, NULL, 0);
    char cmd[300];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
    if (system(cmd))
        fprintf(stderr, "load: could not remove %s\n", dir);
    free(rss), free(slow), free(got), free(floor_lat.v), free(d_lat.v);
    zmq_ctx_term(ctx);
    return 0;
}
