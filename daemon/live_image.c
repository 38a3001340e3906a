/* live_image.c — binning, the 8-bit window and base64 for live images (live_image.h). */
#include "live_image.h"

#include <stdlib.h>
#include <string.h>

int live_bin_for(int w, int h, int max_side)
{
    int b = 1;
    if (max_side < 1)
        max_side = 1;
    while (w / b > max_side || h / b > max_side)
        b++;
    return b;
}

void live_bin(const uint16_t *px, int w, int h, int bin, uint16_t *out)
{
    int ow = w / bin, oh = h / bin;
    if (bin == 1) {
        memcpy(out, px, (size_t)w * h * sizeof *px);
        return;
    }
    uint32_t *row = calloc((size_t)ow, sizeof *row), n = (uint32_t)bin * bin;
    if (!row) { /* out of memory: decimate instead, still the right size */
        for (int y = 0; y < oh; y++)
            for (int x = 0; x < ow; x++)
                out[(size_t)y * ow + x] = px[(size_t)y * bin * w + (size_t)x * bin];
        return;
    }
    for (int y = 0; y < oh; y++) {
        memset(row, 0, (size_t)ow * sizeof *row);
        for (int j = 0; j < bin; j++) {
            const uint16_t *src = px + (size_t)(y * bin + j) * w;
            for (int x = 0; x < ow; x++)
                for (int i = 0; i < bin; i++)
                    row[x] += src[x * bin + i];
        }
        for (int x = 0; x < ow; x++)
            out[(size_t)y * ow + x] = (uint16_t)((row[x] + n / 2) / n);
    }
    free(row);
}

void live_window(const uint16_t *px, size_t n, double qlo, double qhi, int *lo, int *hi)
{
    static _Thread_local uint32_t hist[65536];
    memset(hist, 0, sizeof hist);
    for (size_t i = 0; i < n; i++)
        hist[px[i]]++;
    double want[2] = {qlo * n, qhi * n};
    int got[2] = {0, 65535}, k = 0;
    size_t acc = 0;
    for (int v = 0; v < 65536 && k < 2; v++) {
        acc += hist[v];
        while (k < 2 && (double)acc >= want[k] && acc > 0)
            got[k++] = v;
    }
    *lo = got[0];
    *hi = got[1] > got[0] ? got[1] : got[0] + 1;
}

void live_to8(const uint16_t *px, size_t n, int lo, int hi, uint8_t *out)
{
    double k = 255.0 / (hi > lo ? hi - lo : 1);
    for (size_t i = 0; i < n; i++) {
        double v = (px[i] - lo) * k + 0.5;
        out[i] = v <= 0 ? 0 : v >= 255 ? 255 : (uint8_t)v;
    }
}

size_t base64_encode(const void *src, size_t n, char *out)
{
    static const char T[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    const unsigned char *p = src;
    size_t k = 0;
    for (size_t i = 0; i < n; i += 3) {
        unsigned v = (unsigned)p[i] << 16 | (i + 1 < n ? p[i + 1] << 8 : 0) | (i + 2 < n ? p[i + 2] : 0);
        out[k++] = T[v >> 18 & 63];
        out[k++] = T[v >> 12 & 63];
        out[k++] = i + 1 < n ? T[v >> 6 & 63] : '=';
        out[k++] = i + 2 < n ? T[v & 63] : '=';
    }
    return k;
}
