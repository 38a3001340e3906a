/* planner.h — the planner thread: patterns become waves the stage can run, off the control
 * thread so that a long plan never delays an answer to anyone.
 *
 * A request carries everything planning needs (pattern, anchor, start position, options,
 * calibration) and comes back with either a prepared cut or an error naming the field.
 * Prepared cuts are immutable and reference-counted. The control thread keeps the last few
 * (struct plan_cache), keyed by everything a plan depends on, so a cut that repeats a dry run
 * (or an earlier cut from the same place) starts without a round trip to this thread.
 */
#ifndef FESLAD_PLANNER_H
#define FESLAD_PLANNER_H

#include "calibration.h"
#include "config.h"

#include <jansson.h>
#include <stdatomic.h>
#include <stdint.h>

/* A planned cut, ready for the motion thread; immutable once made. */
struct prepared {
    atomic_int refs;
    char *key;
    fesla_pattern *pattern;
    char *pattern_json;              /* normalised, every default filled in */
    double anchor[3];                /* stage setpoint that puts the sample origin in focus */
    double from[3];                  /* sample frame: where the plan starts and ends */
    struct calibration cal;
    fesla_plan_options opt;
    size_t n;                        /* samples at opt.rate_hz */
    double (*pos)[3];                /* stage setpoints */
    double (*pred)[3];               /* predicted actual stage position (the plan's model) */
    uint8_t *lines;                  /* FESLA_LINE_* */
    int64_t gated;                   /* samples with the gate on */
    double first_gate_s, last_gate_s;
    double tolerance_um;
    char raster[32], shaper[16];
    char outcome[12];                /* "complete", or "partial" when allow_partial asked */
    double box_coverage;             /* worst predicted coverage over the model's box */
    char box_stage[64];              /* where it is worst */
    json_t *summary;                 /* fesla-plan's summary, if evaluated (dry runs) */
    fesla_model model;               /* what it was planned for: every cut checks it (model_check.h) */
};

void prepared_ref(struct prepared *p);
void prepared_unref(struct prepared *p);

enum plan_kind { PLAN_DRY_RUN, PLAN_FOR_CUT };

struct daemon;

struct plan_request {
    uint64_t token;                  /* the control thread's */
    /* control thread: called with the request when the planner is done (or at once, from the
     * cache); it owns the request then */
    void (*done)(struct daemon *d, struct plan_request *r);
    int kind;
    int detail;                      /* dry run: add the path and the predicted pulses */
    int64_t first, count;            /* detail 2: the page of samples [first, first + count) */
    fesla_pattern *pattern;          /* owned by the request */
    fesla_plan_options opt;          /* anchor, from, rotation, rates, delays, budget */
    fesla_model model;
    struct calibration cal;
    struct safety_cfg safety;
    int shutter_line;
    char *key;                       /* plan_key(), if the control thread made it */
    /* out; prep may also come in set (a cache hit that wants its detail) */
    int ok;
    char code[24];                   /* API error code when !ok */
    char field[128], message[480];
    struct prepared *prep;
    json_t *detail_json;
    int cached;
    double plan_ms;
};

/* Everything a plan depends on, as text: equal keys, equal plans (caller frees). */
char *plan_key(const struct plan_request *r, const char *pattern_json);

struct plan_cache {
    struct prepared *slot[8];        /* most recent first */
};
struct prepared *plan_cache_find(struct plan_cache *c, const char *key);
void plan_cache_put(struct plan_cache *c, struct prepared *p);
void plan_cache_free(struct plan_cache *c);
/* What it holds against its bounds: {plans, samples, max_plans, max_samples} (for status). */
json_t *plan_cache_json(const struct plan_cache *c);

struct planner;

/* Starts the thread; requests arrive and return as pointers on an inproc PAIR at endpoint. */
struct planner *planner_start(void *zctx, const char *endpoint);
void planner_stop(struct planner *p);
void plan_request_free(struct plan_request *r);

#endif
