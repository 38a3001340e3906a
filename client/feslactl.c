/* feslactl — the command line for feslad (API v1 through libfesla-client).
 *
 *   feslactl [--endpoint EP] [--events EP] [--key FILE --server-key FILE] [--timeout S] CMD ...
 *
 * One subcommand per API command (see `feslactl help` and `feslactl CMD --help`), plus
 * `watch` (the event stream), `protocol run|--dry-run` and `keygen`. Replies print as text, or
 * as JSON with --json. A daemon error prints its code and message and exits 1; bad usage
 * exits 2; no daemon (a timeout) exits 3; a cut that did not end done exits 4.
 */
#include "fesla-client.h"
#include "params.h"

#include <errno.h>
#include <fcntl.h>
#include <stdarg.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

static fesla_client *C;
static int json_out;
static volatile sig_atomic_t interrupted;

static void on_sigint(int sig)
{
    (void)sig;
    interrupted = 1;
}

static int usage_error(const char *cmd, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int usage_error(const char *cmd, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "feslactl %s: ", cmd);
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, " (feslactl %s --help)\n", cmd);
    va_end(ap);
    return 2;
}

static int failed(const fesla_client_error *e)
{
    fprintf(stderr, "feslactl: %s: %s%s%s%s\n", e->code, e->message, e->field[0] ? " [field " : "",
            e->field, e->field[0] ? "]" : "");
    return strcmp(e->code, "timeout") && strcmp(e->code, "connection") ? 1 : 3;
}

static void print_json(json_t *v)
{
    char *t = json_dumps(v, JSON_INDENT(2) | JSON_ENCODE_ANY);
    printf("%s\n", t ? t : "null");
    free(t);
}

/* Finish a command: print its result (as text with `show`, or JSON), free it. */
static int done(json_t *res, const fesla_client_error *e, void (*show)(json_t *))
{
    if (!res)
        return failed(e);
    if (json_out || !show)
        print_json(res);
    else
        show(res);
    json_decref(res);
    return 0;
}

static int parse_list(const char *s, double *out, int n)
{
    for (int i = 0; i < n; i++) {
        char *end;
        errno = 0;
        out[i] = strtod(s, &end);
        if (end == s || errno || !isfinite(out[i]))
            return -1;
        s = end;
        if (i < n - 1) {
            if (*s != ',')
                return -1;
            s++;
        }
    }
    return *s ? -1 : 0;
}

/* --pattern FILE or inline JSON. */
static json_t *load_pattern(const char *cmd, const char *arg)
{
    json_error_t je;
    json_t *p = arg[0] == '{' ? json_loads(arg, 0, &je) : json_load_file(arg, 0, &je);
    if (!p || !json_is_object(p)) {
        fprintf(stderr, "feslactl %s: --pattern %s: %s (line %d)\n", cmd, arg,
                p ? "not a JSON object" : je.text, je.line);
        json_decref(p);
        return NULL;
    }
    return p;
}

static const char *opt(int argc, char **argv, int *i, const char *cmd)
{
    if (*i + 1 >= argc) {
        usage_error(cmd, "%s needs a value", argv[*i]);
        return NULL;
    }
    return argv[++*i];
}

static int wants_help(int argc, char **argv)
{
    for (int i = 0; i < argc; i++)
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h"))
            return 1;
    return 0;
}

/* ---- text views --------------------------------------------------------------------------------- */

static const char *str(json_t *o, const char *k)
{
    const char *v = json_string_value(json_object_get(o, k));
    return v ? v : "";
}

static double num(json_t *o, const char *k) { return json_number_value(json_object_get(o, k)); }

static long long integer(json_t *o, const char *k)
{
    json_t *v = json_object_get(o, k);
    return json_is_integer(v) ? (long long)json_integer_value(v) : (long long)json_number_value(v);
}

static void show_hello(json_t *r)
{
    json_t *dv = json_object_get(r, "devices");
    printf("%s %s, API %lld; you are %s (auth %s)\n", str(r, "server"), str(r, "version"),
           integer(r, "api"), str(r, "role"), str(r, "auth"));
    printf("devices   stage %s, shutter %s, gate %s, camera %s\n", str(dv, "stage"),
           str(dv, "shutter"), str(dv, "gate"), *str(dv, "camera") ? str(dv, "camera") : "none");
}

static void show_vec(const char *label, json_t *a, const char *unit)
{
    printf("%s", label);
    for (size_t k = 0; k < json_array_size(a); k++)
        printf("%s%g", k ? ", " : "", json_number_value(json_array_get(a, k)));
    printf("%s\n", unit);
}

static void show_config(json_t *r)
{
    json_t *in = json_object_get(r, "instrument"), *cal = json_object_get(r, "calibration");
    json_t *dv = json_object_get(r, "devices");
    printf("devices      stage %s, shutter %s, gate %s, camera %s\n", str(dv, "stage"),
           str(dv, "shutter"), str(dv, "gate"), *str(dv, "camera") ? str(dv, "camera") : "none");
    show_vec("stage min    ", json_object_get(in, "stage_min_um"), " um");
    show_vec("stage max    ", json_object_get(in, "stage_max_um"), " um");
    printf("servo        %g Hz, waves up to %lld samples; stage model %s\n", num(in, "servo_rate_hz"),
           integer(in, "max_wave"), str(r, "model"));
    printf("laser        %g Hz pulses; gate delay %g us; shutter opens in %g ms, closes in %g ms%s\n",
           num(in, "rep_rate_hz"), 1e6 * num(in, "gate_delay_s"), 1e3 * num(in, "shutter_open_delay_s"),
           1e3 * num(in, "shutter_close_delay_s"),
           json_is_true(json_object_get(in, "shutter_line")) ? " (driven by the wave's line)" : "");
    printf("calibration  %g um/pixel, laser focus at pixel ", num(cal, "um_per_pixel"));
    show_vec("", json_object_get(cal, "focus_pixel"), "");
    show_vec("             image (u, v) -> stage (x, y): ", json_object_get(cal, "image_to_stage"), "");
    show_vec("             sample -> stage rotation R: ", json_object_get(cal, "R"), "");
    const char *sec;
    json_t *o, *conf = json_object_get(r, "config");
    printf("\nconfiguration (%s):\n", str(conf, "source"));
    json_object_foreach(conf, sec, o)
    {
        if (!json_is_object(o))
            continue;
        printf("[%s]\n", sec);
        const char *k;
        json_t *v;
        json_object_foreach(o, k, v) printf("%s = %s\n", k, json_string_value(v));
    }
}

static void show_move(json_t *r)
{
    json_t *t = json_object_get(r, "target");
    int settled = json_is_true(json_object_get(r, "settled"));
    printf("stage %s %.3f, %.3f, %.3f um", settled ? "at" : "moving to",
           json_number_value(json_array_get(t, 0)), json_number_value(json_array_get(t, 1)),
           json_number_value(json_array_get(t, 2)));
    if (!settled && *str(r, "message"))
        printf(" (%s)", str(r, "message"));
    printf("\n");
}

static void show_arm(json_t *r)
{
    printf("armed for %.1f s: cuts are allowed until then (feslactl disarm ends it)\n",
           num(r, "expires_in_s"));
}

static void show_disarm(json_t *r)
{
    printf("%s\n", json_is_true(json_object_get(r, "was_armed")) ? "disarmed" : "was not armed");
}

static void show_abort(json_t *r)
{
    if (json_is_true(json_object_get(r, "aborted")) && json_object_get(r, "cut_id"))
        printf("aborted cut %lld: beam off, stage stopped\n", integer(r, "cut_id"));
    else if (json_is_true(json_object_get(r, "aborted")))
        printf("aborted the motion: beam off, stage stopped\n");
    else
        printf("nothing was running; the beam is off\n");
}

static void show_cleared(json_t *r)
{
    printf("%s\n", json_is_true(json_object_get(r, "cleared")) ? "fault cleared" : str(r, "message"));
}

static void show_acquired(json_t *r)
{
    if (json_is_false(json_object_get(r, "stopped"))) {
        printf("%s\n", str(r, "message"));
        return;
    }
    printf("%s: %lld frames, %lld dropped, %.1f MB in %.1f s: %s\n", str(r, "state"),
           integer(r, "frames"), integer(r, "drops"), integer(r, "file_bytes") / 1e6,
           num(r, "elapsed_s"), str(r, "path"));
    if (*str(r, "reason"))
        printf("reason: %s\n", str(r, "reason"));
}

static void show_started(json_t *r)
{
    printf("acquiring %lldx%lld frames every %g s (%g ms exposure) to %s (%s)", integer(r, "width"),
           integer(r, "height"), num(r, "interval_s"), 1e3 * num(r, "exposure_s"), str(r, "path"),
           str(r, "format"));
    if (integer(r, "frames_expected") > 0)
        printf(", %lld frames", integer(r, "frames_expected"));
    printf("\n");
}

static void show_protocol_abort(json_t *r)
{
    printf("%s\n", json_is_true(json_object_get(r, "aborted")) ? "protocol aborted" : "no protocol was running");
}

