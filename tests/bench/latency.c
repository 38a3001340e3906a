/* tests/bench/latency — how promptly a real feslad --sim answers, while its camera streams.
 *
 * Starts feslad on temporary ipc:// endpoints with the simulated instrument, its EM-CCD
 * streaming 512x512 frames at 100 fps to an HDF5 file (the sim camera's readout shortened to
 * 8 ms, as in crop mode, so that 100 fps full frames are possible), and measures:
 *   - command round trip (status), one client, and 20 clients at once;
 *   - cut trigger latency: from sending `cut` to the wave's start on the stage (as the daemon
 *     reports it, CLOCK_MONOTONIC, comparable across processes), for a cut whose plan is cached
 *     (its dry run came first, as in normal use), and from the request's arrival in the daemon;
 *     the first gate-on follows the start by the plan's own approach time, reported apart;
 *   - frames written and dropped while all of this ran.
 * Goals: trigger p99 <= 2 ms, status p99 <= 5 ms with 20 clients.
 *
 *   latency [FESLAD] [--cuts N]       (FESLAD default: build-release/daemon/feslad)
 */
#include "simd.h"

#include <jansson.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

static char cmd_ep[512], dir[256];
static void *ctx;

static int64_t mono_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double pct(double *v, int n, double p)
{
    qsort(v, n, sizeof *v, cmp);
    int i = (int)(p * (n - 1) + 0.5);
    return v[i];
}

static void *dealer(void)
{
    void *s = zmq_socket(ctx, ZMQ_DEALER);
    int z = 0;
    zmq_setsockopt(s, ZMQ_LINGER, &z, sizeof z);
    zmq_connect(s, cmd_ep);
    return s;
}

/* Send a request and wait for its reply (NULL after 30 s). */
static json_t *call(void *s, const char *cmd, json_t *args)
{
    static _Thread_local unsigned id;
    json_t *req = json_pack("{sIssso}", "id", (json_int_t)++id, "cmd", cmd, "args",
                            args ? args : json_object());
    char *text = json_dumps(req, JSON_COMPACT);
    json_decref(req);
    zmq_send(s, text, strlen(text), 0);
    free(text);
    for (;;) {
        zmq_pollitem_t it = {s, 0, ZMQ_POLLIN, 0};
        if (zmq_poll(&it, 1, 30000) <= 0)
            return NULL;
        char buf[1 << 16];
        int n = zmq_recv(s, buf, sizeof buf - 1, 0);
        if (n < 0)
            return NULL;
        buf[n < (int)sizeof buf - 1 ? n : (int)sizeof buf - 1] = 0;
        json_t *r = json_loads(buf, 0, NULL);
        if (r && json_integer_value(json_object_get(r, "id")) == id)
            return r;
        json_decref(r);
    }
}

#define PER_CLIENT 200
static double many[20 * PER_CLIENT];

static void *client(void *arg)
{
    int k = (int)(intptr_t)arg;
    void *s = dealer();
    for (int i = 0; i < PER_CLIENT; i++) {
        int64_t t0 = mono_ns();
        json_t *r = call(s, "status", NULL);
        many[k * PER_CLIENT + i] = (mono_ns() - t0) * 1e-6;
        json_decref(r);
    }
    zmq_close(s);
    return NULL;
}

