/* cmd_calibrate.c — calibration.run (operator): camera <-> stage and the laser's focus pixel,
 * measured, not typed.
 *
 * The job (calibrate.c, the motion thread) moves the stage in a small circle about where it
 * is and registers the images; here the fit becomes the calibration in effect (µm per pixel
 * and the image's rotation and mirror; the focus pixel and the embryo's angle stay), is
 * written to data_dir/calibration/calibration-<UTC>.json with its date and residuals, and is
 * published as a `calibration` event; config.get shows it with its source. A fit whose
 * residuals exceed max_residual_px, or a sample that moved meanwhile (the image back at the
 * start differs from the first by more than that), is refused as `incomplete` and changes
 * nothing. Refused while armed, in fault, busy, acquiring, or without a camera; an acquisition
 * cannot start while it runs (instrument.camera_claimed).
 *
 * With `focus_at: [u, v]` it finds the laser's focus pixel by a test burn instead: the laser
 * must be armed. It films the sample (a job, calibrate.c), burns a small square (burn_um) at
 * the sample point seen at (u, v) — an ordinary cut, planned and recorded like any other —
 * films again, and finds the dark spot the burn left (register.h). Where the burn landed
 * against where it was aimed is the error of the focus pixel in use; the corrected one is used
 * at once and saved like the camera's. A spot too faint or not compact (fibres severed beyond
 * it darken too: burn on a uniform fluorescent slide) is refused as `incomplete`. The burn's
 * phases are a small state machine run from tick(). Control thread.
 */
#include "feslad.h"

#include "calibrate.h"
#include "log.h"
#include "session.h"

#include <errno.h>
#include <stdarg.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

struct calibrate_args {
    double step_um, exposure_ms, em_gain, max_residual_px;
    int64_t frames;
    double focus_at[2], burn_um;
};

/* The focus burn under way. */
enum { F_IDLE = 0, F_BEFORE, F_BURN, F_AFTER };
struct focus_run {
    int phase;
    uint64_t token;                /* the pending reply */
    double aim[2];                 /* the pixel aimed at */
    double stage[3];               /* where the stage films from (and the burn returns to) */
    double burn_um, min_snr;
    int frames, width, height;
    struct fesla_camera_settings cam;
    float *before;
    struct capture cap;            /* the burn's cut, an internal request */
    json_t *cut;                   /* its result */
    double centre_um[3];           /* where the beam-on path truly went, sample frame */
    int have_centre;
};

struct calibrate_state {
    struct focus_run f;
    struct job_listener listener;  /* the burn's trace */
};

static const struct subsystem calibrate_subsystem;

static struct calibrate_state *state(struct daemon *d) { return subsystem_state(d, &calibrate_subsystem); }

/* The map in effect: the fit's scale and turn; the rest of the calibration stays. */
static void apply(struct daemon *d, const struct register_fit *f, const char *file, const char *date)
{
    d->cal.um_per_pixel = f->um_per_pixel;
    memcpy(d->cal.M, f->M, sizeof d->cal.M);
    snprintf(d->cal.source, sizeof d->cal.source, "%s", file);
    snprintf(d->cal.date, sizeof d->cal.date, "%s", date);
    d->cal.residual_px = f->residual_px;
    d->cfg.calibration.um_per_pixel = f->um_per_pixel;
    d->cfg.calibration.image_angle_deg = f->image_angle_deg;
    d->cfg.calibration.image_flip = f->image_flip;
}

static json_t *result_json(const struct calibrate_job *cj, const char *date)
{
    const struct register_fit *f = &cj->fit;
    json_t *pts = json_array();
    for (int i = 0; i < CAL_POINTS; i++)
        json_array_append_new(pts, json_pack("{s[ff]s[ff]}", "stage_offset_um", cj->ds[i][0], cj->ds[i][1],
                                             "image_shift_px", cj->du[i][0], cj->du[i][1]));
    char conf[256];
    snprintf(conf, sizeof conf, "[calibration]\num_per_pixel = %.6g\nimage_angle_deg = %.4f\nimage_flip = %s\n",
             f->um_per_pixel, f->image_angle_deg, f->image_flip ? "x" : "none");
    return json_pack("{sssfsfsss[ffff]sfsfsfs[ff]sfs[fff]sosIss}", "date", date, "um_per_pixel",
                     f->um_per_pixel, "image_angle_deg", f->image_angle_deg, "image_flip",
                     f->image_flip ? "x" : "none", "image_to_stage", f->M[0], f->M[1], f->M[2], f->M[3],
                     "residual_px", f->residual_px, "residual_max_px", f->residual_max_px, "skew",
                     f->skew, "drift_px", cj->drift_px[0], cj->drift_px[1], "step_um", cj->step_um,
                     "stage_um", cj->centre[0], cj->centre[1], cj->centre[2], "points", pts,
                     "frames_per_point", (json_int_t)cj->frames, "config", conf);
}

