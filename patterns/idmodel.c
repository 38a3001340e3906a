/* idmodel.c — from fitted axes to a model the planner can use, and from a recorded motion back
 * to how far the stage is from its model (fesla-identify.h).
 *
 * The identified box is the estimate plus and minus k_sd standard deviations plus a fixed
 * margin. The standard deviations say how well this record determined the stage; the margin
 * covers what one record cannot say: the bias of a model without the stage's every mode, and
 * the stage changing after it was measured (a dish of another weight, temperature). The
 * margin is what docs/identify.md justifies from measurements, and what every cut then checks.
 *
 * The check runs the same fit on a cut's own trace, started at the model in use and without a
 * search: a few Gauss-Newton steps say which parameters the motion determined and where they
 * lie. A parameter only counts when the motion determined it well (3 sd within half its box),
 * and it is outside when even its 3-sd interval misses the box.
 */
#include "fesla-identify.h"
#include "internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char AXN[3] = {'x', 'y', 'z'};

void fesla_identify_margin_default(fesla_identify_margin *m)
{
    m->k_sd = 3;
    m->f_rel = 0.02;
    m->zeta_rel = 0.10;
    m->gain_rel = 0.005;
    m->delay_s = 10e-6;
}

/* estimate, sd and the margin's half-width of parameter p of a fit */
static void param(const fesla_axis_fit *f, const fesla_identify_margin *mg, int p, double *est,
                  double *sd, double *margin)
{
    switch (p) {
    case 0:
        *est = f->d.f_hz, *sd = f->sd_f_hz, *margin = mg->f_rel * f->d.f_hz;
        return;
    case 1:
        *est = f->d.zeta, *sd = f->sd_zeta, *margin = mg->zeta_rel * f->d.zeta;
        return;
    case 2:
        *est = f->d.gain, *sd = f->sd_gain, *margin = mg->gain_rel * f->d.gain;
        return;
    default:
        *est = f->d.delay_s, *sd = f->sd_delay_s, *margin = mg->delay_s;
    }
}

static double *box_range(fesla_axis_box *b, int p)
{
    return p == 0 ? b->f_hz : p == 1 ? b->zeta : p == 2 ? b->gain : b->delay_s;
}

void fesla_identify_effective(const fesla_axis_fit *fit, double rate_hz, fesla_axis_dyn *eff)
{
    *eff = fit->d;
    eff->mode2_weight = eff->mode2_ratio = eff->mode2_zeta = 0;
    if (fit->d.mode2_weight == 0)
        return;
    fesla_excite_options o;
    fesla_excite_options_default(&o);
    o.rate_hz = rate_hz;
    o.duration_s = 0.5;
    o.f_hi_hz = 250;
    o.share = 1;
    size_t n = fesla_excite_length(&o);
    double *u = malloc(n * sizeof *u), *y = malloc(n * sizeof *y);
    fesla_error e;
    fesla_axis_fit single;
    fesla_fit_options fo;
    fesla_fit_options_default(&fo);
    fo.rate_hz = rate_hz;
    fo.guess = *eff;
    fo.search = 0;
    if (u && y && !fesla_excite_make(&o, eff, u, &e)) {
        fesla_axis_simulate(&fit->d, rate_hz, 0, u, n, y);
        if (!fesla_fit_axis(u, y, n, &fo, &single, &e))
            *eff = single.d;
    }
    free(u), free(y);
}

