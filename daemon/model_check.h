/* model_check.h — every cut checks the model it was planned with against its own trace.
 *
 * The motion thread runs the check once a cut's beam is safe (cut.c): the recorded stage
 * motion against what the plan's model predicts from the same commands, and the deviation of
 * each axis' frequency, damping, gain and delay that the difference implies, judged against
 * the model's uncertainty box (patterns/fesla-identify.h). The control thread puts the result
 * into the cut's reply, its `cut` event and the run file's /cuts, and warns (`model_drift`)
 * when the stage has left its box (cmd_identify.c). Also: the model in use as `status` and
 * `config.get` show it. Pure computation: either thread.
 */
#ifndef FESLAD_MODEL_CHECK_H
#define FESLAD_MODEL_CHECK_H

#include "fesla-driver.h"
#include "fesla-identify.h"

#include <jansson.h>
#include <stddef.h>

struct model_check {
    int done;                /* 0: not run (too short a trace, or a failure) */
    char model[32];          /* the model the cut was planned with */
    fesla_trace_check c;
};

/* The stage-frame trace of a cut (as the recorder gave it, wave samples from 0) against the
 * model it was planned with. Costs a few milliseconds per 10 000 samples. */
void model_check_cut(const fesla_model *m, double rate_hz, const struct fesla_trace_sample *tr,
                     size_t n, struct model_check *out);
/* {model, rms_um: [x,y,z], max_um, deviation: {x: {f_rel, zeta_rel, gain_rel, delay_us,
 * sd: {...}}, ...}, outside_box, message}, or null if not done. */
json_t *model_check_json(const struct model_check *mc);

/* What a run file's /cuts keeps of it: the worst axis' rms and max, the drift flag, and the
 * whole check as JSON text (*json malloc'd, NULL if the check did not run); rms and max are
 * NaN then. */
void model_check_record(const struct model_check *mc, double *rms_um, double *max_um, int *drift,
                        char **json);

/* The model in use: {name, source, identified: null | {date, stage, method, age_s,
 * validation_rms_um}, axes: {x: {f_hz, zeta, gain, delay_us, box: {f_hz, zeta, gain,
 * delay_us}}, ...}}. */
json_t *model_info_json(const fesla_model *m, const char *source);
/* Seconds since an identified model's date (ISO 8601 UTC), -1 if it has none. */
double model_age_s(const fesla_model *m);

#endif
