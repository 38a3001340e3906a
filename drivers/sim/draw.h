/* draw.h — how the simulated embryos look: photon rates of cytoplasm, microtubules and
 * centrosomes on a pixel grid (see draw.c). Shared by the static embryo (specimen.c) and the
 * living one (twin_embryo.c). Called from the camera thread only. */
#ifndef FESLA_SIM_DRAW_H
#define FESLA_SIM_DRAW_H

#include <stddef.h>

/* A pixel grid in specimen coordinates: pixel (i, j) is centred at
 * (x0 + (i + 0.5) pix, y0 + (j + 0.5) pix), seen at focal plane zf. */
struct grid {
    float *px;
    int w, h;
    double x0, y0, pix, zf;
};

/* the embryo: an ellipsoid (50 x 30 x 30 um) centred at x = -10 */
extern const double EMB_C[3], EMB_R[3];
/* photons per second: per um^2 for areas, per um for microtubules */
#define RATE_OUT 1100.0
#define RATE_CYTO 3000.0
#define RATE_MT 9000.0
#define RATE_CENTRO 280000.0
#define SIGMA_Z 0.45      /* focal depth (Gaussian sigma), um */
#define CENTRO_SIGMA 0.5  /* centrosome size (Gaussian sigma), um */

/* Distance along d from c to the embryo's cortex (c inside). */
double draw_to_cortex(const double c[3], const double d[3]);
/* Fill g with the embryo's section at zf: dim outside, cytoplasm inside, a soft edge. */
void draw_cytoplasm(const struct grid *g);
/* Add a microtubule from c along unit d over lengths [a, b], of relative brightness bright,
 * fading as exp(-l / fade) along it (fade = INFINITY: no fading) and rising linearly from 0
 * at a over the first `rise` um (0: at once). */
void draw_mt(const struct grid *g, const double c[3], const double d[3], double a, double b,
             double bright, double fade, double rise);
/* Add a centrosome: a bright 3-D spot at c, `rate` photons/s/um^2 at its peak. */
void draw_spot(const struct grid *g, const double c[3], double rate);
/* out (w x h pixels of size tex->pix, the first at x0, y0) = tex shifted bilinearly;
 * outside tex, the slide. */
void draw_shift(const struct grid *tex, double x0, double y0, int w, int h, float *out);

#endif