/* data_dir/calibration/calibration-<UTC>.json; its path into file, or "" on failure. */
static void save(struct daemon *d, json_t *res, const char *stamp, char *file, size_t n)
{
    char dir[1100];
    snprintf(dir, sizeof dir, "%.1000s/calibration", d->cfg.daemon.data_dir[0] ? d->cfg.daemon.data_dir : ".");
    mkdir(d->cfg.daemon.data_dir, 0775);
    mkdir(dir, 0775);
    snprintf(file, n, "%s/calibration-%s.json", dir, stamp);
    if (json_dump_file(res, file, JSON_INDENT(2) | JSON_SORT_KEYS)) {
        log_warn("calibration.run: %s: cannot write: %s", file, strerror(errno));
        file[0] = 0;
    }
}

static void calibrate_done(struct daemon *d, struct job *j)
{
    struct calibrate_job *cj = (struct calibrate_job *)j;
    struct pending *p = pending_find(&d->pending, j->token);
    struct request *r = p ? &p->req : NULL;
    double max_res = p && p->extra ? json_real_value(json_object_get(p->extra, "max_residual_px")) : 0.5;
    d->in.camera_claimed = 0;
    if (r)
        r->cmd = "calibration.run";
    if (j->ok && (cj->fit.residual_px > max_res || hypot(cj->drift_px[0], cj->drift_px[1]) > max_res)) {
        j->ok = 0;
        snprintf(j->code, sizeof j->code, "incomplete");
        snprintf(j->message, sizeof j->message, "the image shifts do not fit a rotation and a scale "
                 "(residual %.3g px, drift %.3g px, limit %.3g px): is the sample moving or out of "
                 "focus? Nothing changed", cj->fit.residual_px, hypot(cj->drift_px[0], cj->drift_px[1]),
                 max_res);
    }
    if (!j->ok) {
        log_warn("calibration.run: %s", j->message);
        if (r)
            reply_error(r, j->code, NULL, "calibration.run: %s", j->message);
    } else {
        time_t now = time(NULL);
        struct tm tm;
        gmtime_r(&now, &tm);
        char date[32], stamp[32], file[1200];
        strftime(date, sizeof date, "%Y-%m-%dT%H:%M:%SZ", &tm);
        strftime(stamp, sizeof stamp, "%Y%m%dT%H%M%SZ", &tm);
        json_t *res = result_json(cj, date);
        save(d, res, stamp, file, sizeof file);
        apply(d, &cj->fit, file[0] ? file : "calibration.run (not saved)", date);
        json_object_set_new(res, "file", json_string(file));
        json_object_set_new(res, "calibration", calibration_to_json(&d->cal));
        log_info("calibration.run: %.5g um/px, image %.3f deg%s, residual %.3g px (%s)",
                 cj->fit.um_per_pixel, cj->fit.image_angle_deg, cj->fit.image_flip ? " mirrored" : "",
                 cj->fit.residual_px, file);
        publish(d, "calibration", json_deep_copy(res));
        if (r)
            reply_ok(r, res);
        else
            json_decref(res);
    }
    if (p)
        pending_drop(&d->pending, p);
    supervisor_publish_state(d, NULL);
}

