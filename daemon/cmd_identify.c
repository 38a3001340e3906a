/* cmd_identify.c — knowing the stage: stage.identify (operator), the model in use, and the
 * check of every cut against it.
 *
 * stage.identify runs identification waves on the stage (identify.c, the motion thread;
 * beam safe throughout), makes the fits into a model with its identified box
 * (patterns/fesla-identify.h), writes it to data_dir/models/identified-<UTC>.json and
 * publishes it as a `model` event; from then on new plans use it. A stage identified far
 * outside its prior's box (the wrong stage, a loose mount, a broken sensor) is reported by
 * name and its model kept aside (rejected-<UTC>.json) unless the request says "accept": true.
 * At start, `[planner] model = identified` (the default) takes the latest model identified on
 * this same stage (the same [stage] section), else the p545 prior.
 *
 * Every cut's trace comes back checked against the model it was planned with (model_check.h);
 * a cut that left the box publishes `model_drift`, `status` shows it until the next
 * identification, and with `[planner] on_drift = refuse` further cuts are refused (cuts.c).
 * Control thread.
 */
#include "feslad.h"

#include "identify.h"
#include "log.h"

#include <dirent.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

struct identify_state {
    char dir[1024];          /* data_dir/models */
    char stage[96];          /* which stage: its [stage] section, as text */
    fesla_model prior;       /* what identification starts from, and checks against */
    json_t *drift;           /* the last cut that left its box, or NULL */
};

static const struct subsystem identify_subsystem;

static struct identify_state *state(struct daemon *d)
{
    return subsystem_state(d, &identify_subsystem);
}

/* ---- the stage and its model files --------------------------------------------------------- */

/* The stage's identity: its driver and options, the way the configuration names it. */
static void stage_identity(struct daemon *d, char *out, size_t n)
{
    struct fesla_option o[64];
    size_t k = config_device_options(&d->cfg, "stage", o, 64);
    int len = snprintf(out, n, "%s", config_get(&d->cfg, "stage", "driver"));
    for (size_t i = 0; i < k && len >= 0 && (size_t)len < n; i++)
        len += snprintf(out + len, n - len, " %s=%s", o[i].key, o[i].value);
}

static int read_model(const char *path, fesla_model *m, char *err, size_t n)
{
    FILE *f = fopen(path, "rb");
    if (!f)
        return snprintf(err, n, "%.1300s: %.200s", path, strerror(errno)), -1;
    static char text[1 << 16];
    size_t len = fread(text, 1, sizeof text - 1, f);
    fclose(f);
    text[len] = 0;
    fesla_error pe;
    if (fesla_model_parse(m, text, len, &pe))
        return snprintf(err, n, "%.1200s: %s: %s (got %s)", path, pe.field, pe.problem, pe.value), -1;
    return 0;
}

/* The newest identified-*.json of this stage (names sort by their UTC stamp). */
static int latest_model(struct identify_state *s, fesla_model *m, char *path, size_t n)
{
    DIR *dir = opendir(s->dir);
    if (!dir)
        return -1;
    char best[256] = "";
    struct dirent *e;
    while ((e = readdir(dir)))
        if (!strncmp(e->d_name, "identified-", 11) && strstr(e->d_name, ".json") &&
            strcmp(e->d_name, best) > 0 && strlen(e->d_name) < sizeof best) {
            char p[1400], err[1800];
            fesla_model cand;
            snprintf(p, sizeof p, "%s/%s", s->dir, e->d_name);
            if (read_model(p, &cand, err, sizeof err) == 0 && !strcmp(cand.identified.stage, s->stage))
                snprintf(best, sizeof best, "%s", e->d_name);
            else if (read_model(p, &cand, err, sizeof err))
                log_warn("models: %s (skipped)", err);
        }
    closedir(dir);
    if (!best[0])
        return -1;
    char err[1800];
    snprintf(path, n, "%s/%s", s->dir, best);
    return read_model(path, m, err, sizeof err);
}

