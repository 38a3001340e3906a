/* register.c — image shifts by cross-correlation and the camera <-> stage fit (register.h).
 *
 * A radix-2 FFT of its own (Debian's FFTW is not among the project's dependencies, and the
 * crops are powers of two). Called from the motion thread only, inside a calibration job.
 */
#include "register.h"

#include <complex.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef double complex cpx;

/* In place, length n (a power of two); inverse without the 1/n. */
static void fft1(cpx *x, int n, int stride, int inverse)
{
    for (int i = 1, j = 0; i < n; i++) {
        int bit = n >> 1;
        for (; j & bit; bit >>= 1)
            j ^= bit;
        j ^= bit;
        if (i < j) {
            cpx t = x[i * stride];
            x[i * stride] = x[j * stride];
            x[j * stride] = t;
        }
    }
    for (int len = 2; len <= n; len <<= 1) {
        double ang = (inverse ? 2 : -2) * M_PI / len;
        for (int i = 0; i < n; i += len)
            for (int k = 0; k < len / 2; k++) {
                cpx w = cexp(I * ang * k);
                cpx u = x[(i + k) * stride], v = x[(i + k + len / 2) * stride] * w;
                x[(i + k) * stride] = u + v;
                x[(i + k + len / 2) * stride] = u - v;
            }
    }
}

static void fft2(cpx *x, int n, int inverse)
{
    for (int r = 0; r < n; r++)
        fft1(x + (size_t)r * n, n, 1, inverse);
    for (int c = 0; c < n; c++)
        fft1(x + c, n, n, inverse);
    if (inverse)
        for (size_t i = 0; i < (size_t)n * n; i++)
            x[i] /= (double)n * n;
}

static double freq(int i, int n) { return (i < n / 2 ? i : i - n) / (double)n; }

/* out = the windowed, mean-free image, transformed. */
static void windowed(const double *img, int n, const double *win, cpx *out)
{
    double mean = 0;
    for (size_t i = 0; i < (size_t)n * n; i++)
        mean += img[i];
    mean /= (double)n * n;
    for (int y = 0; y < n; y++)
        for (int x = 0; x < n; x++)
            out[(size_t)y * n + x] = (img[(size_t)y * n + x] - mean) * win[y] * win[x];
    fft2(out, n, 0);
}

static double parabola(double cm, double c0, double cp)
{
    double d = cm - 2 * c0 + cp;
    return d == 0 ? 0 : 0.5 * (cm - cp) / d;
}

/* The cross-correlation's peak of fa (transformed, windowed a) against b. */
static void xcorr_peak(const cpx *fa, const double *b, int n, const double *win, cpx *tmp,
                       double d[2])
{
    windowed(b, n, win, tmp);
    for (size_t i = 0; i < (size_t)n * n; i++)
        tmp[i] *= conj(fa[i]);
    fft2(tmp, n, 1);
    size_t best = 0;
    for (size_t i = 1; i < (size_t)n * n; i++)
        if (creal(tmp[i]) > creal(tmp[best]))
            best = i;
    int j = (int)(best / n), i = (int)(best % n);
#define C(y, x) creal(tmp[(size_t)(((y) + n) % n) * n + ((x) + n) % n])
    double di = parabola(C(j, i - 1), C(j, i), C(j, i + 1));
    double dj = parabola(C(j - 1, i), C(j, i), C(j + 1, i));
#undef C
    d[0] = (i < n / 2 ? i : i - n) + di;
    d[1] = (j < n / 2 ? j : j - n) + dj;
}

/* out = img shifted by d (circularly, through its transform fimg). */
static void fourier_shift(const cpx *fimg, int n, const double d[2], cpx *tmp, double *out)
{
    for (int y = 0; y < n; y++)
        for (int x = 0; x < n; x++)
            tmp[(size_t)y * n + x] = fimg[(size_t)y * n + x] *
                                     cexp(-2 * M_PI * I * (freq(x, n) * d[0] + freq(y, n) * d[1]));
    fft2(tmp, n, 1);
    for (size_t i = 0; i < (size_t)n * n; i++)
        out[i] = creal(tmp[i]);
}

int register_check_size(int w, int h, char *err, size_t n)
{
    const char *side = w < REGISTER_MIN_PX ? "width" : h < REGISTER_MIN_PX ? "height" : NULL;
    if (side) {
        snprintf(err, n, "image %s: %d px is too small to register (at least %d)", side,
                 w < REGISTER_MIN_PX ? w : h, REGISTER_MIN_PX);
        return REGISTER_E_SIZE;
    }
    if ((long long)w * h > REGISTER_MAX_PIXELS) {
        snprintf(err, n, "image size: %d x %d px is more than %lld pixels", w, h, REGISTER_MAX_PIXELS);
        return REGISTER_E_SIZE;
    }
    return 0;
}

int register_size(int w, int h)
{
    if (w < REGISTER_MIN_PX || h < REGISTER_MIN_PX)
        return 0;
    int n = 256;
    while (n > REGISTER_MIN_PX && (n > w || n > h))
        n >>= 1;
    return n;
}

