/* calibrate.c — the camera <-> stage measurement, run by the motion thread (calibrate.h).
 *
 * The beam is made safe first and stays so: nothing here opens a shutter or a picker. The
 * stage goes to each position, settles, and only frames whose exposure began after it settled
 * are averaged, so no image is smeared by the move. The registrations and the fit run here,
 * after the last move (a fraction of a second), while nothing else may use the stage.
 */
#include "calibrate.h"

#include "motion_internal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int yield(struct motion_ctx *c, struct job *j)
{
    if (atomic_load(&j->abort))
        return job_error(j, "aborted", "stopped by an abort"), -1;
    /* the focus burn films while armed, on purpose; the camera's calibration never is */
    if (((struct calibrate_job *)j)->mode == CAL_CAMERA && atomic_load(&c->m->armed_until_ns))
        return job_error(j, "busy", "stopped: the laser was armed (calibrate before arming)"), -1;
    return 0;
}

static int fail(struct motion_ctx *c, struct job *j, int rc, const char *what,
                const struct fesla_derr *e)
{
    if (motion_is_device_fault(rc) && strncmp(what, "camera", 6)) {
        motion_fault(c, rc, "stage: %s", e->message);
        j->fault = 1;
    }
    return job_error(j, "device_error", "%s: %s", what, e->message), -1;
}

/* Move to target and wait until it is there and still. */
static int go(struct motion_ctx *c, struct calibrate_job *cj, const double target[3])
{
    struct fesla_stage *st = c->m->in->stage;
    struct fesla_derr e = {0, ""};
    double off;
    trail_depart(&c->m->in->trail, fesla_now_ns());
    int rc = st->ops->move(st, target, &e);
    if (rc)
        return fail(c, &cj->job, rc, "stage: move", &e);
    rc = motion_settle(c, target, cj->settle_um, cj->settle_timeout_ms, &off, &e);
    if (rc < 0)
        return job_error(&cj->job, "device_error", "the stage did not settle: %.3g um from (%.3f, %.3f) um",
                         off, target[0], target[1]), -1;
    return rc ? fail(c, &cj->job, rc, "stage: settling", &e) : 0;
}

/* The next frame that began after `after` into buf; -1 after job_error. */
static int one_frame(struct motion_ctx *c, struct calibrate_job *cj, int64_t after, uint16_t *buf)
{
    struct fesla_camera *cam = c->m->in->camera;
    size_t npx = (size_t)cj->width * cj->height;
    /* a camera that stopped sending, not one that is slow under load */
    int64_t until = fesla_now_ns() + (int64_t)((cj->cam.exposure_s + 30) * 1e9);
    for (;;) {
        if (yield(c, &cj->job))
            return -1;
        if (fesla_now_ns() > until)
            return job_error(&cj->job, "device_error", "camera: no frame in 30 s"), -1;
        struct fesla_frame f = {.pixels = buf, .capacity = npx};
        struct fesla_derr e = {0, ""};
        int rc = cam->ops->read_frame(cam, &f, 50, &e);
        motion_report(c, 0, NULL);
        if (rc == FESLA_E_TIMEOUT)
            continue;
        if (rc && rc != FESLA_E_OVERRUN)
            return fail(c, &cj->job, rc, "camera", &e);
        if (f.t_start_ns >= after && f.width == cj->width && f.height == cj->height)
            return 0;
    }
}

/* The mean of `frames` frames exposed after `after`, into img (w x h): each one triggered
 * then, so a camera that cannot keep pace (a loaded simulator) never hands over an image of
 * an earlier moment. */
static int film(struct motion_ctx *c, struct calibrate_job *cj, int64_t after, uint16_t *buf, float *img)
{
    struct fesla_camera *cam = c->m->in->camera;
    size_t npx = (size_t)cj->width * cj->height;
    memset(img, 0, npx * sizeof *img);
    for (int got = 0; got < cj->frames; got++) {
        struct fesla_derr e = {0, ""};
        int rc = cam->ops->trigger(cam, &e);
        if (rc)
            return fail(c, &cj->job, rc, "camera: trigger", &e);
        if (one_frame(c, cj, after, buf))
            return -1;
        for (size_t i = 0; i < npx; i++)
            img[i] += buf[i] / (float)cj->frames;
    }
    return 0;
}