/* mkdir -p: the data dir itself may not exist yet. */
static void make_dirs(const char *dir)
{
    char p[1024];
    snprintf(p, sizeof p, "%s", dir);
    for (char *c = p + 1; *c; c++)
        if (*c == '/') {
            *c = 0;
            mkdir(p, 0775);
            *c = '/';
        }
    mkdir(p, 0775);
}

static int write_model(const char *dir, const char *path, const fesla_model *m, char *err, size_t n)
{
    make_dirs(dir);
    char *text = fesla_model_to_json(m), tmp[1400];
    snprintf(tmp, sizeof tmp, "%.1300s.part", path);
    FILE *f = text ? fopen(tmp, "wb") : NULL;
    int ok = f && fputs(text, f) >= 0 && fputc('\n', f) != EOF;
    ok = f && fclose(f) == 0 && ok;
    free(text);
    if (!ok || rename(tmp, path)) {
        snprintf(err, n, "%.1300s: %.200s", path, strerror(errno));
        unlink(tmp);
        return -1;
    }
    return 0;
}

/* ---- results as JSON --------------------------------------------------------------------- */

static json_t *fit_json(const struct identify_job *ij, int k)
{
    const fesla_axis_fit *f = &ij->fit[k];
    json_t *o = json_pack("{sfsfsfsfs{sfsfsfsf}sfsf}", "f_hz", f->d.f_hz, "zeta", f->d.zeta, "gain",
                          f->d.gain, "delay_us", f->d.delay_s * 1e6, "sd", "f_hz", f->sd_f_hz, "zeta",
                          f->sd_zeta, "gain", f->sd_gain, "delay_us", f->sd_delay_s * 1e6,
                          "fit_rms_um", f->rms_um, "validation_rms_um", ij->validation_rms_um[k]);
    if (f->d.mode2_weight != 0)
        json_object_set_new(o, "mode2", json_pack("{sfsfsf}", "f_hz", f->d.f_hz * f->d.mode2_ratio,
                                                  "zeta", f->d.mode2_zeta, "weight", f->d.mode2_weight));
    return o;
}

static json_t *result_json(const struct identify_job *ij, const fesla_model *m, const char *file,
                           int used, const char *outside)
{
    json_t *fits = json_object();
    for (int k = 0; k < 3; k++)
        if (ij->axes >> k & 1)
            json_object_set_new(fits, (const char *[]){"x", "y", "z"}[k], fit_json(ij, k));
    return json_pack("{sssbsososos[fff]sf}", "file", file, "used", used, "outside_prior",
                     outside[0] ? json_string(outside) : json_null(), "fit", fits, "model",
                     model_info_json(m, file), "cross_motion_um", ij->cross_um[0], ij->cross_um[1],
                     ij->cross_um[2], "duration_s", ij->motion_s);
}

/* ---- stage.identify ------------------------------------------------------------------------- */

static void fill_identified(struct identify_state *s, const struct identify_job *ij, fesla_model *m)
{
    fesla_identified *id = &m->identified;
    time_t now = time(NULL);
    struct tm tm;
    gmtime_r(&now, &tm);
    strftime(id->date, sizeof id->date, "%Y-%m-%dT%H:%M:%SZ", &tm);
    snprintf(id->stage, sizeof id->stage, "%s", s->stage);
    const fesla_excite_options *e = &ij->opt.excite;
    char method[160];
    snprintf(method, sizeof method, "%s %g-%g Hz, %g s + %g s validation per axis",
             fesla_excitation_name(e->kind), e->f_lo_hz, e->f_hi_hz, e->duration_s,
             ij->opt.validation.duration_s);
    snprintf(id->method, sizeof id->method, "%.*s", (int)sizeof id->method - 1, method);
    memcpy(id->validation_rms_um, ij->validation_rms_um, sizeof id->validation_rms_um);
    id->duration_s = ij->motion_s;
    snprintf(id->notes, sizeof id->notes,
             "box: the fit's estimate and the single mode the planner uses, +- (3 sd + 2 %% f, "
             "10 %% zeta, 0.5 %% gain, 10 us delay); docs/identify.md");
}

