/* tracker.c — the tracker as the control thread sees it: `track` events, status.track, and the
 * recent results that phase triggers predict from (tracker.h).
 *
 * It starts the tracker thread (track_thread.c), gives its frame tap to the acquisitions
 * (session.h), and turns every struct track_msg the thread sends into a `track` event. It keeps
 * the last KEEP of them for tracker_latest()/tracker_before(). Control thread.
 */
#include "tracker.h"

#include "feslad.h"
#include "log.h"
#include "session.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <zmq.h>

#define TRACK_EP "inproc://fesla-tracker"
#define KEEP 1024

struct tracking {
    struct tracker *t;
    void *sock;
    struct track_msg *keep[KEEP];
    int head, n;
    uint64_t frames, found[TRACK_TARGETS];
    double spot_ms_sum, spot_ms_max, fit_ms_max;
    int gen;
    int64_t last_arrival_ns;   /* when the newest result came */
    struct job_listener jobs;  /* the stage moves: frames exposed meanwhile stay out of the record */
};

static const struct subsystem tracker_subsystem;

static struct tracking *state(struct daemon *d) { return subsystem_state(d, &tracker_subsystem); }

static json_t *num(double v) { return isfinite(v) ? json_real(v) : json_null(); }

static json_t *point_json(const struct track_point *p)
{
    if (!p->found)
        return json_pack("{sbsb}", "found", 0, "moving", p->moving);
    return json_pack("{sbsbsososososo}", "found", 1, "moving", p->moving, "position",
                     json_pack("[ooo]", num(p->p[0]), num(p->p[1]), num(p->p[2])), "velocity",
                     json_pack("[oo]", num(p->vel[0]), num(p->vel[1])), "anchor",
                     json_pack("[ooo]", num(p->anchor[0]), num(p->anchor[1]), num(p->anchor[2])),
                     "pixel", json_pack("[oo]", num(p->u), num(p->v)), "signal", num(p->signal));
}

static json_t *osc_json(const struct track_msg *m)
{
    if (!m->have_fit)
        return json_pack("{sbss}", "valid", 0, "reason", "no fit yet");
    const struct osc_fit *f = &m->osc;
    json_t *o = json_pack("{sbsososososo}", "valid", f->valid, "amplitude_um", num(f->amplitude_um),
                          "period_s", num(f->period_s), "phase_deg", num(osc_phase(f, m->t)),
                          "center_um", num(f->c), "residual_um", num(f->resid_um));
    if (!f->valid)
        json_object_set_new(o, "reason", json_string(f->why));
    return o;
}

static json_t *msg_json(const struct track_msg *m)
{
    return json_pack("{sIsfsosososf}", "frame", (json_int_t)m->frame, "t_frame", m->t_unix_ns * 1e-9,
                     "posterior", point_json(&m->pt[TRACK_POSTERIOR]), "anterior",
                     point_json(&m->pt[TRACK_ANTERIOR]), "oscillation", osc_json(m), "track_ms",
                     m->spot_ms + m->fit_ms);
}

static void keep(struct tracking *s, struct track_msg *m)
{
    if (m->gen != s->gen) { /* a new acquisition: the old results go */
        for (int i = 0; i < s->n; i++)
            free(s->keep[(s->head + KEEP - 1 - i) % KEEP]);
        s->n = 0, s->gen = m->gen;
        s->frames = s->found[0] = s->found[1] = 0;
        s->spot_ms_sum = s->spot_ms_max = s->fit_ms_max = 0;
    }
    if (s->n == KEEP)
        free(s->keep[s->head]);
    else
        s->n++;
    s->keep[s->head] = m;
    s->head = (s->head + 1) % KEEP;
    s->frames++;
    for (int k = 0; k < TRACK_TARGETS; k++)
        s->found[k] += m->pt[k].found;
    s->spot_ms_sum += m->spot_ms;
    s->spot_ms_max = fmax(s->spot_ms_max, m->spot_ms);
    s->fit_ms_max = fmax(s->fit_ms_max, m->fit_ms);
}

