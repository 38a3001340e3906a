/* track_thread.c — the tracker thread and its frame tap (see tracker.h).
 *
 * Threads: the camera thread calls tap_frame (copies the frame into the triple buffer's back
 * slot, publishes it, never waits); the tracker thread takes the newest published frame and
 * works on it; the writer thread pulls /tracks rows (tap_rows, an SPSC ring); the control
 * thread calls begin/end around an acquisition (under run_mu, which the tracker thread holds
 * while it works on a frame) and reads the messages.
 */
#include "tracker.h"

#include "acquire.h"
#include "calibration.h"
#include "clock.h"
#include "track_spot.h"

#include <math.h>
#include <pthread.h>
#include <semaphore.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <zmq.h>

#define FRESH 4
#define ROWS 4096             /* /tracks rows waiting for the writer */
#define HIST 8192             /* positions kept per centrosome */
#define SEARCH_UM 3.0         /* a centrosome is looked for this far from where it was */
#define LOST_S 1.0            /* not seen for this long: searched for in the whole frame */
#define VEL_S 1.0             /* velocities: a line through this much of the record */
#define MIN_SNR 8.0

struct hist {
    double t[HIST], x[HIST], y[HIST];
    int n, head;              /* ring: n entries ending before head */
};

struct tracker {
    struct calibration cal;
    struct osc_limits lim;
    /* triple buffer: camera thread writes back, tracker reads front, mid is exchanged */
    uint16_t *buf[3];
    struct acq_frame hdr[3];
    int hgen[3];
    size_t cap;
    int back, front;
    atomic_int mid;
    atomic_int gen;           /* acquisitions begun */
    atomic_llong offered, done, dropped;
    sem_t wake;
    /* rows for the writer */
    struct store_track rows[ROWS];
    atomic_size_t rhead, rtail;
    /* the run, set by begin() under run_mu */
    pthread_mutex_t run_mu;
    struct store_info info;
    double ref[3];            /* the sample frame's origin: the setpoint at the run's start */
    /* tracker thread */
    struct hist h[TRACK_TARGETS];
    double last_seen[TRACK_TARGETS], last_uv[TRACK_TARGETS][2];
    double period_hint, last_search, last_search_frame;
    int run_gen;
    void *sock;
    pthread_t thread;
    int thread_up;
    atomic_int quit, free_on_end;
    atomic_llong busy_from, busy_to;  /* the stage's last motion, CLOCK_MONOTONIC */
    struct acq_tap tap;
};

/* ---- camera thread ----------------------------------------------------------------------- */

static void tap_frame(void *ctx, const struct acq_frame *f)
{
    struct tracker *t = ctx;
    size_t npx = (size_t)f->width * f->height;
    if (npx > t->cap || !t->buf[t->back]) {
        atomic_fetch_add(&t->dropped, 1);
        return;
    }
    memcpy(t->buf[t->back], f->px, npx * sizeof *f->px);
    t->hdr[t->back] = *f;
    t->hdr[t->back].px = t->buf[t->back];
    t->hgen[t->back] = atomic_load(&t->gen);
    int prev = atomic_exchange(&t->mid, t->back | FRESH);
    if (prev & FRESH)
        atomic_fetch_add(&t->dropped, 1); /* replaced before the tracker took it */
    else
        atomic_fetch_add(&t->offered, 1);
    t->back = prev & 3;
    sem_post(&t->wake);
}

/* ---- writer thread ----------------------------------------------------------------------- */

static size_t tap_rows(void *ctx, struct store_track *out, size_t max)
{
    struct tracker *t = ctx;
    size_t tail = atomic_load_explicit(&t->rtail, memory_order_relaxed);
    size_t head = atomic_load_explicit(&t->rhead, memory_order_acquire), n = 0;
    for (; tail + n != head && n < max; n++)
        out[n] = t->rows[(tail + n) % ROWS];
    atomic_store_explicit(&t->rtail, tail + n, memory_order_release);
    return n;
}

static int tap_pending(void *ctx)
{
    struct tracker *t = ctx;
    return atomic_load(&t->mid) & FRESH || atomic_load(&t->offered) > atomic_load(&t->done) ||
           atomic_load(&t->rhead) != atomic_load(&t->rtail);
}

static void push_row(struct tracker *t, const struct store_track *r)
{
    size_t head = atomic_load_explicit(&t->rhead, memory_order_relaxed);
    if (head - atomic_load_explicit(&t->rtail, memory_order_acquire) >= ROWS)
        return; /* the writer is behind: /tracks misses the row, the events still have it */
    t->rows[head % ROWS] = *r;
    atomic_store_explicit(&t->rhead, head + 1, memory_order_release);
}

