/* track_spot.c — finding and fitting bright spots (see track_spot.h). Any thread; pure. */
#include "track_spot.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define FIT_R 5          /* the fit uses the pixels within this of the start */
#define CANDIDATES 16    /* binned maxima tried per search */

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Median and robust rms (1.4826 MAD) of n values (reordered). */
static void median_mad(double *v, int n, double *med, double *rms)
{
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    *med = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
    for (int i = 0; i < n; i++)
        v[i] = fabs(v[i] - *med);
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    *rms = 1.4826 * (n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]));
}

/* Solve the 5x5 system A x = b in place (Gaussian elimination with partial pivoting). */
static int solve5(double A[5][5], double b[5], double x[5])
{
    for (int c = 0; c < 5; c++) {
        int p = c;
        for (int r = c + 1; r < 5; r++)
            if (fabs(A[r][c]) > fabs(A[p][c]))
                p = r;
        if (fabs(A[p][c]) < 1e-300)
            return -1;
        for (int k = 0; k < 5; k++) {
            double t = A[c][k];
            A[c][k] = A[p][k], A[p][k] = t;
        }
        double t = b[c];
        b[c] = b[p], b[p] = t;
        for (int r = c + 1; r < 5; r++) {
            double f = A[r][c] / A[c][c];
            for (int k = c; k < 5; k++)
                A[r][k] -= f * A[c][k];
            b[r] -= f * b[c];
        }
    }
    for (int c = 4; c >= 0; c--) {
        double s = b[c];
        for (int k = c + 1; k < 5; k++)
            s -= A[c][k] * x[k];
        x[c] = s / A[c][c];
    }
    return 0;
}

struct window {
    int x0, y0, x1, y1;              /* inclusive */
    double val[(2 * FIT_R + 1) * (2 * FIT_R + 1)];
    double x[(2 * FIT_R + 1) * (2 * FIT_R + 1)], y[(2 * FIT_R + 1) * (2 * FIT_R + 1)];
    int n;
};

/* Sum of squared residuals of the Gaussian p = {bg, amp, u, v, sigma}; with J, the normal
 * equations too. */
static double residuals(const struct window *W, const double p[5], double JtJ[5][5], double Jtr[5])
{
    double ss = 0, is2 = 1 / (p[4] * p[4]);
    if (JtJ) {
        memset(JtJ, 0, 25 * sizeof(double));
        memset(Jtr, 0, 5 * sizeof(double));
    }
    for (int i = 0; i < W->n; i++) {
        double dx = W->x[i] - p[2], dy = W->y[i] - p[3], r2 = dx * dx + dy * dy;
        double g = exp(-0.5 * r2 * is2), res = W->val[i] - (p[0] + p[1] * g);
        ss += res * res;
        if (!JtJ)
            continue;
        double J[5] = {1, g, p[1] * g * dx * is2, p[1] * g * dy * is2, p[1] * g * r2 * is2 / p[4]};
        for (int a = 0; a < 5; a++) {
            Jtr[a] += J[a] * res;
            for (int b = 0; b <= a; b++)
                JtJ[a][b] += J[a] * J[b];
        }
    }
    if (JtJ)
        for (int a = 0; a < 5; a++)
            for (int b = a + 1; b < 5; b++)
                JtJ[a][b] = JtJ[b][a];
    return ss;
}

/* Levenberg-Marquardt from p; 0 when it converged to something spot-like. */
static int fit_gaussian(const struct window *W, double p[5])
{
    double lambda = 1e-3, JtJ[5][5], Jtr[5];
    double ss = residuals(W, p, JtJ, Jtr);
    for (int it = 0; it < 30; it++) {
        double A[5][5], b[5], dp[5], q[5];
        memcpy(A, JtJ, sizeof A);
        memcpy(b, Jtr, sizeof b);
        for (int k = 0; k < 5; k++)
            A[k][k] *= 1 + lambda;
        if (solve5(A, b, dp))
            return -1;
        for (int k = 0; k < 5; k++)
            q[k] = p[k] + dp[k];
        if (q[4] < 0.3)
            q[4] = 0.3;
        double sq = residuals(W, q, NULL, NULL);
        if (sq < ss) {
            memcpy(p, q, sizeof q);
            ss = residuals(W, p, JtJ, Jtr);
            lambda = fmax(lambda * 0.3, 1e-7);
            if (fabs(dp[2]) + fabs(dp[3]) < 1e-5)
                break;
        } else if ((lambda *= 10) > 1e8) {
            break;
        }
    }
    return isfinite(p[2]) && isfinite(p[3]) && p[1] > 0 ? 0 : -1;
}

/* The brightest 3x3 sum within +-2 of (u, v). */
static void brightest(const uint16_t *px, int w, int h, int *iu, int *iv)
{
    int cu = *iu, cv = *iv;
    double best = -1;
    for (int y = cv - 2; y <= cv + 2; y++)
        for (int x = cu - 2; x <= cu + 2; x++) {
            if (x < 1 || y < 1 || x >= w - 1 || y >= h - 1)
                continue;
            double s = 0;
            for (int j = -1; j <= 1; j++)
                for (int i = -1; i <= 1; i++)
                    s += px[(size_t)(y + j) * w + x + i];
            if (s > best)
                best = s, *iu = x, *iv = y;
        }
}