/* Refusals before anything moves; -1 after replying. */
static int refuse(struct daemon *d, struct request *r, double step, int burn)
{
    if (!d->in.camera)
        return reply_error(r, "device_error", NULL, "calibration.run: needs a camera ([camera] section)"), -1;
    if (supervisor_refuse_busy_or_fault(d, r))
        return -1;
    if (d->sup.armed_until_ns && !burn)
        return reply_error(r, "busy", NULL, "calibration.run: refused while the laser is armed (disarm first)"), -1;
    if (state(d)->f.phase)
        return reply_error(r, "busy", NULL, "calibration.run: a focus burn is under way"), -1;
    if (session_running(d) || d->in.camera_claimed)
        return reply_error(r, "busy", NULL, "calibration.run: the camera is recording (acquire.stop first)"), -1;
    char why[96];
    const struct fesla_camera_info *ci = &d->in.camera_info;
    if (register_check_size(ci->sensor_width, ci->sensor_height, why, sizeof why))
        return reply_error(r, "device_error", "camera", "calibration.run: camera: %s", why), -1;
    const double *c = d->snap.stage.target_um;
    for (int k = 0; k < 2; k++)
        if (c[k] - step < d->in.limits.min_um[k] || c[k] + step > d->in.limits.max_um[k])
            return reply_error(r, "invalid_argument", "step_um",
                               "calibration.run: the stage at %c = %.3f um is within step_um = %.3g um of "
                               "its range's end (%g..%g um): move it first",
                               "xyz"[k], c[k], step, d->in.limits.min_um[k], d->in.limits.max_um[k]), -1;
    return 0;
}

static struct calibrate_job *new_job(struct daemon *d, const struct request *r, const struct calibrate_args *a)
{
    struct calibrate_job *cj = calloc(1, sizeof *cj);
    if (!cj)
        return NULL;
    const struct fesla_camera_info *ci = &d->in.camera_info;
    memcpy(cj->centre, d->snap.stage.target_um, sizeof cj->centre);
    cj->step_um = a->step_um;
    cj->frames = (int)a->frames;
    double readout = ci->readout_s > 0 ? ci->readout_s : 0;
    cj->cam = (struct fesla_camera_settings){a->exposure_ms * 1e-3, fmax(a->exposure_ms * 1e-3, readout) + 0.01,
                                             {0, 0, ci->sensor_width, ci->sensor_height}, 1,
                                             fmin(a->em_gain, ci->max_em_gain), FESLA_TRIGGER_SOFTWARE};
    cj->settle_um = d->cfg.safety.settle_um;
    cj->settle_timeout_ms = d->cfg.safety.settle_timeout_ms + 1000;
    cj->job.kind = JOB_OTHER;
    cj->job.run = calibrate_run;
    cj->job.complete = calibrate_done;
    atomic_init(&cj->job.abort, ABORT_NONE);
    atomic_init(&cj->job.abort_ns, 0);
    atomic_init(&cj->job.abort_from_ns, 0);
    cj->job.received_ns = r->received_ns;
    return cj;
}

static void start_focus(struct daemon *d, struct request *r, const struct calibrate_args *a);