/* ---- control thread ---------------------------------------------------------------------- */

static void tap_begin(void *ctx, const struct store_info *info, const double setpoint[3])
{
    struct tracker *t = ctx;
    pthread_mutex_lock(&t->run_mu);
    size_t npx = (size_t)info->width * info->height;
    if (npx > t->cap) {
        for (int i = 0; i < 3; i++) {
            free(t->buf[i]);
            t->buf[i] = malloc(npx * sizeof *t->buf[i]);
        }
        t->cap = t->buf[0] && t->buf[1] && t->buf[2] ? npx : 0;
    }
    t->info = *info;
    t->info.fesla_version = t->info.config_json = t->info.calibration_json = NULL;
    memcpy(t->ref, setpoint, sizeof t->ref);
    atomic_store(&t->mid, t->front == 0 ? 1 : 0); /* nothing fresh */
    t->back = 3 - t->front - (atomic_load(&t->mid) & 3);
    atomic_store(&t->offered, 0), atomic_store(&t->done, 0), atomic_store(&t->dropped, 0);
    atomic_store(&t->rhead, 0), atomic_store(&t->rtail, 0);
    atomic_fetch_add(&t->gen, 1);
    pthread_mutex_unlock(&t->run_mu);
}

static void tap_end(void *ctx)
{
    struct tracker *t = ctx;
    if (atomic_load(&t->free_on_end)) {
        for (int i = 0; i < 3; i++)
            free(t->buf[i]);
        sem_destroy(&t->wake);
        pthread_mutex_destroy(&t->run_mu);
        free(t);
    }
}

/* ---- tracker thread ---------------------------------------------------------------------- */

static void hist_add(struct hist *h, double t, double x, double y)
{
    if (h->n && t - h->t[(h->head + HIST - 1) % HIST] > 5.0)
        h->n = 0; /* a gap: the record starts again */
    h->t[h->head] = t, h->x[h->head] = x, h->y[h->head] = y;
    h->head = (h->head + 1) % HIST;
    if (h->n < HIST)
        h->n++;
}

/* The last `span` seconds of the record, in order, into t/x/y; how many. */
static int hist_since(const struct hist *h, double from, double *t, double *x, double *y)
{
    int k = 0;
    for (int i = h->n; i > 0; i--) {
        int j = (h->head + HIST - i) % HIST;
        if (h->t[j] < from)
            continue;
        t[k] = h->t[j], x[k] = h->x[j], y[k] = h->y[j], k++;
    }
    return k;
}

/* Least-squares slope of v on t. */
static double slope(const double *t, const double *v, int n)
{
    double mt = 0, mv = 0, stt = 0, stv = 0;
    for (int i = 0; i < n; i++)
        mt += t[i] / n, mv += v[i] / n;
    for (int i = 0; i < n; i++)
        stt += (t[i] - mt) * (t[i] - mt), stv += (t[i] - mt) * (v[i] - mv);
    return stt > 0 ? stv / stt : NAN;
}

/* A fitted spot into the sample frame, through the calibration and the frame's stage. */
static void place(const struct tracker *t, const struct acq_frame *f, const struct spot *s,
                  struct track_point *p)
{
    double b = t->info.binning;
    p->u = t->info.roi[0] + (s->u + 0.5) * b, p->v = t->info.roi[1] + (s->v + 0.5) * b;
    calibration_pixel_anchor(&t->cal, f->stage_um, p->u, p->v, p->anchor);
    calibration_to_sample(&t->cal, t->ref, p->anchor, p->p);
    p->signal = s->amp, p->sigma_um = s->sigma_px * t->cal.um_per_pixel * b;
    p->found = 1;
}

/* Find both centrosomes: near where each was, else in the whole frame (the posterior is the
 * one further along the sample's x). */
