/* acquire.c — the camera and writer threads of an acquisition (see acquire.h). */
#include "acquire.h"

#include "log.h"

#include <hdf5.h>
#include "motion.h"

#include <errno.h>
#include <stdarg.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <time.h>
#include <zmq.h>

#define FLUSH_NS 1000000000LL /* at least once a second */
#define RECENT 8192           /* frames remembered for filing cuts */
#define HEADROOM (4 << 20)    /* kept free for the file's closing metadata */

struct slot {
    uint64_t index;
    double t_camera_s;
    int64_t t_start_ns;       /* CLOCK_MONOTONIC */
    double exposure_s;
    double stage_um[3];
    int width, height;
    uint16_t px[];
};

void acq_msg_free(struct acq_msg *m)
{
    if (!m)
        return;
    free(m->gate_runs);
    free(m->pattern);
    free(m->reason);
    free(m->model_check);
    free(m->trace);
    free(m->outline);
    free(m->json);
    free(m->pixels);
    free(m);
}

static void sleep_us(int us)
{
    struct timespec ts = {0, us * 1000L};
    nanosleep(&ts, NULL);
}

static void set_error(struct acquisition *q, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void set_error(struct acquisition *q, const char *fmt, ...)
{
    int zero = 0;
    if (!atomic_compare_exchange_strong(&q->failed, &zero, 1))
        return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(q->error, sizeof q->error, fmt, ap);
    va_end(ap);
    atomic_store(&q->stop, 1);
}

/* ---- the camera thread ------------------------------------------------------------------------ */

/* The stage at t from the trail. During a cut the trail is the recorder's trace, read every few
 * milliseconds: a frame may end before the samples of its middle have been read, so wait for
 * them (up to 250 ms) rather than call the position unknown. NaN only where there is a hole. */
static void stage_at(const struct trail *tr, int64_t t, double out[3])
{
    for (int waited = 0; trail_at(tr, t, 25000000, out); waited++) {
        if (waited >= 250 || !trail_behind(tr, t)) {
            out[0] = out[1] = out[2] = NAN;
            return;
        }
        sleep_us(1000);
    }
}

static void *camera_main(void *arg)
{
    struct acquisition *q = arg;
    struct fesla_camera *cam = q->in->camera;
    struct fesla_derr e = {0, ""};
    uint16_t *scratch = malloc(q->frame_px * sizeof *scratch);
    int64_t t0 = fesla_now_ns(), last = -1, heard = t0;
    /* a camera silent for two frame periods and a second more has stopped: measured on the
     * clock, not by counting reads (a camera that hangs makes each read last longer) */
    int64_t limit_ns = (int64_t)((2 * q->a.cam.interval_s + 1) * 1e9);
    if (!scratch || cam->ops->start(cam, q->a.frames, &e)) {
        set_error(q, "camera: %s", scratch ? device_message("camera", e.message) : "out of memory");
        free(scratch);
        atomic_store(&q->cam_done, 1);
        return NULL;
    }
    atomic_store(&q->t_start_ns, t0);
    while (!atomic_load(&q->stop)) {
        if (q->a.frames > 0 && last + 1 >= q->a.frames)
            break;
        if (q->a.duration_s > 0 && fesla_now_ns() - t0 >= (int64_t)(q->a.duration_s * 1e9))
            break;
        struct slot *s = ring_reserve(&q->ring);
        if (!s && !q->a.drop) { /* overflow = block: wait for room, the camera buffers */
            sleep_us(200);
            continue;
        }
        struct fesla_frame f = {.pixels = s ? s->px : scratch, .capacity = q->frame_px};
        int rc = cam->ops->read_frame(cam, &f, 100, &e);
        if (rc == FESLA_E_TIMEOUT) {
            int64_t quiet = fesla_now_ns() - heard;
            if (quiet >= limit_ns) {
                set_error(q, "camera: no frame for %.0f ms (2 x interval + 1 s): %s", quiet * 1e-6,
                          device_message("camera", e.message));
                break;
            }
            continue;
        }
        if (rc != FESLA_OK && rc != FESLA_E_OVERRUN) {
            set_error(q, "camera: %s", device_message("camera", e.message));
            break;
        }
        heard = fesla_now_ns();
        if (!isfinite(f.stage_um[0])) /* a camera that does not know: the motion thread's trail */
            stage_at(&q->in->trail, f.t_start_ns + (int64_t)(f.exposure_s * 0.5e9), f.stage_um);
        if (last >= 0 && (int64_t)f.index > last + 1)
            atomic_fetch_add(&q->drops_device, (int64_t)f.index - last - 1);
        last = (int64_t)f.index;
        if (!s) {
            atomic_fetch_add(&q->drops_ring, 1);
            continue;
        }
        s->index = f.index;
        s->t_camera_s = f.t_camera_s;
        s->t_start_ns = f.t_start_ns;
        s->exposure_s = f.exposure_s;
        memcpy(s->stage_um, f.stage_um, sizeof s->stage_um);
        s->width = f.width, s->height = f.height;
        ring_commit(&q->ring);
        atomic_fetch_add(&q->frames_read, 1);
        /* the taps (tracker, live image) copy what they want or drop the frame: never a wait */
        const struct acq_frame af = {s->index, s->t_camera_s, s->t_start_ns, s->exposure_s,
                                     {s->stage_um[0], s->stage_um[1], s->stage_um[2]},
                                     s->width, s->height, s->px};
        for (int k = 0; k < q->a.ntaps; k++)
            q->a.taps[k]->frame(q->a.taps[k]->ctx, &af);
    }
    cam->ops->stop(cam, &e);
    free(scratch);
    atomic_store(&q->cam_done, 1);
    return NULL;
}

/* ---- the writer thread ------------------------------------------------------------------------ */

struct span {
    int kind;
    uint32_t id;
    int64_t t0, t1;
    double (*runs)[2];
    size_t nruns;
};

struct recent {
    int64_t index, t0, t1;
};

struct writer {
    struct acquisition *q;
    void *sock;
    struct span *spans;
    size_t nspans;
    struct acq_msg **cuts;          /* waiting for the frames after them */
    size_t ncuts;
    struct recent recent[RECENT];
    size_t nrecent;                 /* total frames written */
    int64_t last_preview;
};

static void on_timeline(struct writer *w, struct acq_msg *m)
{
    for (size_t i = 0; i < w->nspans; i++)
        if (w->spans[i].kind == m->kind && w->spans[i].id == m->id) {
            w->spans[i].t1 = m->t1_ns; /* it closes */
            return;
        }
    struct span *s = realloc(w->spans, (w->nspans + 1) * sizeof *s);
    if (!s)
        return;
    w->spans = s;
    s[w->nspans++] = (struct span){m->kind, m->id, m->t0_ns, m->t1_ns, m->gate_runs, m->nruns};
    m->gate_runs = NULL; /* the span has them now */
}

static uint32_t flags_for(const struct writer *w, int64_t t0, int64_t t1)
{
    uint32_t f = 0;
    for (size_t i = 0; i < w->nspans; i++) {
        const struct span *s = &w->spans[i];
        if (s->t0 > t1 || s->t1 < t0)
            continue;
        f |= FRAME_STAGE_MOVING;
        if (s->kind != SPAN_CUT)
            continue;
        f |= FRAME_CUT_ACTIVE;
        for (size_t r = 0; r < s->nruns; r++) {
            int64_t a = s->t0 + (int64_t)(s->runs[r][0] * 1e9);
            int64_t b = s->t0 + (int64_t)(s->runs[r][1] * 1e9);
            if (b > s->t1)
                b = s->t1; /* the beam stopped with the cut */
            if (a <= t1 && b >= t0)
                f |= FRAME_BEAM_ON;
        }
    }
    return f;
}

/* File a cut with the first and last frame whose exposure overlaps it. */
static void file_cut(struct writer *w, struct acq_msg *m)
{
    struct acquisition *q = w->q;
    int64_t first = -1, last = -1;
    size_t have = w->nrecent < RECENT ? w->nrecent : RECENT;
    for (size_t k = 0; k < have; k++) {
        const struct recent *r = &w->recent[(w->nrecent - have + k) % RECENT];
        if (r->t1 >= m->t0_ns && r->t0 <= m->t1_ns) {
            if (first < 0)
                first = r->index;
            last = r->index;
        }
    }
    m->cut.frame_first = first;
    m->cut.frame_last = last;
    m->cut.pattern_json = m->pattern;
    m->cut.reason = m->reason;
    m->cut.model_check_json = m->model_check;
    m->cut.trace = (const double(*)[6])m->trace;
    m->cut.outline = (const float(*)[2])m->outline;
    m->cut.noutline = m->noutline;
    char err[512];
    if (!atomic_load(&q->failed) && q->a.ops->cut(q->st, &m->cut, err, sizeof err))
        set_error(q, "%s", err);
    /* tell the control thread which frames it spans (for clients' lists); skipped, never
     * waited for, when the control thread is busy: the file has it anyway. A running cut's
     * row is not yet the cut's: its frames are told when it is filed for good. */
    struct acq_msg *back = m->cut.running ? NULL : calloc(1, sizeof *back);
    if (back) {
        *back = (struct acq_msg){.type = ACQ_CUT_FILED, .id = m->cut.id, .t0_ns = first, .t1_ns = last};
        if (zmq_send(w->sock, &back, sizeof back, ZMQ_DONTWAIT) != (int)sizeof back)
            acq_msg_free(back);
    }
}

static void file_due_cuts(struct writer *w, int64_t exposure_start, int all)
{
    size_t k = 0;
    for (size_t i = 0; i < w->ncuts; i++) {
        if (all || w->cuts[i]->t1_ns < exposure_start) {
            file_cut(w, w->cuts[i]);
            acq_msg_free(w->cuts[i]);
        } else {
            w->cuts[k++] = w->cuts[i];
        }
    }
    w->ncuts = k;
}

static void preview(struct writer *w, const struct slot *s)
{
    double hz = w->q->a.preview_hz;
    int64_t now = fesla_now_ns();
    if (hz <= 0 || now - w->last_preview < (int64_t)(1e9 / hz))
        return;
    w->last_preview = now;
    int step = 1;
    while (s->width / step > 128 || s->height / step > 128)
        step++;
    int pw = s->width / step, ph = s->height / step;
    struct acq_msg *m = calloc(1, sizeof *m);
    if (!m || !(m->pixels = malloc((size_t)pw * ph * sizeof *m->pixels))) {
        acq_msg_free(m);
        return;
    }
    for (int y = 0; y < ph; y++)
        for (int x = 0; x < pw; x++)
            m->pixels[y * pw + x] = s->px[(size_t)y * step * s->width + (size_t)x * step];
    m->type = ACQ_PREVIEW;
    m->index = s->index, m->t_camera_s = s->t_camera_s;
    m->width = pw, m->height = ph, m->step = step;
    if (zmq_send(w->sock, &m, sizeof m, ZMQ_DONTWAIT) != (int)sizeof m)
        acq_msg_free(m); /* the control thread is busy: this preview is skipped, never waited for */
}

/* A full disk found by a failed write leaves HDF5 unable to close its file properly; so the
 * writer stops one frame early instead, with room left for a clean close. Both the free space
 * and the process's file-size limit count. */
static int room_for(struct acquisition *q, size_t bytes)
{
    char dir[4096];
    snprintf(dir, sizeof dir, "%s", q->a.path);
    char *slash = strrchr(dir, '/');
    if (slash)
        *slash = 0;
    struct statvfs v;
    double need = (double)bytes + HEADROOM;
    if (statvfs(dir[0] ? dir : "/", &v) == 0 && (double)v.f_bavail * v.f_frsize < need) {
        set_error(q, "disk full: %.1f MB left in %s, a frame needs %.1f MB with the file's headroom",
                  (double)v.f_bavail * v.f_frsize / 1e6, dir, need / 1e6);
        return 0;
    }
    struct rlimit rl;
    struct stat st;
    if (getrlimit(RLIMIT_FSIZE, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY &&
        stat(q->a.path, &st) == 0 && (double)st.st_size + need > (double)rl.rlim_cur) {
        set_error(q, "file size limit reached: %.1f MB of %.1f MB (RLIMIT_FSIZE)",
                  st.st_size / 1e6, (double)rl.rlim_cur / 1e6);
        return 0;
    }
    return 1;
}

static void write_frame(struct writer *w, const struct slot *s)
{
    struct acquisition *q = w->q;
    int64_t t0 = s->t_start_ns, t1 = t0 + (int64_t)(s->exposure_s * 1e9);
    file_due_cuts(w, t0, 0);
    struct store_frame f = {s->index, s->t_camera_s, wall_from_mono(t0),
                            {s->stage_um[0], s->stage_um[1], s->stage_um[2]}, flags_for(w, t0, t1),
                            s->px};
    char err[512];
    if (atomic_load(&q->failed) || !room_for(q, (size_t)s->width * s->height * 2))
        return;
    if (q->a.ops->frame(q->st, &f, err, sizeof err)) {
        set_error(q, "%s", err);
        return;
    }
    w->recent[w->nrecent % RECENT] = (struct recent){(int64_t)s->index, t0, t1};
    w->nrecent++;
    atomic_fetch_add(&q->frames_written, 1);
    atomic_fetch_add(&q->bytes_written, (int64_t)s->width * s->height * 2);
    preview(w, s);
}

/* A tap's rows (tracks) into the store; at the end, a moment for the frames it still has. */
static void file_tap_rows(struct writer *w, const struct acq_tap *tap, int last)
{
    struct acquisition *q = w->q;
    struct store_track rows[64];
    char err[512];
    int64_t until = fesla_now_ns() + 200000000LL;
    for (;;) {
        size_t n = tap->rows(tap->ctx, rows, 64);
        if (n && !atomic_load(&q->failed) && q->a.ops->track(q->st, rows, n, err, sizeof err))
            set_error(q, "%s", err);
        if (n == 64)
            continue;
        if (!last || !tap->pending(tap->ctx) || fesla_now_ns() > until)
            return;
        sleep_us(1000);
    }
}

static void file_tracks(struct writer *w, int last)
{
    for (int k = 0; k < w->q->a.ntaps; k++)
        if (w->q->a.taps[k]->rows)
            file_tap_rows(w, w->q->a.taps[k], last);
}

static void *writer_main(void *arg)
{
    struct writer w = {.q = arg};
    struct acquisition *q = w.q;
    w.sock = q->sock; /* connected before the thread started: nothing sent to it is lost */
    H5Eset_auto2(H5E_DEFAULT, NULL, NULL); /* HDF5 errors are reported, not printed */
    int64_t last_flush = fesla_now_ns();
    char err[512];
    for (;;) {
        int busy = 0;
        struct acq_msg *m;
        while (zmq_recv(w.sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m) {
            busy = 1;
            if (m->type == ACQ_TIMELINE) {
                on_timeline(&w, m);
                acq_msg_free(m);
            } else if (m->type == ACQ_CUT && m->now) { /* a running cut: on disk at once */
                file_cut(&w, m);
                acq_msg_free(m);
                if (!atomic_load(&q->failed) && q->a.ops->flush(q->st, err, sizeof err))
                    set_error(q, "%s", err);
            } else if (m->type == ACQ_CUT) {
                struct acq_msg **c = realloc(w.cuts, (w.ncuts + 1) * sizeof *c);
                if (c) {
                    w.cuts = c;
                    w.cuts[w.ncuts++] = m;
                } else {
                    acq_msg_free(m);
                }
            } else if (m->type == ACQ_EVENT) {
                if (!atomic_load(&q->failed) &&
                    q->a.ops->event(q->st, m->t_ns, m->topic, m->json, err, sizeof err))
                    set_error(q, "%s", err);
                acq_msg_free(m);
            } else {
                acq_msg_free(m);
            }
        }
        struct slot *s;
        for (int k = 0; k < 64 && (s = ring_peek(&q->ring)); k++) {
            write_frame(&w, s);
            ring_release(&q->ring);
            busy = 1;
        }
        file_tracks(&w, 0);
        int64_t now = fesla_now_ns();
        if (!atomic_load(&q->failed) && now - last_flush >= FLUSH_NS) {
            if (q->a.ops->flush(q->st, err, sizeof err))
                set_error(q, "%s", err);
            last_flush = now;
        }
        if (atomic_load(&q->cam_done) && !ring_peek(&q->ring))
            break;
        if (!busy) {
            zmq_pollitem_t it = {w.sock, 0, ZMQ_POLLIN, 0};
            zmq_poll(&it, 1, 2);
        }
    }
    file_due_cuts(&w, 0, 1);
    file_tracks(&w, 1);
    /* late messages (the last events of the run) */
    struct acq_msg *m;
    while (zmq_recv(w.sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m) {
        if (m->type == ACQ_EVENT && !atomic_load(&q->failed))
            q->a.ops->event(q->st, m->t_ns, m->topic, m->json, err, sizeof err);
        else if (m->type == ACQ_CUT && !atomic_load(&q->failed))
            file_cut(&w, m);
        acq_msg_free(m);
    }
    if (q->a.ops->close(q->st, &q->file_bytes, err, sizeof err))
        set_error(q, "%s", err);
    q->st = NULL;
    for (size_t i = 0; i < w.nspans; i++)
        free(w.spans[i].runs);
    free(w.spans);
    free(w.cuts);
    atomic_store(&q->writer_done, 1); /* the socket stays open: acquisition_join drains it */
    return NULL;
}

int acquisition_start(struct acquisition *q, void *zctx, const char *endpoint,
                      struct instrument *in, const struct acq_args *a,
                      const struct store_info *info, char *err, size_t n)
{
    memset(q, 0, sizeof *q);
    q->a = *a;
    q->in = in;
    q->info = *info;
    q->zctx = zctx;
    q->frame_px = (size_t)info->width * info->height;
    struct fesla_derr e = {0, ""};
    if (in->camera->ops->configure(in->camera, &a->cam, &e)) {
        snprintf(err, n, "camera: %s", device_message("camera", e.message));
        return -1;
    }
    size_t slot = (sizeof(struct slot) + q->frame_px * 2 + 63) / 64 * 64;
    if (ring_init(&q->ring, (size_t)a->ring_frames, slot)) {
        snprintf(err, n, "out of memory for a ring of %d frames of %zu bytes", a->ring_frames, slot);
        return -1;
    }
    if (a->ops->open(&q->st, a->path, info, err, n)) {
        ring_free(&q->ring);
        return -1;
    }
    q->sock = zmq_socket(zctx, ZMQ_PAIR);
    zmq_connect(q->sock, endpoint);
    if (pthread_create(&q->writer_thread, NULL, writer_main, q)) {
        zmq_close(q->sock);
        int64_t b;
        a->ops->close(q->st, &b, err, n);
        ring_free(&q->ring);
        snprintf(err, n, "cannot start the writer thread");
        return -1;
    }
    if (pthread_create(&q->cam_thread, NULL, camera_main, q)) {
        atomic_store(&q->cam_done, 1);
        pthread_join(q->writer_thread, NULL);
        ring_free(&q->ring);
        snprintf(err, n, "cannot start the camera thread");
        return -1;
    }
    return 0;
}

void acquisition_join(struct acquisition *q)
{
    pthread_join(q->cam_thread, NULL);
    pthread_join(q->writer_thread, NULL);
    /* what the control thread sent after the writer's last look: its socket is ours now */
    struct acq_msg *m;
    while (zmq_recv(q->sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m)
        acq_msg_free(m);
    zmq_close(q->sock);
    ring_free(&q->ring);
}
