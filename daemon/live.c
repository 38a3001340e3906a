/* live.c — the live image as the control thread sees it: live.start, live.stop, status.live,
 * and the `live` events (live.h; docs/daemon.md "The live image").
 *
 * Live images are for watching, not for the record: binned to the display size asked for,
 * 8 or 16 bit, at most `fps` a second, while a lease lasts (a viewer that dies stops them by
 * itself). With nothing recording, this subsystem configures and starts the camera and hands
 * it to the live thread; an acquisition or calibration.run that needs the camera takes it
 * back first (instrument.camera_yield), and the live image then comes from the acquisition's
 * frames (its tap) or pauses during a calibration, and resumes on the camera alone after.
 * Control thread.
 */
#include "live.h"
#include "live_image.h"

#include "feslad.h"
#include "log.h"
#include "session.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zmq.h>

#define LIVE_EP "inproc://fesla-live"

struct live_state {
    struct live *l;
    void *sock;
    int on, owning;             /* wanted; the camera is ours (configured, started, handed over) */
    struct live_settings set;
    double exposure_s, em_gain, lease_s;
    int64_t lease_until;
};

static const struct subsystem live_subsystem;

static struct live_state *state(struct daemon *d) { return subsystem_state(d, &live_subsystem); }

static void publish_state(struct daemon *d, const char *st, const char *reason)
{
    json_t *ev = json_pack("{ss}", "state", st);
    if (reason)
        json_object_set_new(ev, "reason", json_string(reason));
    publish(d, "live.state", ev);
}

/* ---- the camera: ours, or given back -------------------------------------------------------- */

static void let_go(struct daemon *d, struct live_state *s)
{
    if (!s->owning)
        return;
    live_release(s->l);
    struct fesla_derr e = {0, ""};
    d->in.camera->ops->stop(d->in.camera, &e);
    s->owning = 0;
}

/* instrument.camera_yield: an acquisition or a calibration is about to use the camera. */
static void yield(void *ctx)
{
    struct daemon *d = ctx;
    struct live_state *s = state(d);
    if (s)
        let_go(d, s);
}

static double min_interval(const struct daemon *d, double exposure_s)
{
    return fmax(exposure_s, d->in.camera_info.readout_s);
}

/* Configure and start the camera for live images and give it to the live thread. */
static int take(struct daemon *d, struct live_state *s, char *err, size_t n)
{
    const struct fesla_camera_info *ci = &d->in.camera_info;
    struct fesla_camera *cam = d->in.camera;
    struct fesla_camera_settings cs = {s->exposure_s, fmax(1 / s->set.fps, min_interval(d, s->exposure_s)),
                                       {0, 0, ci->sensor_width, ci->sensor_height}, 1, s->em_gain,
                                       FESLA_TRIGGER_INTERNAL};
    struct fesla_derr e = {0, ""};
    if (cam->ops->configure(cam, &cs, &e) || cam->ops->start(cam, 0, &e)) {
        snprintf(err, n, "camera: %s", device_message("camera", e.message));
        return -1;
    }
    live_own(s->l);
    s->owning = 1;
    return 0;
}

static const char *source(struct daemon *d, const struct live_state *s)
{
    if (!s->on)
        return "off";
    return s->owning ? "camera" : session_running(d) ? "acquisition" : "paused";
}

static void turn_off(struct daemon *d, struct live_state *s, const char *st, const char *reason)
{
    let_go(d, s);
    live_set(s->l, &s->set, 0);
    s->on = 0;
    log_info("live images %s%s%s", st, reason ? ": " : "", reason ? reason : "");
    publish_state(d, st, reason);
}

/* ---- commands -------------------------------------------------------------------------------- */

struct start_args {
    int64_t max_size, bits;
    double range[2], fps, exposure_ms, em_gain, lease_s;
};

#define A(f) offsetof(struct start_args, f)
enum { SPEC_BITS = 1, SPEC_RANGE, SPEC_FPS, SPEC_EXPOSURE, SPEC_EM_GAIN };
static const struct arg_spec start_spec[] = {
    {"max_size", ARG_INTEGER, A(max_size), 8, 8192, NULL, 0, 0, NULL},
    {"bits", ARG_INTEGER, A(bits), 8, 16, NULL, 0, 0, "must be 8 or 16"},
    {"range", ARG_VECTOR, A(range), 0, 0, NULL, 2, 0, NULL},
    {"fps", ARG_NUMBER, A(fps), 0.1, 100, NULL, 0, 0, NULL},
    {"exposure_ms", ARG_NUMBER, A(exposure_ms), 0, 1e6, NULL, 0, 0, NULL},
    {"em_gain", ARG_NUMBER, A(em_gain), 1, 1e5, NULL, 0, 0, NULL},
    {"lease_s", ARG_NUMBER, A(lease_s), 1, 3600, NULL, 0, 0, NULL},
    {NULL, 0, 0, 0, 0, NULL, 0, 0, NULL},
};
#undef A

