/* model_check.c — a cut's trace against its model (see model_check.h). */
#include "model_check.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

void model_check_cut(const fesla_model *m, double rate_hz, const struct fesla_trace_sample *tr,
                     size_t n, struct model_check *out)
{
    memset(out, 0, sizeof *out);
    snprintf(out->model, sizeof out->model, "%s", m->name);
    /* the recorder's samples may start late or skip: the check needs them whole from 0 */
    size_t k = 0;
    while (k < n && tr[k].n == (int64_t)k)
        k++;
    if (k < 400)
        return;
    double(*cmd)[3] = malloc(k * sizeof *cmd), (*act)[3] = malloc(k * sizeof *act);
    if (cmd && act) {
        for (size_t i = 0; i < k; i++)
            for (int a = 0; a < 3; a++)
                cmd[i][a] = tr[i].cmd_um[a], act[i][a] = tr[i].act_um[a];
        fesla_error e;
        out->done = fesla_trace_check_model(m, (const double(*)[3])cmd, (const double(*)[3])act, k,
                                            rate_hz, NULL, &out->c, &e) == 0;
    }
    free(cmd), free(act);
}

static json_t *axis_json(const struct model_check *mc, int k)
{
    const fesla_trace_check *c = &mc->c;
    static const char *const names[4] = {"f_rel", "zeta_rel", "gain_rel", "delay_us"};
    json_t *o = json_object(), *sd = json_object();
    for (int p = 0; p < 4; p++) {
        if (!c->measured[k][p])
            continue; /* the cut did not determine it: say nothing rather than noise */
        double s = p == 3 ? 1e6 : 1;
        json_object_set_new(o, names[p], json_real(c->dev[k][p] * s));
        json_object_set_new(sd, names[p], json_real(c->sd[k][p] * s));
    }
    json_object_set_new(o, "sd", sd);
    return o;
}

json_t *model_check_json(const struct model_check *mc)
{
    if (!mc->done)
        return json_null();
    const fesla_trace_check *c = &mc->c;
    json_t *dev = json_object();
    for (int k = 0; k < 3; k++)
        if (c->motion_um[k] > 0)
            json_object_set_new(dev, (const char *[]){"x", "y", "z"}[k], axis_json(mc, k));
    return json_pack("{sss[fff]s[fff]sosbss}", "model", mc->model, "rms_um", c->rms_um[0],
                     c->rms_um[1], c->rms_um[2], "max_um", c->max_um[0], c->max_um[1], c->max_um[2],
                     "deviation", dev, "outside_box", c->outside, "message", c->message);
}

double model_age_s(const fesla_model *m)
{
    if (!m->identified.present || !m->identified.date[0])
        return -1;
    struct tm tm;
    memset(&tm, 0, sizeof tm);
    const char *end = strptime(m->identified.date, "%Y-%m-%dT%H:%M:%S", &tm);
    if (!end)
        return -1;
    return difftime(time(NULL), timegm(&tm));
}

static json_t *range_json(const double r[2], double s) { return json_pack("[ff]", r[0] * s, r[1] * s); }

json_t *model_info_json(const fesla_model *m, const char *source)
{
    json_t *axes = json_object();
    for (int k = 0; k < 3; k++) {
        const fesla_axis_model *a = &m->axis[k];
        const fesla_axis_box *b = &m->box[k];
        json_object_set_new(axes, (const char *[]){"x", "y", "z"}[k],
                            json_pack("{sfsfsfsfs{sosososo}}", "f_hz", a->f_hz, "zeta", a->zeta,
                                      "gain", a->gain, "delay_us", a->delay_s * 1e6, "box", "f_hz",
                                      range_json(b->f_hz, 1), "zeta", range_json(b->zeta, 1),
                                      "gain", range_json(b->gain, 1), "delay_us",
                                      range_json(b->delay_s, 1e6)));
    }
    json_t *id = json_null();
    if (m->identified.present) {
        const fesla_identified *i = &m->identified;
        id = json_pack("{sssssssfs[fff]}", "date", i->date, "stage", i->stage, "method", i->method,
                       "age_s", model_age_s(m), "validation_rms_um", i->validation_rms_um[0],
                       i->validation_rms_um[1], i->validation_rms_um[2]);
    }
    return json_pack("{sssssoso}", "name", m->name, "source", source ? source : "", "identified", id,
                     "axes", axes);
}

void model_check_record(const struct model_check *mc, double *rms_um, double *max_um, int *drift,
                        char **json)
{
    *rms_um = *max_um = mc->done ? 0 : NAN;
    *drift = mc->done && mc->c.outside;
    for (int k = 0; mc->done && k < 3; k++) {
        *rms_um = fmax(*rms_um, mc->c.rms_um[k]);
        *max_um = fmax(*max_um, mc->c.max_um[k]);
    }
    json_t *o = model_check_json(mc);
    *json = mc->done ? json_dumps(o, JSON_COMPACT) : NULL;
    json_decref(o);
}
