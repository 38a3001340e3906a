/* session.c — acquisitions as the control thread sees them: acquire.start and acquire.stop,
 * the timeline of motion and cuts it forwards to the writer, the events it files, progress
 * (`acquire` events once a second) and previews (`frame` events), and the end of a run.
 *
 * It hears of moves and cuts as a job listener and of every event as a bus listener, and
 * passes them to the writer thread over an inproc PAIR (acquire.h); nothing calls it by name
 * but the protocol, through session.h. Its state is struct session. Control thread.
 *
 * Run files live inside [daemon] data_dir: a relative path is taken from there (directories
 * created as needed), an absolute one must lie inside it unless allow_any_path, `..` is
 * refused, and an existing file is never replaced unless the request says overwrite.
 */
#include "session.h"

#include "datapath.h"
#include "feslad.h"
#include "fesla-driver-util.h"
#include "live_image.h"
#include "log.h"
#include "outline.h"

#ifndef FESLA_VERSION
#define FESLA_VERSION "0"
#endif

#include <ctype.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zmq.h>

#define ACQ_EP "inproc://fesla-writer"

struct session {
    struct acquisition *acq;   /* the running one, NULL if none */
    void *sock;                /* the control thread's end of the PAIR to the writer */
    uint64_t stop_token;       /* a PENDING_STOP waiting for the file to close, 0 if none */
    char path[4096];
    int64_t next_progress, last_bytes, last_t;
    double mb_s;
    struct job_listener listener; /* moves and cuts, for the timeline and the record */
    const struct acq_tap *taps[ACQ_TAPS]; /* offered every frame (the tracker, the live image) */
    int ntaps;
    uint32_t cut_id;           /* the running cut whose row this run's file has, 0 if none */
    size_t cut_sent;           /* its trace rows the writer took so far */
    int cut_stalled;           /* the writer's queue refused an update: no more until the end,
                                * which then sends every row from cut_sent on */
};

static const struct subsystem session_subsystem;

static struct session *state(struct daemon *d) { return subsystem_state(d, &session_subsystem); }

static int has_suffix(const char *s, const char *suf)
{
    size_t a = strlen(s), b = strlen(suf);
    return a >= b && !strcasecmp(s + a - b, suf);
}

/* The format a file name asks for by its extension: 0 hdf5 (.h5, .hdf5, .hdf), 1 ome-tiff
 * (.ome.tif, .ome.tiff, .tif, .tiff: an OME-TIFF is a TIFF), -1 none (no extension, or a dot
 * before digits, as in run.7), -2 an extension that names no format (run.txt, out.zarr). */
static int format_of(const char *path)
{
    const char *base = strrchr(path, '/');
    base = base ? base + 1 : path;
    if (has_suffix(base, ".h5") || has_suffix(base, ".hdf5") || has_suffix(base, ".hdf"))
        return 0;
    if (has_suffix(base, ".tif") || has_suffix(base, ".tiff"))
        return 1;
    const char *dot = strrchr(base, '.');
    if (!dot || dot == base || !dot[1])
        return -1;
    for (const char *c = dot + 1; *c; c++)
        if (!isalpha((unsigned char)*c))
            return -1;
    return -2;
}

/* The run file's absolute path (datapath.c: inside data_dir, no links, FIFOs or devices on the
 * way, directories made only for a real run), or -1 after replying: a mistake in the path is
 * invalid_argument naming it; only data_dir itself failing is the server's. */