/* The fits are back: a model, its file, and (unless it is far from its prior) its use. */
static void identify_done(struct daemon *d, struct job *j)
{
    struct identify_job *ij = (struct identify_job *)j;
    struct identify_state *s = state(d);
    struct pending *p = pending_find(&d->pending, j->token);
    struct request *r = p ? &p->req : NULL;
    if (r)
        r->cmd = "stage.identify";
    if (!j->ok) {
        log_warn("stage.identify: %s", j->message);
        if (r)
            reply_error(r, j->code, NULL, "stage.identify: %s", j->message);
    } else {
        fesla_identify_margin mg;
        fesla_identify_margin_default(&mg);
        fesla_model m;
        fesla_error e;
        char outside[512], file[1200], err[1800];
        int rc = fesla_identify_model(&d->cfg.model, ij->fit, ij->axes, &mg, ij->opt.excite.rate_hz, &m, &e);
        fill_identified(s, ij, &m);
        int far = fesla_identify_outside_prior(&s->prior, ij->fit, ij->axes, &mg, outside, sizeof outside);
        int accept = p && p->extra && json_is_true(json_object_get(p->extra, "accept"));
        int use = !rc && (!far || accept);
        char stamp[32];
        snprintf(stamp, sizeof stamp, "%.19s", m.identified.date); /* 2025-05-01T12:00:00 */
        for (char *c = stamp; *c; c++)
            if (*c == ':')
                *c = '-';
        snprintf(file, sizeof file, "%s/%s-%.20sZ.json", s->dir, use ? "identified" : "rejected", stamp);
        if (rc)
            snprintf(outside, sizeof outside, "the fits make no valid model: %s: %s (got %s)", e.field,
                     e.problem, e.value);
        if (!rc && write_model(s->dir, file, &m, err, sizeof err)) {
            log_warn("stage.identify: %s", err);
            snprintf(file, sizeof file, "(not saved: %.1100s)", err);
        }
        if (use) {
            d->cfg.model = m;
            snprintf(d->cfg.model_source, sizeof d->cfg.model_source, "%s", file);
            d->model_drift[0] = 0;
            json_decref(s->drift);
            s->drift = NULL;
        }
        json_t *res = result_json(ij, &m, file, use, outside);
        log_info("stage.identify: %s (%s)%s%s", use ? "in use" : "NOT used", file, outside[0] ? ": " : "",
                 outside);
        publish(d, "model", json_deep_copy(res));
        if (r && use)
            reply_ok(r, res);
        else {
            json_decref(res);
            if (r)
                reply_error(r, rc ? "internal" : "outside_prior", rc ? NULL : "accept",
                            "stage.identify: %s; the model was not used (kept as %s)%s", outside, file,
                            rc ? "" : ": repeat with \"accept\": true to plan for this stage");
        }
    }
    if (p)
        pending_drop(&d->pending, p);
    supervisor_publish_state(d, NULL);
}

struct identify_args {
    const char *axes;
    int excitation; /* enum fesla_excitation: EXCITATIONS is in its order */
    int accept;
};

static const char *const EXCITATIONS[] = {"multisine", "chirp", "steps", NULL};

/* The waves go about where the stage is: they must fit its range. */
static int check_room(struct daemon *d, const struct request *r, const fesla_identify_options *o)
{
    double reach = o->excite.amplitude_um * 1.5;
    const double *c = d->snap.stage.target_um;
    for (int k = 0; k < 3; k++)
        if (c[k] - reach < d->in.limits.min_um[k] || c[k] + reach > d->in.limits.max_um[k]) {
            reply_error(r, "invalid_argument", NULL,
                        "stage.identify: the stage at %c = %.3f um is within %.1f um of its range's end "
                        "(%g..%g um): move it first",
                        "xyz"[k], c[k], reach, d->in.limits.min_um[k], d->in.limits.max_um[k]);
            return -1;
        }
    if (fesla_identify_wave_length(o) > d->in.limits.max_wave) {
        reply_error(r, "device_error", NULL, "stage.identify: the stage takes waves of %zu samples, "
                    "identification needs %zu", d->in.limits.max_wave, fesla_identify_wave_length(o));
        return -1;
    }
    return 0;
}

