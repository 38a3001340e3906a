/* session.c — acquisitions as the control thread sees them: acquire.start and acquire.stop,
 * the timeline of motion and cuts it forwards to the writer, the events it files, progress
 * (`acquire` events once a second) and previews (`frame` events), and the end of a run.
 *
 * Run files live inside [daemon] data_dir: a relative path is taken from there (directories
 * created as needed), an absolute one must lie inside it unless allow_any_path, `..` is
 * refused, and an existing file is never replaced unless the request says overwrite.
 */
#include "feslad.h"

#include "fesla-driver-util.h"
#include "log.h"

#ifndef FESLA_VERSION
#define FESLA_VERSION "0"
#endif

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zmq.h>

#define ACQ_EP "inproc://fesla-writer"

static int mkdirs(const char *dir)
{
    char p[4096];
    snprintf(p, sizeof p, "%s", dir);
    for (char *c = p + 1; *c; c++)
        if (*c == '/') {
            *c = 0;
            if (mkdir(p, 0775) && errno != EEXIST)
                return -1;
            *c = '/';
        }
    return mkdir(p, 0775) && errno != EEXIST ? -1 : 0;
}

static int has_suffix(const char *s, const char *suf)
{
    size_t a = strlen(s), b = strlen(suf);
    return a >= b && !strcmp(s + a - b, suf);
}

/* The run file's absolute path, or -1 after replying. */
static int resolve_path(struct daemon *d, const struct request *r, const char *given,
                        const struct store_ops *ops, int overwrite, char *out, size_t n)
{
    json_t *v = json_object_get(r->args, "path");
    if (!*given || strlen(given) > 3000)
        return api_bad_arg(d, r, "path", v, "must be a file name of 1 to 3000 characters");
    for (const char *c = given; *c; c++)
        if ((unsigned char)*c < 0x20)
            return api_bad_arg(d, r, "path", v, "contains control characters");
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "/%s/", given);
    if (strstr(tmp, "/../") || strstr(tmp, "/./"))
        return api_bad_arg(d, r, "path", v, "may not contain . or .. components");
    const char *root = d->cfg.daemon.data_dir;
    if (mkdirs(root)) {
        reply_error(d, r, "device_error", "path", "data_dir %s: cannot create: %s", root, strerror(errno));
        return -1;
    }
    char rootreal[PATH_MAX];
    if (!realpath(root, rootreal)) {
        reply_error(d, r, "device_error", "path", "data_dir %s: %s", root, strerror(errno));
        return -1;
    }
    char full[8192];
    if (given[0] == '/')
        snprintf(full, sizeof full, "%s", given);
    else if (snprintf(full, sizeof full, "%s/%s", rootreal, given) >= (int)sizeof full)
        return api_bad_arg(d, r, "path", v, "is too long");
    int ext = has_suffix(full, ops->extension) ||
              (ops == &store_hdf5 && (has_suffix(full, ".hdf5") || has_suffix(full, ".hdf"))) ||
              (ops == &store_tiff && has_suffix(full, ".ome.tiff"));
    if (!ext)
        strncat(full, ops->extension, sizeof full - strlen(full) - 1);
    /* the directory must exist (under data_dir we make it) and lie where it is allowed */
    char dir[8192];
    snprintf(dir, sizeof dir, "%s", full);
    char *slash = strrchr(dir, '/');
    *slash = 0;
    size_t rl = strlen(rootreal);
    int inside = !strncmp(dir, rootreal, rl) && (dir[rl] == 0 || dir[rl] == '/');
    if (inside && mkdirs(dir[0] ? dir : "/")) {
        reply_error(d, r, "device_error", "path", "path: cannot create %s: %s", dir, strerror(errno));
        return -1;
    }
    char dirreal[PATH_MAX];
    if (!realpath(dir[0] ? dir : "/", dirreal))
        return api_bad_arg(d, r, "path", v, "its directory does not exist");
    inside = !strncmp(dirreal, rootreal, rl) && (dirreal[rl] == 0 || dirreal[rl] == '/');
    if (!inside && !d->cfg.daemon.allow_any_path) {
        char p[300];
        snprintf(p, sizeof p, "must lie inside data_dir %s ([daemon] allow_any_path to allow more)",
                 rootreal);
        return api_bad_arg(d, r, "path", v, p);
    }
    if (snprintf(out, n, "%s/%s", dirreal, slash + 1) >= (int)n)
        return api_bad_arg(d, r, "path", v, "is too long");
    struct stat st;
    if (stat(out, &st) == 0) {
        if (!overwrite)
            return api_bad_arg(d, r, "path", v, "exists (pass overwrite: true to replace it)");
        if (r->dry)
            return 0;
        unlink(out);
        if (ops == &store_tiff) { /* and its sidecar */
            char side[4096];
            snprintf(side, sizeof side, "%s", out);
            char *dot = strstr(side, ".ome.tif");
            if (dot) {
                strcpy(dot, ".events.jsonl");
                unlink(side);
            }
        }
    }
    return 0;
}