static int resolve_path(struct daemon *d, const struct request *r, const char *given,
                        const struct store_ops *ops, int overwrite, char *out, size_t n)
{
    json_t *v = json_object_get(r->args, "path");
    char name[3100], why[600];
    if (strlen(given) > 3000)
        return arg_bad(r, "path", v, "must be a file name of 1 to 3000 characters");
    snprintf(name, sizeof name, "%s", given);
    /* no extension at all: the format's (parse_start refused the ones that name none) */
    if (format_of(name) < 0 && *name && name[strlen(name) - 1] != '/')
        strncat(name, ops->extension, sizeof name - strlen(name) - 1);
    int flags = (overwrite ? DATAPATH_EXISTING_OK : 0) | (r->dry ? 0 : DATAPATH_CREATE_DIRS) |
                (d->cfg.daemon.allow_any_path ? DATAPATH_ANYWHERE : 0);
    int rc = datapath_resolve(d->cfg.daemon.data_dir, name, flags, out, n, why, sizeof why);
    if (rc == DATAPATH_BAD)
        return arg_bad(r, "path", v, why);
    if (rc) {
        reply_error(r, "storage_error", "path", "path: %s", why);
        return -1;
    }
    if (overwrite && !r->dry && access(out, F_OK) == 0) {
        unlink(out);
        if (ops == &store_tiff) { /* and its sidecar */
            char side[4096];
            snprintf(side, sizeof side, "%s", out);
            char *dot = strstr(side, ".ome.tif"), *slash = strrchr(side, '/');
            if (!dot && (dot = strrchr(side, '.')) && slash && dot < slash)
                dot = NULL; /* as store_tiff.c names it */
            if (dot) {
                strcpy(dot, ".events.jsonl");
                unlink(side);
            }
        }
    }
    return 0;
}

/* ---- acquire.start ------------------------------------------------------------------------- */

struct start_args {
    const char *path;
    int format;
    int64_t frames, binning, ring_frames, compression_level;
    double duration_s, exposure_ms, interval_s, em_gain, preview_hz;
    double roi[4];
    int overflow, overwrite, compression;
};

static const char *const FORMATS[] = {"hdf5", "ome-tiff", NULL};
static const char *const OVERFLOW[] = {"drop", "block", NULL};
static const char *const COMPRESSION[] = {"none", "gzip", NULL};

#define A(f) offsetof(struct start_args, f)
enum { SPEC_FORMAT = 1, SPEC_EXPOSURE = 4, SPEC_ROI = 6, SPEC_EM_GAIN = 8 };
static const struct arg_spec start_spec[] = {
    {"path", ARG_STRING, A(path), 0, 0, NULL, 0, 1, "required: a file name (inside data_dir)"},
    {"format", ARG_CHOICE, A(format), 0, 0, FORMATS, 0, 0, "must be \"hdf5\" or \"ome-tiff\""},
    {"frames", ARG_INTEGER, A(frames), 1, 1e9, NULL, 0, 0, NULL},
    {"duration_s", ARG_NUMBER, A(duration_s), 1e-3, 1e7, NULL, 0, 0, NULL},
    {"exposure_ms", ARG_NUMBER, A(exposure_ms), 0, 1e6, NULL, 0, 0, NULL},
    {"interval_s", ARG_NUMBER, A(interval_s), 1e-4, 1e5, NULL, 0, 0, NULL},
    {"roi", ARG_VECTOR, A(roi), 0, 0, NULL, 4, 0, NULL},
    {"binning", ARG_INTEGER, A(binning), 1, 64, NULL, 0, 0, NULL},
    {"em_gain", ARG_NUMBER, A(em_gain), 1, 1e5, NULL, 0, 0, NULL},
    {"overflow", ARG_CHOICE, A(overflow), 0, 0, OVERFLOW, 0, 0,
     "must be \"drop\" (never block the camera) or \"block\""},
    {"preview_hz", ARG_NUMBER, A(preview_hz), 0, 30, NULL, 0, 0, NULL},
    {"overwrite", ARG_BOOL, A(overwrite), 0, 0, NULL, 0, 0, NULL},
    {"ring_frames", ARG_INTEGER, A(ring_frames), 2, 100000, NULL, 0, 0, NULL},
    {"compression", ARG_CHOICE, A(compression), 0, 0, COMPRESSION, 0, 0,
     "must be \"none\" or \"gzip\" (lossless deflate)"},
    {"compression_level", ARG_INTEGER, A(compression_level), 1, 9, NULL, 0, 0, NULL},
    {NULL, 0, 0, 0, 0, NULL, 0, 0, NULL},
};
#undef A