static void show_status(json_t *s)
{
    json_t *st = json_object_get(s, "stage"), *f = json_object_get(s, "fault"),
           *a = json_object_get(s, "acquisition"), *lc = json_object_get(s, "last_cut"),
           *pr = json_object_get(s, "protocol");
    printf("state     %s%s\n", json_string_value(json_object_get(s, "state")),
           json_is_true(json_object_get(s, "armed")) ? ", ARMED" : "");
    if (json_is_true(json_object_get(s, "armed")))
        printf("armed     %.1f s left\n", json_number_value(json_object_get(s, "arm_remaining_s")));
    printf("shutter   %s\n", json_string_value(json_object_get(s, "shutter")));
    printf("stage     %.3f, %.3f, %.3f um\n", json_number_value(json_object_get(st, "x")),
           json_number_value(json_object_get(st, "y")), json_number_value(json_object_get(st, "z")));
    if (json_is_object(f))
        printf("fault     %s: %s\n", json_string_value(json_object_get(f, "code")),
               json_string_value(json_object_get(f, "message")));
    if (json_is_object(a))
        printf("acquiring %s: %lld frames, %lld dropped, %.1f MB/s\n",
               json_string_value(json_object_get(a, "path")),
               (long long)json_integer_value(json_object_get(a, "frames")),
               (long long)json_integer_value(json_object_get(a, "drops")),
               json_number_value(json_object_get(a, "mb_s")));
    if (json_is_object(pr))
        printf("protocol  %s: %s\n", json_string_value(json_object_get(pr, "name")),
               json_string_value(json_object_get(pr, "step")));
    if (json_is_object(lc))
        printf("last cut  %lld %s: %lld pulses, p99 %.3f um, coverage %.2f %%\n",
               (long long)json_integer_value(json_object_get(lc, "cut_id")),
               json_string_value(json_object_get(lc, "status")),
               (long long)json_integer_value(json_object_get(lc, "pulses")),
               json_number_value(json_object_get(lc, "err_p99_um")),
               100 * json_number_value(json_object_get(lc, "coverage")));
}

static void show_cut(json_t *r)
{
    const char *st = json_string_value(json_object_get(r, "status"));
    printf("cut %lld %s", (long long)json_integer_value(json_object_get(r, "cut_id")), st ? st : "?");
    if (json_object_get(r, "pulses"))
        printf(": %lld pulses in %.1f ms, p99 %.3f um, max %.3f um, coverage %.2f %%",
               (long long)json_integer_value(json_object_get(r, "pulses")),
               1e3 * json_number_value(json_object_get(r, "duration_s")),
               json_number_value(json_object_get(r, "err_p99_um")),
               json_number_value(json_object_get(r, "err_max_um")),
               100 * json_number_value(json_object_get(r, "coverage")));
    const char *why = json_string_value(json_object_get(r, "reason"));
    printf("%s%s\n", why && *why ? ": " : "", why && *why ? why : "");
    json_t *t = json_object_get(r, "trigger");
    if (t && json_object_get(t, "phase_error_deg"))
        printf("  at %s: measured phase %.2f deg, error %+.2f deg (%+.3f %% of the %.2f s period), "
               "centrosome predicted at y %.3f um\n", str(t, "phase"),
               json_number_value(json_object_get(t, "measured_phase_deg")),
               json_number_value(json_object_get(t, "phase_error_deg")),
               100 * json_number_value(json_object_get(t, "phase_error_period")),
               json_number_value(json_object_get(t, "period_s")),
               json_number_value(json_array_get(json_object_get(t, "position_um"), 1)));
}

static void show_plan(json_t *r)
{
    json_t *p = json_object_get(r, "predicted");
    printf("%.1f ms, %lld pulses, %s/%s, predicted p99 %.3f um, coverage %.2f %%%s\n",
           1e3 * json_number_value(json_object_get(r, "duration_s")),
           (long long)json_integer_value(json_object_get(r, "pulses")),
           json_string_value(json_object_get(r, "raster")),
           json_string_value(json_object_get(r, "shaper")),
           json_number_value(json_object_get(p, "err_p99_um")),
           100 * json_number_value(json_object_get(p, "coverage")),
           json_is_true(json_object_get(r, "cached")) ? " (cached)" : "");
    size_t i;
    json_t *w;
    json_array_foreach(json_object_get(r, "warnings"), i, w) printf("warning: %s\n", json_string_value(w));
}

/* ---- plan --svg: the surface, the planned path and the predicted pulses, three views ----------- */

struct pts {
    double (*p)[3];
    size_t n, cap;
};

static void add(struct pts *s, double x, double y, double z)
{
    if (s->n == s->cap) {
        s->cap = s->cap ? 2 * s->cap : 1024;
        s->p = realloc(s->p, s->cap * sizeof *s->p);
    }
    s->p[s->n][0] = x, s->p[s->n][1] = y, s->p[s->n][2] = z;
    s->n++;
}

static void vec(json_t *a, double v[3], double d0, double d1, double d2)
{
    v[0] = d0, v[1] = d1, v[2] = d2;
    for (int k = 0; k < 3 && json_is_array(a); k++)
        v[k] = json_number_value(json_array_get(a, k));
}

static void unit(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    for (int k = 0; k < 3 && n > 0; k++)
        v[k] /= n;
}

static void cross(const double a[3], const double b[3], double o[3])
{
    o[0] = a[1] * b[2] - a[2] * b[1], o[1] = a[2] * b[0] - a[0] * b[2], o[2] = a[0] * b[1] - a[1] * b[0];
}

/* e1 orthogonal to a, x made orthogonal to it (y if a is x), e2 = a x e1: DESIGN §3's frame */
static void frame(const double a[3], double e1[3], double e2[3])
{
    double x[3] = {1, 0, 0};
    if (fabs(a[0]) > 0.999)
        x[0] = 0, x[1] = 1;
    double d = x[0] * a[0] + x[1] * a[1] + x[2] * a[2];
    for (int k = 0; k < 3; k++)
        e1[k] = x[k] - d * a[k];
    unit(e1);
    cross(a, e1, e2);
}

static void sample_surface(json_t *p, struct pts *s)
{
    const char *type = json_string_value(json_object_get(p, "type"));
    if (!type)
        return;
    if (!strcmp(type, "multi")) {
        size_t i;
        json_t *part;
        json_array_foreach(json_object_get(p, "parts"), i, part) sample_surface(part, s);
        return;
    }
    double c[3];
    vec(json_object_get(p, "center"), c, 0, 0, 0);
    if (!strcmp(type, "plane")) {
        double n[3], up[3], u[3], v[3];
        vec(json_object_get(p, "normal"), n, 1, 0, 0);
        vec(json_object_get(p, "up"), up, 0, 0, 1);
        unit(n);
        double d = up[0] * n[0] + up[1] * n[1] + up[2] * n[2];
        for (int k = 0; k < 3; k++)
            v[k] = up[k] - d * n[k];
        unit(v);
        cross(v, n, u);
        double w = json_number_value(json_object_get(p, "width")), h = json_number_value(json_object_get(p, "height"));
        for (int i = 0; i <= 40; i++)
            for (int j = 0; j <= 40; j++)
                if (i % 10 == 0 || j % 10 == 0 || i == 40 || j == 40) {
                    double a = (i / 40.0 - 0.5) * w, b = (j / 40.0 - 0.5) * h;
                    add(s, c[0] + a * u[0] + b * v[0], c[1] + a * u[1] + b * v[1], c[2] + a * u[2] + b * v[2]);
                }
        return;
    }
    double ax[3], e1[3], e2[3];
    int cup = !strcmp(type, "cup");
    vec(json_object_get(p, cup ? "opening" : "axis"), ax, 0, !strcmp(type, "cylinder"), strcmp(type, "cylinder") ? 1 : 0);
    unit(ax);
    frame(ax, e1, e2);
    double R = json_number_value(json_object_get(p, "radius"));
    if (cup) {
        double half = json_number_value(json_object_get(p, "opening_half_angle_deg")) * M_PI / 180;
        for (int i = 0; i <= 12; i++) {
            double th = half + (M_PI - half) * i / 12;
            for (int j = 0; j < 90; j++) {
                double ph = 2 * M_PI * j / 90, r = R * sin(th), z = R * cos(th);
                add(s, c[0] + z * ax[0] + r * (cos(ph) * e1[0] + sin(ph) * e2[0]),
                    c[1] + z * ax[1] + r * (cos(ph) * e1[1] + sin(ph) * e2[1]),
                    c[2] + z * ax[2] + r * (cos(ph) * e1[2] + sin(ph) * e2[2]));
            }
        }
        return;
    }
    double start = 0, span = 2 * M_PI, len = json_number_value(json_object_get(p, "length"));
    if (!strcmp(type, "arc")) {
        start = json_number_value(json_object_get(p, "start_deg")) * M_PI / 180;
        span = json_number_value(json_object_get(p, "span_deg")) * M_PI / 180;
        len = json_number_value(json_object_get(p, "height"));
    }
    for (int i = 0; i <= 90; i++)
        for (int j = 0; j <= 4; j++) {
            double th = start + span * i / 90, h = (j / 4.0 - 0.5) * len;
            add(s, c[0] + R * (cos(th) * e1[0] + sin(th) * e2[0]) + h * ax[0],
                c[1] + R * (cos(th) * e1[1] + sin(th) * e2[1]) + h * ax[1],
                c[2] + R * (cos(th) * e1[2] + sin(th) * e2[2]) + h * ax[2]);
        }
}

/* The drawing's colours: the scheme of fesla.draw (client/python/fesla/draw.py), so that every
 * picture fesla makes means the same with the same colour (docs/view.md, "Pictures"). */
#define C_SURFACE "#a8d5a2"
#define C_PATH "#9a9a9a"
#define C_PULSES "#d62728"
#define C_KEEPOUT "#ff7f0e"