static void detect(struct tracker *t, const struct acq_frame *f, double tf, struct track_point *pt)
{
    double pix = t->cal.um_per_pixel * t->info.binning, r = SEARCH_UM / pix;
    int missing = 0;
    for (int k = 0; k < TRACK_TARGETS; k++) {
        struct spot s;
        pt[k].found = 0;
        if (tf - t->last_seen[k] > LOST_S) {
            missing = 1;
            continue;
        }
        double u = t->last_uv[k][0], v = t->last_uv[k][1];
        if (spot_find(f->px, f->width, f->height, (int)(u - r), (int)(v - r), (int)(u + r) + 1,
                      (int)(v + r) + 1, 1, MIN_SNR, &s, 1) == 1) {
            place(t, f, &s, &pt[k]);
            t->last_uv[k][0] = s.u, t->last_uv[k][1] = s.v;
        }
    }
    int tracked = pt[0].found || pt[1].found;
    if (!missing || (tracked && tf - t->last_search_frame < 0.5))
        return; /* the other one (outside the ROI?) is looked for twice a second */
    t->last_search_frame = tf;
    struct spot s[2];
    int n = spot_find(f->px, f->width, f->height, 0, 0, f->width, f->height, 3.0 / pix, MIN_SNR, s, 2);
    struct track_point c[2];
    for (int i = 0; i < n; i++)
        place(t, f, &s[i], &c[i]);
    if (n == 2 && c[1].p[0] > c[0].p[0]) {
        struct track_point tp = c[0];
        c[0] = c[1], c[1] = tp;
        struct spot ts = s[0];
        s[0] = s[1], s[1] = ts;
    }
    for (int i = 0; i < n; i++) {
        int taken = 0; /* a spot already followed is not the other one */
        for (int k = 0; k < TRACK_TARGETS; k++)
            taken |= pt[k].found && hypot(pt[k].p[0] - c[i].p[0], pt[k].p[1] - c[i].p[1]) < 3.0;
        int k = n == 2 ? i : (pt[0].found || tf - t->last_seen[0] <= LOST_S);
        if (taken || pt[k].found)
            continue;
        pt[k] = c[i];
        t->last_uv[k][0] = s[i].u, t->last_uv[k][1] = s[i].v;
    }
}

void tracker_motion(struct tracker *t, int moving, int64_t at_ns)
{
    if (moving) {
        atomic_store(&t->busy_to, INT64_MAX);
        atomic_store(&t->busy_from, at_ns);
    } else {
        atomic_store(&t->busy_to, at_ns);
    }
}

/* Did the stage move during the frame's exposure? */
static int moved(struct tracker *t, const struct acq_frame *f)
{
    int64_t a = f->t_start_ns, b = a + (int64_t)(f->exposure_s * 1e9);
    int64_t from = atomic_load(&t->busy_from), to = atomic_load(&t->busy_to);
    return from && a <= to && b >= from;
}

static void velocities(struct tracker *t, double tf, struct track_point *pt)
{
    static _Thread_local double tt[HIST], xx[HIST], yy[HIST];
    for (int k = 0; k < TRACK_TARGETS; k++) {
        pt[k].vel[0] = pt[k].vel[1] = NAN;
        if (!pt[k].found || pt[k].moving) /* blurred, and placed with a moving stage */
            continue;
        hist_add(&t->h[k], tf, pt[k].p[0], pt[k].p[1]);
        t->last_seen[k] = tf;
        int n = hist_since(&t->h[k], tf - VEL_S, tt, xx, yy);
        if (n >= 3)
            pt[k].vel[0] = slope(tt, xx, n), pt[k].vel[1] = slope(tt, yy, n);
    }
}

/* The posterior's y: a running fit near the last period, a search now and then otherwise. */
static int fit_posterior(struct tracker *t, double tf, struct osc_fit *fit)
{
    static _Thread_local double tt[HIST], xx[HIST], yy[HIST];
    const struct hist *h = &t->h[TRACK_POSTERIOR];
    if (h->n < 16)
        return 0;
    if (t->period_hint <= 0 && tf - t->last_search < 1.0)
        return 0;
    double from = t->period_hint > 0 ? tf - fmax(1.5 * t->period_hint, 10) : tf - 150;
    int n = hist_since(h, from, tt, xx, yy);
    if (t->period_hint <= 0)
        t->last_search = tf;
    if (osc_fit(tt, yy, n, t->period_hint, &t->lim, fit))
        return 0;
    t->period_hint = fit->valid ? fit->period_s : 0;
    return 1;
}

static void file_rows(struct tracker *t, const struct acq_frame *f, const struct track_msg *m)
{
    for (int k = 0; k < TRACK_TARGETS; k++) {
        const struct track_point *p = &m->pt[k];
        int osc = k == TRACK_POSTERIOR && m->have_fit && m->osc.valid;
        struct store_track r = {
            f->index, f->t_camera_s + 0.5 * f->exposure_s, m->t_unix_ns, (uint8_t)k,
            (uint8_t)p->found, (uint8_t)p->moving, p->p[0], p->p[1], p->p[2], p->u, p->v, p->vel[0], p->vel[1],
            p->signal, p->sigma_um, osc ? m->osc.amplitude_um : NAN, osc ? m->osc.period_s : NAN,
            osc ? osc_phase(&m->osc, m->t) : NAN};
        if (!p->found)
            r.x_um = r.y_um = r.z_um = r.u_px = r.v_px = r.signal = r.sigma_um = NAN;
        push_row(t, &r);
    }
}

