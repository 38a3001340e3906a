/* identify.c — the identification waves, run by the motion thread (see identify.h).
 *
 * Safety first and throughout: the beam is made safe before the first wave and every wave's
 * trigger lines are low, so neither the picker nor a line-driven shutter can follow it; a
 * stage that fails a wave (following error, lost link) is a fault like in a cut. The fit of
 * each axis runs here, between waves (about 0.1 s each), so the instrument is never moved
 * by anything else while the record is being read.
 */
#include "identify.h"

#include "motion_internal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Stop at once when asked to, or when someone armed the laser meanwhile. */
static int yield(struct motion_ctx *c, struct job *j)
{
    if (atomic_load(&j->abort))
        return job_error(j, "aborted", "stopped by an abort"), -1;
    if (atomic_load(&c->m->armed_until_ns))
        return job_error(j, "busy", "stopped: the laser was armed (identify before arming)"), -1;
    return 0;
}

static int device_error(struct motion_ctx *c, struct job *j, int rc, const char *what,
                        const struct fesla_derr *e)
{
    if (motion_is_device_fault(rc)) {
        motion_fault(c, rc, "stage: %s", e->message);
        j->fault = 1;
    }
    return job_error(j, "device_error", "stage: %s: %s", what, e->message), -1;
}

/* Run one wave from rest at its first sample; the recorder's trace into tr. */
static int run_wave(struct motion_ctx *c, struct identify_job *ij, const double (*pos)[3], size_t n,
                    struct fesla_trace_sample *tr)
{
    struct job *j = &ij->job;
    struct fesla_stage *st = c->m->in->stage;
    struct fesla_derr e = {0, ""};
    double off;
    int rc = motion_settle(c, pos[0], ij->settle_um, ij->settle_timeout_ms, &off, &e);
    if (rc < 0)
        return job_error(j, "device_error", "the stage did not settle at the start: %.3g um away", off), -1;
    if (rc)
        return device_error(c, j, rc, "settling", &e);
    struct fesla_wave w = {n, pos, NULL}; /* no trigger lines: nothing can fire */
    if ((rc = st->ops->load(st, &w, &e)))
        return device_error(c, j, rc, "loading the wave", &e);
    if (yield(c, j) || (rc = st->ops->start(st, 0, NULL, &e)))
        return rc ? device_error(c, j, rc, "starting the wave", &e) : -1;
    for (;;) {
        rc = st->ops->wait(st, 20, &e);
        if (rc == FESLA_OK)
            break;
        if (yield(c, j)) { /* an abort stops the wave from the control thread too */
            st->ops->abort(st, &e);
            return -1;
        }
        if (rc != FESLA_E_TIMEOUT)
            return device_error(c, j, rc, "the wave", &e);
        motion_report(c, 0, NULL);
    }
    size_t got = 0, k = 0;
    for (int quiet = 0; got < n && quiet < 50; quiet = k ? 0 : quiet + 1) {
        if ((rc = st->ops->read_trace(st, got, tr + got, n - got, &k, &e)))
            return device_error(c, j, rc, "reading the data recorder", &e);
        got += k;
        if (!k)
            motion_sleep_ns(1000000);
    }
    if (got != n)
        return job_error(j, "device_error", "stage: the data recorder gave %zu of %zu samples", got, n), -1;
    return 0;
}

/* One axis: its wave, its record, its fit. */
static int identify_axis(struct motion_ctx *c, struct identify_job *ij, int k, double (*pos)[3],
                         double (*cmd)[3], double (*act)[3], struct fesla_trace_sample *tr, size_t n)
{
    struct job *j = &ij->job;
    fesla_error fe;
    if (fesla_identify_wave(&ij->opt, &ij->prior, k, ij->centre, pos, &fe))
        return job_error(j, "invalid_argument", "%s: %s (got %s)", fe.field, fe.problem, fe.value), -1;
    if (run_wave(c, ij, (const double(*)[3])pos, n, tr))
        return -1;
    for (size_t i = 0; i < n; i++)
        for (int a = 0; a < 3; a++)
            cmd[i][a] = tr[i].cmd_um[a], act[i][a] = tr[i].act_um[a];
    ij->motion_s += n / ij->opt.excite.rate_hz;
    for (int a = 0; a < 3; a++) { /* how much the others moved while k was excited */
        if (a == k)
            continue;
        double ss = 0;
        for (size_t i = 0; i < n; i++)
            ss += (act[i][a] - act[0][a]) * (act[i][a] - act[0][a]);
        ij->cross_um[a] = fmax(ij->cross_um[a], sqrt(ss / n));
    }
    if (fesla_identify_fit(&ij->opt, &ij->prior, k, (const double(*)[3])cmd, (const double(*)[3])act, n,
                           &ij->fit[k], &ij->validation_rms_um[k], &fe))
        return job_error(j, "device_error", "axis %c: the fit failed: %s: %s (got %s)", "xyz"[k], fe.field,
                    fe.problem, fe.value), -1;
    motion_report(c, 1, NULL);
    return 0;
}

void identify_run(struct motion_ctx *c, struct job *j)
{
    struct identify_job *ij = (struct identify_job *)j;
    j->ok = 1;
    instrument_beam_safe(c->m->in); /* and it stays so: the waves carry no trigger lines */
    if (atomic_load(&c->m->fault)) {
        job_error(j, "fault", "refused: the instrument is in fault");
        return;
    }
    size_t n = fesla_identify_wave_length(&ij->opt);
    double(*pos)[3] = malloc(n * sizeof *pos), (*cmd)[3] = malloc(n * sizeof *cmd),
          (*act)[3] = malloc(n * sizeof *act);
    struct fesla_trace_sample *tr = malloc(n * sizeof *tr);
    if (!pos || !cmd || !act || !tr)
        job_error(j, "internal", "out of memory for %zu samples", n);
    for (int k = 0; k < 3 && j->ok; k++)
        if (ij->axes >> k & 1 && !yield(c, j))
            identify_axis(c, ij, k, pos, cmd, act, tr, n);
    free(pos), free(cmd), free(act), free(tr);
    /* back where it was, whatever happened (a failed wave stops where the stage is) */
    struct fesla_derr e = {0, ""};
    if (!j->fault)
        c->m->in->stage->ops->move(c->m->in->stage, ij->centre, &e);
}
