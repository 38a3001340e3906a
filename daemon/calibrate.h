/* calibrate.h — calibration.run's measurement as a motion-thread job (calibrate.c) and what
 * its command (cmd_calibrate.c) gives it and gets back.
 *
 * Camera <-> stage: the job makes the beam safe, films the sample at the stage's position and
 * at CAL_POINTS positions on a circle of step_um about it (each after the stage settled,
 * averaging `frames` frames that began after it), and once more back at the start, so a
 * sample that moved meanwhile shows as drift; then registers every image against the first
 * and fits the map (register.h). It owns the camera for its run (the command refuses
 * acquisitions meanwhile) and touches no beam device but to keep them safe.
 *
 * Film (CAL_FILM): the mean of `frames` frames where the stage is, into image; the focus burn
 * (cmd_calibrate.c) films before and after its test burn.
 */
#ifndef FESLAD_CALIBRATE_H
#define FESLAD_CALIBRATE_H

#include "motion.h"
#include "register.h"

#define CAL_POINTS 8

enum calibrate_mode { CAL_CAMERA = 0, CAL_FILM };

struct calibrate_job {
    struct job job;                  /* first: the motion thread and jobs.c see a job */
    /* in */
    int mode;                        /* enum calibrate_mode */
    double centre[3];                /* stage frame: where it starts and ends */
    double step_um;
    int frames;                      /* averaged per position */
    struct fesla_camera_settings cam;
    double settle_um, settle_timeout_ms;
    /* out (ok, code and message in job) */
    double ds[CAL_POINTS][2];        /* stage offsets, um */
    double du[CAL_POINTS][2];        /* image shifts, px */
    double drift_px[2];              /* the image back at the start against the first */
    struct register_fit fit;
    int width, height;
    float *image;                    /* CAL_FILM: width x height, the command's to free */
};

/* The job's run() (motion thread). */
void calibrate_run(struct motion_ctx *c, struct job *j);

#endif
