/* identify.h — stage identification as a motion-thread job (identify.c) and what its command
 * (cmd_identify.c) gives it and gets back.
 *
 * The job makes the beam safe, then per axis runs one identification wave from rest
 * (patterns/fesla-identify.h: an excitation, then a validation signal; trigger lines all
 * low), reads the data recorder's whole trace and fits the axis. It yields at once to an
 * abort, to arming (the operator wants to cut) and to any device error. It touches nothing
 * but the stage; the control thread turns its fits into a model (cmd_identify.c).
 */
#ifndef FESLAD_IDENTIFY_H
#define FESLAD_IDENTIFY_H

#include "motion.h"

#include "fesla-identify.h"

struct identify_job {
    struct job job;                  /* first: the motion thread and jobs.c see a job */
    /* in */
    fesla_identify_options opt;
    fesla_model prior;               /* scales the waves and starts the fits */
    unsigned axes;                   /* bit k: identify axis k */
    double centre[3];                /* stage frame: where the waves go about, and end */
    double settle_um, settle_timeout_ms;
    /* out (ok, code and message in job) */
    fesla_axis_fit fit[3];
    double validation_rms_um[3];
    double motion_s;                 /* how long the waves ran, in total */
    double cross_um[3];              /* rms motion of each axis while another was excited */
};

/* The job's run() (motion thread). */
void identify_run(struct motion_ctx *c, struct job *j);

#endif