int fesla_identify_model(const fesla_model *prior, const fesla_axis_fit fit[3], unsigned axes,
                         const fesla_identify_margin *mg, double rate_hz, fesla_model *out,
                         fesla_error *err)
{
    *out = *prior;
    snprintf(out->name, sizeof out->name, "identified");
    memset(&out->identified, 0, sizeof out->identified);
    out->identified.present = 1;
    for (int k = 0; k < 3; k++) {
        if (!(axes >> k & 1))
            continue;
        fesla_axis_model *a = &out->axis[k];
        fesla_axis_dyn eff;
        fesla_identify_effective(&fit[k], rate_hz, &eff);
        a->f_hz = eff.f_hz;
        a->zeta = eff.zeta;
        a->gain = eff.gain;
        a->delay_s = eff.delay_s;
        const double nominal[4] = {eff.f_hz, eff.zeta, eff.gain, eff.delay_s};
        for (int p = 0; p < 4; p++) {
            double est, sd, margin;
            param(&fit[k], mg, p, &est, &sd, &margin);
            double *b = box_range(&out->box[k], p), *ci = box_range(&out->identified.ci[k], p);
            ci[0] = est - mg->k_sd * sd, ci[1] = est + mg->k_sd * sd;
            b[0] = fmin(est, nominal[p]) - mg->k_sd * sd - margin;
            b[1] = fmax(est, nominal[p]) + mg->k_sd * sd + margin;
            if (p == 3) /* a delay is never negative */
                ci[0] = fmax(ci[0], 0), b[0] = fmax(b[0], 0);
        }
    }
    /* the legacy mirrors follow axis x (the model file writer reads box[] and axis[]) */
    out->delay_samples = (int)lround(out->axis[0].delay_s * 20000);
    out->f_rel_lo = out->box[0].f_hz[0] / out->axis[0].f_hz - 1;
    out->f_rel_hi = out->box[0].f_hz[1] / out->axis[0].f_hz - 1;
    out->zeta_rel_lo = out->box[0].zeta[0] / out->axis[0].zeta - 1;
    out->zeta_rel_hi = out->box[0].zeta[1] / out->axis[0].zeta - 1;
    return fesla_model_check(out, err);
}

static void describe(char *msg, size_t n, int k, int p, double est, const double lo,
                     const double hi, double nominal)
{
    static const char *const what[4] = {"f", "zeta", "gain", "delay"};
    if (p == 3)
        snprintf(msg, n, "%c: delay %.1f us lies outside the prior box %.1f..%.1f us", AXN[k],
                 est * 1e6, lo * 1e6, hi * 1e6);
    else
        snprintf(msg, n, "%c: %s %.4g%s (%+.1f %% of the prior's %.4g) lies outside the prior box "
                         "%.4g..%.4g",
                 AXN[k], what[p], est, p == 0 ? " Hz" : "", 100 * (est / nominal - 1), nominal, lo, hi);
}

int fesla_identify_outside_prior(const fesla_model *prior, const fesla_axis_fit fit[3],
                                 unsigned axes, const fesla_identify_margin *mg, char *msg,
                                 size_t n)
{
    if (n)
        msg[0] = 0;
    for (int k = 0; k < 3; k++) {
        if (!(axes >> k & 1))
            continue;
        fesla_axis_box b = prior->box[k];
        const fesla_axis_model *a = &prior->axis[k];
        const double nominal[4] = {a->f_hz, a->zeta, a->gain, a->delay_s};
        for (int p = 0; p < 4; p++) {
            double est, sd, margin;
            param(&fit[k], mg, p, &est, &sd, &margin);
            const double *r = box_range(&b, p);
            if (est >= r[0] - margin && est <= r[1] + margin)
                continue;
            describe(msg, n, k, p, est, r[0], r[1], nominal[p]);
            return 1;
        }
    }
    return 0;
}

/* ---- the check of a model against a recorded motion ---------------------------------------- */