static void cmd_calibrate(struct daemon *d, struct request *r)
{
    static const struct arg_spec spec[] = {
        {"step_um", ARG_NUMBER, offsetof(struct calibrate_args, step_um), 0.2, 50, NULL, 0, 0, NULL},
        {"frames", ARG_INTEGER, offsetof(struct calibrate_args, frames), 1, 64, NULL, 0, 0, NULL},
        {"exposure_ms", ARG_NUMBER, offsetof(struct calibrate_args, exposure_ms), 0.1, 2000, NULL, 0, 0, NULL},
        {"em_gain", ARG_NUMBER, offsetof(struct calibrate_args, em_gain), 1, 1e5, NULL, 0, 0, NULL},
        {"max_residual_px", ARG_NUMBER, offsetof(struct calibrate_args, max_residual_px), 0.001, 100, NULL, 0, 0, NULL},
        {"focus_at", ARG_VECTOR, offsetof(struct calibrate_args, focus_at), 0, 0, NULL, 2, 0, NULL},
        {"burn_um", ARG_NUMBER, offsetof(struct calibrate_args, burn_um), 0.5, 20, NULL, 0, 0, NULL},
        {NULL, 0, 0, 0, 0, NULL, 0, 0, NULL},
    };
    /* about 30 pixels at the pixel size believed now: far enough to measure, near enough to
     * keep most of the image in common */
    const struct fesla_camera_info *ci = &d->in.camera_info;
    struct calibrate_args a = {fmin(20, fmax(2, 30 * d->cal.um_per_pixel)),
                               ci->default_exposure_s > 0 ? ci->default_exposure_s * 1e3 : 50,
                               ci->default_em_gain >= 1 ? ci->default_em_gain : 300, 0.5, 4, {0, 0}, 2};
    uint64_t given;
    if (args_parse(r, spec, &a, &given))
        return;
    if (given & (1u << 5)) { /* focus_at: the focus burn */
        if (!(given & (1u << 1)))
            a.frames = 16;
        if (!refuse(d, r, 0, 1))
            start_focus(d, r, &a);
        return;
    }
    if (refuse(d, r, a.step_um, 0))
        return;
    struct calibrate_job *cj = new_job(d, r, &a);
    struct pending *p = cj && !r->dry ? pending_new(&d->pending, r, PENDING_JOB) : NULL;
    if (!cj || (!r->dry && !p)) {
        free(cj);
        reply_error(r, "internal", NULL, "calibration.run: out of memory");
        return;
    }
    if (r->dry) {
        reply_ok(r, json_pack("{sfsi}", "step_um", a.step_um, "positions", CAL_POINTS + 2));
        free(cj);
        return;
    }
    p->extra = json_pack("{sf}", "max_residual_px", a.max_residual_px);
    cj->job.token = p->token;
    instrument_camera_yield(&d->in); /* the live image lets go of the camera */
    d->in.camera_claimed = 1;
    log_info("calibration.run: a circle of %.3g um about (%.3f, %.3f) um, %d frames each", a.step_um,
             cj->centre[0], cj->centre[1], cj->frames);
    jobs_submit(d, &cj->job);
    supervisor_publish_state(d, NULL);
}

/* ---- the focus burn ------------------------------------------------------------------------ */

static void focus_done(struct daemon *d, struct job *j);