static void crop(const float *img, int w, int h, int n, double *out)
{
    int x0 = (w - n) / 2, y0 = (h - n) / 2;
    for (int y = 0; y < n; y++)
        for (int x = 0; x < n; x++)
            out[(size_t)y * n + x] = img[(size_t)(y0 + y) * w + x0 + x];
}

int register_shift(const float *a, const float *b, int w, int h, double d[2])
{
    char why[96];
    if (register_check_size(w, h, why, sizeof why))
        return REGISTER_E_SIZE;
    int n = register_size(w, h);
    size_t nn = (size_t)n * n;
    double *ca = malloc(nn * sizeof *ca), *cb = malloc(nn * sizeof *cb), *win = malloc(n * sizeof *win),
           *moved = malloc(nn * sizeof *moved);
    cpx *fa = malloc(nn * sizeof *fa), *fb = malloc(nn * sizeof *fb), *tmp = malloc(nn * sizeof *tmp);
    int ok = ca && cb && win && moved && fa && fb && tmp;
    if (ok) {
        for (int i = 0; i < n; i++)
            win[i] = 0.5 - 0.5 * cos(2 * M_PI * i / (n - 1)); /* numpy's hanning */
        crop(a, w, h, n, ca);
        crop(b, w, h, n, cb);
        windowed(ca, n, win, fa);
        for (size_t i = 0; i < nn; i++)
            fb[i] = cb[i];
        fft2(fb, n, 0);
        d[0] = d[1] = 0;
        for (int round = 0; round < 3; round++) {
            double back[2] = {-d[0], -d[1]}, e[2];
            fourier_shift(fb, n, back, tmp, moved);
            xcorr_peak(fa, moved, n, win, tmp, e);
            d[0] += e[0], d[1] += e[1];
        }
    }
    free(ca), free(cb), free(win), free(moved), free(fa), free(fb), free(tmp);
    return ok ? 0 : REGISTER_E_MEMORY;
}

int register_fit(const double (*ds)[2], const double (*du)[2], int n, struct register_fit *out)
{
    /* du = A ds in least squares: A^T = (S^T S)^-1 S^T U */
    double sxx = 0, sxy = 0, syy = 0, su[2][2] = {{0}};
    for (int i = 0; i < n; i++) {
        sxx += ds[i][0] * ds[i][0], sxy += ds[i][0] * ds[i][1], syy += ds[i][1] * ds[i][1];
        for (int r = 0; r < 2; r++)
            for (int c = 0; c < 2; c++)
                su[r][c] += ds[i][r] * du[i][c];
    }
    double det = sxx * syy - sxy * sxy;
    if (n < 2 || !(fabs(det) > 1e-12 * (sxx * syy + 1e-300)))
        return -1;
    double At[2][2]; /* rows: ds components; columns: du components */
    for (int c = 0; c < 2; c++) {
        At[0][c] = (syy * su[0][c] - sxy * su[1][c]) / det;
        At[1][c] = (-sxy * su[0][c] + sxx * su[1][c]) / det;
    }
    double dA = At[0][0] * At[1][1] - At[0][1] * At[1][0];
    if (!(fabs(dA) > 0))
        return -1;
    double k = 1 / sqrt(fabs(dA)), B[4] = {k * At[0][0], k * At[0][1], k * At[1][0], k * At[1][1]};
    /* B = k A^T; the nearest rotation or reflection (2 x 2 polar decomposition) */
    int flip = dA < 0;
    double th = flip ? atan2(B[2] + B[1], B[0] - B[3]) : atan2(B[2] - B[1], B[0] + B[3]);
    double c = cos(th), s = sin(th);
    double *M = out->M;
    if (flip)
        M[0] = c, M[1] = s, M[2] = s, M[3] = -c;
    else
        M[0] = c, M[1] = -s, M[2] = s, M[3] = c;
    /* calibration.c: M = [[cb fu, -sb fv], [sb fu, cb fv]]; a mirror is reported as x */
    out->image_flip = flip;
    out->image_angle_deg = (flip ? atan2(-M[2], -M[0]) : atan2(M[2], M[0])) * 180 / M_PI;
    out->um_per_pixel = k;
    /* singular values of B: from its Frobenius norm and determinant */
    double f2 = B[0] * B[0] + B[1] * B[1] + B[2] * B[2] + B[3] * B[3], dB = fabs(B[0] * B[3] - B[1] * B[2]);
    double root = sqrt(fmax(f2 * f2 / 4 - dB * dB, 0));
    double smax = sqrt(f2 / 2 + root), smin = sqrt(fmax(f2 / 2 - root, 1e-300));
    out->skew = smax / smin - 1;
    double sum = 0, worst = 0;
    for (int i = 0; i < n; i++) { /* predicted du = M^T ds / k */
        double pu = (M[0] * ds[i][0] + M[2] * ds[i][1]) / k, pv = (M[1] * ds[i][0] + M[3] * ds[i][1]) / k;
        double e = hypot(du[i][0] - pu, du[i][1] - pv);
        sum += e * e, worst = fmax(worst, e);
    }
    out->residual_px = sqrt(sum / n);
    out->residual_max_px = worst;
    return 0;
}