static void check_axis(const fesla_model *m, int k, const double *c, const double *a, size_t n,
                       double rate, const fesla_identify_margin *floor, fesla_trace_check *out)
{
    const fesla_axis_model *am = &m->axis[k];
    fesla_axis_dyn d = {am->f_hz, am->zeta, am->gain, am->delay_s, 0, 0, 0};
    fesla_fit_residual(&d, rate, c, a, n, 0, &out->rms_um[k], &out->max_um[k]);
    fesla_fit_options fo;
    fesla_fit_options_default(&fo);
    fo.rate_hz = rate;
    fo.guess = d;
    fo.search = 0;
    fo.max_iter = 8;
    fesla_axis_fit f;
    fesla_error e;
    if (out->motion_um[k] < 0.05 || fesla_fit_axis(c, a, n, &fo, &f, &e))
        return; /* too little motion to say anything */
    fesla_identify_margin mg = {0, 0, 0, 0, 0};
    const double nominal[4] = {am->f_hz, am->zeta, am->gain, am->delay_s};
    fesla_axis_box box = m->box[k];
    for (int p = 0; p < 4; p++) {
        double est, sd, margin;
        param(&f, &mg, p, &est, &sd, &margin);
        double *r = box_range(&box, p);
        double rel = p == 3 ? 1 : nominal[p];
        double fl = p == 0 ? floor->f_rel * rel : p == 1 ? floor->zeta_rel * rel
                  : p == 2 ? floor->gain_rel * rel : floor->delay_s;
        if (r[1] - r[0] < 2 * fl) { /* narrower than identification can promise */
            double mid = (r[0] + r[1]) / 2;
            r[0] = mid - fl, r[1] = mid + fl;
        }
        out->dev[k][p] = p == 3 ? est - nominal[p] : est / nominal[p] - 1;
        out->sd[k][p] = sd / rel;
        /* determined: its 3-sd interval fits within half the (judged) box */
        double half = (r[1] - r[0]) / 2;
        out->measured[k][p] = isfinite(sd) && 3 * sd <= half;
        if (!out->measured[k][p] || (est + 3 * sd >= r[0] && est - 3 * sd <= r[1]))
            continue;
        if (!out->outside) {
            static const char *const what[4] = {"f", "zeta", "gain", "delay"};
            if (p == 3)
                snprintf(out->message, sizeof out->message,
                         "%c: delay %.1f +- %.1f us, outside the model's box %.1f..%.1f us", AXN[k],
                         est * 1e6, 3 * sd * 1e6, r[0] * 1e6, r[1] * 1e6);
            else
                snprintf(out->message, sizeof out->message,
                         "%c: %s %+.1f +- %.1f %% of the model's, outside its box %+.1f..%+.1f %%",
                         AXN[k], what[p], 100 * out->dev[k][p], 300 * sd / rel,
                         100 * (r[0] / rel - 1), 100 * (r[1] / rel - 1));
        }
        out->outside = 1;
    }
}

int fesla_trace_check_model(const fesla_model *m, const double (*cmd)[3], const double (*act)[3],
                            size_t n, double rate_hz, const fesla_identify_margin *floor,
                            fesla_trace_check *out, fesla_error *err)
{
    memset(out, 0, sizeof *out);
    fesla_identify_margin dflt;
    fesla_identify_margin_default(&dflt);
    if (!floor)
        floor = &dflt;
    char v[48];
    if (n < 2 || !(rate_hz >= 100 && rate_hz <= 1e6)) {
        snprintf(v, sizeof v, "%zu samples at %g Hz", n, rate_hz);
        fesla__error(err, "trace", v, "too short or a bad rate");
        return -1;
    }
    double *c = malloc(n * sizeof *c), *a = malloc(n * sizeof *a);
    if (!c || !a) {
        free(c), free(a);
        fesla__error(err, "trace", "", "out of memory");
        return -1;
    }
    for (int k = 0; k < 3; k++) {
        double ss = 0;
        for (size_t i = 0; i < n; i++) {
            c[i] = cmd[i][k], a[i] = act[i][k];
            ss += sqr(c[i] - c[0]);
            if (!isfinite(c[i]) || !isfinite(a[i])) {
                free(c), free(a);
                snprintf(v, sizeof v, "sample %zu axis %c", i, AXN[k]);
                fesla__error(err, "trace", v, "is not finite");
                return -1;
            }
        }
        out->motion_um[k] = sqrt(ss / n);
        check_axis(m, k, c, a, n, rate_hz, floor, out);
    }
    free(c), free(a);
    return 0;
}
