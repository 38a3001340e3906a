/* frames.h — frames of the living embryo with their truth, for the tracker's test and bench.
 *
 * The sim camera's own pieces (drivers/sim/specimen.c, emccd.c, linked in as in the module)
 * render the twin embryo at a chosen time and stage offset, with the camera's default EM-CCD
 * settings (50 ms exposure, gain 300, QE 0.9, 40 e- read noise, 12 e-/ADU, bias 100): the
 * signal the daemon sees by default. The truth is where the specimen says its centrosomes
 * are, in frame pixels (pixel i centred at i).
 */
#ifndef FESLA_TRACK_FRAMES_H
#define FESLA_TRACK_FRAMES_H

#include "emccd.h"
#include "specimen.h"

#include <stdlib.h>

#define FR_PIX 0.267
#define FR_EXPOSURE 0.05
#define FR_QE 0.9

struct frames {
    struct specimen *s;
    struct emccd em;
    float *lam;
    int w, h;
    uint64_t rng;
};

static inline int frames_init(struct frames *f, int w, int h, uint64_t seed)
{
    f->w = w, f->h = h, f->rng = seed * 2654435761u + 1;
    f->s = specimen_new(SPECIMEN_TWIN, 0, seed, NULL, NULL);
    f->lam = malloc((size_t)w * h * sizeof *f->lam);
    struct emccd_params p = {300, 40, 12, 100, seed};
    double lmax = specimen_max_rate(f->s, FR_PIX) * FR_EXPOSURE * FR_QE + 1;
    f->em = (struct emccd){0};
    return f->s && f->lam && emccd_build(&f->em, &p, lmax) == 0 ? 0 : -1;
}

/* The embryo at time t (s, forward only) seen with the frame's centre at specimen (cx, cy):
 * pixels into px, the centrosomes' true frame positions into truth[k] = {u, v} (k: 0
 * posterior, 1 anterior). */
static inline void frames_take(struct frames *f, double t, double cx, double cy, uint16_t *px,
                               double truth[2][2])
{
    specimen_advance(f->s, t);
    double x0 = cx - f->w / 2.0 * FR_PIX, y0 = cy - f->h / 2.0 * FR_PIX, c[2][3];
    specimen_render(f->s, x0, y0, FR_PIX, f->w, f->h, 0, f->lam);
    for (size_t i = 0; i < (size_t)f->w * f->h; i++)
        f->lam[i] = f->lam[i] * (float)(FR_EXPOSURE * FR_QE) + 0.005f;
    emccd_apply(&f->em, f->lam, px, (size_t)f->w * f->h, &f->rng);
    specimen_centrosomes(f->s, c);
    for (int k = 0; k < 2; k++) { /* specimen_centrosomes: [0] anterior, [1] posterior */
        truth[k][0] = (c[1 - k][0] - x0) / FR_PIX - 0.5;
        truth[k][1] = (c[1 - k][1] - y0) / FR_PIX - 0.5;
    }
}

static inline void frames_free(struct frames *f)
{
    specimen_free(f->s);
    emccd_free(&f->em);
    free(f->lam);
}

#endif