/* The calibration's maps, as config.get gives them: R (sample -> stage) and M (image -> stage). */
struct view_cal {
    double R[9], M[4], um_per_pixel;
    int have;
};

static void cal_from_json(json_t *c, struct view_cal *v)
{
    static const double I3[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, I2[4] = {1, 0, 0, 1};
    memcpy(v->R, I3, sizeof v->R);
    memcpy(v->M, I2, sizeof v->M);
    v->um_per_pixel = 1;
    json_t *R = json_object_get(c, "R"), *M = json_object_get(c, "image_to_stage");
    v->have = json_array_size(R) == 9 && json_array_size(M) == 4;
    for (int k = 0; v->have && k < 9; k++)
        v->R[k] = json_number_value(json_array_get(R, k));
    for (int k = 0; v->have && k < 4; k++)
        v->M[k] = json_number_value(json_array_get(M, k));
    if (v->have)
        v->um_per_pixel = json_number_value(json_object_get(c, "um_per_pixel"));
}

/* Where a sample point appears in the image relative to the anchor's pixel, in um along the
 * image axes (u right, v down): M^T (R p)_xy, the inverse of daemon/calibration.c's map. */
static void to_image(const struct view_cal *c, const double p[3], double out[2])
{
    double q[2];
    for (int i = 0; i < 2; i++)
        q[i] = c->R[3 * i] * p[0] + c->R[3 * i + 1] * p[1] + c->R[3 * i + 2] * p[2];
    out[0] = c->M[0] * q[0] + c->M[2] * q[1];
    out[1] = c->M[1] * q[0] + c->M[3] * q[1];
}

/* A panel's 2-D coordinates of a point: view 0 the camera (v down), 1 side x-z, 2 end y-z (z up). */
static void project(const struct view_cal *c, int view, const double p[3], double out[2])
{
    if (view == 0) {
        to_image(c, p, out);
        return;
    }
    out[0] = p[view == 1 ? 0 : 1];
    out[1] = -p[2];
}

static double nice_length(double span)
{
    double target = span / 5, e = pow(10, floor(log10(target))), best = e;
    const double m[4] = {1, 2, 5, 10};
    for (int i = 0; i < 4; i++)
        if (fabs(m[i] * e - target) < fabs(best - target))
            best = m[i] * e;
    return best;
}

static void svg_legend(FILE *f, double x, double y, size_t pulses, int keepouts)
{
    fprintf(f, "<rect x=\"%g\" y=\"%g\" width=\"8\" height=\"8\" fill=\"" C_SURFACE "\"/>"
               "<text x=\"%g\" y=\"%g\" font-size=\"12\">surface to cut</text>\n", x + 4, y - 8, x + 21, y);
    x += 125;
    fprintf(f, "<line x1=\"%g\" y1=\"%g\" x2=\"%g\" y2=\"%g\" stroke=\"" C_PATH "\" stroke-width=\"2\"/>"
               "<text x=\"%g\" y=\"%g\" font-size=\"12\">planned path</text>\n", x, y - 4, x + 16, y - 4, x + 21, y);
    x += 115;
    fprintf(f, "<rect x=\"%g\" y=\"%g\" width=\"8\" height=\"8\" fill=\"" C_PULSES "\"/>"
               "<text x=\"%g\" y=\"%g\" font-size=\"12\">predicted pulses (%zu)</text>\n", x + 4, y - 8, x + 21, y, pulses);
    x += 175;
    fprintf(f, "<path d=\"M%g %gl8 8m0 -8l-8 8\" stroke=\"black\" stroke-width=\"1.5\"/>"
               "<text x=\"%g\" y=\"%g\" font-size=\"12\">anchor</text>\n", x + 4, y - 8, x + 21, y);
    if (keepouts)
        fprintf(f, "<rect x=\"%g\" y=\"%g\" width=\"10\" height=\"10\" fill=\"none\" stroke=\"" C_KEEPOUT
                   "\" stroke-dasharray=\"2 2\"/><text x=\"%g\" y=\"%g\" font-size=\"12\">keep-out</text>\n",
                x + 83, y - 9, x + 100, y);
}

static void svg_arrow(FILE *f, double x, double y, double dx, double dy, const char *label)
{
    double n = hypot(dx, dy) > 0 ? hypot(dx, dy) : 1, ux = dx / n, uy = dy / n;
    fprintf(f, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#444\" stroke-width=\"1.2\"/>"
               "<text x=\"%.1f\" y=\"%.1f\" font-size=\"11\" fill=\"#444\" text-anchor=\"middle\">%s</text>\n",
            x, y, x + dx, y + dy, x + dx + 9 * ux, y + dy + 9 * uy + 4, label);
}

struct drawing {
    struct pts surf, path, pulses, keep; /* keep: keep-out centres, radius in keep_r */
    double keep_r[64];
    struct view_cal cal;
};

static void collect_keep_outs(json_t *p, struct drawing *g)
{
    size_t i;
    json_t *k, *part;
    json_array_foreach(json_object_get(p, "keep_out"), i, k) if (g->keep.n < 64)
    {
        double c[3];
        vec(json_object_get(k, "center"), c, 0, 0, 0);
        g->keep_r[g->keep.n] = json_number_value(json_object_get(k, "radius"));
        add(&g->keep, c[0], c[1], c[2]);
    }
    json_array_foreach(json_object_get(p, "parts"), i, part) collect_keep_outs(part, g);
}

/* One panel: a frame, its title, the layers, the keep-outs, the anchor, a scale bar. */
static void svg_panel(FILE *f, const struct drawing *g, int view, double ox, double oy, double P,
                      double k, const double mid[2], double scale_um)
{
    static const char *title[3] = {"camera view (as imaged: u right, v down)",
                                   "sample frame, side: x right, z up", "sample frame, end: y right, z up"};
    fprintf(f, "<rect x=\"%g\" y=\"%g\" width=\"%g\" height=\"%g\" fill=\"#fbfbfb\" stroke=\"#ccc\"/>\n"
               "<text x=\"%g\" y=\"%g\" font-size=\"12\">%s</text>\n", ox, oy, P, P, ox, oy - 8, title[view]);
    double q[2];
#define PX(pt) (project(&g->cal, view, (pt), q), ox + P / 2 + (q[0] - mid[0]) * k)
#define PY() (oy + P / 2 + (q[1] - mid[1]) * k)
    for (size_t i = 0; i < g->surf.n; i++) {
        double x = PX(g->surf.p[i]);
        fprintf(f, "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"1\" fill=\"" C_SURFACE "\"/>\n", x, PY());
    }
    fprintf(f, "<polyline fill=\"none\" stroke=\"" C_PATH "\" stroke-width=\"0.8\" points=\"");
    for (size_t i = 0; i < g->path.n; i++) {
        double x = PX(g->path.p[i]);
        fprintf(f, "%.1f,%.1f ", x, PY());
    }
    fprintf(f, "\"/>\n");
    for (size_t i = 0; i < g->pulses.n; i++) {
        double x = PX(g->pulses.p[i]);
        fprintf(f, "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"0.9\" fill=\"" C_PULSES "\"/>\n", x, PY());
    }
    for (size_t i = 0; i < g->keep.n; i++) {
        double x = PX(g->keep.p[i]);
        fprintf(f, "<ellipse cx=\"%.1f\" cy=\"%.1f\" rx=\"%.1f\" ry=\"%.1f\" fill=\"none\" stroke=\"" C_KEEPOUT
                   "\" stroke-dasharray=\"3 2\"/>\n", x, PY(), g->keep_r[i] * k, g->keep_r[i] * k);
    }
    const double o[3] = {0, 0, 0};
    double ax = PX(o);
    fprintf(f, "<path d=\"M%.1f %.1fl8 8m0 -8l-8 8\" stroke=\"black\" stroke-width=\"1.5\"/>\n", ax - 4, PY() - 4);
#undef PX
#undef PY
    double bx = ox + 12, by = oy + P - 12;
    fprintf(f, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#222\" stroke-width=\"3\"/>"
               "<text x=\"%.1f\" y=\"%.1f\" font-size=\"11\" text-anchor=\"middle\">%g µm</text>\n",
            bx, by, bx + scale_um * k, by, bx + scale_um * k / 2, by - 5, scale_um);
    if (view == 0) { /* where the sample's axes point in the image */
        const double ex[3] = {1, 0, 0}, ey[3] = {0, 1, 0};
        double dx[2], dy[2];
        to_image(&g->cal, ex, dx);
        to_image(&g->cal, ey, dy);
        svg_arrow(f, ox + P - 40, oy + P - 40, 22 * dx[0], 22 * dx[1], "x");
        svg_arrow(f, ox + P - 40, oy + P - 40, 22 * dy[0], 22 * dy[1], "y");
        if (g->cal.have)
            fprintf(f, "<text x=\"%g\" y=\"%g\" font-size=\"10\" fill=\"#666\">1 px = %.3g µm</text>\n",
                    ox + P - 92, oy + 14, g->cal.um_per_pixel);
    }
}

/* plan --svg: the surface, the planned path and the predicted pulses, as the camera shows them
 * (through the daemon's calibration) and from two sides of the sample frame, at one scale, with
 * a legend and scale bars: the layout of fesla.draw.plan_svg. */
static int write_svg(const char *file, json_t *plan, json_t *calibration)
{
    struct drawing g = {0};
    cal_from_json(calibration, &g.cal);
    sample_surface(json_object_get(plan, "pattern"), &g.surf);
    collect_keep_outs(json_object_get(plan, "pattern"), &g);
    size_t i;
    json_t *q;
    json_array_foreach(json_object_get(plan, "path"), i, q)
        add(&g.path, json_number_value(json_array_get(q, 0)), json_number_value(json_array_get(q, 1)),
            json_number_value(json_array_get(q, 2)));
    json_array_foreach(json_object_get(plan, "pulse_positions"), i, q)
        add(&g.pulses, json_number_value(json_array_get(q, 0)), json_number_value(json_array_get(q, 1)),
            json_number_value(json_array_get(q, 2)));
    /* each panel's extent; one scale for all of them */
    double lo[3][2], hi[3][2], ext = 1e-3;
    struct pts *all[3] = {&g.surf, &g.path, &g.pulses};
    for (int v = 0; v < 3; v++) {
        lo[v][0] = lo[v][1] = 0, hi[v][0] = hi[v][1] = 0; /* the anchor is always in view */
        for (int a = 0; a < 3; a++)
            for (size_t k = 0; k < all[a]->n; k++) {
                double p2[2];
                project(&g.cal, v, all[a]->p[k], p2);
                for (int d = 0; d < 2; d++)
                    lo[v][d] = fmin(lo[v][d], p2[d]), hi[v][d] = fmax(hi[v][d], p2[d]);
            }
        ext = fmax(ext, fmax(hi[v][0] - lo[v][0], hi[v][1] - lo[v][1]));
    }
    ext *= 1.15;
    FILE *f = fopen(file, "w");
    if (!f) {
        fprintf(stderr, "feslactl plan: --svg %s: %s\n", file, strerror(errno));
        free(g.surf.p), free(g.path.p), free(g.pulses.p), free(g.keep.p);
        return 1;
    }
    const double P = 300, M = 40, top = 64, W = 3 * P + 4 * M, H = top + P + 76;
    json_t *pred = json_object_get(plan, "predicted");
    fprintf(f, "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%g\" height=\"%g\" viewBox=\"0 0 %g %g\" "
               "font-family=\"sans-serif\">\n<rect width=\"100%%\" height=\"100%%\" fill=\"white\"/>\n", W, H, W, H);
    fprintf(f, "<text x=\"%g\" y=\"22\" font-size=\"15\">%s: %zu pulses, %.1f ms, predicted p99 %.3f µm, "
               "coverage %.2f %%</text>\n", M, json_string_value(json_object_get(json_object_get(plan, "pattern"), "type")),
            g.pulses.n, 1e3 * num(plan, "duration_s"), num(pred, "err_p99_um"), 100 * num(pred, "coverage"));
    json_t *an = json_object_get(plan, "anchor");
    fprintf(f, "<text x=\"%g\" y=\"42\" font-size=\"12\" fill=\"#555\">anchor at stage %.2f, %.2f, %.2f µm%s</text>\n",
            M, json_number_value(json_array_get(an, 0)), json_number_value(json_array_get(an, 1)),
            json_number_value(json_array_get(an, 2)),
            g.cal.have ? "; camera view through the daemon's calibration" : "");
    for (int v = 0; v < 3; v++) {
        double mid[2] = {(lo[v][0] + hi[v][0]) / 2, (lo[v][1] + hi[v][1]) / 2};
        svg_panel(f, &g, v, M + v * (P + M), top, P, P / ext, mid, nice_length(ext));
    }
    svg_legend(f, M, top + P + 36, g.pulses.n, g.keep.n > 0);
    fprintf(f, "<text x=\"%g\" y=\"%g\" font-size=\"11\" fill=\"#666\">x: anterior to posterior, y: transverse, "
               "z: optical axis; all lengths in µm</text>\n</svg>\n", M, top + P + 62);
    int bad = ferror(f);
    fclose(f);
    free(g.surf.p), free(g.path.p), free(g.pulses.p), free(g.keep.p);
    return bad ? 1 : 0;
}

/* The daemon sends a plan's samples a page at a time: fetch the rest into plan's "samples"
 * (its cmd, gate and shutter grow). 0, or -1 with e set. */
static int all_samples(json_t *args, json_t *plan, fesla_client_error *e)
{
    json_t *s = json_object_get(plan, "samples");
    while (json_is_integer(json_object_get(s, "next"))) {
        json_t *a = json_deep_copy(args);
        json_object_set(a, "first", json_object_get(s, "next"));
        json_object_set_new(a, "count", json_integer(20000));
        json_t *more = fesla_call(C, "plan", a, e);
        json_t *ms = json_object_get(more, "samples");
        if (!ms) {
            json_decref(more);
            return -1;
        }
        json_array_extend(json_object_get(s, "cmd"), json_object_get(ms, "cmd"));
        const char *keys[2] = {"gate", "shutter"};
        for (int k = 0; k < 2; k++) {
            char *joined = NULL;
            if (asprintf(&joined, "%s%s", json_string_value(json_object_get(s, keys[k])),
                         json_string_value(json_object_get(ms, keys[k]))) < 0) {
                json_decref(more);
                return -1;
            }
            json_object_set_new(s, keys[k], json_string(joined));
            free(joined);
        }
        json_object_set(s, "next", json_object_get(ms, "next"));
        json_decref(more);
    }
    return 0;
}

static int write_csv(const char *file, json_t *plan)
{
    json_t *s = json_object_get(plan, "samples");
    if (!s) {
        fprintf(stderr, "feslactl plan: --csv: the plan is too long to list every sample\n");
        return 1;
    }
    FILE *f = strcmp(file, "-") ? fopen(file, "w") : stdout;
    if (!f) {
        fprintf(stderr, "feslactl plan: --csv %s: %s\n", file, strerror(errno));
        return 1;
    }
    double rate = json_number_value(json_object_get(s, "rate_hz"));
    const char *g = json_string_value(json_object_get(s, "gate")), *sh = json_string_value(json_object_get(s, "shutter"));
    fprintf(f, "t_s,x_um,y_um,z_um,gate,shutter\n");
    size_t i;
    json_t *p;
    json_array_foreach(json_object_get(s, "cmd"), i, p)
        fprintf(f, "%.6f,%.6f,%.6f,%.6f,%c,%c\n", i / rate, json_number_value(json_array_get(p, 0)),
                json_number_value(json_array_get(p, 1)), json_number_value(json_array_get(p, 2)), g[i], sh[i]);
    if (f != stdout)
        fclose(f);
    return 0;
}

/* ---- subcommands ----------------------------------------------------------------------------------------- */

static const char H_PLAN[] =
    "usage: feslactl plan --pattern FILE|JSON [--at-stage X,Y,Z | --at-pixel U,V] [--svg FILE] "
    "[--csv FILE|-]\n"
    "  A dry run: the plan and its predicted accuracy; nothing moves.\n"
    "  --svg FILE   draw the surface, the planned path and the predicted pulses (three views)\n"
    "  --csv FILE   every sample, like fesla-plan --format csv (- for standard output)\n";
static const char H_CUT[] =
    "usage: feslactl cut --pattern FILE|JSON (--at-stage X,Y,Z | --at-pixel U,V |\n"
    "                    --at-phase T_m|T_p|DEGREES [--timeout S]) [--no-wait]\n"
    "  Plan and execute a cut (arm first). --at-stage: the stage setpoint that puts the pattern's\n"
    "  origin in focus; --at-pixel: the full-sensor pixel showing it now; --at-phase: on the\n"
    "  tracked posterior centrosome, where it will be when its oscillation reaches that phase\n"
    "  (T_p the peak, T_m the midpoint on the way down; an acquisition must be running), within\n"
    "  --timeout seconds (60). Waits for the result unless --no-wait.\n";

static int anchor_opts(const char *cmd, int argc, char **argv, int *i, fesla_anchor *a)
{
    const char *v;
    if (!strcmp(argv[*i], "--at-stage")) {
        if (!(v = opt(argc, argv, i, cmd)) || parse_list(v, a->v, 3))
            return usage_error(cmd, "--at-stage needs X,Y,Z (um)");
        a->kind = FESLA_ANCHOR_STAGE;
        return 0;
    }
    if (!strcmp(argv[*i], "--at-pixel")) {
        if (!(v = opt(argc, argv, i, cmd)) || parse_list(v, a->v, 2))
            return usage_error(cmd, "--at-pixel needs U,V (pixels)");
        a->kind = FESLA_ANCHOR_PIXEL;
        return 0;
    }
    return -1;
}

static int cmd_plan(int argc, char **argv)
{
    if (wants_help(argc, argv))
        return printf("%s", H_PLAN), 0;
    fesla_anchor a = {FESLA_ANCHOR_HERE, {0}};
    const char *pattern = NULL, *svg = NULL, *csv = NULL;
    for (int i = 1; i < argc; i++) {
        int r = anchor_opts("plan", argc, argv, &i, &a);
        if (r > 0)
            return r;
        if (r == 0)
            continue;
        if (!strcmp(argv[i], "--pattern") && (pattern = opt(argc, argv, &i, "plan")))
            continue;
        if (!strcmp(argv[i], "--svg") && (svg = opt(argc, argv, &i, "plan")))
            continue;
        if (!strcmp(argv[i], "--csv") && (csv = opt(argc, argv, &i, "plan")))
            continue;
        return usage_error("plan", "unexpected %s", argv[i]);
    }
    if (!pattern)
        return usage_error("plan", "--pattern is required");
    json_t *p = load_pattern("plan", pattern);
    if (!p)
        return 2;
    fesla_client_error e;
    json_t *res = fesla_plan(C, json_incref(p), &a, 0, &e);
    if (res && (svg || csv)) {
        json_decref(res);
        json_t *args = json_pack("{soso}", "pattern", p, "detail", csv ? json_string("samples") : json_true());
        p = NULL; /* args has it now */
        if (a.kind == FESLA_ANCHOR_STAGE)
            json_object_set_new(args, "anchor", json_pack("{s[fff]}", "stage", a.v[0], a.v[1], a.v[2]));
        else if (a.kind == FESLA_ANCHOR_PIXEL)
            json_object_set_new(args, "anchor", json_pack("{s[ff]}", "pixel", a.v[0], a.v[1]));
        json_t *keep = csv ? json_deep_copy(args) : NULL;
        res = fesla_call(C, "plan", args, &e);
        if (res && csv && all_samples(keep, res, &e)) {
            json_decref(res);
            res = NULL;
        }
        json_decref(keep);
        json_t *conf = res && svg ? fesla_config_get(C, &e) : NULL;
        int bad = res && svg && (!conf || write_svg(svg, res, json_object_get(conf, "calibration")));
        json_decref(conf);
        if (bad && !conf) {
            json_decref(res);
            return failed(&e);
        }
        if (bad) {
            json_decref(res);
            return 1;
        }
        if (res && csv && write_csv(csv, res)) {
            json_decref(res);
            return 1;
        }
        if (res && csv && !strcmp(csv, "-")) {
            json_decref(res);
            return 0;
        }
        if (res) { /* the summary, without the bulky detail */
            json_object_del(res, "path");
            json_object_del(res, "pulse_positions");
            json_object_del(res, "samples");
        }
    }
    json_decref(p);
    return done(res, &e, show_plan);
}

/* --at-phase T_m|T_p|DEGREES [--timeout S] as the cut's "trigger". */
static json_t *phase_trigger(const char *phase, const char *timeout)
{
    char *end;
    json_t *t = json_object();
    if (!strcmp(phase, "T_m") || !strcmp(phase, "T_p")) {
        json_object_set_new(t, "phase", json_string(phase));
    } else {
        double deg = strtod(phase, &end);
        if (end == phase || *end || !isfinite(deg)) {
            json_decref(t);
            usage_error("cut", "--at-phase needs T_m, T_p or degrees (got %s)", phase);
            return NULL;
        }
        json_object_set_new(t, "phase", json_real(deg));
    }
    json_object_set_new(t, "target", json_string("posterior"));
    if (timeout) {
        double s = strtod(timeout, &end);
        if (end == timeout || *end || !(s > 0)) {
            json_decref(t);
            usage_error("cut", "--timeout needs seconds (got %s)", timeout);
            return NULL;
        }
        json_object_set_new(t, "timeout_s", json_real(s));
    }
    return t;
}

static int cmd_cut(int argc, char **argv)
{
    if (wants_help(argc, argv))
        return printf("%s", H_CUT), 0;
    fesla_anchor a = {FESLA_ANCHOR_HERE, {0}};
    const char *pattern = NULL, *phase = NULL, *timeout = NULL;
    int wait = 1;
    for (int i = 1; i < argc; i++) {
        int r = anchor_opts("cut", argc, argv, &i, &a);
        if (r > 0)
            return r;
        if (r == 0)
            continue;
        if (!strcmp(argv[i], "--pattern") && (pattern = opt(argc, argv, &i, "cut")))
            continue;
        if (!strcmp(argv[i], "--at-phase") && (phase = opt(argc, argv, &i, "cut")))
            continue;
        if (!strcmp(argv[i], "--timeout") && (timeout = opt(argc, argv, &i, "cut")))
            continue;
        if (!strcmp(argv[i], "--no-wait")) {
            wait = 0;
            continue;
        }
        return usage_error("cut", "unexpected %s", argv[i]);
    }
    if (!pattern)
        return usage_error("cut", "--pattern is required");
    if ((a.kind == FESLA_ANCHOR_HERE) == !phase)
        return usage_error("cut", "say where (one of): --at-stage X,Y,Z, --at-pixel U,V or --at-phase PHASE");
    if (timeout && !phase)
        return usage_error("cut", "--timeout goes with --at-phase");
    json_t *trig = phase ? phase_trigger(phase, timeout) : NULL;
    if (phase && !trig)
        return 2;
    json_t *p = load_pattern("cut", pattern);
    if (!p) {
        json_decref(trig);
        return 2;
    }
    fesla_client_error e;
    json_t *res = trig ? fesla_call(C, "cut", json_pack("{sosbso}", "pattern", p, "wait", wait, "trigger", trig), &e)
                       : fesla_cut(C, p, &a, wait, &e);
    /* a cut that did not do what was asked (incomplete, aborted, failed) is not a success */
    const char *st = res ? json_string_value(json_object_get(res, "status")) : NULL;
    int short_of_it = st && strcmp(st, "done") && strcmp(st, "running") && strcmp(st, "partial");
    int rc = done(res, &e, show_cut);
    return rc ? rc : short_of_it ? 4 : 0;
}

static int simple(int argc, char **argv, const char *cmd, const char *help,
                  json_t *(*fn)(fesla_client *, fesla_client_error *), void (*show)(json_t *))
{
    if (wants_help(argc, argv))
        return printf("%s", help), 0;
    if (argc > 1)
        return usage_error(argv[0], "takes no arguments (got %s)", argv[1]);
    (void)cmd;
    fesla_client_error e;
    return done(fn(C, &e), &e, show);
}

static int cmd_move(int argc, char **argv)
{
    static const char H[] = "usage: feslactl move [X,Y,Z] [--x X] [--y Y] [--z Z] [--no-wait]\n"
                            "  Move the stage (stage frame, um); waits until it has settled.\n";
    if (wants_help(argc, argv))
        return printf("%s", H), 0;
    double t[3] = {0};
    unsigned axes = 0;
    int wait = 1;
    for (int i = 1; i < argc; i++) {
        const char *v;
        if (!strcmp(argv[i], "--no-wait")) {
            wait = 0;
        } else if ((!strcmp(argv[i], "--x") || !strcmp(argv[i], "--y") || !strcmp(argv[i], "--z"))) {
            int k = argv[i][2] - 'x';
            if (!(v = opt(argc, argv, &i, "move")) || parse_list(v, &t[k], 1))
                return usage_error("move", "%s needs a number (um)", argv[i - 1]);
            axes |= 1u << k;
        } else if (argv[i][0] != '-' && parse_list(argv[i], t, 3) == 0) {
            axes = 7;
        } else {
            return usage_error("move", "unexpected %s", argv[i]);
        }
    }
    if (!axes)
        return usage_error("move", "give X,Y,Z or --x/--y/--z");
    fesla_client_error e;
    return done(fesla_stage_move(C, t, axes, wait, &e), &e, show_move);
}

static void show_identify(json_t *r)
{
    json_t *axes = json_object_get(json_object_get(r, "model"), "axes"), *fit = json_object_get(r, "fit");
    const char *k;
    json_t *f;
    json_object_foreach(fit, k, f) {
        json_t *a = json_object_get(axes, k), *b = json_object_get(a, "box");
        printf("%s: f %.3f Hz, zeta %.4f, gain %.4f, delay %.1f us; validation %.4f um rms; "
               "box f %.2f..%.2f Hz, zeta %.3f..%.3f, delay %.1f..%.1f us\n",
               k, json_number_value(json_object_get(f, "f_hz")), json_number_value(json_object_get(f, "zeta")),
               json_number_value(json_object_get(f, "gain")), json_number_value(json_object_get(f, "delay_us")),
               json_number_value(json_object_get(f, "validation_rms_um")),
               json_number_value(json_array_get(json_object_get(b, "f_hz"), 0)),
               json_number_value(json_array_get(json_object_get(b, "f_hz"), 1)),
               json_number_value(json_array_get(json_object_get(b, "zeta"), 0)),
               json_number_value(json_array_get(json_object_get(b, "zeta"), 1)),
               json_number_value(json_array_get(json_object_get(b, "delay_us"), 0)),
               json_number_value(json_array_get(json_object_get(b, "delay_us"), 1)));
    }
    printf("model %s (%s)\n", str(r, "file"), json_is_true(json_object_get(r, "used")) ? "in use" : "not used");
}

/* stage identify: the only stage subcommand (stage.move is `move`). */
static int cmd_stage(int argc, char **argv)
{
    static const char H[] =
        "usage: feslactl stage identify [--axes xyz] [--excitation chirp|multisine|steps] [--accept]\n"
        "  Measure the stage from its own trace (beam safe; refused while armed) and plan for it\n"
        "  from now on; --accept uses a stage found outside its prior box (docs/identify.md).\n";
    if (wants_help(argc, argv) || argc < 2)
        return argc < 2 ? usage_error("stage", "only `stage identify`") : (printf("%s", H), 0);
    if (strcmp(argv[1], "identify"))
        return usage_error("stage", "only `stage identify` (got %s)", argv[1]);
    json_t *args = json_object();
    for (int i = 2; i < argc; i++) {
        const char *v;
        if (!strcmp(argv[i], "--accept"))
            json_object_set_new(args, "accept", json_true());
        else if ((!strcmp(argv[i], "--axes") || !strcmp(argv[i], "--excitation")) &&
                 (v = opt(argc, argv, &i, "stage identify")))
            json_object_set_new(args, argv[i - 1] + 2, json_string(v));
        else {
            json_decref(args);
            return usage_error("stage identify", "unexpected %s", argv[i]);
        }
    }
    fesla_client_error e;
    return done(fesla_call(C, "stage.identify", args, &e), &e, show_identify);
}

static void show_calibrate(json_t *r)
{
    json_t *fp = json_object_get(r, "focus_pixel");
    if (fp) {
        json_t *was = json_object_get(r, "was"), *off = json_object_get(r, "burn_at"), *aim = json_object_get(r, "aimed_at");
        printf("focus pixel %.3f, %.3f (was %.3f, %.3f): the burn aimed at %.2f, %.2f landed at %.2f, %.2f "
               "(snr %.0f)\nin use now; saved as %s\nfor feslad.conf:\n%s",
               json_number_value(json_array_get(fp, 0)), json_number_value(json_array_get(fp, 1)),
               json_number_value(json_array_get(was, 0)), json_number_value(json_array_get(was, 1)),
               json_number_value(json_array_get(aim, 0)), json_number_value(json_array_get(aim, 1)),
               json_number_value(json_array_get(off, 0)), json_number_value(json_array_get(off, 1)),
               json_number_value(json_object_get(r, "snr")), str(r, "file"), str(r, "config"));
        return;
    }
    json_t *drift = json_object_get(r, "drift_px");
    printf("%.6g um per pixel, image at %.3f deg%s; residual %.3g px rms (max %.3g), drift %.3g px\n",
           json_number_value(json_object_get(r, "um_per_pixel")),
           json_number_value(json_object_get(r, "image_angle_deg")),
           !strcmp(str(r, "image_flip"), "none") ? "" : ", mirrored",
           json_number_value(json_object_get(r, "residual_px")),
           json_number_value(json_object_get(r, "residual_max_px")),
           hypot(json_number_value(json_array_get(drift, 0)), json_number_value(json_array_get(drift, 1))));
    printf("in use now; saved as %s\nfor feslad.conf:\n%s", str(r, "file"), str(r, "config"));
}

static double timeout_s = 30; /* --timeout */

/* calibrate: camera <-> stage, measured by the daemon (calibration.run). */
static int cmd_calibrate(int argc, char **argv)
{
    static const char H[] =
        "usage: feslactl calibrate [--step UM] [--frames N] [--exposure MS] [--em-gain G]\n"
        "                          [--max-residual PX]\n"
        "  Move the stage in a small circle about where it is (beam safe; refused while armed or\n"
        "  recording), register the images and use the measured um per pixel, image rotation and\n"
        "  mirror at once; the result is saved in data_dir/calibration with its date and residuals.\n"
        "       feslactl calibrate --focus-at U,V [--burn UM] [--frames N]\n"
        "  The laser's focus pixel instead, by a test burn (a ring of UM, 2) at sensor pixel U,V of\n"
        "  a uniform fluorescent slide, found in the image; needs the laser armed.\n";
    static const struct { const char *flag, *key; } F[] = {
        {"--step", "step_um"}, {"--frames", "frames"}, {"--exposure", "exposure_ms"},
        {"--em-gain", "em_gain"}, {"--max-residual", "max_residual_px"}, {"--burn", "burn_um"},
        {NULL, NULL}};
    if (wants_help(argc, argv))
        return printf("%s", H), 0;
    json_t *args = json_object();
    for (int i = 1; i < argc; i++) {
        double uv[2];
        if (!strcmp(argv[i], "--focus-at")) {
            const char *v = opt(argc, argv, &i, "calibrate");
            if (!v || parse_list(v, uv, 2)) {
                json_decref(args);
                return usage_error("calibrate", "--focus-at: give U,V (got %s)", v ? v : "nothing");
            }
            json_object_set_new(args, "focus_at", json_pack("[ff]", uv[0], uv[1]));
            continue;
        }
        int k = 0;
        while (F[k].flag && strcmp(argv[i], F[k].flag))
            k++;
        const char *v = F[k].flag ? opt(argc, argv, &i, "calibrate") : NULL;
        char *end = NULL;
        double x = v ? strtod(v, &end) : 0;
        if (!v || end == v || *end) {
            json_decref(args);
            return F[k].flag && v ? usage_error("calibrate", "%s: not a number (got %s)", F[k].flag, v)
                                  : usage_error("calibrate", "unexpected %s", argv[i]);
        }
        json_object_set_new(args, F[k].key, !strcmp(F[k].key, "frames") ? json_integer((json_int_t)x) : json_real(x));
    }
    fesla_client_error e;
    if (timeout_s < 120) /* it takes a few seconds; more on a slow camera */
        fesla_client_set_timeout(C, 120000);
    return done(fesla_call(C, "calibration.run", args, &e), &e, show_calibrate);
}

static int cmd_arm(int argc, char **argv)
{
    static const char H[] = "usage: feslactl arm SECONDS\n  Allow cuts for this long.\n";
    if (wants_help(argc, argv))
        return printf("%s", H), 0;
    double s;
    if (argc != 2 || parse_list(argv[1], &s, 1))
        return usage_error("arm", "needs SECONDS");
    fesla_client_error e;
    return done(fesla_arm(C, s, &e), &e, show_arm);
}

static void progress_line(json_t *ev)
{
    fprintf(stderr, "\r%-8s %6lld frames  %4lld dropped  %7.1f MB/s  %7.1f s   ",
            json_string_value(json_object_get(ev, "state")),
            (long long)json_integer_value(json_object_get(ev, "frames")),
            (long long)json_integer_value(json_object_get(ev, "drops")),
            json_number_value(json_object_get(ev, "mb_s")),
            json_number_value(json_object_get(ev, "elapsed_s")));
}

static int cmd_acquire(int argc, char **argv)
{
    static const char H[] =
        "usage: feslactl acquire start --path P [--format hdf5|ome-tiff] [--frames N] [--duration S]\n"
        "                              [--interval S] [--exposure MS] [--roi X,Y,W,H] [--binning N]\n"
        "                              [--em-gain G] [--compression gzip] [--overwrite] [--detach]\n"
        "       feslactl acquire stop\n"
        "  On a terminal, start follows the run with a progress line until it ends (Ctrl-C stops\n"
        "  following, not the run); --detach returns at once.\n";
    if (argc < 2 || wants_help(argc, argv))
        return printf("%s", H), argc < 2 ? 2 : 0;
    fesla_client_error e;
    if (!strcmp(argv[1], "stop")) {
        if (argc > 2)
            return usage_error("acquire stop", "takes no arguments");
        return done(fesla_acquire_stop(C, &e), &e, show_acquired);
    }
    if (strcmp(argv[1], "start"))
        return usage_error("acquire", "start or stop (got %s)", argv[1]);
    json_t *a = json_object();
    int detach = !isatty(2);
    static const struct {
        const char *flag, *key;
        int kind; /* 0 string, 1 number, 2 integer */
    } map[] = {{"--path", "path", 0},       {"--format", "format", 0},     {"--frames", "frames", 2},
               {"--duration", "duration_s", 1}, {"--interval", "interval_s", 1},
               {"--exposure", "exposure_ms", 1}, {"--binning", "binning", 2}, {"--em-gain", "em_gain", 1},
               {"--compression", "compression", 0}, {"--preview-hz", "preview_hz", 1}};
    for (int i = 2; i < argc; i++) {
        size_t k = 0;
        while (k < sizeof map / sizeof map[0] && strcmp(argv[i], map[k].flag))
            k++;
        const char *v;
        if (k < sizeof map / sizeof map[0]) {
            if (!(v = opt(argc, argv, &i, "acquire start")))
                return 2;
            double x;
            if (map[k].kind && parse_list(v, &x, 1))
                return usage_error("acquire start", "%s needs a number", map[k].flag);
            json_object_set_new(a, map[k].key, map[k].kind == 0 ? json_string(v)
                                               : map[k].kind == 1 ? json_real(x)
                                                                  : json_integer((json_int_t)x));
        } else if (!strcmp(argv[i], "--roi")) {
            double r[4];
            if (!(v = opt(argc, argv, &i, "acquire start")) || parse_list(v, r, 4))
                return usage_error("acquire start", "--roi needs X,Y,W,H");
            json_object_set_new(a, "roi", json_pack("[iiii]", (int)r[0], (int)r[1], (int)r[2], (int)r[3]));
        } else if (!strcmp(argv[i], "--overwrite")) {
            json_object_set_new(a, "overwrite", json_true());
        } else if (!strcmp(argv[i], "--detach")) {
            detach = 1;
        } else {
            json_decref(a);
            return usage_error("acquire start", "unexpected %s", argv[i]);
        }
    }
    if (!detach)
        fesla_subscribe(C, "acquire", &e);
    json_t *res = fesla_acquire_start(C, a, &e);
    if (!res || detach || json_out)
        return done(res, &e, show_started);
    fprintf(stderr, "acquiring to %s\n", json_string_value(json_object_get(res, "path")));
    json_decref(res);
    signal(SIGINT, on_sigint);
    int rc = 0;
    while (!interrupted) {
        char topic[32];
        json_t *ev;
        int got = fesla_next_event(C, topic, sizeof topic, &ev, 250, &e);
        if (got < 0)
            break;
        if (!got)
            continue;
        const char *st = json_string_value(json_object_get(ev, "state"));
        if (st && strcmp(st, "started"))
            progress_line(ev);
        int end = st && (!strcmp(st, "done") || !strcmp(st, "failed"));
        if (end) {
            fprintf(stderr, "\n");
            if (!strcmp(st, "failed")) {
                fprintf(stderr, "feslactl: the acquisition failed: %s\n",
                        json_string_value(json_object_get(ev, "reason")));
                rc = 1;
            }
        }
        json_decref(ev);
        if (end)
            break;
    }
    if (interrupted)
        fprintf(stderr, "\nstopped following; the acquisition goes on (feslactl acquire stop)\n");
    return rc;
}

/* One protocol event, as `protocol run` and `watch` print it. */
static void print_protocol_event(json_t *ev)
{
    printf("%8.3f s  %-8s %s %s", num(ev, "t_s"), str(ev, "state"), str(ev, "step"), str(ev, "kind"));
    if (json_object_get(ev, "cut_id"))
        printf(" cut %lld %s, %lld pulses", integer(ev, "cut_id"), str(ev, "status"), integer(ev, "pulses"));
    if (json_object_get(ev, "label"))
        printf(" \"%s\"", str(ev, "label"));
    if (json_object_get(ev, "reason"))
        printf(": %s", str(ev, "reason"));
    printf("\n");
}

/* One event as a line of text: the local time, the topic and what it says. */
static void print_event(const char *topic, json_t *ev)
{
    time_t t = (time_t)num(ev, "t");
    struct tm tm;
    localtime_r(&t, &tm);
    printf("%02d:%02d:%02d.%03d %-8s ", tm.tm_hour, tm.tm_min, tm.tm_sec,
           (int)(fmod(num(ev, "t"), 1) * 1000), topic);
    if (!strcmp(topic, "state")) {
        printf("%s%s", str(ev, "state"), json_is_true(json_object_get(ev, "armed")) ? ", armed" : "");
        printf("%s%s\n", *str(ev, "reason") ? ": " : "", str(ev, "reason"));
    } else if (!strcmp(topic, "cut")) {
        show_cut(ev);
    } else if (!strcmp(topic, "acquire")) {
        printf("%s %s: %lld frames, %lld dropped, %.1f MB/s, %.1f s%s%s\n", str(ev, "state"),
               str(ev, "path"), integer(ev, "frames"), integer(ev, "drops"), num(ev, "mb_s"),
               num(ev, "elapsed_s"), *str(ev, "reason") ? ": " : "", str(ev, "reason"));
    } else if (!strcmp(topic, "frame")) {
        printf("#%lld at %.3f s, %lldx%lld (decimated by %lld)\n", integer(ev, "index"),
               num(ev, "t_camera_s"), integer(ev, "width"), integer(ev, "height"), integer(ev, "step"));
    } else if (!strcmp(topic, "protocol")) {
        print_protocol_event(ev);
    } else if (!strcmp(topic, "fault")) {
        printf("%s%s%s\n", json_is_true(json_object_get(ev, "active")) ? str(ev, "code") : "",
               json_is_true(json_object_get(ev, "active")) ? ": " : "", str(ev, "message"));
    } else if (!strcmp(topic, "log")) {
        printf("%s: %s\n", str(ev, "level"), str(ev, "message"));
    } else {
        json_object_del(ev, "data"); /* pixels */
        char *j = json_dumps(ev, JSON_COMPACT);
        printf("%s\n", j ? j : "");
        free(j);
    }
}

static int cmd_watch(int argc, char **argv)
{
    static const char H[] = "usage: feslactl watch [--json] [--count N] [--timeout S] [TOPIC...]\n"
                            "  Print events (state, cut, acquire, frame, protocol, fault, log) until\n"
                            "  Ctrl-C, N events or S seconds.\n";
    if (wants_help(argc, argv))
        return printf("%s", H), 0;
    long count = -1;
    double timeout = -1;
    int topics = 0;
    fesla_client_error e;
    for (int i = 1; i < argc; i++) {
        const char *v;
        if (!strcmp(argv[i], "--json"))
            json_out = 1;
        else if (!strcmp(argv[i], "--count") && (v = opt(argc, argv, &i, "watch")))
            count = atol(v);
        else if (!strcmp(argv[i], "--timeout") && (v = opt(argc, argv, &i, "watch")))
            timeout = atof(v);
        else if (argv[i][0] != '-') {
            fesla_subscribe(C, argv[i], &e);
            topics++;
        } else
            return usage_error("watch", "unexpected %s", argv[i]);
    }
    json_t *h = fesla_hello(C, &e); /* no daemon: say so now, not after waiting for events */
    if (!h)
        return failed(&e);
    json_decref(h);
    if (!topics && fesla_subscribe(C, "", &e))
        return failed(&e);
    signal(SIGINT, on_sigint);
    double left = timeout;
    while (!interrupted && count != 0 && (timeout < 0 || left > 0)) {
        char topic[32];
        json_t *ev;
        int got = fesla_next_event(C, topic, sizeof topic, &ev, 100, &e);
        left -= 0.1;
        if (got <= 0)
            continue;
        if (json_out) {
            json_t *line = json_pack("{ssso}", "topic", topic, "event", ev);
            char *t = json_dumps(line, JSON_COMPACT);
            printf("%s\n", t);
            free(t);
            json_decref(line);
        } else {
            print_event(topic, ev);
            json_decref(ev);
        }
        fflush(stdout);
        if (count > 0)
            count--;
    }
    return 0;
}

/* The protocol with its parameters and templates expanded. With {n}, the counter starts at 1
 * and goes up while the daemon's dry run says a file already exists, so that a second embryo
 * gets the next free name. NULL with perr set (bad parameters) or e set (the daemon). */
static json_t *expand_protocol(json_t *raw, json_t *vals, char *perr, size_t pn, fesla_client_error *e)
{
    struct params_builtin b = {.n = 1};
    time_t now = time(NULL);
    struct tm tm;
    localtime_r(&now, &tm);
    strftime(b.date, sizeof b.date, "%Y-%m-%d", &tm);
    strftime(b.time, sizeof b.time, "%H%M%S", &tm);
    perr[0] = 0;
    int counter = params_use_counter(raw, vals);
    for (;; b.n++) {
        json_t *doc = params_expand(raw, vals, &b, perr, pn);
        if (!doc || !counter)
            return doc;
        json_t *dry = fesla_protocol_run(C, json_incref(doc), 1, 0, e);
        if (dry) {
            json_decref(dry);
            return doc;
        }
        int taken = !strcmp(e->code, "invalid_argument") && strstr(e->message, "exists") &&
                    strstr(e->field, "path");
        if (!taken || b.n >= 100000) {
            json_decref(doc);
            return NULL;
        }
        json_decref(doc);
    }
}

static int cmd_protocol(int argc, char **argv)
{
    static const char H[] = "usage: feslactl protocol run FILE [--set NAME=VALUE]... [--dry-run]\n"
                            "       feslactl protocol abort\n"
                            "  run: validate the protocol and plan every cut, then run it (its steps\n"
                            "  print as they go); --dry-run prints the timeline instead.\n"
                            "  --set NAME=VALUE  a parameter the protocol declares, e.g.\n"
                            "                    --set anchor=pixel:255,256 --set embryo=7\n"
                            "  File names may use {date}, {time} and {n} (the first free number).\n";
    if (argc < 2 || wants_help(argc, argv))
        return printf("%s", H), argc < 2 ? 2 : 0;
    fesla_client_error e;
    if (!strcmp(argv[1], "abort"))
        return done(fesla_protocol_abort(C, &e), &e, show_protocol_abort);
    int dry = 0, nset = 0;
    const char *file = NULL;
    char **set = calloc((size_t)argc, sizeof *set);
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "run"))
            continue;
        if (!strcmp(argv[i], "--dry-run"))
            dry = 1;
        else if (!strcmp(argv[i], "--set") && i + 1 < argc)
            set[nset++] = argv[++i];
        else if (argv[i][0] != '-' && !file)
            file = argv[i];
        else
            return usage_error("protocol", "unexpected %s", argv[i]);
    }
    if (strcmp(argv[1], "run") || !file)
        return usage_error("protocol", "run FILE [--dry-run], or abort");
    json_error_t je;
    json_t *raw = json_load_file(file, 0, &je);
    if (!raw) {
        fprintf(stderr, "feslactl protocol: %s: %s (line %d)\n", file, je.text, je.line);
        free(set);
        return 2;
    }
    char perr[512];
    json_t *vals = params_values(raw, nset, set, perr, sizeof perr);
    free(set);
    json_t *doc = vals ? expand_protocol(raw, vals, perr, sizeof perr, &e) : NULL;
    json_decref(raw);
    json_decref(vals);
    if (!doc) {
        if (*perr) {
            fprintf(stderr, "feslactl protocol: %s\n", perr);
            return 2;
        }
        return failed(&e);
    }
    if (!dry)
        fesla_subscribe(C, "protocol", &e);
    fesla_client_set_timeout(C, 24 * 3600 * 1000);
    json_t *res = fesla_protocol_run(C, doc, dry, 0, &e);
    if (!res)
        return failed(&e);
    if (json_out && dry)
        return done(res, &e, NULL);
    if (dry) {
        size_t i;
        json_t *s;
        printf("%s: about %.2f s\n", json_string_value(json_object_get(res, "name")),
               json_number_value(json_object_get(res, "estimated_s")));
        json_array_foreach(json_object_get(res, "timeline"), i, s)
        {
            printf("  %8.3f s  %-10s %-8s", json_number_value(json_object_get(s, "t_s")),
                   json_string_value(json_object_get(s, "step")), json_string_value(json_object_get(s, "kind")));
            if (json_object_get(s, "duration_s"))
                printf(" %.3f s", json_number_value(json_object_get(s, "duration_s")));
            printf("\n");
        }
        json_decref(res);
        return 0;
    }
    json_decref(res);
    int rc = 0;
    signal(SIGINT, on_sigint);
    while (!interrupted) {
        char topic[32];
        json_t *ev;
        if (fesla_next_event(C, topic, sizeof topic, &ev, 250, &e) <= 0)
            continue;
        const char *st = json_string_value(json_object_get(ev, "state"));
        if (json_out) {
            char *t = json_dumps(ev, JSON_COMPACT);
            printf("%s\n", t);
            free(t);
        } else {
            print_protocol_event(ev);
        }
        fflush(stdout);
        int end = st && (!strcmp(st, "done") || !strcmp(st, "failed") || !strcmp(st, "aborted"));
        if (end && strcmp(st, "done"))
            rc = 1;
        json_decref(ev);
        if (end)
            break;
    }
    if (interrupted) {
        json_decref(fesla_protocol_abort(C, &e));
        fprintf(stderr, "aborted\n");
        rc = 1;
    }
    return rc;
}