/* ---- the burn's spot ----------------------------------------------------------------------- */

static int cmp_float(const void *a, const void *b)
{
    float x = *(const float *)a, y = *(const float *)b;
    return (x > y) - (x < y);
}

/* Median and robust spread of v (sorted in place). */
static void robust(float *v, size_t n, double *median, double *sigma)
{
    qsort(v, n, sizeof *v, cmp_float);
    *median = n ? v[n / 2] : 0;
    for (size_t i = 0; i < n; i++)
        v[i] = fabsf(v[i] - (float)*median);
    qsort(v, n, sizeof *v, cmp_float);
    *sigma = n ? 1.4826 * v[n / 2] : 0;
}

/* The b x b box with the largest sum of d; its centre (pixel coordinates) into c. */
static void darkest_box(const float *d, int w, int h, int b, double *best_sum, double c[2])
{
    double *sat = calloc((size_t)(w + 1) * (h + 1), sizeof *sat);
    *best_sum = -1e300;
    c[0] = w / 2.0, c[1] = h / 2.0;
    if (!sat)
        return;
#define II(x, y) sat[(size_t)(y) * (w + 1) + (x)]
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            II(x + 1, y + 1) = d[(size_t)y * w + x] + II(x, y + 1) + II(x + 1, y) - II(x, y);
    for (int y = 0; y + b <= h; y++)
        for (int x = 0; x + b <= w; x++) {
            double s = II(x + b, y + b) - II(x, y + b) - II(x + b, y) + II(x, y);
            if (s > *best_sum)
                *best_sum = s, c[0] = x + b / 2.0, c[1] = y + b / 2.0;
        }
#undef II
    free(sat);
}

/* Sum of d - bg (clip: of max(d - bg, 0)) and its first moments over pixels within r
 * (Chebyshev) of c. */
static double moments(const float *d, int w, int h, const double c[2], double r, double bg, int clip,
                      double m[2])
{
    double s = 0;
    m[0] = m[1] = 0;
    for (int y = (int)floor(c[1] - r); y <= (int)ceil(c[1] + r); y++)
        for (int x = (int)floor(c[0] - r); x <= (int)ceil(c[0] + r); x++) {
            if (x < 0 || y < 0 || x >= w || y >= h || fabs(x + 0.5 - c[0]) > r || fabs(y + 0.5 - c[1]) > r)
                continue;
            double v = d[(size_t)y * w + x] - bg;
            if (v > 0 || !clip)
                s += v, m[0] += v * (x + 0.5), m[1] += v * (y + 0.5);
        }
    return s;
}

int register_spot(const float *before, const float *after, int w, int h, double side_px,
                  struct register_spot *out)
{
    char why[96];
    if (register_check_size(w, h, why, sizeof why) || !(side_px >= 0 && side_px <= (w < h ? w : h)))
        return REGISTER_E_SIZE;
    size_t n = (size_t)w * h;
    float *d = malloc(n * sizeof *d), *tmp = malloc(n * sizeof *tmp);
    if (!d || !tmp)
        return free(d), free(tmp), REGISTER_E_MEMORY;
    for (size_t i = 0; i < n; i++)
        d[i] = tmp[i] = before[i] - after[i];
    double bg, sigma, peak, c[2], m[2];
    robust(tmp, n, &bg, &sigma);
    int b = (int)fmax(3, lround(side_px));
    darkest_box(d, w, h, b, &peak, c);
    out->snr = sigma > 0 ? (peak - bg * b * b) / (sigma * b) : 0;
    /* the centroid of the darkening in a window about the estimate: noise's share is spread
     * evenly about the window's centre, so recentring converges on the spot's */
    double r = 0.75 * b;
    for (int round = 0; round < 20; round++) {
        double s = moments(d, w, h, c, r, bg, 0, m);
        if (!(s > 0))
            break;
        double nc[2] = {m[0] / s, m[1] / s}, moved = hypot(nc[0] - c[0], nc[1] - c[1]);
        c[0] = nc[0], c[1] = nc[1];
        if (moved < 1e-3)
            break;
    }
    double inner = moments(d, w, h, c, 0.75 * b, bg, 0, m), outer = moments(d, w, h, c, 1.5 * b, bg, 0, m);
    out->compact = outer > 0 ? inner / outer : 0;
    /* the darkest box elsewhere (3 sides away): a second mark nearly as dark is ambiguous */
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            if (fabs(x + 0.5 - c[0]) < 3 * b && fabs(y + 0.5 - c[1]) < 3 * b)
                d[(size_t)y * w + x] = (float)bg;
    double second, c2[2];
    darkest_box(d, w, h, b, &second, c2);
    out->next = (second - bg * b * b) / fmax(peak - bg * b * b, 1e-300);
    out->at[0] = c[0], out->at[1] = c[1];
    free(d), free(tmp);
    return 0;
}
