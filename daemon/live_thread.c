/* live_thread.c — the live thread: reads the camera itself, or takes the frames an
 * acquisition offers, and makes `live` events of them (live.h).
 *
 * Threads: the camera thread of an acquisition calls tap_frame (a copy into the triple
 * buffer's back slot, never a wait); the live thread does the rest; the control thread sets
 * the settings and hands the camera over and back (under mu) and reads the messages.
 */
#include "live.h"

#include "acquire.h"
#include "clock.h"
#include "live_image.h"
#include "trail.h"

#include <math.h>
#include <pthread.h>
#include <semaphore.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

#define FRESH 4
#define QUIET_MS 3000 /* a camera of our own silent this long has failed */

struct live {
    void *sock;
    struct fesla_camera *cam;
    const struct trail *trail;
    pthread_t thread;
    pthread_mutex_t mu;             /* guards everything down to why[] */
    pthread_cond_t cv;
    int quit, own, release, failed;
    char why[320];
    struct live_settings set;
    int acq_roi[4], acq_bin;        /* the running acquisition's frames (tap begin) */
    atomic_int on;
    atomic_llong min_gap_ns, last_ns; /* the rate: frames closer than this are not taken */
    /* triple buffer: the camera thread writes back, the live thread reads front */
    uint16_t *buf[3];
    struct acq_frame hdr[3];
    int back;
    atomic_int mid;
    size_t cap;
    sem_t wake;
    uint16_t *own_px, *binned;
    uint8_t *px8;
    int sensor_w, sensor_h, quiet_ms;
    atomic_int orphan;              /* freed: the acquisition's tap end() frees the memory */
    atomic_llong sent, dropped;
    struct acq_tap tap;
};

void live_msg_free(struct live_msg *m)
{
    if (m)
        free(m->text);
    free(m);
}

void live_stamp(struct live_msg *m, uint64_t seq, double t)
{
    char s[LIVE_STAMP_W + 1];
    snprintf(s, sizeof s, "%-*llu", LIVE_STAMP_W, (unsigned long long)seq);
    memcpy(m->text + m->seq_at, s, LIVE_STAMP_W);
    snprintf(s, sizeof s, "%-*.6f", LIVE_STAMP_W, t);
    memcpy(m->text + m->t_at, s, LIVE_STAMP_W);
}

/* ---- camera thread (an acquisition's) -------------------------------------------------------- */

/* Is a frame exposed at t_ns due, at the requested rate? (Claims it if so.) */
static int due(struct live *l, int64_t t_ns)
{
    int64_t last = atomic_load(&l->last_ns);
    if (last && t_ns - last < atomic_load(&l->min_gap_ns) && t_ns >= last)
        return 0;
    atomic_store(&l->last_ns, t_ns);
    return 1;
}

static void tap_frame(void *ctx, const struct acq_frame *f)
{
    struct live *l = ctx;
    size_t npx = (size_t)f->width * f->height;
    if (!atomic_load(&l->on) || npx > l->cap || !due(l, f->t_start_ns))
        return;
    memcpy(l->buf[l->back], f->px, npx * sizeof *f->px);
    l->hdr[l->back] = *f;
    l->hdr[l->back].px = l->buf[l->back];
    int prev = atomic_exchange(&l->mid, l->back | FRESH);
    if (prev & FRESH)
        atomic_fetch_add(&l->dropped, 1); /* replaced before the live thread took it */
    l->back = prev & 3;
    sem_post(&l->wake);
}

static void tap_begin(void *ctx, const struct store_info *info, const double setpoint_um[3])
{
    (void)setpoint_um;
    struct live *l = ctx;
    pthread_mutex_lock(&l->mu);
    memcpy(l->acq_roi, info->roi, sizeof l->acq_roi);
    l->acq_bin = info->binning;
    pthread_mutex_unlock(&l->mu);
    atomic_store(&l->last_ns, 0);
}

static void free_memory(struct live *l);

static void tap_end(void *ctx)
{
    struct live *l = ctx;
    if (atomic_load(&l->orphan))
        free_memory(l);
}

/* ---- the live thread ---------------------------------------------------------------------- */