/* The arguments, checked against the camera and each other; -1 after replying. */
static int parse_start(struct daemon *d, const struct request *r, struct start_args *a, uint64_t *given)
{
    const struct fesla_camera_info *ci = &d->in.camera_info;
    *a = (struct start_args){512, 16, {-1, -1}, 10,
                             ci->default_exposure_s > 0 ? ci->default_exposure_s * 1e3 : 50,
                             ci->default_em_gain >= 1 ? ci->default_em_gain : 1, 30};
    struct arg_spec spec[sizeof start_spec / sizeof start_spec[0]];
    memcpy(spec, start_spec, sizeof spec);
    spec[SPEC_EXPOSURE].lo = ci->min_exposure_s * 1e3; /* the camera's own limits */
    spec[SPEC_EM_GAIN].hi = ci->max_em_gain >= 1 ? ci->max_em_gain : 1;
    if (args_parse(r, spec, a, given))
        return -1;
    if (a->bits != 8 && a->bits != 16)
        return arg_bad(r, "bits", json_object_get(r->args, "bits"), "must be 8 or 16");
    json_t *jr = json_object_get(r->args, "range");
    if (jr && (a->bits != 8 || !(a->range[0] >= 0 && a->range[1] > a->range[0] && a->range[1] <= 65535)))
        return arg_bad(r, "range", jr, a->bits != 8 ? "only with bits 8 (16 bits are the counts)"
                                                    : "must be [lo, hi] counts, 0 <= lo < hi <= 65535");
    if (session_running(d) && (*given & (1u << SPEC_EXPOSURE | 1u << SPEC_EM_GAIN))) {
        const char *f = *given & (1u << SPEC_EXPOSURE) ? "exposure_ms" : "em_gain";
        return arg_bad(r, f, json_object_get(r->args, f),
                       "the running acquisition sets the camera: leave it out, or acquire.stop first");
    }
    double fastest = 1 / min_interval(d, a->exposure_ms * 1e-3);
    if (!session_running(d) && a->fps > fastest * 1.000001) {
        char p[160];
        snprintf(p, sizeof p, "at most %.4g with exposure_ms %.4g (the camera's exposure and readout)",
                 fastest, a->exposure_ms);
        return arg_bad(r, "fps", json_object_get(r->args, "fps"), p);
    }
    return 0;
}

static json_t *describe(struct daemon *d, const struct live_state *s)
{
    int w = d->in.camera_info.sensor_width, h = d->in.camera_info.sensor_height;
    int b = live_bin_for(w, h, s->set.max_side);
    int64_t sent, dropped;
    live_counts(s->l, &sent, &dropped);
    double bytes = (double)(w / b) * (h / b) * (s->set.bits / 8);
    json_t *o = json_pack("{sbsssisisisisfsfsfsfsIsIsf}", "on", s->on, "source", source(d, s),
                          "max_size", s->set.max_side, "bits", s->set.bits, "width", w / b, "height",
                          h / b, "fps", s->set.fps, "exposure_ms", s->exposure_s * 1e3, "em_gain",
                          s->em_gain, "lease_s", s->lease_s, "sent", (json_int_t)sent, "dropped",
                          (json_int_t)dropped, "mb_s", bytes * 4 / 3 * s->set.fps / 1e6);
    json_object_set_new(o, "lease_remaining_s", json_real(fmax(0, (s->lease_until - fesla_now_ns()) * 1e-9)));
    if (s->set.bits == 8)
        json_object_set_new(o, "range", s->set.lo < 0 ? json_string("auto") : json_pack("[ii]", s->set.lo, s->set.hi));
    return o;
}

static void cmd_live_start(struct daemon *d, struct request *r)
{
    struct live_state *s = state(d);
    struct start_args a;
    uint64_t given;
    if (!d->in.camera || !s || !s->l)
        return (void)reply_error(r, "device_error", NULL, "live.start: no [camera] is configured");
    if (parse_start(d, r, &a, &given) || r->dry) {
        if (r->dry)
            reply_ok(r, json_pack("{sb}", "on", 0));
        return;
    }
    struct live_settings set = {(int)a.max_size, (int)a.bits, (int)a.range[0], (int)a.range[1], a.fps};
    int camera_change = a.exposure_ms * 1e-3 != s->exposure_s || a.em_gain != s->em_gain ||
                        a.fps != s->set.fps;
    if (s->owning && camera_change)
        let_go(d, s); /* taken again below with the new settings */
    int was_on = s->on;
    s->set = set, s->exposure_s = a.exposure_ms * 1e-3, s->em_gain = a.em_gain, s->lease_s = a.lease_s;
    s->lease_until = fesla_now_ns() + (int64_t)(a.lease_s * 1e9);
    live_set(s->l, &set, 1);
    s->on = 1;
    char err[320];
    if (!s->owning && !session_running(d) && !d->in.camera_claimed && take(d, s, err, sizeof err)) {
        turn_off(d, s, "failed", err);
        return (void)reply_error(r, "device_error", NULL, "live.start: %s", err);
    }
    if (!was_on) {
        log_info("live images on: at most %d px, %d bit, %.3g fps (%s)", set.max_side, set.bits,
                 set.fps, source(d, s));
        publish_state(d, "started", NULL);
    }
    reply_ok(r, describe(d, s));
}