void cmd_acquire_start(struct daemon *d, struct request *r)
{
    static const char *const known[] = {"path", "format", "frames", "duration_s", "interval_s",
                                        "exposure_ms", "roi", "binning", "em_gain", "overflow",
                                        "preview_hz", "overwrite", "ring_frames", "compression",
                                        "compression_level", NULL};
    if (api_need_operator(d, r) || api_known_args(d, r, known))
        return;
    if (!d->in.camera) {
        reply_error(d, r, "device_error", NULL, "acquire.start: no [camera] is configured");
        return;
    }
    if (d->acq && !r->dry) {
        reply_error(d, r, "busy", NULL, "acquire.start: an acquisition is running (%s)", d->acq_path);
        return;
    }
    if (d->fault && !r->dry) {
        reply_error(d, r, "fault", NULL, "acquire.start: refused in fault (%s)", d->fault_msg);
        return;
    }
    json_t *jp = json_object_get(r->args, "path"), *jf = json_object_get(r->args, "format");
    if (!json_is_string(jp)) {
        api_bad_arg(d, r, "path", jp, "required: a file name (inside data_dir)");
        return;
    }
    const char *path = json_string_value(jp);
    const struct store_ops *ops = has_suffix(path, ".ome.tif") || has_suffix(path, ".ome.tiff")
                                      ? &store_tiff
                                      : &store_hdf5;
    if (jf) {
        if (json_is_string(jf) && !strcmp(json_string_value(jf), "hdf5"))
            ops = &store_hdf5;
        else if (json_is_string(jf) && !strcmp(json_string_value(jf), "ome-tiff"))
            ops = &store_tiff;
        else {
            api_bad_arg(d, r, "format", jf, "must be \"hdf5\" or \"ome-tiff\"");
            return;
        }
    }
    const struct fesla_camera_info *ci = &d->in.camera_info;
    struct acq_args a = {.ops = ops, .drop = 1, .preview_hz = 2};
    a.cam.exposure_s = 0.05;
    a.cam.interval_s = 0.1;
    a.cam.roi[2] = ci->sensor_width, a.cam.roi[3] = ci->sensor_height;
    a.cam.binning = 1;
    a.cam.em_gain = 1;
    a.cam.trigger = FESLA_TRIGGER_INTERNAL;
    double frames = 0, exp_ms = 50, interval = 0.1, bin = 1, ring = 0, level = 1;
    int overwrite = 0;
    if (api_get_number(d, r, r->args, "frames", "frames", &frames, 0, 1, 1e9) < 0 ||
        api_get_number(d, r, r->args, "duration_s", "duration_s", &a.duration_s, 0, 1e-3, 1e7) < 0 ||
        api_get_number(d, r, r->args, "exposure_ms", "exposure_ms", &exp_ms, 0,
                       ci->min_exposure_s * 1e3, 1e6) < 0 ||
        api_get_number(d, r, r->args, "interval_s", "interval_s", &interval, 0, 1e-4, 1e5) < 0 ||
        api_get_number(d, r, r->args, "binning", "binning", &bin, 0, 1, 64) < 0 ||
        api_get_number(d, r, r->args, "em_gain", "em_gain", &a.cam.em_gain, 0, 1,
                       ci->max_em_gain) < 0 ||
        api_get_number(d, r, r->args, "preview_hz", "preview_hz", &a.preview_hz, 0, 0, 30) < 0 ||
        api_get_number(d, r, r->args, "ring_frames", "ring_frames", &ring, 0, 2, 100000) < 0 ||
        api_get_number(d, r, r->args, "compression_level", "compression_level", &level, 0, 1, 9) < 0 ||
        api_get_bool(d, r, "overwrite", &overwrite) < 0)
        return;
    if (frames != floor(frames) || bin != floor(bin) || ring != floor(ring)) {
        const char *f = frames != floor(frames) ? "frames" : bin != floor(bin) ? "binning" : "ring_frames";
        api_bad_arg(d, r, f, json_object_get(r->args, f), "must be a whole number");
        return;
    }
    a.frames = (int64_t)frames;
    a.cam.exposure_s = exp_ms * 1e-3;
    a.cam.interval_s = interval;
    a.cam.binning = (int)bin;
    json_t *jr = json_object_get(r->args, "roi");
    if (jr) {
        double roi[4];
        if (api_get_vector(d, r, jr, "roi", roi, 4))
            return;
        for (int k = 0; k < 4; k++)
            a.cam.roi[k] = (int)roi[k];
        if (roi[0] < 0 || roi[1] < 0 || roi[2] < 1 || roi[3] < 1 ||
            roi[0] + roi[2] > ci->sensor_width || roi[1] + roi[3] > ci->sensor_height) {
            char p[96];
            snprintf(p, sizeof p, "must be [x, y, width, height] on the %dx%d sensor",
                     ci->sensor_width, ci->sensor_height);
            api_bad_arg(d, r, "roi", jr, p);
            return;
        }
    }
    int deflate = 0;
    json_t *jz = json_object_get(r->args, "compression");
    if (jz) {
        if (!json_is_string(jz) || (strcmp(json_string_value(jz), "none") && strcmp(json_string_value(jz), "gzip"))) {
            api_bad_arg(d, r, "compression", jz, "must be \"none\" or \"gzip\" (lossless deflate)");
            return;
        }
        deflate = strcmp(json_string_value(jz), "gzip") ? 0 : (int)level;
    }
    json_t *jo = json_object_get(r->args, "overflow");
    if (jo) {
        if (!json_is_string(jo) || (strcmp(json_string_value(jo), "drop") && strcmp(json_string_value(jo), "block"))) {
            api_bad_arg(d, r, "overflow", jo, "must be \"drop\" (never block the camera) or \"block\"");
            return;
        }
        a.drop = !strcmp(json_string_value(jo), "drop");
    }
    int w = a.cam.roi[2] / a.cam.binning, h = a.cam.roi[3] / a.cam.binning;
    if (w < 1 || h < 1) {
        api_bad_arg(d, r, "binning", json_object_get(r->args, "binning"), "leaves no pixel of the ROI");
        return;
    }
    size_t frame_bytes = (size_t)w * h * 2;
    /* a second of frames, at least 16, at most 512 MB */
    int want = ring > 0 ? (int)ring : (int)fmax(16, ceil(1.0 / a.cam.interval_s));
    if ((double)want * frame_bytes > 512e6)
        want = (int)fmax(2, 512e6 / frame_bytes);
    a.ring_frames = want;
    if (resolve_path(d, r, path, ops, overwrite, a.path, sizeof a.path))
        return;
    if (r->dry) {
        reply_ok(d, r, json_pack("{sssssisisIsfsf}", "path", a.path, "format", ops->name, "width",
                                 w, "height", h, "frames_expected",
                                 (json_int_t)(a.frames ? a.frames
                                                       : a.duration_s > 0 ? (int64_t)ceil(a.duration_s / a.cam.interval_s)
                                                                          : 0),
                                 "interval_s", a.cam.interval_s, "duration_s",
                                 a.frames ? a.frames * a.cam.interval_s : a.duration_s));
        return;
    }
    json_t *jc = config_to_json(&d->cfg), *jk = calibration_to_json(&d->cal);
    char *config = json_dumps(jc, JSON_COMPACT), *calib = json_dumps(jk, JSON_COMPACT);
    json_decref(jc);
    json_decref(jk);
    struct store_info info = {w, h, {a.cam.roi[0], a.cam.roi[1], a.cam.roi[2], a.cam.roi[3]},
                              a.cam.binning, ci->pixel_um * a.cam.binning, a.cam.exposure_s,
                              a.cam.interval_s, a.cam.em_gain, a.frames, deflate, FESLA_VERSION,
                              config, calib};
    if (!info.frames_expected && a.duration_s > 0)
        info.frames_expected = (int64_t)ceil(a.duration_s / a.cam.interval_s);
    struct acquisition *q = calloc(1, sizeof *q);
    char err[640] = "";
    if (!d->acq_sock) {
        d->acq_sock = zmq_socket(d->zctx, ZMQ_PAIR);
        zmq_bind(d->acq_sock, ACQ_EP);
    }
    int rc = q ? acquisition_start(q, d->zctx, ACQ_EP, &d->in, &a, &info, err, sizeof err) : -1;
    free(config);
    free(calib);
    if (rc) {
        free(q);
        reply_error(d, r, strstr(err, "camera:") ? "invalid_argument" : "device_error", NULL,
                    "acquire.start: %s", q ? err : "out of memory");
        return;
    }
    d->acq = q;
    snprintf(d->acq_path, sizeof d->acq_path, "%s", a.path);
    d->acq_next_progress = fesla_now_ns() + 1000000000LL;
    d->acq_last_bytes = 0;
    d->acq_last_t = fesla_now_ns();
    d->acq_mb_s = 0;
    log_info("acquiring %dx%d frames every %.3g s to %s (%s)", w, h, a.cam.interval_s, a.path,
             ops->name);
    json_t *res = json_pack("{sssssisisIsfsfsi}", "path", a.path, "format", ops->name, "width", w,
                            "height", h, "frames_expected", (json_int_t)info.frames_expected,
                            "interval_s", a.cam.interval_s, "exposure_s", a.cam.exposure_s,
                            "ring_frames", a.ring_frames);
    publish(d, "acquire", json_pack("{sssssO}", "state", "started", "path", a.path, "settings", res));
    reply_ok(d, r, res);
    supervisor_publish_state(d, NULL);
}

