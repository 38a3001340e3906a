/* live_image.h — the live image made small enough to stream: binning to a display size, an
 * 8-bit contrast window, base64 (live_image.c). Pure functions, any thread. */
#ifndef FESLAD_LIVE_IMAGE_H
#define FESLAD_LIVE_IMAGE_H

#include <stddef.h>
#include <stdint.h>

/* The smallest whole bin b with w / b and h / b both at most max_side (at least 1). */
int live_bin_for(int w, int h, int max_side);
/* out[(w / bin) x (h / bin)]: the mean of each bin x bin block (rows and columns that do not
 * fill a block are left out), rounded. */
void live_bin(const uint16_t *px, int w, int h, int bin, uint16_t *out);
/* The counts at the fractions qlo and qhi of the n pixels (a histogram; hi > lo always). */
void live_window(const uint16_t *px, size_t n, double qlo, double qhi, int *lo, int *hi);
/* 8 bits: lo and below -> 0, hi and above -> 255, linear between, rounded. */
void live_to8(const uint16_t *px, size_t n, int lo, int hi, uint8_t *out);
/* Standard base64 with padding; out holds 4 * ceil(n / 3) characters (no NUL). Returns them. */
size_t base64_encode(const void *src, size_t n, char *out);

#endif