/* The arguments into the camera's settings and the run's; -1 after replying. */
static int parse_start(struct daemon *d, const struct request *r, struct acq_args *a,
                       int *overwrite, int *deflate)
{
    const struct fesla_camera_info *ci = &d->in.camera_info;
    /* the camera's own defaults (feslad --describe), where it has them */
    struct start_args s = {.exposure_ms = ci->default_exposure_s > 0 ? ci->default_exposure_s * 1e3 : 50,
                           .interval_s = ci->default_interval_s > 0 ? ci->default_interval_s : 0.1,
                           .binning = 1, .em_gain = ci->default_em_gain >= 1 ? ci->default_em_gain : 1,
                           .preview_hz = 2, .compression_level = 1};
    s.roi[2] = ci->sensor_width, s.roi[3] = ci->sensor_height;
    struct arg_spec spec[sizeof start_spec / sizeof start_spec[0]];
    memcpy(spec, start_spec, sizeof spec);
    spec[SPEC_EXPOSURE].lo = ci->min_exposure_s * 1e3; /* the camera's own limits */
    spec[SPEC_EM_GAIN].hi = ci->max_em_gain;
    uint64_t given;
    if (args_parse(r, spec, &s, &given))
        return -1;
    /* the format follows the extension, or it is an error: never a suffix added behind one */
    int by_name = format_of(s.path);
    json_t *jp = json_object_get(r->args, "path");
    if (by_name == -2)
        return arg_bad(r, "path", jp, "its extension names no format: .h5 (hdf5) or .ome.tif (ome-tiff)");
    if (given & (1u << SPEC_FORMAT) && by_name >= 0 && by_name != s.format) {
        char p[160];
        snprintf(p, sizeof p, "does not match the path's extension (%s)", by_name ? "ome-tiff" : "hdf5");
        return arg_bad(r, "format", json_object_get(r->args, "format"), p);
    }
    a->ops = (given & (1u << SPEC_FORMAT) ? s.format : by_name == 1) ? &store_tiff : &store_hdf5;
    if (given & (1u << SPEC_ROI)) {
        json_t *jr = json_object_get(r->args, "roi");
        if (s.roi[0] < 0 || s.roi[1] < 0 || s.roi[2] < 1 || s.roi[3] < 1 ||
            s.roi[0] + s.roi[2] > ci->sensor_width || s.roi[1] + s.roi[3] > ci->sensor_height) {
            char p[96];
            snprintf(p, sizeof p, "must be [x, y, width, height] on the %dx%d sensor",
                     ci->sensor_width, ci->sensor_height);
            return arg_bad(r, "roi", jr, p);
        }
    }
    a->frames = s.frames;
    a->duration_s = s.duration_s;
    a->drop = s.overflow == 0;
    a->preview_hz = s.preview_hz;
    a->ring_frames = (int)s.ring_frames;
    a->cam = (struct fesla_camera_settings){s.exposure_ms * 1e-3, s.interval_s,
                                            {(int)s.roi[0], (int)s.roi[1], (int)s.roi[2], (int)s.roi[3]},
                                            (int)s.binning, s.em_gain, FESLA_TRIGGER_INTERNAL};
    *overwrite = s.overwrite;
    *deflate = s.compression ? (int)s.compression_level : 0;
    if (a->cam.roi[2] / a->cam.binning < 1 || a->cam.roi[3] / a->cam.binning < 1)
        return arg_bad(r, "binning", json_object_get(r->args, "binning"), "leaves no pixel of the ROI");
    /* the ring: a second of frames, at least 16, at most 512 MB */
    size_t frame_bytes = (size_t)(a->cam.roi[2] / a->cam.binning) * (a->cam.roi[3] / a->cam.binning) * 2;
    int want = a->ring_frames > 0 ? a->ring_frames : (int)fmax(16, ceil(1.0 / a->cam.interval_s));
    if ((double)want * frame_bytes > 512e6)
        want = (int)fmax(2, 512e6 / frame_bytes);
    a->ring_frames = want;
    return resolve_path(d, r, s.path, a->ops, *overwrite, a->path, sizeof a->path);
}

static int64_t frames_expected(const struct acq_args *a)
{
    if (a->frames)
        return a->frames;
    return a->duration_s > 0 ? (int64_t)ceil(a->duration_s / a->cam.interval_s) : 0;
}