static json_t *progress(struct daemon *d, const char *state)
{
    struct acquisition *q = d->acq;
    int64_t t0 = atomic_load(&(q)->t_start_ns);
    return json_pack("{sssssIsIsIsIsfsfsI}", "state", state, "path", d->acq_path, "frames",
                     (json_int_t)atomic_load(&(q)->frames_written),
                     "frames_read", (json_int_t)atomic_load(&(q)->frames_read),
                     "drops", (json_int_t)(atomic_load(&(q)->drops_ring) +
                                           atomic_load(&(q)->drops_device)),
                     "drops_writer", (json_int_t)atomic_load(&(q)->drops_ring),
                     "mb_s", d->acq_mb_s, "elapsed_s", t0 ? (fesla_now_ns() - t0) * 1e-9 : 0.0,
                     "bytes", (json_int_t)atomic_load(&(q)->bytes_written));
}

json_t *session_status(struct daemon *d)
{
    return d->acq ? progress(d, "running") : json_null();
}

static void finish(struct daemon *d)
{
    struct acquisition *q = d->acq;
    acquisition_join(q);
    session_on_writer(d); /* the last previews */
    int failed = atomic_load(&q->failed);
    json_t *ev = progress(d, failed ? "failed" : "done");
    json_object_set_new(ev, "file_bytes", json_integer(q->file_bytes));
    json_object_set_new(ev, "drops_device", json_integer(atomic_load(&q->drops_device)));
    if (failed) {
        json_object_set_new(ev, "reason", json_string(q->error));
        log_error("acquisition stopped: %s (the file is closed and readable: %s)", q->error,
                  d->acq_path);
    } else {
        log_info("acquisition done: %lld frames, %lld dropped, %s",
                 (long long)atomic_load(&q->frames_written),
                 (long long)(atomic_load(&q->drops_ring) + atomic_load(&q->drops_device)),
                 d->acq_path);
    }
    d->acq = NULL;
    free(q);
    if (d->acq_stop) {
        reply_ok(d, &d->acq_stop->req, json_deep_copy(ev));
        pending_drop(d, d->acq_stop);
        d->acq_stop = NULL;
    }
    publish(d, "acquire", ev);
    supervisor_publish_state(d, NULL);
}