/* Parse axes ("xyz", "x", "zy", ...) into a mask; -1 after replying. */
static int axes_mask(const struct request *r, const char *axes, unsigned *mask)
{
    *mask = 0;
    for (const char *c = axes; *c; c++) {
        const char *at = strchr("xyz", *c);
        if (!at || !*c || (*mask >> (at - "xyz") & 1))
            return arg_bad(r, "axes", json_object_get(r->args, "axes"),
                           "must name each of x, y, z at most once (e.g. \"xyz\")");
        *mask |= 1u << (at - "xyz");
    }
    if (!*mask)
        return arg_bad(r, "axes", json_object_get(r->args, "axes"), "must name at least one axis");
    return 0;
}

static struct identify_job *new_job(struct daemon *d, const struct request *r,
                                    const struct identify_args *a, unsigned mask)
{
    struct identify_state *s = state(d);
    struct identify_job *ij = calloc(1, sizeof *ij);
    if (!ij)
        return NULL;
    fesla_identify_options_default(&ij->opt);
    ij->opt.excite.rate_hz = ij->opt.validation.rate_hz = d->in.limits.servo_rate_hz;
    ij->opt.excite.kind = ij->opt.validation.kind = (fesla_excitation)a->excitation;
    ij->opt.excite.v_max_um_s = ij->opt.validation.v_max_um_s = d->cfg.model.v_max_um_s;
    ij->opt.excite.a_max_um_s2 = ij->opt.validation.a_max_um_s2 = d->cfg.model.a_max_um_s2;
    ij->opt.excite.j_max_um_s3 = ij->opt.validation.j_max_um_s3 = d->cfg.model.j_max_um_s3;
    ij->prior = s->prior;
    ij->axes = mask;
    memcpy(ij->centre, d->snap.stage.target_um, sizeof ij->centre);
    ij->settle_um = d->cfg.safety.settle_um;
    ij->settle_timeout_ms = d->cfg.safety.settle_timeout_ms + 500;
    ij->job.kind = JOB_OTHER;
    ij->job.run = identify_run;
    ij->job.complete = identify_done;
    atomic_init(&ij->job.abort, ABORT_NONE);
    atomic_init(&ij->job.abort_ns, 0);
    atomic_init(&ij->job.abort_from_ns, 0);
    ij->job.received_ns = r->received_ns;
    return ij;
}

static void cmd_identify(struct daemon *d, struct request *r)
{
    static const struct arg_spec spec[] = {
        {"axes", ARG_STRING, offsetof(struct identify_args, axes), 0, 0, NULL, 0, 0, NULL},
        {"excitation", ARG_CHOICE, offsetof(struct identify_args, excitation), 0, 0, EXCITATIONS, 0, 0, NULL},
        {"accept", ARG_BOOL, offsetof(struct identify_args, accept), 0, 0, NULL, 0, 0, NULL},
        {NULL, 0, 0, 0, 0, NULL, 0, 0, NULL},
    };
    struct identify_args a = {"xyz", FESLA_EXCITE_CHIRP, 0};
    if (args_parse(r, spec, &a, NULL))
        return;
    unsigned mask;
    if (axes_mask(r, a.axes, &mask))
        return;
    if (supervisor_refuse_busy_or_fault(d, r))
        return;
    if (d->sup.armed_until_ns) {
        reply_error(r, "busy", NULL, "stage.identify: refused while the laser is armed (disarm first)");
        return;
    }
    struct identify_job *ij = new_job(d, r, &a, mask);
    if (!ij || check_room(d, r, &ij->opt)) {
        if (!ij)
            reply_error(r, "internal", NULL, "stage.identify: out of memory");
        free(ij);
        return;
    }
    if (r->dry) {
        reply_ok(r, json_pack("{sfsI}", "duration_s",
                              __builtin_popcount(mask) * fesla_identify_wave_length(&ij->opt) /
                                  ij->opt.excite.rate_hz,
                              "axes", (json_int_t)mask));
        free(ij);
        return;
    }
    struct pending *p = pending_new(&d->pending, r, PENDING_JOB);
    if (!p) {
        free(ij);
        reply_error(r, "internal", NULL, "stage.identify: out of memory");
        return;
    }
    p->extra = json_pack("{sb}", "accept", a.accept);
    ij->job.token = p->token;
    log_info("stage.identify: axes %s, %s, about (%.3f, %.3f, %.3f) um", a.axes,
             fesla_excitation_name(ij->opt.excite.kind), ij->centre[0], ij->centre[1], ij->centre[2]);
    jobs_submit(d, &ij->job);
    supervisor_publish_state(d, NULL);
}