static void take_window(const uint16_t *px, int w, int h, int iu, int iv, struct window *W,
                        double *border, int *nb)
{
    W->x0 = iu - FIT_R < 0 ? 0 : iu - FIT_R, W->x1 = iu + FIT_R >= w ? w - 1 : iu + FIT_R;
    W->y0 = iv - FIT_R < 0 ? 0 : iv - FIT_R, W->y1 = iv + FIT_R >= h ? h - 1 : iv + FIT_R;
    W->n = *nb = 0;
    for (int y = W->y0; y <= W->y1; y++)
        for (int x = W->x0; x <= W->x1; x++) {
            double v = px[(size_t)y * w + x];
            W->val[W->n] = v, W->x[W->n] = x, W->y[W->n] = y, W->n++;
            if (x == W->x0 || x == W->x1 || y == W->y0 || y == W->y1)
                border[(*nb)++] = v;
        }
}

int spot_fit(const uint16_t *px, int w, int h, double u, double v, struct spot *out)
{
    if (!(u >= 0 && v >= 0 && u <= w - 1 && v <= h - 1))
        return -1;
    int iu = (int)lround(u), iv = (int)lround(v);
    brightest(px, w, h, &iu, &iv);
    static _Thread_local struct window W;
    double border[8 * FIT_R + 4], bg, noise;
    int nb;
    take_window(px, w, h, iu, iv, &W, border, &nb);
    if (W.n < 49)
        return -1;
    median_mad(border, nb, &bg, &noise);
    double peak = 0, sw = 0, sx = 0, sy = 0;
    for (int i = 0; i < W.n; i++) {
        double d = W.val[i] - bg;
        if (fabs(W.x[i] - iu) <= 1 && fabs(W.y[i] - iv) <= 1)
            peak += d / 9;
        if (d > 0 && fabs(W.x[i] - iu) <= 2 && fabs(W.y[i] - iv) <= 2)
            sw += d, sx += d * W.x[i], sy += d * W.y[i];
    }
    if (peak <= 0 || sw <= 0)
        return -1;
    double p[5] = {bg, peak * 1.3, sx / sw, sy / sw, 1.8};
    if (fit_gaussian(&W, p) || p[4] > 4.5 || p[4] < 0.5 || fabs(p[2] - iu) > 2.5 ||
        fabs(p[3] - iv) > 2.5)
        return -1;
    *out = (struct spot){p[2], p[3], p[1], p[0], p[4], noise, p[1] / fmax(noise, 1e-9)};
    return 0;
}

/* The binned 3x3 maxima of the box, brightest first (up to CANDIDATES): pixel centres. */
static int candidates(const uint16_t *px, int w, int x0, int y0, int bw, int bh, double (*cand)[3])
{
    uint32_t *B = malloc((size_t)bw * bh * sizeof *B);
    if (!B)
        return 0;
    for (int j = 0; j < bh; j++) {
        const uint16_t *r0 = px + (size_t)(y0 + 2 * j) * w + x0, *r1 = r0 + w;
        for (int i = 0; i < bw; i++)
            B[(size_t)j * bw + i] = (uint32_t)r0[2 * i] + r0[2 * i + 1] + r1[2 * i] + r1[2 * i + 1];
    }
    int nc = 0;
    for (int j = 1; j < bh - 1; j++)
        for (int i = 1; i < bw - 1; i++) {
            const uint32_t *c = B + (size_t)j * bw + i;
            uint32_t s = c[0];
            if (s < c[-1] || s <= c[1] || s < c[-bw] || s <= c[bw] || s < c[-bw - 1] ||
                s <= c[bw + 1] || s < c[-bw + 1] || s <= c[bw - 1])
                continue;
            double val = (double)s + c[-1] + c[1] + c[-bw] + c[bw];
            if (nc == CANDIDATES && val <= cand[nc - 1][2])
                continue;
            int k = nc < CANDIDATES ? nc++ : nc - 1;
            for (; k > 0 && cand[k - 1][2] < val; k--)
                memcpy(cand[k], cand[k - 1], sizeof cand[k]);
            cand[k][0] = x0 + 2 * i + 0.5, cand[k][1] = y0 + 2 * j + 0.5, cand[k][2] = val;
        }
    free(B);
    return nc;
}

int spot_find(const uint16_t *px, int w, int h, int x0, int y0, int x1, int y1, double min_sep,
              double min_snr, struct spot *out, int max)
{
    x0 = x0 < 0 ? 0 : x0, y0 = y0 < 0 ? 0 : y0;
    x1 = x1 > w ? w : x1, y1 = y1 > h ? h : y1;
    int bw = (x1 - x0) / 2, bh = (y1 - y0) / 2;
    if (bw < 3 || bh < 3 || max <= 0)
        return 0;
    double cand[CANDIDATES][3];
    int nc = candidates(px, w, x0, y0, bw, bh, cand), n = 0;
    for (int c = 0; c < nc && n < max; c++) {
        struct spot s;
        if (spot_fit(px, w, h, cand[c][0], cand[c][1], &s) || s.snr < min_snr)
            continue;
        int near = 0;
        for (int k = 0; k < n; k++)
            near |= hypot(out[k].u - s.u, out[k].v - s.v) < min_sep;
        if (!near)
            out[n++] = s;
    }
    /* brightest first */
    for (int a = 1; a < n; a++)
        for (int b = a; b > 0 && out[b].amp > out[b - 1].amp; b--) {
            struct spot t = out[b];
            out[b] = out[b - 1], out[b - 1] = t;
        }
    return n;
}