void session_tick(struct daemon *d)
{
    if (!d->acq)
        return;
    if (atomic_load(&d->acq->writer_done)) {
        finish(d);
        return;
    }
    int64_t now = fesla_now_ns();
    if (now >= d->acq_next_progress) {
        int64_t b = atomic_load(&d->acq->bytes_written);
        d->acq_mb_s = (b - d->acq_last_bytes) / ((now - d->acq_last_t) * 1e-9) / 1e6;
        d->acq_last_bytes = b, d->acq_last_t = now;
        d->acq_next_progress = now + 1000000000LL;
        publish(d, "acquire", progress(d, "running"));
    }
}

void cmd_acquire_stop(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (api_need_operator(d, r) || api_known_args(d, r, known))
        return;
    if (!d->acq) {
        reply_ok(d, r, json_pack("{sbss}", "stopped", 0, "message", "no acquisition is running"));
        return;
    }
    if (d->acq_stop) {
        reply_error(d, r, "busy", NULL, "acquire.stop: already stopping");
        return;
    }
    d->acq_stop = calloc(1, sizeof *d->acq_stop);
    if (!d->acq_stop) {
        reply_error(d, r, "internal", NULL, "acquire.stop: out of memory");
        return;
    }
    request_keep(&d->acq_stop->req, r);
    atomic_store(&d->acq->stop, 1); /* the reply comes when the file is closed */
}

