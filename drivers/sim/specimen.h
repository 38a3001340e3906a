/* specimen.h — the synthetic embryo the simulated camera looks at (see specimen.c). */
#ifndef FESLA_SIM_SPECIMEN_H
#define FESLA_SIM_SPECIMEN_H

#include <stddef.h>
#include <stdint.h>

enum { SPECIMEN_EMBRYO = 0, SPECIMEN_FLAT = 1, SPECIMEN_DARK = 2 };

struct specimen;

/* flat_rate: photons per um^2 per second of the flat field */
struct specimen *specimen_new(int kind, double flat_rate, uint64_t seed);
void specimen_free(struct specimen *s);
/* Mark delivered pulses (specimen coordinates) with a voxel of these full diameters. */
void specimen_ablate(struct specimen *s, const double (*q)[3], size_t n, double lateral,
                     double axial);
/* Photon rates (photons/s) of w x h pixels of size pix (um), the first centred at
 * (x0 + pix/2, y0 + pix/2), focal plane zf, all in specimen coordinates. */
int specimen_render(struct specimen *s, double x0, double y0, double pix, int w, int h, double zf,
                    float *out);
/* Brightest photon rate of a pixel of size pix (um). */
double specimen_max_rate(const struct specimen *s, double pix);

#endif
