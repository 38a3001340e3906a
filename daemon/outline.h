/* outline.h — where a cut's delivered pulses appear in the camera image, for the run files'
 * regions of interest (OME ROIs in store_tiff.c).
 *
 * Pure: no I/O, no globals, no threads (the control thread calls it when it files a cut).
 */
#ifndef FESLAD_OUTLINE_H
#define FESLAD_OUTLINE_H

#include "calibration.h"

#include <stddef.h>

/* The beam-on parts of a cut's trace (t_s, x, y, z in the sample frame, gate, shutter), as
 * full-sensor pixel coordinates seen from the imaging position (the plan's start, `from` in
 * the sample frame): u = focus + M^T (R (p - from))_xy / k, the inverse of the pixel anchor.
 * Each beam-on run becomes a polyline, points at least `step` px apart (the step grows so that
 * at most max_points come out), runs separated by a NaN point. The number of points, with
 * *out malloc'ed (NULL and 0 when the beam was never on or memory ran out). */
size_t cut_outline(const struct calibration *cal, const double from[3], const double (*trace)[6],
                   size_t n, size_t max_points, float (**out)[2]);

#endif