/* Every position filmed into imgs[0 .. CAL_POINTS + 1]: the start, the circle, the start again. */
static int tour(struct motion_ctx *c, struct calibrate_job *cj, uint16_t *buf, float **imgs)
{
    for (int i = 0; i < CAL_POINTS + 2; i++) {
        double t[3] = {cj->centre[0], cj->centre[1], cj->centre[2]};
        if (i >= 1 && i <= CAL_POINTS) {
            double a = 2 * M_PI * (i - 1) / CAL_POINTS;
            cj->ds[i - 1][0] = cj->step_um * cos(a), cj->ds[i - 1][1] = cj->step_um * sin(a);
            t[0] += cj->ds[i - 1][0], t[1] += cj->ds[i - 1][1];
        }
        if (yield(c, &cj->job) || go(c, cj, t))
            return -1;
        if (film(c, cj, fesla_now_ns(), buf, imgs[i]))
            return -1;
    }
    return 0;
}

static int measure(struct motion_ctx *c, struct calibrate_job *cj, float **imgs)
{
    struct job *j = &cj->job;
    for (int i = 1; i <= CAL_POINTS + 1; i++) {
        double d[2];
        char why[96];
        if (register_check_size(cj->width, cj->height, why, sizeof why))
            return job_error(j, "device_error", "camera: %s", why), -1;
        if (register_shift(imgs[0], imgs[i], cj->width, cj->height, d))
            return job_error(j, "internal", "out of memory registering images"), -1;
        if (i <= CAL_POINTS)
            cj->du[i - 1][0] = d[0], cj->du[i - 1][1] = d[1];
        else
            cj->drift_px[0] = d[0], cj->drift_px[1] = d[1];
        motion_report(c, 0, NULL);
    }
    if (register_fit((const double(*)[2])cj->ds, (const double(*)[2])cj->du, CAL_POINTS, &cj->fit))
        return job_error(j, "incomplete", "the image shifts do not determine a map"), -1;
    return 0;
}

void calibrate_run(struct motion_ctx *c, struct job *j)
{
    struct calibrate_job *cj = (struct calibrate_job *)j;
    struct fesla_camera *cam = c->m->in->camera;
    struct fesla_derr e = {0, ""};
    j->ok = 1;
    instrument_beam_safe(c->m->in);
    if (atomic_load(&c->m->fault)) {
        job_error(j, "fault", "refused: the instrument is in fault");
        return;
    }
    cj->width = cj->cam.roi[2] / cj->cam.binning, cj->height = cj->cam.roi[3] / cj->cam.binning;
    size_t npx = (size_t)cj->width * cj->height;
    uint16_t *buf = malloc(npx * sizeof *buf);
    float *imgs[CAL_POINTS + 2] = {0};
    int ok = buf != NULL;
    for (int i = 0; i < CAL_POINTS + 2; i++)
        ok = ok && (imgs[i] = malloc(npx * sizeof *imgs[i])) != NULL;
    int rc = 0;
    if (!ok)
        job_error(j, "internal", "out of memory for %zu-pixel images", npx);
    else if ((rc = cam->ops->configure(cam, &cj->cam, &e)) || (rc = cam->ops->start(cam, 0, &e)))
        fail(c, j, rc, "camera", &e);
    else if (cj->mode == CAL_FILM) {
        if (!film(c, cj, fesla_now_ns(), buf, imgs[0]))
            cj->image = imgs[0], imgs[0] = NULL;
        cam->ops->stop(cam, &e);
    } else {
        int toured = !tour(c, cj, buf, imgs);
        cam->ops->stop(cam, &e);
        if (toured)
            measure(c, cj, imgs);
    }
    free(buf);
    for (int i = 0; i < CAL_POINTS + 2; i++)
        free(imgs[i]);
    if (!j->fault && cj->mode == CAL_CAMERA) /* back where it was, whatever happened */
        c->m->in->stage->ops->move(c->m->in->stage, cj->centre, &e);
}