/* What the run file says about itself, and the acquisition's threads started. */
static int start_run(struct daemon *d, struct session *ss, const struct acq_args *a, int deflate,
                     char *err, size_t n)
{
    const struct fesla_camera_info *ci = &d->in.camera_info;
    int w = a->cam.roi[2] / a->cam.binning, h = a->cam.roi[3] / a->cam.binning;
    json_t *jc = config_to_json(&d->cfg), *jk = calibration_to_json(&d->cal);
    char *config = json_dumps(jc, JSON_COMPACT), *calib = json_dumps(jk, JSON_COMPACT);
    json_decref(jc);
    json_decref(jk);
    struct store_info info = {w, h, {a->cam.roi[0], a->cam.roi[1], a->cam.roi[2], a->cam.roi[3]},
                              a->cam.binning, ci->pixel_um * a->cam.binning, a->cam.exposure_s,
                              a->cam.interval_s, a->cam.em_gain, frames_expected(a), deflate,
                              FESLA_VERSION, config, calib};
    struct acquisition *q = calloc(1, sizeof *q);
    struct acq_args with_taps = *a;
    memcpy(with_taps.taps, ss->taps, sizeof ss->taps);
    with_taps.ntaps = ss->ntaps;
    for (int k = 0; k < ss->ntaps; k++)
        ss->taps[k]->begin(ss->taps[k]->ctx, &info, d->snap.stage.target_um);
    instrument_camera_yield(&d->in); /* the live image lets go of the camera */
    int rc = q ? acquisition_start(q, d->zctx, ACQ_EP, &d->in, &with_taps, &info, err, n) : -1;
    if (!q)
        snprintf(err, n, "out of memory");
    free(config);
    free(calib);
    if (rc) {
        for (int k = 0; k < ss->ntaps; k++)
            ss->taps[k]->end(ss->taps[k]->ctx);
        free(q);
        return -1;
    }
    ss->acq = q;
    ss->cut_id = 0; /* a cut that began before this run is filed when it ends */
    snprintf(ss->path, sizeof ss->path, "%s", a->path);
    ss->next_progress = fesla_now_ns() + 1000000000LL;
    ss->last_bytes = 0;
    ss->last_t = fesla_now_ns();
    ss->mb_s = 0;
    return 0;
}

static json_t *start_result(const struct acq_args *a)
{
    int w = a->cam.roi[2] / a->cam.binning, h = a->cam.roi[3] / a->cam.binning;
    return json_pack("{sssssisisIsfsf}", "path", a->path, "format", a->ops->name, "width", w,
                     "height", h, "frames_expected", (json_int_t)frames_expected(a),
                     "interval_s", a->cam.interval_s, "duration_s",
                     a->frames ? a->frames * a->cam.interval_s : a->duration_s);
}

static void cmd_acquire_start(struct daemon *d, struct request *r)
{
    struct session *ss = state(d);
    if (!d->in.camera) {
        reply_error(r, "device_error", NULL, "acquire.start: no [camera] is configured");
        return;
    }
    if (ss->acq && !r->dry) {
        reply_error(r, "busy", NULL, "acquire.start: an acquisition is running (%s)", ss->path);
        return;
    }
    if (d->in.camera_claimed && !r->dry) {
        reply_error(r, "busy", NULL, "acquire.start: the camera is in use by calibration.run");
        return;
    }
    if (d->sup.fault && !r->dry) {
        reply_error(r, "fault", NULL, "acquire.start: refused in fault (%s)", d->sup.fault_msg);
        return;
    }
    struct acq_args a = {0};
    int overwrite = 0, deflate = 0;
    if (parse_start(d, r, &a, &overwrite, &deflate))
        return;
    json_t *res = start_result(&a);
    if (r->dry) {
        reply_ok(r, res);
        return;
    }
    char err[640] = "";
    if (start_run(d, ss, &a, deflate, err, sizeof err)) {
        json_decref(res);
        /* "camera: binning: ..." is about the argument of that name, when there is one */
        char field[32] = "";
        if (!strncmp(err, "camera: ", 8)) {
            size_t k = strcspn(err + 8, ": ");
            for (int i = 0; start_spec[i].name && k < sizeof field; i++)
                if (strlen(start_spec[i].name) == k && !strncmp(err + 8, start_spec[i].name, k))
                    snprintf(field, sizeof field, "%s", start_spec[i].name);
        }
        reply_error(r, strstr(err, "camera:") ? "invalid_argument" : "device_error", field,
                    "acquire.start: %s", err);
        return;
    }
    log_info("acquiring %dx%d frames every %.3g s to %s (%s)", a.cam.roi[2] / a.cam.binning,
             a.cam.roi[3] / a.cam.binning, a.cam.interval_s, a.path, a.ops->name);
    json_object_del(res, "duration_s");
    json_object_set_new(res, "exposure_s", json_real(a.cam.exposure_s));
    json_object_set_new(res, "ring_frames", json_integer(a.ring_frames));
    publish(d, "acquire", json_pack("{sssssO}", "state", "started", "path", a.path, "settings", res));
    reply_ok(r, res);
    supervisor_publish_state(d, NULL);
}