static int cmd_keygen(int argc, char **argv)
{
    static const char H[] = "usage: feslactl keygen NAME\n"
                            "  Write a CURVE key pair: NAME.key (the secret, for --key or the server's\n"
                            "  server_key) and NAME.pub; prints the line for feslad's clients file.\n";
    if (wants_help(argc, argv))
        return printf("%s", H), 0;
    if (argc != 2)
        return usage_error("keygen", "needs NAME");
    char pub[41], sec[41], path[4096];
    if (fesla_keygen(pub, sec)) {
        fprintf(stderr, "feslactl keygen: this libzmq has no CURVE\n");
        return 1;
    }
    const char *ext[2] = {".key", ".pub"}, *val[2] = {sec, pub};
    for (int i = 0; i < 2; i++) {
        snprintf(path, sizeof path, "%s%s", argv[1], ext[i]);
        int fd = open(path, O_WRONLY | O_CREAT | O_EXCL, i ? 0644 : 0600);
        FILE *f = fd >= 0 ? fdopen(fd, "w") : NULL;
        if (!f) {
            fprintf(stderr, "feslactl keygen: %s: %s\n", path, strerror(errno));
            return 1;
        }
        fprintf(f, "%s\n", val[i]);
        fclose(f);
    }
    printf("%s operator\n", pub);
    return 0;
}

