/* cmd_calibrate.c — calibration.run (operator): camera <-> stage measured, not typed.
 *
 * The job (calibrate.c, the motion thread) moves the stage in a small circle about where it
 * is and registers the images; here the fit becomes the calibration in effect (µm per pixel
 * and the image's rotation and mirror; the focus pixel and the embryo's angle stay), is
 * written to data_dir/calibration/calibration-<UTC>.json with its date and residuals, and is
 * published as a `calibration` event; config.get shows it with its source. A fit whose
 * residuals exceed max_residual_px, or a sample that moved meanwhile (the image back at the
 * start differs from the first by more than that), is refused as `incomplete` and changes
 * nothing. Refused while armed, in fault, busy, acquiring, or without a camera; an acquisition
 * cannot start while it runs (instrument.camera_claimed). Control thread.
 */
#include "feslad.h"

#include "calibrate.h"
#include "log.h"
#include "session.h"

#include <errno.h>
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
};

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
static int refuse(struct daemon *d, struct request *r, double step)
{
    if (!d->in.camera)
        return reply_error(r, "device_error", NULL, "calibration.run: needs a camera ([camera] section)"), -1;
    if (supervisor_refuse_busy_or_fault(d, r))
        return -1;
    if (d->sup.armed_until_ns)
        return reply_error(r, "busy", NULL, "calibration.run: refused while the laser is armed (disarm first)"), -1;
    if (session_running(d) || d->in.camera_claimed)
        return reply_error(r, "busy", NULL, "calibration.run: the camera is recording (acquire.stop first)"), -1;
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
                                             fmin(a->em_gain, ci->max_em_gain), FESLA_TRIGGER_INTERNAL};
    cj->settle_um = d->cfg.safety.settle_um;
    cj->settle_timeout_ms = d->cfg.safety.settle_timeout_ms + 1000;
    cj->job.kind = JOB_OTHER;
    cj->job.run = calibrate_run;
    cj->job.complete = calibrate_done;
    atomic_init(&cj->job.abort, ABORT_NONE);
    atomic_init(&cj->job.abort_ns, 0);
    cj->job.received_ns = r->received_ns;
    return cj;
}

static void cmd_calibrate(struct daemon *d, struct request *r)
{
    static const struct arg_spec spec[] = {
        {"step_um", ARG_NUMBER, offsetof(struct calibrate_args, step_um), 0.2, 50, NULL, 0, 0, NULL},
        {"frames", ARG_INTEGER, offsetof(struct calibrate_args, frames), 1, 64, NULL, 0, 0, NULL},
        {"exposure_ms", ARG_NUMBER, offsetof(struct calibrate_args, exposure_ms), 0.1, 2000, NULL, 0, 0, NULL},
        {"em_gain", ARG_NUMBER, offsetof(struct calibrate_args, em_gain), 1, 1e5, NULL, 0, 0, NULL},
        {"max_residual_px", ARG_NUMBER, offsetof(struct calibrate_args, max_residual_px), 0.001, 100, NULL, 0, 0, NULL},
        {NULL, 0, 0, 0, 0, NULL, 0, 0, NULL},
    };
    /* about 30 pixels at the pixel size believed now: far enough to measure, near enough to
     * keep most of the image in common */
    struct calibrate_args a = {fmin(20, fmax(2, 30 * d->cal.um_per_pixel)), 50, 300, 0.5, 4};
    if (args_parse(r, spec, &a, NULL) || refuse(d, r, a.step_um))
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
    d->in.camera_claimed = 1;
    log_info("calibration.run: a circle of %.3g um about (%.3f, %.3f) um, %d frames each", a.step_um,
             cj->centre[0], cj->centre[1], cj->frames);
    jobs_submit(d, &cj->job);
    supervisor_publish_state(d, NULL);
}

static const char *calibrate_state(struct daemon *d, void *st)
{
    (void)st;
    return d->job && d->job->run == calibrate_run ? "calibrating" : NULL;
}

static const struct command commands[] = {
    {"calibration.run", ROLE_OPERATOR, cmd_calibrate}, /* measure camera <-> stage */
    {NULL, 0, NULL},
};

static const struct subsystem calibrate_subsystem = {
    .name = "calibrate",
    .order = 26,
    .commands = commands,
    .state = calibrate_state,
};
FESLAD_SUBSYSTEM(calibrate_subsystem)