/* ---- progress, previews and the end of a run ------------------------------------------------ */

static json_t *progress(struct session *ss, const char *state)
{
    struct acquisition *q = ss->acq;
    int64_t t0 = atomic_load(&q->t_start_ns);
    return json_pack("{sssssIsIsIsIsfsfsI}", "state", state, "path", ss->path, "frames",
                     (json_int_t)atomic_load(&q->frames_written),
                     "frames_read", (json_int_t)atomic_load(&q->frames_read),
                     "drops", (json_int_t)(atomic_load(&q->drops_ring) +
                                           atomic_load(&q->drops_device)),
                     "drops_writer", (json_int_t)atomic_load(&q->drops_ring),
                     "mb_s", ss->mb_s, "elapsed_s", t0 ? (fesla_now_ns() - t0) * 1e-9 : 0.0,
                     "bytes", (json_int_t)atomic_load(&q->bytes_written));
}

/* A preview as text: uint16 little-endian in base64, built by hand, so that a preview costs
 * the control thread next to nothing. */
static void publish_preview(struct daemon *d, const struct acq_msg *m)
{
    size_t nb = (size_t)m->width * m->height * 2, k = 0;
    char *ev = malloc((nb + 2) / 3 * 4 + 256);
    if (!ev)
        return;
    k = (size_t)sprintf(ev,
                        "{\"index\":%llu,\"t_camera_s\":%.6f,\"width\":%d,\"height\":%d,"
                        "\"step\":%d,\"encoding\":\"uint16le-base64\",\"seq\":%llu,"
                        "\"t\":%.6f,\"data\":\"",
                        (unsigned long long)m->index, m->t_camera_s, m->width, m->height, m->step,
                        (unsigned long long)bus_next_seq(&d->bus), wall_ns() * 1e-9);
    k += base64_encode(m->pixels, nb, ev + k);
    memcpy(ev + k, "\"}", 3);
    bus_publish_text(&d->bus, "frame", ev, k + 2);
    free(ev);
}