int main(int argc, char **argv)
{
    const char *feslad = "build-release/daemon/feslad";
    int ncuts = 50;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--cuts") && i + 1 < argc)
            ncuts = atoi(argv[++i]);
        else
            feslad = argv[i];
    }
    snprintf(dir, sizeof dir, "/tmp/fesla-latency-XXXXXX");
    if (!mkdtemp(dir))
        return 1;
    char ev_ep[512], log[512];
    snprintf(cmd_ep, sizeof cmd_ep, "ipc://%s/command", dir);
    snprintf(ev_ep, sizeof ev_ep, "ipc://%s/events", dir);
    pid_t pid = simd_spawn(feslad, dir, cmd_ep, ev_ep, log, sizeof log);
    if (pid < 0) {
        perror(feslad);
        return 1;
    }
    ctx = zmq_ctx_new();
    void *s = dealer();
    json_t *r = NULL;
    for (int i = 0; i < 100 && !r; i++)
        r = call(s, "hello", NULL);
    if (!r) {
        fprintf(stderr, "feslad did not answer (log: %s)\n", log);
        return 1;
    }
    json_decref(r);

    /* one client, idle instrument */
    enum { N1 = 2000 };
    static double one[N1];
    for (int i = 0; i < N1; i++) {
        int64_t t0 = mono_ns();
        json_decref(call(s, "status", NULL));
        one[i] = (mono_ns() - t0) * 1e-6;
    }
    double one50 = pct(one, N1, 0.5), one99 = pct(one, N1, 0.99);

    /* the camera streams 512x512 at 100 fps to disk from here on */
    r = call(s, "acquire.start", json_pack("{sssfsf}", "path", "bench.h5", "interval_s", 0.01,
                                           "exposure_ms", 5.0));
    if (!r || !json_is_true(json_object_get(r, "ok"))) {
        fprintf(stderr, "acquire.start failed: %s\n", r ? json_dumps(r, 0) : "no reply");
        return 1;
    }
    json_decref(r);
    sleep(1);
    pthread_t th[20];
    for (int k = 0; k < 20; k++)
        pthread_create(&th[k], NULL, client, (void *)(intptr_t)k);
    for (int k = 0; k < 20; k++)
        pthread_join(th[k], NULL);
    double m50 = pct(many, 20 * PER_CLIENT, 0.5), m99 = pct(many, 20 * PER_CLIENT, 0.99);

    /* cuts: the arc of Figure 1E, its plan cached by a dry run */
    json_t *pat = json_pack("{sssfsfsfsf}", "type", "arc", "radius", 4.5, "start_deg", -135.0,
                            "span_deg", 90.0, "height", 6.0);
    json_t *anchor = json_pack("{s[fff]}", "stage", 100.0, 100.0, 100.0);
    json_decref(call(s, "arm", json_pack("{sf}", "seconds", 600.0)));
    json_decref(call(s, "plan", json_pack("{sOsO}", "pattern", pat, "anchor", anchor)));
    double *trig = calloc(ncuts, sizeof *trig), *srv = calloc(ncuts, sizeof *srv);
    double first_gate = 0;
    int ok = 0;
    for (int i = 0; i < ncuts; i++) {
        int64_t t0 = mono_ns();
        r = call(s, "cut", json_pack("{sOsO}", "pattern", pat, "anchor", anchor));
        json_t *res = r ? json_object_get(r, "result") : NULL;
        if (!res || strcmp(json_string_value(json_object_get(res, "status")), "done")) {
            fprintf(stderr, "cut %d: %s\n", i, r ? json_dumps(r, 0) : "no reply");
            json_decref(r);
            continue;
        }
        int64_t start = json_integer_value(json_object_get(res, "t_start_monotonic_ns"));
        trig[ok] = (start - t0) * 1e-6;
        srv[ok] = json_number_value(json_object_get(res, "latency_ms"));
        first_gate = json_number_value(json_object_get(json_object_get(res, "planned"), "first_gate_s"));
        ok++;
        json_decref(r);
        usleep(20000);
    }
    r = call(s, "acquire.stop", NULL);
    json_t *res = r ? json_object_get(r, "result") : NULL;
    long long frames = json_integer_value(json_object_get(res, "frames"));
    long long drops = json_integer_value(json_object_get(res, "drops"));
    double elapsed = json_number_value(json_object_get(res, "elapsed_s"));
    json_decref(r);
    json_decref(call(s, "disarm", NULL));

    double t50 = ok ? pct(trig, ok, 0.5) : -1, t99 = ok ? pct(trig, ok, 0.99) : -1;
    double s50 = ok ? pct(srv, ok, 0.5) : -1, s99 = ok ? pct(srv, ok, 0.99) : -1;
    printf("status round trip, 1 client, idle         p50 %6.3f ms  p99 %6.3f ms  (%d)\n", one50,
           one99, N1);
    printf("status round trip, 20 clients, streaming  p50 %6.3f ms  p99 %6.3f ms  (%d)\n", m50, m99,
           20 * PER_CLIENT);
    printf("cut sent -> wave start (client clock)      p50 %6.3f ms  p99 %6.3f ms  (%d cuts)\n",
           t50, t99, ok);
    printf("cut received -> wave start (daemon)        p50 %6.3f ms  p99 %6.3f ms\n", s50, s99);
    printf("first gate-on after the start (the plan's approach): %.2f ms\n", first_gate * 1e3);
    printf("camera: %lld frames written, %lld dropped in %.1f s (512x512 at 100 fps to HDF5)\n",
           frames, drops, elapsed);
    printf("{\"status_p50_ms\": %.4f, \"status_p99_ms\": %.4f, \"status20_p50_ms\": %.4f, "
           "\"status20_p99_ms\": %.4f, \"trigger_p50_ms\": %.4f, \"trigger_p99_ms\": %.4f, "
           "\"frames\": %lld, \"drops\": %lld}\n",
           one50, one99, m50, m99, t50, t99, frames, drops);
    zmq_close(s);
    kill(pid, SIGTERM);
    int st;
    waitpid(pid, &st, 0);
    zmq_ctx_term(ctx);
    char rm[600];
    snprintf(rm, sizeof rm, "rm -rf '%s'", dir);
    if (system(rm))
        return 1;
    return WIFEXITED(st) && WEXITSTATUS(st) == 0 ? 0 : 1;
}