void session_on_writer(struct daemon *d)
{
    struct acq_msg *m;
    while (d->acq_sock && zmq_recv(d->acq_sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m) {
        if (m->type == ACQ_PREVIEW) {
            /* uint16 little-endian, base64, built as text: a preview must cost the control
             * thread next to nothing */
            size_t nb = (size_t)m->width * m->height * 2, k = 0;
            char *ev = malloc((nb + 2) / 3 * 4 + 256);
            static const char T[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
            const unsigned char *p = (const unsigned char *)m->pixels;
            if (ev) {
                k = (size_t)sprintf(ev,
                                    "{\"index\":%llu,\"t_camera_s\":%.6f,\"width\":%d,\"height\":%d,"
                                    "\"step\":%d,\"encoding\":\"uint16le-base64\",\"seq\":%llu,"
                                    "\"t\":%.6f,\"data\":\"",
                                    (unsigned long long)m->index, m->t_camera_s, m->width,
                                    m->height, m->step, (unsigned long long)++d->seq,
                                    wall_ns() * 1e-9);
                for (size_t i = 0; i < nb; i += 3) {
                    unsigned v = p[i] << 16 | (i + 1 < nb ? p[i + 1] << 8 : 0) | (i + 2 < nb ? p[i + 2] : 0);
                    ev[k++] = T[v >> 18 & 63];
                    ev[k++] = T[v >> 12 & 63];
                    ev[k++] = i + 1 < nb ? T[v >> 6 & 63] : '=';
                    ev[k++] = i + 2 < nb ? T[v & 63] : '=';
                }
                memcpy(ev + k, "\"}", 3);
                zmq_send(d->pub, "frame", 5, ZMQ_SNDMORE | ZMQ_DONTWAIT);
                zmq_send(d->pub, ev, k + 2, ZMQ_DONTWAIT);
                free(ev);
            }
        }
        acq_msg_free(m);
    }
}

static void to_writer(struct daemon *d, struct acq_msg *m)
{
    if (!d->acq || zmq_send(d->acq_sock, &m, sizeof m, ZMQ_DONTWAIT) != (int)sizeof m)
        acq_msg_free(m);
}

void session_event(struct daemon *d, const char *topic, const char *json)
{
    if (!d->acq || !strcmp(topic, "frame"))
        return;
    struct acq_msg *m = calloc(1, sizeof *m);
    if (!m)
        return;
    m->type = ACQ_EVENT;
    m->t_ns = wall_ns();
    snprintf(m->topic, sizeof m->topic, "%s", topic);
    m->json = strdup(json);
    to_writer(d, m);
}

void session_cut_started(struct daemon *d, struct job *j)
{
    if (!d->acq)
        return;
    struct acq_msg *m = calloc(1, sizeof *m);
    if (!m)
        return;
    m->type = ACQ_TIMELINE;
    m->kind = SPAN_CUT;
    m->id = j->cut_id;
    m->t0_ns = j->t_start_ns;
    m->t1_ns = INT64_MAX;
    /* the gate-on runs of the plan, for the frames' "beam on" flag */
    const struct prepared *P = j->prep;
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
    to_writer(d, m);
}

void session_cut_done(struct daemon *d, struct job *j)
{
    if (!d->acq || !j->t_start_ns)
        return;
    struct acq_msg *m = calloc(1, sizeof *m);
    struct acq_msg *c = calloc(1, sizeof *c);
    if (!m || !c) {
        free(m), free(c);
        return;
    }
    m->type = ACQ_TIMELINE;
    m->kind = SPAN_CUT;
    m->id = j->cut_id;
    m->t1_ns = j->t_end_ns;
    to_writer(d, m);
    static const char *status[] = {"running", "done", "aborted", "failed"};
    c->type = ACQ_CUT;
    c->t0_ns = j->t_start_ns;
    c->t1_ns = j->t_end_ns;
    c->cut = (struct store_cut){j->cut_id, j->t_start_unix_ns, j->t_end_unix_ns, -1, -1,
                                status[j->status < 4 ? j->status : 3], NULL, NULL,
                                (uint64_t)j->measured.pulses, j->measured.err_p99_um,
                                j->measured.err_max_um, j->measured.coverage, NULL, j->ntrace};
    c->pattern = strdup(j->prep->pattern_json);
    c->reason = strdup(j->reason);
    c->trace = j->trace; /* the job gives its trace to the record */
    j->trace = NULL;
    to_writer(d, c);
}

void session_move(struct daemon *d, struct job *j, int done)
{
    if (!d->acq)
        return;
    struct acq_msg *m = calloc(1, sizeof *m);
    if (!m)
        return;
    m->type = ACQ_TIMELINE;
    m->kind = SPAN_MOVE;
    m->id = (uint32_t)j->token;
    m->t0_ns = fesla_now_ns();
    m->t1_ns = done ? fesla_now_ns() : INT64_MAX;
    to_writer(d, m);
}

void session_shutdown(struct daemon *d)
{
    if (!d->acq)
        return;
    atomic_store(&d->acq->stop, 1);
    int64_t until = fesla_now_ns() + 10000000000LL;
    while (!atomic_load(&d->acq->writer_done) && fesla_now_ns() < until) {
        struct timespec ts = {0, 5000000};
        nanosleep(&ts, NULL);
        session_on_writer(d);
    }
    if (atomic_load(&d->acq->writer_done))
        finish(d);
    else
        log_error("the writer did not finish in 10 s; its file may need h5clear -s");
}