static void new_run(struct tracker *t, int gen)
{
    memset(t->h, 0, sizeof t->h);
    for (int k = 0; k < TRACK_TARGETS; k++)
        t->last_seen[k] = -INFINITY;
    t->period_hint = 0, t->last_search = t->last_search_frame = -INFINITY;
    t->run_gen = gen;
}

static void work(struct tracker *t, const struct acq_frame *f, int gen)
{
    if (gen != t->run_gen)
        new_run(t, gen);
    int64_t t0 = fesla_now_ns();
    int64_t mid_ns = f->t_start_ns + (int64_t)(f->exposure_s * 0.5e9);
    struct track_msg *m = calloc(1, sizeof *m);
    if (!m)
        return;
    m->frame = f->index, m->gen = gen, m->t = mid_ns * 1e-9, m->t_unix_ns = wall_from_mono(mid_ns);
    for (int k = 0; k < TRACK_TARGETS; k++)
        m->pt[k].vel[0] = m->pt[k].vel[1] = NAN;
    if (isfinite(f->stage_um[0]) && isfinite(f->stage_um[1]))
        detect(t, f, m->t, m->pt); /* a frame whose stage is unknown cannot be placed */
    for (int k = 0; k < TRACK_TARGETS; k++)
        m->pt[k].moving = moved(t, f);
    velocities(t, m->t, m->pt);
    int64_t t1 = fesla_now_ns();
    m->have_fit = m->pt[TRACK_POSTERIOR].found && !m->pt[TRACK_POSTERIOR].moving &&
                  fit_posterior(t, m->t, &m->osc);
    m->spot_ms = (t1 - t0) * 1e-6, m->fit_ms = (fesla_now_ns() - t1) * 1e-6;
    m->dropped = atomic_load(&t->dropped);
    file_rows(t, f, m);
    if (zmq_send(t->sock, &m, sizeof m, ZMQ_DONTWAIT) != (int)sizeof m)
        free(m);
}

static void *tracker_main(void *arg)
{
    struct tracker *t = arg;
    while (!atomic_load(&t->quit)) {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        ts.tv_nsec += 50000000;
        if (ts.tv_nsec >= 1000000000)
            ts.tv_sec++, ts.tv_nsec -= 1000000000;
        sem_timedwait(&t->wake, &ts);
        pthread_mutex_lock(&t->run_mu);
        if (atomic_load(&t->mid) & FRESH) {
            t->front = atomic_exchange(&t->mid, t->front) & 3;
            if (t->hgen[t->front] == atomic_load(&t->gen))
                work(t, &t->hdr[t->front], t->hgen[t->front]);
            atomic_fetch_add(&t->done, 1);
        }
        pthread_mutex_unlock(&t->run_mu);
    }
    return NULL;
}

struct tracker *tracker_new(void *zctx, const char *endpoint, const struct calibration *cal,
                            const struct osc_limits *lim)
{
    struct tracker *t = calloc(1, sizeof *t);
    if (!t)
        return NULL;
    t->cal = *cal, t->lim = *lim;
    t->back = 0, t->front = 1;
    atomic_init(&t->mid, 2);
    sem_init(&t->wake, 0, 0);
    pthread_mutex_init(&t->run_mu, NULL);
    t->tap = (struct acq_tap){tap_begin, tap_frame, tap_rows, tap_pending, tap_end, t};
    t->sock = zmq_socket(zctx, ZMQ_PAIR);
    if (!t->sock || zmq_connect(t->sock, endpoint) || pthread_create(&t->thread, NULL, tracker_main, t)) {
        if (t->sock)
            zmq_close(t->sock);
        sem_destroy(&t->wake);
        pthread_mutex_destroy(&t->run_mu);
        free(t);
        return NULL;
    }
    t->thread_up = 1;
    return t;
}

const struct acq_tap *tracker_tap(struct tracker *t) { return &t->tap; }
int tracker_gen(struct tracker *t) { return atomic_load(&t->gen); }
double tracker_run_interval(struct tracker *t) { return t->info.interval_s; }

void tracker_free(struct tracker *t, int acquisition_running)
{
    atomic_store(&t->quit, 1);
    sem_post(&t->wake);
    pthread_join(t->thread, NULL);
    zmq_close(t->sock);
    if (acquisition_running) {
        atomic_store(&t->free_on_end, 1); /* the writer may still ask for rows */
        return;
    }
    atomic_store(&t->free_on_end, 1);
    tap_end(t);
}