static int read_key(const char *file, char out[41])
{
    FILE *f = fopen(file, "r");
    char line[128] = "";
    if (!f || !fgets(line, sizeof line, f)) {
        fprintf(stderr, "feslactl: %s: %s\n", file, f ? "empty" : strerror(errno));
        if (f)
            fclose(f);
        return -1;
    }
    fclose(f);
    line[strcspn(line, " \r\n")] = 0;
    if (strlen(line) != 40) {
        fprintf(stderr, "feslactl: %s: the first line must be a 40-character Z85 key\n", file);
        return -1;
    }
    memcpy(out, line, 41);
    return 0;
}

static const char HELP[] =
    "usage: feslactl [--endpoint EP] [--events EP] [--key FILE --server-key FILE] [--timeout S]\n"
    "                [--json] COMMAND [ARGS]\n"
    "\n"
    "commands (feslactl COMMAND --help for each):\n"
    "  hello | status | config          who, what state, which configuration\n"
    "  move X,Y,Z                       move the stage\n"
    "  stage identify [--axes xyz]      measure the stage and plan for what it is\n"
    "  calibrate [--step UM]            measure camera <-> stage by moving the stage\n"
    "  plan --pattern P [--svg F]       a dry run of a cut, drawn\n"
    "  arm SECONDS | disarm             allow cuts for a while, or stop allowing them\n"
    "  cut --pattern P --at-stage X,Y,Z plan and execute a cut (or --at-phase T_m|T_p|DEG)\n"
    "  abort                            stop the beam and the motion now\n"
    "  fault clear                      leave fault once its cause is gone\n"
    "  acquire start|stop               stream frames to a run file\n"
    "  watch [TOPIC...]                 print events\n"
    "  protocol run FILE [--dry-run]    run a protocol\n"
    "  keygen NAME                      a CURVE key pair\n"
    "\n"
    "  --endpoint EP  the daemon's command endpoint (default " FESLA_DEFAULT_COMMAND ")\n"
    "  --events EP    its event endpoint (default " FESLA_DEFAULT_EVENTS ")\n"
    "  --key FILE     this client's CURVE secret key; --server-key FILE the server's public key\n"
    "  --timeout S    how long to wait for a reply (default 30)\n"
    "  --json         print replies as JSON\n"
    "exit status: 0 ok, 1 the daemon refused (its message is printed), 2 bad usage, 3 no daemon,\n"
    "4 a cut that did not end done (incomplete, aborted, failed)\n";