/* ---- every cut checks the model -------------------------------------------------------------- */

static void cut_checked(void *ctx, struct daemon *d, const struct job *j)
{
    struct identify_state *s = ctx;
    if (j->kind != JOB_CUT || !j->check.done || !j->check.c.outside)
        return;
    snprintf(d->model_drift, sizeof d->model_drift, "cut %u: %s", j->cut_id, j->check.c.message);
    json_decref(s->drift);
    s->drift = json_pack("{sIsssoss}", "cut_id", (json_int_t)j->cut_id, "message", j->check.c.message,
                         "check", model_check_json(&j->check), "on_drift",
                         d->cfg.planner.on_drift ? "refuse" : "warn");
    log_warn("model drift: %s (%s)", d->model_drift,
             d->cfg.planner.on_drift ? "further cuts refused until stage.identify" : "warning only");
    publish(d, "model_drift", json_deep_copy(s->drift));
}

static struct job_listener checked_listener = {.finished = cut_checked};

/* ---- the subsystem ------------------------------------------------------------------------- */

static int identify_start(struct daemon *d, void **st, char *err, size_t n)
{
    struct identify_state *s = calloc(1, sizeof *s);
    if (!s)
        return snprintf(err, n, "identify: out of memory"), -1;
    snprintf(s->dir, sizeof s->dir, "%.1000s/models", d->cfg.daemon.data_dir[0] ? d->cfg.daemon.data_dir : ".");
    stage_identity(d, s->stage, sizeof s->stage);
    s->prior = d->cfg.model;
    if (!strcmp(d->cfg.planner.model, "identified")) {
        fesla_model m;
        char path[1400];
        if (latest_model(s, &m, path, sizeof path) == 0) {
            d->cfg.model = m;
            snprintf(d->cfg.model_source, sizeof d->cfg.model_source, "%s", path);
            log_info("model: %s, identified %s", path, m.identified.date);
        } else {
            log_info("model: the p545 prior (no stage.identify of this stage in %s yet)", s->dir);
        }
    }
    checked_listener.ctx = s;
    jobs_listen(d, &checked_listener);
    *st = s;
    return 0;
}

static void identify_status(struct daemon *d, void *st, json_t *o)
{
    struct identify_state *s = st;
    json_t *m = model_info_json(&d->cfg.model, d->cfg.model_source);
    json_object_set_new(m, "drift", s->drift ? json_incref(s->drift) : json_null());
    json_object_set_new(o, "model", m);
}

static const char *identify_state_name(struct daemon *d, void *st)
{
    (void)st;
    return d->job && d->job->run == identify_run ? "identifying" : NULL;
}

static void identify_stop(struct daemon *d, void *st)
{
    struct identify_state *s = st;
    jobs_unlisten(d, &checked_listener);
    json_decref(s->drift);
    free(s);
}

static const struct command commands[] = {
    {"stage.identify", ROLE_OPERATOR, cmd_identify}, /* measure the stage, plan for what it is */
    {NULL, 0, NULL},
};

static const struct subsystem identify_subsystem = {
    .name = "identify",
    .order = 25,
    .commands = commands,
    .start = identify_start,
    .status = identify_status,
    .state = identify_state_name,
    .stop = identify_stop,
};
FESLAD_SUBSYSTEM(identify_subsystem)
