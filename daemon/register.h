/* register.h — image registration and the camera <-> stage fit, for calibration.run.
 *
 * Pure functions (no I/O, no globals, no threads): they run on the motion thread, inside the
 * calibration job, between moves.
 *
 * register_shift finds the shift d that moves image a onto image b (b(x) = a(x - d)) to about
 * a hundredth of a pixel on a textured image: the peak of the windowed cross-correlation,
 * refined by shifting b back by the estimate and measuring what is left (a window biases a large
 * shift toward zero, a small one it does not).
 *
 * register_fit fits stage offsets ds (µm) to image shifts du (px) with the daemon's model
 * (calibration.h): du = M^T ds / k, M a rotation perhaps with a mirror, k the µm per pixel.
 * k = 1/sqrt|det A| of the least-squares A (du = A ds); M is the orthogonal matrix nearest to
 * k A^T; the residuals are what the model leaves, in pixels.
 */
#ifndef FESLAD_REGISTER_H
#define FESLAD_REGISTER_H

#include <stddef.h>

/* The smallest side registered, and the largest image (pixels) taken. */
#define REGISTER_MIN_PX 8
#define REGISTER_MAX_PIXELS ((long long)1 << 28)
/* The codes of register_shift and register_spot. */
#define REGISTER_E_MEMORY (-1)
#define REGISTER_E_SIZE (-2)

/* 0 if a w x h image can be registered; else REGISTER_E_SIZE with a message naming the side
 * and its value in err ("image width: 4 px is too small to register (at least 8)"). */
int register_check_size(int w, int h, char *err, size_t n);
/* The largest power of two that fits both sides, at most 256: the crop that is registered
 * (0 when a side is under REGISTER_MIN_PX). */
int register_size(int w, int h);
/* a, b: w x h images (row-major); the n x n centre crops are registered, n = register_size.
 * 0, REGISTER_E_MEMORY, or REGISTER_E_SIZE for a size register_check_size refuses. */
int register_shift(const float *a, const float *b, int w, int h, double d[2]);

struct register_fit {
    double um_per_pixel;
    double M[4];              /* image (u, v) -> stage (x, y), row-major */
    double image_angle_deg;   /* with image_flip: [calibration]'s keys for M */
    int image_flip;           /* 0 none, 1 x */
    double residual_px, residual_max_px;
    double skew;              /* how far A is from a scaled rotation: larger / smaller singular value - 1 */
};
/* n >= 2 pairs; -1 if the offsets do not span the plane. */
int register_fit(const double (*ds)[2], const double (*du)[2], int n, struct register_fit *out);

/* The dark spot a test burn left (before - after), a square of about side px: the box of that
 * side that darkened most, refined to the centroid of the darkening about it (above the
 * background of a ring around it, recentred until it stays). snr: the spot's darkening over
 * the noise of one box; compact: the share of the darkening within 3 sides that lies within
 * 1.5 (a fibre severed beyond the spot spreads it: far from 1); next: the darkest box 3 sides
 * or more away against this one (another mark, or a streak: near 1). 0, REGISTER_E_MEMORY,
 * or REGISTER_E_SIZE for a size register_check_size refuses or a side_px that is not a number
 * between 0 and the image's smaller side. */
struct register_spot {
    double at[2];             /* pixel coordinates: pixel i spans [i, i + 1) */
    double snr, compact, next;
};
int register_spot(const float *before, const float *after, int w, int h, double side_px,
                  struct register_spot *out);

#endif