/* The event's text: what the frame is, where its pixels lie on the sensor, then the pixels. */
static struct live_msg *encode(struct live *l, const struct acq_frame *f, const struct live_settings *s,
                               const int roi[4], int cbin, const char *source)
{
    int b = live_bin_for(f->width, f->height, s->max_side), w = f->width / b, h = f->height / b;
    size_t n = (size_t)w * h, nbytes = n * (s->bits == 8 ? 1 : 2);
    struct live_msg *m = calloc(1, sizeof *m);
    if (!m || !(m->text = malloc(nbytes / 3 * 4 + 8 + 1024))) {
        live_msg_free(m);
        return NULL;
    }
    live_bin(f->px, f->width, f->height, b, l->binned);
    int lo = 0, hi = 65535;
    const void *data = l->binned;
    if (s->bits == 8) {
        if (s->lo < 0)
            live_window(l->binned, n, 0.001, 0.999, &lo, &hi);
        else
            lo = s->lo, hi = s->hi;
        live_to8(l->binned, n, lo, hi, l->px8);
        data = l->px8;
    }
#if __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
    for (size_t i = 0; s->bits == 16 && i < n; i++)
        l->binned[i] = (uint16_t)(l->binned[i] >> 8 | l->binned[i] << 8);
#endif
    char stage[96] = "null";
    if (isfinite(f->stage_um[0]))
        snprintf(stage, sizeof stage, "[%.4f,%.4f,%.4f]", f->stage_um[0], f->stage_um[1], f->stage_um[2]);
    int k = snprintf(m->text, 1024, "{\"seq\":%*s,\"t\":%*s,", LIVE_STAMP_W, "", LIVE_STAMP_W, "");
    m->seq_at = 7, m->t_at = 7 + LIVE_STAMP_W + 5;
    k += snprintf(m->text + k, 1024 - (size_t)k,
                  "\"index\":%llu,\"t_camera_s\":%.6f,\"t_frame\":%.6f,\"exposure_s\":%.6f,"
                  "\"width\":%d,\"height\":%d,\"step\":%d,\"binning\":%d,\"roi\":[%d,%d,%d,%d],"
                  "\"pixel0\":[%.2f,%.2f],\"stage\":%s,\"source\":\"%s\",\"bits\":%d,"
                  "\"encoding\":\"%s\",\"lo\":%d,\"hi\":%d,\"dropped\":%lld,\"data\":\"",
                  (unsigned long long)f->index, f->t_camera_s, wall_from_mono(f->t_start_ns) * 1e-9,
                  f->exposure_s, w, h, b, cbin, roi[0], roi[1], roi[2], roi[3],
                  roi[0] + (b * cbin - 1) / 2.0, roi[1] + (b * cbin - 1) / 2.0, stage, source,
                  s->bits, s->bits == 8 ? "uint8-base64" : "uint16le-base64", lo, hi,
                  (long long)atomic_load(&l->dropped));
    k += (int)base64_encode(data, nbytes, m->text + k);
    memcpy(m->text + k, "\"}", 3);
    m->len = (size_t)k + 2;
    return m;
}

static void send_frame(struct live *l, const struct acq_frame *f, int mine)
{
    pthread_mutex_lock(&l->mu);
    struct live_settings s = l->set;
    int roi[4] = {0, 0, l->sensor_w, l->sensor_h}, cbin = 1;
    if (!mine)
        memcpy(roi, l->acq_roi, sizeof roi), cbin = l->acq_bin;
    pthread_mutex_unlock(&l->mu);
    struct live_msg *m = encode(l, f, &s, roi, cbin, mine ? "camera" : "acquisition");
    if (m && zmq_send(l->sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m) {
        atomic_fetch_add(&l->sent, 1);
        return;
    }
    live_msg_free(m); /* the control thread is busy: this one is skipped, never waited for */
    atomic_fetch_add(&l->dropped, 1);
}

static void fail(struct live *l, const char *why)
{
    pthread_mutex_lock(&l->mu);
    l->own = 0, l->failed = 1;
    snprintf(l->why, sizeof l->why, "%s", why);
    pthread_cond_broadcast(&l->cv);
    pthread_mutex_unlock(&l->mu);
}

/* One frame from the camera we own (or a timeout). */
static void read_own(struct live *l)
{
    struct fesla_derr e = {0, ""};
    struct fesla_frame f = {.pixels = l->own_px, .capacity = l->cap};
    int rc = l->cam->ops->read_frame(l->cam, &f, 100, &e);
    if (rc == FESLA_E_TIMEOUT) {
        if ((l->quiet_ms += 100) >= QUIET_MS)
            fail(l, "camera: no frame for 3 s");
        return;
    }
    if (rc != FESLA_OK && rc != FESLA_E_OVERRUN) {
        char why[240];
        snprintf(why, sizeof why, "camera: %.200s", e.message);
        fail(l, why);
        return;
    }
    l->quiet_ms = 0;
    if (!isfinite(f.stage_um[0]) && /* a camera that does not know: the motion thread's trail */
        trail_at(l->trail, f.t_start_ns + (int64_t)(f.exposure_s * 0.5e9), 25000000, f.stage_um))
        f.stage_um[0] = f.stage_um[1] = f.stage_um[2] = NAN;
    if (!atomic_load(&l->on) || (size_t)f.width * f.height > l->cap || !due(l, f.t_start_ns))
        return;
    struct acq_frame a = {f.index, f.t_camera_s, f.t_start_ns, f.exposure_s,
                          {f.stage_um[0], f.stage_um[1], f.stage_um[2]}, f.width, f.height, f.pixels};
    send_frame(l, &a, 1);
}

/* The newest frame an acquisition offered, if one comes within 100 ms. */
static void take_offered(struct live *l, int *front)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    ts.tv_nsec += 100000000L;
    if (ts.tv_nsec >= 1000000000L)
        ts.tv_sec++, ts.tv_nsec -= 1000000000L;
    if (sem_timedwait(&l->wake, &ts) && !(atomic_load(&l->mid) & FRESH))
        return;
    if (!(atomic_load(&l->mid) & FRESH))
        return;
    *front = atomic_exchange(&l->mid, *front) & 3;
    send_frame(l, &l->hdr[*front], 0);
}

