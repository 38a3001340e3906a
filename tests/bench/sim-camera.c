/* tests/bench/sim-camera — what one simulated EM-CCD frame costs.
 *
 * The camera's work per frame is rendering the specimen for the ROI at the stage's position
 * and adding EM-CCD noise (drivers/sim/specimen.c, emccd.c, linked here as they are in the
 * module). Reported: CPU time per frame, p50 and p99 over repeats, for a 512x512 frame and a
 * 128x128 ROI, with the stage still (the cached texture is reused) and moving (shifted every
 * frame, re-rendered whenever it leaves the texture or refocuses), the noise alone, and the
 * living embryo (the twin stepped 0.1 s per frame, its moving parts drawn every frame).
 * Goal: <= 1 ms per 512x512 frame on one core; python-microscope's simulated camera takes ~5 ms.
 */
#include "emccd.h"
#include "specimen.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static void run(const char *label, int w, int h, int mode, int reps)
{
    double pix = 0.267;
    struct specimen *s = specimen_new(mode == 3 ? SPECIMEN_TWIN : SPECIMEN_EMBRYO, 0, 1, NULL, NULL);
    struct emccd em = {0};
    struct emccd_params p = {300, 40, 12, 100, 1};
    emccd_build(&em, &p, 5000);
    float *lam = malloc((size_t)w * h * sizeof *lam);
    uint16_t *px = malloc((size_t)w * h * sizeof *px);
    double *t = malloc(reps * sizeof *t);
    uint64_t rng = 7;
    double sum = 0;
    for (int r = 0; r < reps; r++) {
        /* still: the same view; moving: a cut's worth of motion, 0.1 um per frame in x and z */
        double dx = mode == 1 ? 0.1 * r : 0, dz = mode == 1 ? 0.05 * (r % 40) : 0;
        double x0 = -w / 2.0 * pix + dx, y0 = -h / 2.0 * pix;
        double t0 = now();
        if (mode == 3)
            specimen_advance(s, 0.1 * r);
        if (mode != 2)
            specimen_render(s, x0, y0, pix, w, h, dz, lam);
        else if (r == 0)
            specimen_render(s, x0, y0, pix, w, h, 0, lam);
        if (mode != 2 || r == 0) /* photons/s -> electrons in a 50 ms exposure */
            for (size_t i = 0; i < (size_t)w * h; i++)
                lam[i] = lam[i] * 0.045f + 0.005f;
        emccd_apply(&em, lam, px, (size_t)w * h, &rng);
        t[r] = (now() - t0) * 1e3;
        sum += px[(size_t)(h / 2) * w + w / 2];
    }
    qsort(t, reps, sizeof *t, cmp);
    printf("%-34s %4dx%-4d p50 %7.3f ms  p99 %7.3f ms   (%.0f)\n", label, w, h, t[reps / 2],
           t[(int)((reps - 1) * 0.99)], sum / reps);
    free(lam), free(px), free(t);
    emccd_free(&em);
    specimen_free(s);
}

int main(int argc, char **argv)
{
    int reps = argc > 1 ? atoi(argv[1]) : 200;
    run("still stage: render + noise", 512, 512, 0, reps);
    run("moving stage: render + noise", 512, 512, 1, reps);
    run("still stage: render + noise", 128, 128, 0, reps);
    run("moving stage: render + noise", 128, 128, 1, reps);
    run("noise only", 512, 512, 2, reps);
    run("living embryo: twin + render + noise", 512, 512, 3, reps);
    run("living embryo: twin + render + noise", 128, 128, 3, reps);
    return 0;
}