int main(int argc, char **argv)
{
    const char *cmd_ep = getenv("FESLA_ENDPOINT"), *ev_ep = getenv("FESLA_EVENTS");
    const char *key = NULL, *server_key = NULL;
    double timeout = 30;
    int i = 1;
    for (; i < argc && argv[i][0] == '-'; i++) {
        const char *v;
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h"))
            return printf("%s", HELP), 0;
        else if (!strcmp(argv[i], "--json"))
            json_out = 1;
        else if (!strcmp(argv[i], "--endpoint") && (v = opt(argc, argv, &i, "")))
            cmd_ep = v;
        else if (!strcmp(argv[i], "--events") && (v = opt(argc, argv, &i, "")))
            ev_ep = v;
        else if (!strcmp(argv[i], "--key") && (v = opt(argc, argv, &i, "")))
            key = v;
        else if (!strcmp(argv[i], "--server-key") && (v = opt(argc, argv, &i, "")))
            server_key = v;
        else if (!strcmp(argv[i], "--timeout") && (v = opt(argc, argv, &i, "")))
            timeout = atof(v);
        else {
            fprintf(stderr, "feslactl: unknown option %s (feslactl --help)\n", argv[i]);
            return 2;
        }
    }
    if (i == argc || !strcmp(argv[i], "help")) {
        printf("%s", HELP);
        return i == argc ? 2 : 0;
    }
    int sub_argc = argc - i;
    char **sub = argv + i;
    if (!strcmp(sub[0], "keygen"))
        return cmd_keygen(sub_argc, sub);
    fesla_client_curve curve, *cp = NULL;
    if (key || server_key) {
        char sec[41], srv[41];
        if (!key || !server_key || read_key(key, sec) || read_key(server_key, srv))
        {
            if (!key || !server_key)
                fprintf(stderr, "feslactl: --key and --server-key go together\n");
            return 2;
        }
        memcpy(curve.secret_key, sec, 41);
        memcpy(curve.server_key, srv, 41);
        if (fesla_key_public(curve.public_key, sec)) {
            fprintf(stderr, "feslactl: %s: not a usable secret key\n", key);
            return 2;
        }
        cp = &curve;
    }
    fesla_client_error e;
    C = fesla_client_new(cmd_ep, ev_ep, cp, &e);
    if (!C)
        return failed(&e);
    fesla_client_set_timeout(C, (int)(timeout * 1000));
    timeout_s = timeout;
    int rc;
    const char *c = sub[0];
    if (!strcmp(c, "status"))
        rc = simple(sub_argc, sub, c, "usage: feslactl status\n", fesla_status, show_status);
    else if (!strcmp(c, "hello"))
        rc = simple(sub_argc, sub, c, "usage: feslactl hello\n", fesla_hello, show_hello);
    else if (!strcmp(c, "config"))
        rc = simple(sub_argc, sub, c, "usage: feslactl config\n  The devices, the instrument's figures, the calibration and the configuration.\n",
                    fesla_config_get, show_config);
    else if (!strcmp(c, "disarm"))
        rc = simple(sub_argc, sub, c, "usage: feslactl disarm\n", fesla_disarm, show_disarm);
    else if (!strcmp(c, "abort"))
        rc = simple(sub_argc, sub, c, "usage: feslactl abort\n  Stop the beam and the motion now.\n",
                    fesla_abort, show_abort);
    else if (!strcmp(c, "fault")) {
        if (sub_argc >= 2 && wants_help(sub_argc, sub)) {
            printf("usage: feslactl fault clear\n");
            rc = 0;
        }
        else if (sub_argc != 2 || strcmp(sub[1], "clear"))
            rc = usage_error("fault", "only `fault clear`");
        else
            rc = done(fesla_fault_clear(C, &e), &e, show_cleared);
    } else if (!strcmp(c, "move"))
        rc = cmd_move(sub_argc, sub);
    else if (!strcmp(c, "stage"))
        rc = cmd_stage(sub_argc, sub);
    else if (!strcmp(c, "calibrate"))
        rc = cmd_calibrate(sub_argc, sub);
    else if (!strcmp(c, "plan"))
        rc = cmd_plan(sub_argc, sub);
    else if (!strcmp(c, "arm"))
        rc = cmd_arm(sub_argc, sub);
    else if (!strcmp(c, "cut"))
        rc = cmd_cut(sub_argc, sub);
    else if (!strcmp(c, "acquire"))
        rc = cmd_acquire(sub_argc, sub);
    else if (!strcmp(c, "watch"))
        rc = cmd_watch(sub_argc, sub);
    else if (!strcmp(c, "protocol"))
        rc = cmd_protocol(sub_argc, sub);
    else {
        fprintf(stderr, "feslactl: unknown command %s (feslactl help)\n", c);
        rc = 2;
    }
    fesla_client_free(C);
    return rc;
}