static void *live_main(void *arg)
{
    struct live *l = arg;
    int front = 2;
    pthread_mutex_lock(&l->mu);
    while (!l->quit) {
        if (l->release) {
            l->own = 0, l->release = 0;
            pthread_cond_broadcast(&l->cv);
        }
        int own = l->own;
        pthread_mutex_unlock(&l->mu);
        if (own)
            read_own(l);
        else
            take_offered(l, &front);
        pthread_mutex_lock(&l->mu);
    }
    pthread_mutex_unlock(&l->mu);
    return NULL;
}

/* ---- control thread ------------------------------------------------------------------------- */

struct live *live_new(void *zctx, const char *endpoint, struct fesla_camera *cam,
                      const struct trail *trail, int sensor_w, int sensor_h)
{
    struct live *l = calloc(1, sizeof *l);
    if (!l)
        return NULL;
    l->cam = cam, l->trail = trail, l->sensor_w = sensor_w, l->sensor_h = sensor_h;
    l->cap = (size_t)sensor_w * sensor_h;
    int ok = 1;
    for (int i = 0; i < 3; i++)
        ok &= (l->buf[i] = malloc(l->cap * 2)) != NULL;
    l->own_px = malloc(l->cap * 2), l->binned = malloc(l->cap * 2), l->px8 = malloc(l->cap);
    l->back = 0;
    atomic_init(&l->mid, 1);
    l->set = (struct live_settings){512, 16, -1, -1, 10};
    l->tap = (struct acq_tap){tap_begin, tap_frame, NULL, NULL, tap_end, l};
    pthread_mutex_init(&l->mu, NULL);
    pthread_cond_init(&l->cv, NULL);
    sem_init(&l->wake, 0, 0);
    l->sock = zmq_socket(zctx, ZMQ_PAIR);
    int hwm = 2, linger = 0; /* images waiting for the control thread: a few, never a queue */
    if (l->sock) {
        zmq_setsockopt(l->sock, ZMQ_SNDHWM, &hwm, sizeof hwm);
        zmq_setsockopt(l->sock, ZMQ_LINGER, &linger, sizeof linger);
    }
    if (!ok || !l->own_px || !l->binned || !l->px8 || !l->sock || zmq_connect(l->sock, endpoint) ||
        pthread_create(&l->thread, NULL, live_main, l)) {
        if (l->sock)
            zmq_close(l->sock);
        l->sock = NULL;
        live_free(l, 0);
        return NULL;
    }
    return l;
}

void live_free(struct live *l, int acquisition_running)
{
    if (!l)
        return;
    atomic_store(&l->on, 0);
    if (l->sock) { /* the thread runs */
        pthread_mutex_lock(&l->mu);
        l->quit = 1;
        pthread_mutex_unlock(&l->mu);
        sem_post(&l->wake);
        pthread_join(l->thread, NULL);
        zmq_close(l->sock);
        l->sock = NULL;
    }
    if (acquisition_running)
        atomic_store(&l->orphan, 1); /* its camera thread may still offer a frame: on is 0 */
    else
        free_memory(l);
}

static void free_memory(struct live *l)
{
    for (int i = 0; i < 3; i++)
        free(l->buf[i]);
    free(l->own_px);
    free(l->binned);
    free(l->px8);
    pthread_mutex_destroy(&l->mu);
    pthread_cond_destroy(&l->cv);
    sem_destroy(&l->wake);
    free(l);
}

const struct acq_tap *live_tap(struct live *l) { return &l->tap; }

void live_set(struct live *l, const struct live_settings *s, int on)
{
    pthread_mutex_lock(&l->mu);
    l->set = *s;
    pthread_mutex_unlock(&l->mu);
    atomic_store(&l->min_gap_ns, (int64_t)(0.9e9 / s->fps)); /* 10 %: camera jitter is no reason to skip */
    atomic_store(&l->on, on);
}

void live_own(struct live *l)
{
    pthread_mutex_lock(&l->mu);
    l->own = 1, l->failed = 0, l->quiet_ms = 0;
    pthread_mutex_unlock(&l->mu);
    atomic_store(&l->last_ns, 0);
    sem_post(&l->wake);
}

void live_release(struct live *l)
{
    pthread_mutex_lock(&l->mu);
    if (l->own) {
        l->release = 1;
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        ts.tv_sec += 5; /* a read blocks 100 ms at most; a driver stuck longer has failed anyway */
        while (l->own && !pthread_cond_timedwait(&l->cv, &l->mu, &ts))
            ;
    }
    pthread_mutex_unlock(&l->mu);
}

int live_failed(struct live *l, char *why, size_t n)
{
    pthread_mutex_lock(&l->mu);
    int f = l->failed;
    if (f)
        snprintf(why, n, "%s", l->why);
    l->failed = 0;
    pthread_mutex_unlock(&l->mu);
    return f;
}

void live_counts(struct live *l, int64_t *sent, int64_t *dropped)
{
    *sent = atomic_load(&l->sent);
    *dropped = atomic_load(&l->dropped);
}
