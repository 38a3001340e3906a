/* specimen.h — what the simulated camera looks at (see specimen.c, twin_embryo.c). */
#ifndef FESLA_SIM_SPECIMEN_H
#define FESLA_SIM_SPECIMEN_H

#include "fesla-twin.h"

#include <stddef.h>
#include <stdint.h>

enum { SPECIMEN_EMBRYO = 0, SPECIMEN_FLAT = 1, SPECIMEN_DARK = 2, SPECIMEN_TWIN = 3 };

/* The living embryo: the posterior centrosome's twin parameters, the anterior's M (its other
 * parameters are the posterior's), the grid, and where both start. */
struct specimen_twin_opts {
    fesla_twin_params posterior;
    double M_anterior;
    fesla_twin_config grid;   /* n_polar, n_azimuth, dt, stochastic; seed is the camera's */
    double y0_posterior, y0_anterior;
    double warmup_s;          /* simulated before t = 0, so it is already oscillating */
};
void specimen_twin_opts_default(struct specimen_twin_opts *o);

struct specimen;

/* flat_rate: photons per um^2 per second of the flat field; twin: for SPECIMEN_TWIN (NULL:
 * the defaults). NULL on failure, with the twin's complaint in err if given. */
struct specimen *specimen_new(int kind, double flat_rate, uint64_t seed,
                              const struct specimen_twin_opts *twin, fesla_twin_error *err);
void specimen_free(struct specimen *s);
/* Pulses delivered at specimen coordinates q, at times t_s on the specimen's clock (s since it
 * was made, ascending), marking voxels of these full diameters. The static embryo marks them
 * at once; the living one severs what crosses them when it reaches those times. */
void specimen_ablate(struct specimen *s, const double (*q)[3], const double *t_s, size_t n,
                     double lateral, double axial);
/* Bring the specimen to time t_s on its clock (a static one does not change). */
void specimen_advance(struct specimen *s, double t_s);
/* Where the centrosomes truly are now, specimen frame: [0] anterior, [1] posterior. */
void specimen_centrosomes(const struct specimen *s, double out[2][3]);
/* Photon rates (photons/s) of w x h pixels of size pix (um), the first centred at
 * (x0 + pix/2, y0 + pix/2), focal plane zf, all in specimen coordinates. */
int specimen_render(struct specimen *s, double x0, double y0, double pix, int w, int h, double zf,
                    float *out);
/* Brightest photon rate of a pixel of size pix (um). */
double specimen_max_rate(const struct specimen *s, double pix);

/* twin_embryo.c: the living embryo behind SPECIMEN_TWIN */
struct twin_embryo;
struct grid;
struct twin_embryo *twin_embryo_new(const struct specimen_twin_opts *o, uint64_t seed,
                                    fesla_twin_error *err);
void twin_embryo_free(struct twin_embryo *e);
void twin_embryo_ablate(struct twin_embryo *e, const double (*q)[3], const double *t_s, size_t n,
                        double lateral, double axial);
void twin_embryo_advance(struct twin_embryo *e, double t_s);
void twin_embryo_centrosomes(const struct twin_embryo *e, double out[2][3]);
/* Add the moving parts (centrosomes, astral and spindle MTs) to g. */
void twin_embryo_draw(const struct twin_embryo *e, const struct grid *g);

#endif