static void cmd_live_stop(struct daemon *d, struct request *r)
{
    struct live_state *s = state(d);
    if (arg_known(r, (const char *const[]){NULL}))
        return;
    if (!s || !s->l) /* no camera: never on */
        return (void)reply_ok(r, json_pack("{sbsb}", "on", 0, "was_on", 0));
    int was = s->on;
    if (was && !r->dry)
        turn_off(d, s, "stopped", "live.stop");
    json_t *o = describe(d, s);
    json_object_set_new(o, "was_on", json_boolean(was));
    reply_ok(r, o);
}

/* ---- events and upkeep ----------------------------------------------------------------------- */

static void on_live(struct daemon *d, void *ctx)
{
    struct live_state *s = ctx;
    struct live_msg *m;
    while (zmq_recv(s->sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m) {
        if (s->on) {
            live_stamp(m, bus_next_seq(&d->bus), wall_ns() * 1e-9);
            bus_publish_text(&d->bus, "live", m->text, m->len);
        }
        live_msg_free(m);
    }
}

static void live_tick(struct daemon *d, void *st)
{
    struct live_state *s = st;
    char why[300];
    if (!s->l) /* no camera */
        return;
    if (live_failed(s->l, why, sizeof why)) {
        s->owning = 0; /* the thread let go; the camera is stopped below */
        struct fesla_derr e = {0, ""};
        d->in.camera->ops->stop(d->in.camera, &e);
        if (s->on)
            turn_off(d, s, "failed", why);
    }
    if (!s->on)
        return;
    if (fesla_now_ns() > s->lease_until) {
        turn_off(d, s, "stopped", "the lease ran out (live.start again to renew it)");
        return;
    }
    if (!s->owning && !session_running(d) && !d->in.camera_claimed && take(d, s, why, sizeof why))
        turn_off(d, s, "failed", why);
}

static void live_status(struct daemon *d, void *st, json_t *o)
{
    struct live_state *s = st;
    json_object_set_new(o, "live", s->on ? describe(d, s) : json_null());
}

static int live_start(struct daemon *d, void **st, char *err, size_t n)
{
    struct live_state *s = calloc(1, sizeof *s);
    if (!s) {
        snprintf(err, n, "live: out of memory");
        return -1;
    }
    *st = s;
    if (!d->in.camera)
        return 0; /* live.start says why not */
    const struct fesla_camera_info *ci = &d->in.camera_info;
    int hwm = 2, linger = 0; /* with the thread's 2: a handful of images in flight at most */
    if ((s->sock = zmq_socket(d->zctx, ZMQ_PAIR))) {
        zmq_setsockopt(s->sock, ZMQ_RCVHWM, &hwm, sizeof hwm);
        zmq_setsockopt(s->sock, ZMQ_LINGER, &linger, sizeof linger);
    }
    if (!s->sock || zmq_bind(s->sock, LIVE_EP) ||
        !(s->l = live_new(d->zctx, LIVE_EP, d->in.camera, &d->in.trail, ci->sensor_width,
                          ci->sensor_height))) {
        snprintf(err, n, "live: cannot start its thread");
        if (s->sock)
            zmq_close(s->sock);
        free(s);
        *st = NULL;
        return -1;
    }
    s->set = (struct live_settings){512, 16, -1, -1, 10};
    daemon_watch(d, s->sock, -1, on_live, s);
    session_add_tap(d, live_tap(s->l));
    d->in.camera_yield = yield, d->in.camera_yield_ctx = d;
    return 0;
}

static void live_stop(struct daemon *d, void *st)
{
    struct live_state *s = st;
    if (s->l) {
        let_go(d, s);
        live_set(s->l, &s->set, 0);
        d->in.camera_yield = NULL;
        session_remove_tap(d, live_tap(s->l));
        live_free(s->l, session_running(d));
        daemon_unwatch(d, s->sock, -1);
        on_live(d, s); /* frees what is left */
        zmq_close(s->sock);
    }
    free(s);
}

static const struct command commands[] = {
    {"live.start", ROLE_OPERATOR, cmd_live_start}, /* live images (renews the lease) */
    {"live.stop", ROLE_OPERATOR, cmd_live_stop},
    {NULL, 0, NULL},
};

static const struct subsystem live_subsystem = {
    .name = "live",
    .order = 36, /* after the acquisitions, whose tap it sets */
    .commands = commands,
    .start = live_start,
    .tick = live_tick,
    .status = live_status,
    .stop = live_stop,
};
FESLAD_SUBSYSTEM(live_subsystem)