/* What the writer sends back: previews. */
static void on_writer(struct daemon *d, void *ctx)
{
    struct session *ss = ctx;
    struct acq_msg *m;
    while (zmq_recv(ss->sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m) {
        if (m->type == ACQ_PREVIEW)
            publish_preview(d, m);
        else if (m->type == ACQ_CUT_FILED) /* which frames a cut spans, for the clients' lists */
            publish(d, "acquire", json_pack("{sssssIsIsI}", "state", "running", "path", ss->path,
                                            "cut_id", (json_int_t)m->id, "frame_first",
                                            (json_int_t)m->t0_ns, "frame_last", (json_int_t)m->t1_ns));
        acq_msg_free(m);
    }
}

static void finish(struct daemon *d, struct session *ss)
{
    struct acquisition *q = ss->acq;
    acquisition_join(q);
    for (int k = 0; k < q->a.ntaps; k++)
        q->a.taps[k]->end(q->a.taps[k]->ctx);
    on_writer(d, ss); /* the last previews */
    int failed = atomic_load(&q->failed);
    json_t *ev = progress(ss, failed ? "failed" : "done");
    json_object_set_new(ev, "file_bytes", json_integer(q->file_bytes));
    json_object_set_new(ev, "drops_device", json_integer(atomic_load(&q->drops_device)));
    if (failed) {
        json_object_set_new(ev, "reason", json_string(q->error));
        log_error("acquisition stopped: %s (the file is closed and readable: %s)", q->error,
                  ss->path);
    } else {
        log_info("acquisition done: %lld frames, %lld dropped, %s",
                 (long long)atomic_load(&q->frames_written),
                 (long long)(atomic_load(&q->drops_ring) + atomic_load(&q->drops_device)),
                 ss->path);
    }
    ss->acq = NULL;
    free(q);
    struct pending *p = ss->stop_token ? pending_find(&d->pending, ss->stop_token) : NULL;
    if (p) {
        reply_ok(&p->req, json_deep_copy(ev));
        pending_drop(&d->pending, p);
    }
    ss->stop_token = 0;
    publish(d, "acquire", ev);
    supervisor_publish_state(d, NULL);
}

static void session_tick(struct daemon *d, void *st)
{
    struct session *ss = st;
    if (!ss->acq)
        return;
    if (atomic_load(&ss->acq->writer_done)) {
        finish(d, ss);
        return;
    }
    int64_t now = fesla_now_ns();
    if (now >= ss->next_progress) {
        int64_t b = atomic_load(&ss->acq->bytes_written);
        ss->mb_s = (b - ss->last_bytes) / ((now - ss->last_t) * 1e-9) / 1e6;
        ss->last_bytes = b, ss->last_t = now;
        ss->next_progress = now + 1000000000LL;
        publish(d, "acquire", progress(ss, "running"));
    }
}

static void cmd_acquire_stop(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    struct session *ss = state(d);
    if (arg_known(r, known))
        return;
    if (!ss->acq) {
        reply_ok(r, json_pack("{sbss}", "stopped", 0, "message", "no acquisition is running"));
        return;
    }
    if (ss->stop_token) {
        reply_error(r, "busy", NULL, "acquire.stop: already stopping");
        return;
    }
    struct pending *p = pending_new(&d->pending, r, PENDING_STOP);
    if (!p) {
        reply_error(r, "internal", NULL, "acquire.stop: out of memory");
        return;
    }
    ss->stop_token = p->token;
    atomic_store(&ss->acq->stop, 1); /* the reply comes when the file is closed */
}

int session_running(struct daemon *d)
{
    struct session *ss = state(d);
    return ss && ss->acq;
}

int64_t session_frames_written(struct daemon *d)
{
    struct session *ss = state(d);
    return ss && ss->acq ? atomic_load(&ss->acq->frames_written) : 0;
}

void session_request_stop(struct daemon *d)
{
    struct session *ss = state(d);
    if (ss && ss->acq)
        atomic_store(&ss->acq->stop, 1);
}

/* ---- what the run file hears: events, moves and cuts ------------------------------------------ */

/* 0 when the writer has it; otherwise (no run, or its queue full) it is freed. */
static int to_writer(struct session *ss, struct acq_msg *m)
{
    if (ss->acq && zmq_send(ss->sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m)
        return 0;
    acq_msg_free(m);
    return -1;
}

static void on_event(void *ctx, const char *topic, const json_t *ev, const char *text, size_t len)
{
    (void)ev;
    struct session *ss = ctx;
    if (!ss->acq || !strcmp(topic, "frame") || !strcmp(topic, "live"))
        return; /* images: the file has the frames themselves */
    struct acq_msg *m = calloc(1, sizeof *m);
    if (!m)
        return;
    m->type = ACQ_EVENT;
    m->t_ns = wall_ns();
    snprintf(m->topic, sizeof m->topic, "%s", topic);
    m->json = strndup(text, len);
    to_writer(ss, m);
}

/* The gate-on runs of a plan, for the frames' "beam on" flag. */
static void gate_runs(struct acq_msg *m, const struct prepared *P)
{
    for (size_t i = 0; i < P->n;) {
        if (!(P->lines[i] & FESLA_LINE_GATE)) {
            i++;
            continue;
        }
        size_t b = i;
        while (b < P->n && (P->lines[b] & FESLA_LINE_GATE))
            b++;
        double(*runs)[2] = realloc(m->gate_runs, (m->nruns + 1) * sizeof *runs);
        if (!runs)
            break;
        m->gate_runs = runs;
        runs[m->nruns][0] = i / P->opt.rate_hz + P->opt.gate_delay_s;
        runs[m->nruns][1] = b / P->opt.rate_hz + P->opt.gate_delay_s;
        m->nruns++;
        i = b;
    }
}

static void span(struct session *ss, int kind, uint32_t id, int64_t t0, int64_t t1,
                 const struct prepared *P)
{
    struct acq_msg *m = calloc(1, sizeof *m);
    if (!m)
        return;
    m->type = ACQ_TIMELINE;
    m->kind = kind;
    m->id = id;
    m->t0_ns = t0;
    m->t1_ns = t1;
    if (P)
        gate_runs(m, P);
    to_writer(ss, m);
}

/* A cut's row with trace rows to append (the writer copies what it keeps). */
static struct acq_msg *cut_msg(const struct job *j, const double (*rows)[6], size_t n)
{
    struct acq_msg *c = calloc(1, sizeof *c);
    if (!c)
        return NULL;
    c->type = ACQ_CUT;
    c->cut.id = j->cut_id;
    c->cut.frame_first = c->cut.frame_last = -1;
    c->pattern = strdup(j->prep->pattern_json);
    if (n && (c->trace = malloc(n * sizeof *c->trace)))
        memcpy(c->trace, rows, n * sizeof *c->trace);
    c->cut.ntrace = c->trace ? n : 0;
    return c;
}

/* While the cut runs, its row says what a reader finds if the file is closed before the cut
 * ends, or the daemon dies: the cut was interrupted, and its trace so far follows. Filed at
 * once and flushed (`now`); the row is updated in place when the cut ends. Only the fields
 * the motion thread no longer writes are read here. */
static void file_running_cut(struct session *ss, const struct job *j, const double (*rows)[6],
                             size_t n)
{
    struct acq_msg *c = cut_msg(j, rows, n);
    if (!c)
        return;
    c->now = 1;
    c->cut.running = 1;
    c->t0_ns = j->t_start_ns;
    c->t1_ns = INT64_MAX;
    c->cut.t_start_ns = j->t_start_unix_ns;
    c->cut.status = "interrupted";
    c->cut.pulses = (uint64_t)atomic_load(&j->pulses_so_far);
    c->cut.pulses_counted = -1;
    c->reason = strdup("the record ends here: the run file closed (acquire.stop, a camera lost) "
                       "or the daemon died while the cut was running");
    c->cut.model_rms_um = c->cut.model_max_um = NAN;
    size_t rows_sent = c->cut.ntrace;
    if (to_writer(ss, c) == 0)
        ss->cut_sent += rows_sent;
    else /* a later update would leave a hole in the trace: the final row brings the rest */
        ss->cut_stalled = 1;
}

static void file_cut(struct session *ss, const struct job *j)
{
    size_t sent = ss->cut_id == j->cut_id && ss->cut_sent <= j->ntrace ? ss->cut_sent : 0;
    struct acq_msg *c = cut_msg(j, (const double(*)[6])j->trace, j->ntrace);
    ss->cut_id = 0;
    if (!c)
        return;
    c->cut.trace_from = sent;
    c->t0_ns = j->t_start_ns;
    c->t1_ns = j->t_end_ns;
    c->cut.t_start_ns = j->t_start_unix_ns;
    c->cut.t_end_ns = j->t_end_unix_ns;
    c->cut.status = cut_status_name(j->status);
    c->cut.pulses = (uint64_t)j->measured.pulses;
    c->cut.pulses_counted = j->pulses_counted;
    c->cut.err_p99_um = j->measured.err_p99_um;
    c->cut.err_max_um = j->measured.err_max_um;
    c->cut.coverage = j->measured.coverage;
    /* the reason, and where trace and picker differ, that too */
    if (asprintf(&c->reason, "%s%s%s", j->reason, j->reason[0] && j->pulses_note[0] ? "; " : "",
                 j->pulses_note) < 0)
        c->reason = NULL;
    model_check_record(&j->check, &c->cut.model_rms_um, &c->cut.model_max_um, &c->cut.model_drift,
                       &c->model_check);
    if (c->trace) /* for the OME-TIFF's regions of interest */
        c->noutline = cut_outline(&j->prep->cal, j->prep->from, (const double(*)[6])c->trace,
                                  c->cut.ntrace, 1500, &c->outline);
    to_writer(ss, c);
}

static void job_submitted(void *ctx, struct daemon *d, const struct job *j)
{
    (void)d;
    if (j->kind == JOB_MOVE)
        span(ctx, SPAN_MOVE, (uint32_t)j->token, fesla_now_ns(), INT64_MAX, NULL);
}

static void job_started(void *ctx, struct daemon *d, const struct job *j)
{
    (void)d;
    struct session *ss = ctx;
    if (j->kind != JOB_CUT)
        return;
    span(ctx, SPAN_CUT, j->cut_id, j->t_start_ns, INT64_MAX, j->prep);
    if (!ss->acq)
        return;
    ss->cut_id = j->cut_id;
    ss->cut_sent = 0;
    ss->cut_stalled = 0;
    file_running_cut(ss, j, NULL, 0);
}

static void job_progress(void *ctx, struct daemon *d, const struct job *j, const double (*rows)[6],
                         size_t n)
{
    (void)d;
    struct session *ss = ctx;
    if (ss->acq && j->kind == JOB_CUT && ss->cut_id == j->cut_id && !ss->cut_stalled)
        file_running_cut(ss, j, rows, n);
}

static void job_finished(void *ctx, struct daemon *d, const struct job *j)
{
    (void)d;
    if (j->kind == JOB_MOVE) {
        span(ctx, SPAN_MOVE, (uint32_t)j->token, fesla_now_ns(), fesla_now_ns(), NULL);
    } else if (j->kind == JOB_CUT && j->t_start_ns) {
        span(ctx, SPAN_CUT, j->cut_id, 0, j->t_end_ns, NULL);
        file_cut(ctx, j);
    }
}

/* ---- the subsystem ------------------------------------------------------------------------- */

int session_add_tap(struct daemon *d, const struct acq_tap *tap)
{
    struct session *ss = state(d);
    if (!ss || ss->ntaps == ACQ_TAPS)
        return -1;
    ss->taps[ss->ntaps++] = tap;
    return 0;
}

void session_remove_tap(struct daemon *d, const struct acq_tap *tap)
{
    struct session *ss = state(d);
    for (int k = 0; ss && k < ss->ntaps; k++)
        if (ss->taps[k] == tap) {
            memmove(&ss->taps[k], &ss->taps[k + 1], (size_t)(ss->ntaps - k - 1) * sizeof *ss->taps);
            ss->ntaps--;
            return;
        }
}

static void session_status(struct daemon *d, void *st, json_t *o)
{
    (void)d;
    struct session *ss = st;
    json_object_set_new(o, "acquisition", ss->acq ? progress(ss, "running") : json_null());
}

static const char *session_state(struct daemon *d, void *st)
{
    (void)d;
    return ((struct session *)st)->acq ? "acquiring" : NULL;
}

static int session_start(struct daemon *d, void **st, char *err, size_t n)
{
    struct session *ss = calloc(1, sizeof *ss);
    if (!ss || !(ss->sock = zmq_socket(d->zctx, ZMQ_PAIR)) || zmq_bind(ss->sock, ACQ_EP)) {
        snprintf(err, n, "acquisitions: cannot make the writer's socket");
        if (ss && ss->sock)
            zmq_close(ss->sock);
        free(ss);
        return -1;
    }
    daemon_watch(d, ss->sock, -1, on_writer, ss);
    bus_listen(&d->bus, on_event, ss);
    ss->listener = (struct job_listener){ss, job_submitted, job_started, job_finished, job_progress};
    jobs_listen(d, &ss->listener);
    *st = ss;
    return 0;
}

/* The daemon is stopping: the run file is closed with everything up to now. */
static void session_stop(struct daemon *d, void *st)
{
    struct session *ss = st;
    if (ss->acq) {
        atomic_store(&ss->acq->stop, 1);
        int64_t until = fesla_now_ns() + 10000000000LL;
        while (!atomic_load(&ss->acq->writer_done) && fesla_now_ns() < until) {
            struct timespec ts = {0, 5000000};
            nanosleep(&ts, NULL);
            on_writer(d, ss);
        }
        if (atomic_load(&ss->acq->writer_done))
            finish(d, ss);
        else
            log_error("the writer did not finish in 10 s; its file may need h5clear -s");
    }
    jobs_unlisten(d, &ss->listener);
    bus_unlisten(&d->bus, on_event, ss);
    daemon_unwatch(d, ss->sock, -1);
    zmq_close(ss->sock);
    free(ss);
}

static const struct command commands[] = {
    {"acquire.start", ROLE_OPERATOR, cmd_acquire_start}, /* stream frames to a run file */
    {"acquire.stop", ROLE_OPERATOR, cmd_acquire_stop},   /* finish it (replies once it is closed) */
    {NULL, 0, NULL},
};

static const struct subsystem session_subsystem = {
    .name = "acquisitions",
    .order = 30,
    .commands = commands,
    .start = session_start,
    .tick = session_tick,
    .status = session_status,
    .state = session_state,
    .stop = session_stop,
};
FESLAD_SUBSYSTEM(session_subsystem)
