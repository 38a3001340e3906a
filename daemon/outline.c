/* outline.c — a cut's delivered pulses in camera pixels (outline.h). */
#include "outline.h"

#include <math.h>
#include <stdlib.h>

static void to_pixel(const struct calibration *cal, const double from[3], const double *p, double uv[2])
{
    const double *R = cal->R, *M = cal->M;
    double q[3] = {p[0] - from[0], p[1] - from[1], p[2] - from[2]};
    double dx = R[0] * q[0] + R[1] * q[1] + R[2] * q[2], dy = R[3] * q[0] + R[4] * q[1] + R[5] * q[2];
    uv[0] = cal->focus_px[0] + (M[0] * dx + M[2] * dy) / cal->um_per_pixel;
    uv[1] = cal->focus_px[1] + (M[1] * dx + M[3] * dy) / cal->um_per_pixel;
}

static int beam_on(const double *r) { return r[4] > 0.5 && r[5] > 0.5; }

/* Path length of the beam-on parts, in pixels. */
static double on_length(const struct calibration *cal, const double from[3], const double (*tr)[6], size_t n)
{
    double len = 0, prev[2] = {0, 0};
    int had = 0;
    for (size_t i = 0; i < n; i++) {
        if (!beam_on(tr[i])) {
            had = 0;
            continue;
        }
        double uv[2];
        to_pixel(cal, from, &tr[i][1], uv);
        if (had)
            len += hypot(uv[0] - prev[0], uv[1] - prev[1]);
        prev[0] = uv[0], prev[1] = uv[1], had = 1;
    }
    return len;
}

size_t cut_outline(const struct calibration *cal, const double from[3], const double (*trace)[6],
                   size_t n, size_t max_points, float (**out)[2])
{
    *out = NULL;
    if (!n || cal->um_per_pixel <= 0 || max_points < 4)
        return 0;
    double step = fmax(0.5, on_length(cal, from, trace, n) / (double)(max_points / 2));
    float(*pts)[2] = malloc(max_points * sizeof *pts);
    if (!pts)
        return 0;
    size_t k = 0;
    double last[2] = {0, 0};
    int in_run = 0;
    for (size_t i = 0; i < n && k + 2 < max_points; i++) {
        int on = beam_on(trace[i]), ends = on && (i + 1 == n || !beam_on(trace[i + 1]));
        if (!on) {
            if (in_run)
                pts[k][0] = pts[k][1] = NAN, k++;
            in_run = 0;
            continue;
        }
        double uv[2];
        to_pixel(cal, from, &trace[i][1], uv);
        if (!in_run || ends || hypot(uv[0] - last[0], uv[1] - last[1]) >= step) {
            pts[k][0] = (float)uv[0], pts[k][1] = (float)uv[1], k++;
            last[0] = uv[0], last[1] = uv[1];
        }
        in_run = 1;
    }
    if (!k) {
        free(pts);
        return 0;
    }
    *out = pts;
    return k;
}
