/* track_spot.h — bright spots (centrosomes) in a frame, to a fraction of a pixel.
 *
 * Pure functions on one frame; no state, no I/O. The tracker thread (tracker.c) calls them
 * for every frame it takes; tests and benchmarks call them on rendered frames with a known
 * truth. A spot is a Gaussian blob on a local background: found as the brightest 2x2-binned
 * maximum of a search box, then fitted (background, amplitude, centre, width) by damped
 * Gauss-Newton on the pixels within 5 of it. Positions are frame pixel indices with pixel i
 * centred at i.
 */
#ifndef FESLAD_TRACK_SPOT_H
#define FESLAD_TRACK_SPOT_H

#include <stddef.h>
#include <stdint.h>

struct spot {
    double u, v;          /* centre, pixels */
    double amp, bg;       /* fitted peak above the background, and the background (ADU) */
    double sigma_px;      /* fitted Gaussian width */
    double noise;         /* the background's robust rms (ADU) */
    double snr;           /* amp / noise */
};

/* Search box [x0, x1) x [y0, y1) (clipped to the frame). Up to max spots, brightest first,
 * at least min_sep pixels apart, each with snr >= min_snr and a plausible width. Returns how
 * many were found. */
int spot_find(const uint16_t *px, int w, int h, int x0, int y0, int x1, int y1, double min_sep,
              double min_snr, struct spot *out, int max);

/* Refine a spot near (u, v): the fit started there. 0 and *out on success, -1 if no spot. */
int spot_fit(const uint16_t *px, int w, int h, double u, double v, struct spot *out);

#endif
