/* tests/bench/track — the tracker per 512x512 frame: time and error against the twin's truth.
 *
 * Frames of the living embryo at the default EM-CCD signal (tests/track/frames.h: the sim
 * camera's own rendering and noise), 10 per second of embryo time; the tracker's spot work on
 * each, as the tracker thread does it: a search of the whole frame (what a first frame or a lost
 * centrosome costs) and the running case (a 3 um box around each centrosome's last place).
 * Reported: CPU time per frame (p50, p99) of both and their ratio to the 1 ms budget; the
 * rms and worst error of each centrosome against the specimen's truth; and the oscillation
 * fit's time per frame (1.5 periods of record).
 *   build-release/tests/bench/track [frames]
 */
#include "frames.h"
#include "track_osc.h"
#include "track_spot.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static double cpu(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double pct(double *v, int n, double q)
{
    qsort(v, (size_t)n, sizeof *v, cmp);
    return v[(int)((n - 1) * q)];
}

int main(int argc, char **argv)
{
    int N = argc > 1 ? atoi(argv[1]) : 600;
    struct frames F;
    if (frames_init(&F, 512, 512, 1))
        return 1;
    static uint16_t px[512 * 512];
    double *tf = malloc(N * sizeof *tf), *tw = malloc(N * sizeof *tw), *ty = malloc(N * sizeof *ty);
    double *tt = malloc(N * sizeof *tt), se[2] = {0, 0}, worst[2] = {0, 0}, last[2][2];
    int miss = 0;
    for (int i = 0; i < N; i++) {
        double truth[2][2];
        frames_take(&F, 0.1 * i, 0, 0, px, truth);
        struct spot s[2], w[2];
        double t0 = cpu();
        int n = spot_find(px, 512, 512, 0, 0, 512, 512, 3 / FR_PIX, 8, s, 2);
        double t1 = cpu();
        int found = 0;
        for (int k = 0; k < 2 && i > 0; k++) { /* the running case: a box about the last place */
            double r = 3 / FR_PIX, u = last[k][0], v = last[k][1];
            found += spot_find(px, 512, 512, (int)(u - r), (int)(v - r), (int)(u + r) + 1,
                               (int)(v + r) + 1, 1, 8, &w[k], 1);
        }
        double t2 = cpu();
        tf[i] = (t1 - t0) * 1e3, tw[i] = (t2 - t1) * 1e3;
        if (n != 2 || (i > 0 && found != 2)) {
            miss++;
            continue;
        }
        for (int k = 0; k < 2; k++) {
            struct spot *b = i > 0 ? &w[k] : (s[0].u > s[1].u ? &s[k] : &s[1 - k]);
            double e = hypot(b->u - truth[k][0], b->v - truth[k][1]) * FR_PIX;
            se[k] += e * e, worst[k] = fmax(worst[k], e);
            last[k][0] = b->u, last[k][1] = b->v;
        }
        tt[i] = 0.1 * i, ty[i] = (last[0][1] + 0.5 - 256) * FR_PIX;
    }
    /* the oscillation fit as the tracker runs it: 1.5 periods of the posterior's record */
    struct osc_limits lim;
    osc_limits_default(&lim);
    struct osc_fit f;
    int n0 = N > 450 ? N - 450 : 0, reps = 50;
    osc_fit(tt + n0, ty + n0, N - n0, 0, &lim, &f);
    double hint = f.period_s, c0 = cpu();
    for (int r = 0; r < reps; r++)
        osc_fit(tt + n0, ty + n0, N - n0, hint, &lim, &f);
    double fit_ms = (cpu() - c0) * 1e3 / reps;
    int good = N - miss;
    double wf = pct(tw, N, 0.5), ff = pct(tf, N, 0.5);
    printf("frames %d (512x512, default EM-CCD signal), missed %d\n", N, miss);
    printf("whole-frame search   p50 %.3f ms  p99 %.3f ms  = %.2f of the 1 ms budget\n", ff,
           pct(tf, N, 0.99), ff);
    printf("running (3 um boxes) p50 %.3f ms  p99 %.3f ms  = %.2f of the 1 ms budget\n", wf,
           pct(tw, N, 0.99), wf);
    printf("error vs truth: posterior %.1f nm rms (worst %.1f), anterior %.1f nm rms (worst %.1f)\n",
           1e3 * sqrt(se[0] / good), 1e3 * worst[0], 1e3 * sqrt(se[1] / good), 1e3 * worst[1]);
    printf("oscillation fit %.3f ms per frame (%d positions); period %.2f s, amplitude %.2f um%s\n",
           fit_ms, N - n0, f.period_s, f.amplitude_um, f.valid ? "" : " (not valid)");
    frames_free(&F);
    free(tf), free(tw), free(ty), free(tt);
    return 0;
}