static void focus_end(struct daemon *d, const char *code, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

/* Forget the run (its reply already given, or never to be). */
static void focus_forget(struct daemon *d)
{
    struct focus_run *f = &state(d)->f;
    struct pending *p = pending_find(&d->pending, f->token);
    if (p)
        pending_drop(&d->pending, p);
    pending_orphan_capture(&d->pending, &f->cap);
    json_decref(f->cap.reply);
    json_decref(f->cut);
    free(f->before);
    memset(f, 0, sizeof *f);
    d->in.camera_claimed = 0;
    supervisor_publish_state(d, NULL);
}

/* Reply with an error, then forget the run. */
static void focus_end(struct daemon *d, const char *code, const char *fmt, ...)
{
    struct pending *p = pending_find(&d->pending, state(d)->f.token);
    char msg[400];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    log_warn("calibration.run (focus): %s", msg);
    if (p)
        reply_error(&p->req, code, NULL, "calibration.run: %s", msg);
    focus_forget(d);
}

static int film_job(struct daemon *d, struct focus_run *f)
{
    struct calibrate_job *cj = calloc(1, sizeof *cj);
    if (!cj)
        return -1;
    cj->mode = CAL_FILM;
    memcpy(cj->centre, f->stage, sizeof cj->centre);
    cj->frames = f->frames;
    cj->cam = f->cam;
    cj->job.kind = JOB_OTHER;
    cj->job.run = calibrate_run;
    cj->job.complete = focus_done;
    atomic_init(&cj->job.abort, ABORT_NONE);
    atomic_init(&cj->job.abort_ns, 0);
    atomic_init(&cj->job.abort_from_ns, 0);
    cj->job.received_ns = fesla_now_ns();
    cj->job.token = f->token;
    jobs_submit(d, &cj->job);
    return 0;
}

/* The burn: a small open cylinder about the optical axis, centred on the sample point seen at
 * the aimed pixel. A ring, not a filled square: its pulses lie evenly about the centre, so its
 * mark's centre is the aim's (a raster's first and last lines are not symmetric). */
static void burn(struct daemon *d, struct focus_run *f)
{
    double anchor[3];
    calibration_pixel_anchor(&d->cal, f->stage, f->aim[0], f->aim[1], anchor);
    json_t *pattern = json_pack("{sss[fff]sfsf}", "type", "cylinder", "axis", 0.0, 0.0, 1.0, "radius",
                                f->burn_um / 2, "length", 1.0);
    struct request r = {0};
    f->cap = (struct capture){NULL, 0};
    r.capture = &f->cap;
    r.role = ROLE_OPERATOR;
    r.received_ns = fesla_now_ns();
    r.cmd = "cut";
    r.root = json_pack("{s{sos{s[fff]}sb}}", "args", "pattern", pattern, "anchor", "stage", anchor[0],
                       anchor[1], anchor[2], "wait", 1);
    r.args = json_object_get(r.root, "args");
    f->phase = F_BURN;
    log_info("calibration.run: test burn of %.3g um at pixel (%.2f, %.2f), stage (%.3f, %.3f, %.3f) um",
             f->burn_um, f->aim[0], f->aim[1], anchor[0], anchor[1], anchor[2]);
    api_dispatch(d, &r);
    json_decref(r.root);
}

/* The burn's cut is back with its trace: the middle of the path the beam was on along,
 * as the stage truly moved (midrange, not mean: a ring closed with some overlap burns the
 * same ring). */
static void burn_traced(void *ctx, struct daemon *d, const struct job *j)
{
    struct focus_run *f = &((struct calibrate_state *)ctx)->f;
    (void)d;
    if (f->phase != F_BURN || j->kind != JOB_CUT || !j->trace)
        return;
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (size_t i = 0; i < j->ntrace; i++)
        if (j->trace[i][4] > 0.5 && j->trace[i][5] > 0.5)
            for (int k = 0; k < 3; k++)
                lo[k] = fmin(lo[k], j->trace[i][1 + k]), hi[k] = fmax(hi[k], j->trace[i][1 + k]);
    if (lo[0] > hi[0])
        return;
    for (int k = 0; k < 3; k++)
        f->centre_um[k] = (lo[k] + hi[k]) / 2;
    f->have_centre = 1;
}

/* The spot against the aim: the focus pixel corrected, used, saved, replied. The burn's centre
 * p (sample frame, from its trace) is seen M^T (R p)_xy / k from the aim: what the stage did
 * differently from its setpoints is taken out. */
static void focus_found(struct daemon *d, struct focus_run *f, const float *after)
{
    struct register_spot sp;
    int rc = register_spot(f->before, after, f->width, f->height, f->burn_um / d->cal.um_per_pixel, &sp);
    if (rc == REGISTER_E_SIZE) {
        focus_end(d, "device_error", "the camera's %d x %d px images cannot hold a %.4g px burn",
                  f->width, f->height, f->burn_um / d->cal.um_per_pixel);
        return;
    }
    if (rc) {
        focus_end(d, "internal", "out of memory finding the spot");
        return;
    }
    if (sp.snr < f->min_snr || sp.compact < 0.7 || sp.compact > 1.3 || sp.next > 0.5) {
        focus_end(d, "incomplete", "the burn's mark is %s (snr %.1f, compact %.2f, next %.2f, at %.2f, "
                  "%.2f): burn on a uniform fluorescent sample, or a larger burn_um; the focus pixel "
                  "stays", sp.snr < f->min_snr ? "too faint" : sp.next > 0.5 ? "not the only change"
                  : "not a compact spot", sp.snr, sp.compact, sp.next, sp.at[0], sp.at[1]);
        return;
    }
    double was[2] = {d->cal.focus_px[0], d->cal.focus_px[1]}, off[2] = {0, 0};
    if (f->have_centre) {
        const double *R = d->cal.R, *M = d->cal.M, *p = f->centre_um, k = d->cal.um_per_pixel;
        double sx = R[0] * p[0] + R[1] * p[1] + R[2] * p[2], sy = R[3] * p[0] + R[4] * p[1] + R[5] * p[2];
        off[0] = (M[0] * sx + M[2] * sy) / k, off[1] = (M[1] * sx + M[3] * sy) / k;
    }
    double now[2] = {was[0] + sp.at[0] - f->aim[0] - off[0], was[1] + sp.at[1] - f->aim[1] - off[1]};
    time_t t = time(NULL);
    struct tm tm;
    gmtime_r(&t, &tm);
    char date[32], stamp[40], file[1200];
    strftime(date, sizeof date, "%Y-%m-%dT%H:%M:%SZ", &tm);
    strftime(stamp, sizeof stamp, "focus-%Y%m%dT%H%M%SZ", &tm);
    d->cal.focus_px[0] = now[0], d->cal.focus_px[1] = now[1];
    snprintf(d->cfg.calibration.focus_pixel, sizeof d->cfg.calibration.focus_pixel, "%.3f, %.3f", now[0], now[1]);
    char conf[128];
    snprintf(conf, sizeof conf, "[calibration]\nfocus_pixel = %.3f, %.3f\n", now[0], now[1]);
    json_t *res = json_pack("{sss[ff]s[ff]s[ff]s[ff]sfsfsfsfsOss}", "date", date, "focus_pixel", now[0], now[1],
                            "was", was[0], was[1], "aimed_at", f->aim[0], f->aim[1], "burn_at", sp.at[0],
                            sp.at[1], "snr", sp.snr, "compact", sp.compact, "next", sp.next, "burn_um", f->burn_um, "cut",
                            f->cut ? f->cut : json_null(), "config", conf);
    save(d, res, stamp, file, sizeof file);
    snprintf(d->cal.source, sizeof d->cal.source, "%s", file[0] ? file : "calibration.run (not saved)");
    snprintf(d->cal.date, sizeof d->cal.date, "%s", date);
    json_object_set_new(res, "file", json_string(file));
    json_object_set_new(res, "calibration", calibration_to_json(&d->cal));
    json_object_set_new(res, "burn_offset_px", json_pack("[ff]", off[0], off[1]));
    log_info("calibration.run: focus pixel (%.3f, %.3f), was (%.3f, %.3f) (%s)", now[0], now[1], was[0], was[1], file);
    publish(d, "calibration", json_deep_copy(res));
    struct pending *p = pending_find(&d->pending, f->token);
    if (p)
        reply_ok(&p->req, res);
    else
        json_decref(res);
    focus_forget(d);
}

/* A film job is back (before or after the burn). */
static void focus_done(struct daemon *d, struct job *j)
{
    struct calibrate_job *cj = (struct calibrate_job *)j;
    struct focus_run *f = &state(d)->f;
    if (f->phase != F_BEFORE && f->phase != F_AFTER) {
        free(cj->image);
        return;
    }
    if (!j->ok) {
        free(cj->image);
        focus_end(d, j->code, "%s", j->message);
        return;
    }
    f->width = cj->width, f->height = cj->height;
    if (f->phase == F_BEFORE) {
        f->before = cj->image;
        burn(d, f);
        return;
    }
    const double *s = d->snap.stage.target_um;
    if (fabs(s[0] - f->stage[0]) > 0.01 || fabs(s[1] - f->stage[1]) > 0.01 || fabs(s[2] - f->stage[2]) > 0.01)
        focus_end(d, "incomplete", "the stage moved during the burn's calibration: repeat it");
    else
        focus_found(d, f, cj->image);
    free(cj->image);
}

/* The burn's reply is in: on to the second film. */
static void calibrate_tick(struct daemon *d, void *st)
{
    struct focus_run *f = &((struct calibrate_state *)st)->f;
    if (f->phase != F_BURN || !f->cap.done)
        return;
    json_t *rep = f->cap.reply, *res = json_object_get(rep, "result");
    if (!json_is_true(json_object_get(rep, "ok"))) {
        json_t *e = json_object_get(rep, "error");
        focus_end(d, json_string_value(json_object_get(e, "code")) ? json_string_value(json_object_get(e, "code")) : "internal",
                         "the test burn: %s", json_string_value(json_object_get(e, "message")));
        return;
    }
    const char *status = json_string_value(json_object_get(res, "status"));
    if (!status || strcmp(status, "done")) {
        focus_end(d, "incomplete", "the test burn ended %s: %s", status ? status : "?",
                         json_string_value(json_object_get(res, "reason")) ? json_string_value(json_object_get(res, "reason")) : "");
        return;
    }
    f->cut = json_incref(res);
    f->phase = F_AFTER;
    if (film_job(d, f))
        focus_end(d, "internal", "out of memory");
}

/* calibration.run with focus_at: checks, then the first film. */
static void start_focus(struct daemon *d, struct request *r, const struct calibrate_args *a)
{
    struct focus_run *f = &state(d)->f;
    const struct fesla_camera_info *ci = &d->in.camera_info;
    if (a->focus_at[0] < 0 || a->focus_at[1] < 0 || a->focus_at[0] > ci->sensor_width ||
        a->focus_at[1] > ci->sensor_height) {
        arg_bad(r, "focus_at", json_object_get(r->args, "focus_at"), "must be a pixel on the sensor");
        return;
    }
    double side = a->burn_um / d->cal.um_per_pixel, fits = fmin(ci->sensor_width, ci->sensor_height);
    if (!(side <= fits)) {
        reply_error(r, "invalid_argument", "burn_um", "calibration.run: burn_um: %g um is %.4g px, more than "
                    "the %g px sensor's smaller side (got %g)", a->burn_um, side, fits, a->burn_um);
        return;
    }
    if (!d->sup.armed_until_ns) {
        reply_error(r, "not_armed", NULL, "calibration.run: the focus burn fires the laser: arm first");
        return;
    }
    if (f->phase) {
        reply_error(r, "busy", NULL, "calibration.run: a focus burn is under way");
        return;
    }
    if (r->dry) {
        reply_ok(r, json_pack("{s[ff]sf}", "focus_at", a->focus_at[0], a->focus_at[1], "burn_um", a->burn_um));
        return;
    }
    struct pending *p = pending_new(&d->pending, r, PENDING_JOB);
    if (!p) {
        reply_error(r, "internal", NULL, "calibration.run: out of memory");
        return;
    }
    memset(f, 0, sizeof *f);
    f->token = p->token;
    f->aim[0] = a->focus_at[0], f->aim[1] = a->focus_at[1];
    memcpy(f->stage, d->snap.stage.target_um, sizeof f->stage);
    f->burn_um = a->burn_um, f->frames = (int)a->frames, f->min_snr = 8;
    f->cam = (struct fesla_camera_settings){a->exposure_ms * 1e-3, fmax(a->exposure_ms * 1e-3, ci->readout_s) + 0.01,
                                            {0, 0, ci->sensor_width, ci->sensor_height}, 1,
                                            fmin(a->em_gain, ci->max_em_gain), FESLA_TRIGGER_SOFTWARE};
    f->phase = F_BEFORE;
    instrument_camera_yield(&d->in); /* the live image lets go of the camera */
    d->in.camera_claimed = 1;
    if (film_job(d, f))
        focus_end(d, "internal", "out of memory");
    supervisor_publish_state(d, NULL);
}

static int calibrate_start(struct daemon *d, void **st, char *err, size_t n)
{
    struct calibrate_state *s = calloc(1, sizeof *s);
    if (!s)
        return snprintf(err, n, "calibrate: out of memory"), -1;
    s->listener = (struct job_listener){.ctx = s, .finished = burn_traced};
    jobs_listen(d, &s->listener);
    *st = s;
    return 0;
}

static void calibrate_stop(struct daemon *d, void *st)
{
    struct calibrate_state *s = st;
    if (s->f.phase)
        focus_end(d, "aborted", "the daemon is stopping");
    jobs_unlisten(d, &s->listener);
    free(s);
}

static const char *calibrate_state(struct daemon *d, void *st)
{
    return (d->job && d->job->run == calibrate_run) || ((struct calibrate_state *)st)->f.phase ? "calibrating" : NULL;
}

static const struct command commands[] = {
    {"calibration.run", ROLE_OPERATOR, cmd_calibrate}, /* measure camera <-> stage */
    {NULL, 0, NULL},
};

static const struct subsystem calibrate_subsystem = {
    .name = "calibrate",
    .order = 26,
    .commands = commands,
    .start = calibrate_start,
    .tick = calibrate_tick,
    .state = calibrate_state,
    .stop = calibrate_stop,
};
FESLAD_SUBSYSTEM(calibrate_subsystem)