static void on_tracker(struct daemon *d, void *ctx)
{
    struct tracking *s = ctx;
    struct track_msg *m;
    while (zmq_recv(s->sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m) {
        if (m->gen != tracker_gen(s->t)) { /* from an acquisition that has ended */
            free(m);
            continue;
        }
        keep(s, m);
        s->last_arrival_ns = fesla_now_ns();
        publish(d, "track", msg_json(m));
    }
}

const struct track_msg *tracker_latest(struct daemon *d)
{
    struct tracking *s = state(d);
    if (!s || !s->n || s->gen != tracker_gen(s->t) || !session_running(d))
        return NULL;
    return s->keep[(s->head + KEEP - 1) % KEEP];
}

const struct track_msg *tracker_before(struct daemon *d, double t)
{
    struct tracking *s = state(d);
    if (!s || s->gen != tracker_gen(s->t))
        return NULL;
    for (int i = 0; i < s->n; i++) {
        const struct track_msg *m = s->keep[(s->head + KEEP - 1 - i) % KEEP];
        if (m->t <= t)
            return m;
    }
    return NULL;
}

double tracker_quiet_s(struct daemon *d)
{
    struct tracking *s = state(d);
    return s && s->last_arrival_ns ? (fesla_now_ns() - s->last_arrival_ns) * 1e-9 : INFINITY;
}

double tracker_interval_s(struct daemon *d)
{
    struct tracking *s = state(d);
    return s && session_running(d) ? tracker_run_interval(s->t) : 0;
}

static void tracker_status(struct daemon *d, void *st, json_t *o)
{
    struct tracking *s = st;
    const struct track_msg *m = tracker_latest(d);
    json_t *t = json_pack("{sbsIsIsIsIsosfsf}", "active", session_running(d), "frames",
                          (json_int_t)s->frames, "found_posterior", (json_int_t)s->found[0],
                          "found_anterior", (json_int_t)s->found[1], "dropped",
                          (json_int_t)(m ? m->dropped : 0), "spot_ms_mean",
                          num(s->frames ? s->spot_ms_sum / s->frames : NAN), "spot_ms_max",
                          s->spot_ms_max, "fit_ms_max", s->fit_ms_max);
    json_object_set_new(t, "latest", m ? msg_json(m) : json_null());
    json_object_set_new(o, "track", t);
}

/* A move moves at once; a cut from its wave's start (a triggered one is held still before). */
static void job_submitted(void *ctx, struct daemon *d, const struct job *j)
{
    (void)d;
    if (j->kind != JOB_CUT)
        tracker_motion(((struct tracking *)ctx)->t, 1, fesla_now_ns());
}

static void job_started(void *ctx, struct daemon *d, const struct job *j)
{
    (void)d;
    tracker_motion(((struct tracking *)ctx)->t, 1, j->t_start_ns);
}

static void job_finished(void *ctx, struct daemon *d, const struct job *j)
{
    (void)d, (void)j; /* and a little for the stage to settle */
    tracker_motion(((struct tracking *)ctx)->t, 0, fesla_now_ns() + 50000000LL);
}

static int tracker_start(struct daemon *d, void **st, char *err, size_t n)
{
    struct tracking *s = calloc(1, sizeof *s);
    struct osc_limits lim;
    osc_limits_default(&lim);
    if (!s || !(s->sock = zmq_socket(d->zctx, ZMQ_PAIR)) || zmq_bind(s->sock, TRACK_EP) ||
        !(s->t = tracker_new(d->zctx, TRACK_EP, &d->cal, &lim))) {
        snprintf(err, n, "tracker: cannot start its thread");
        if (s && s->sock)
            zmq_close(s->sock);
        free(s);
        return -1;
    }
    daemon_watch(d, s->sock, -1, on_tracker, s);
    session_add_tap(d, tracker_tap(s->t));
    s->jobs = (struct job_listener){s, job_submitted, job_started, job_finished, NULL};
    jobs_listen(d, &s->jobs);
    *st = s;
    return 0;
}

static void tracker_stop(struct daemon *d, void *st)
{
    struct tracking *s = st;
    session_remove_tap(d, tracker_tap(s->t));
    jobs_unlisten(d, &s->jobs);
    tracker_free(s->t, session_running(d));
    daemon_unwatch(d, s->sock, -1);
    struct track_msg *m;
    while (zmq_recv(s->sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m)
        free(m);
    zmq_close(s->sock);
    for (int i = 0; i < s->n; i++)
        free(s->keep[(s->head + KEEP - 1 - i) % KEEP]);
    free(s);
}

static const struct subsystem tracker_subsystem = {
    .name = "tracker",
    .order = 35, /* after the acquisitions, whose tap it sets */
    .start = tracker_start,
    .status = tracker_status,
    .stop = tracker_stop,
};
FESLAD_SUBSYSTEM(tracker_subsystem)
