/* read-run — read a run file back with the C libraries (libhdf5, libtiff) and print a
 * one-line JSON summary, which test_storage.py compares with what the daemon reported and
 * with what h5py and tifffile see. Independent of the daemon's own writing code.
 *
 *   read-run FILE.h5        {"frames": N, "rows": N, "monotonic": 1, "cuts": K, ...}
 *   read-run FILE.ome.tif   {"pages": N, "width": W, "height": H, "size_t": N}
 */
#include <hdf5.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <tiffio.h>

static int read_h5(const char *path)
{
    H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
    hid_t f = H5Fopen(path, H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, H5P_DEFAULT);
    if (f < 0)
        f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    if (f < 0) {
        printf("{\"error\": \"cannot open\"}\n");
        return 1;
    }
    hid_t im = H5Dopen2(f, "images", H5P_DEFAULT);
    hid_t sp = H5Dget_space(im);
    hsize_t d[3] = {0, 0, 0};
    H5Sget_simple_extent_dims(sp, d, NULL);
    H5Sclose(sp);
    /* the last frame's pixels: read through the filter pipeline, whatever it is */
    double mean = 0;
    if (d[0] > 0) {
        uint16_t *px = malloc(d[1] * d[2] * sizeof *px);
        hid_t fs = H5Dget_space(im);
        hsize_t start[3] = {d[0] - 1, 0, 0}, cnt[3] = {1, d[1], d[2]};
        H5Sselect_hyperslab(fs, H5S_SELECT_SET, start, NULL, cnt, NULL);
        hid_t ms = H5Screate_simple(3, cnt, NULL);
        if (H5Dread(im, H5T_NATIVE_UINT16, ms, fs, H5P_DEFAULT, px) >= 0)
            for (hsize_t i = 0; i < d[1] * d[2]; i++)
                mean += px[i] / (double)(d[1] * d[2]);
        H5Sclose(ms), H5Sclose(fs);
        free(px);
    }
    H5Dclose(im);
    struct row {
        uint64_t index;
        double t;
        uint32_t flags;
    };
    hid_t t = H5Tcreate(H5T_COMPOUND, sizeof(struct row));
    H5Tinsert(t, "index", HOFFSET(struct row, index), H5T_NATIVE_UINT64);
    H5Tinsert(t, "t_camera_s", HOFFSET(struct row, t), H5T_NATIVE_DOUBLE);
    H5Tinsert(t, "flags", HOFFSET(struct row, flags), H5T_NATIVE_UINT32);
    hid_t fr = H5Dopen2(f, "frames", H5P_DEFAULT);
    sp = H5Dget_space(fr);
    hsize_t nr = 0;
    H5Sget_simple_extent_dims(sp, &nr, NULL);
    H5Sclose(sp);
    struct row *rows = calloc(nr + 1, sizeof *rows);
    int mono = 1, flagged = 0;
    if (nr && H5Dread(fr, t, H5S_ALL, H5S_ALL, H5P_DEFAULT, rows) >= 0)
        for (hsize_t i = 0; i < nr; i++) {
            if (i && (rows[i].t <= rows[i - 1].t || rows[i].index <= rows[i - 1].index))
                mono = 0;
            flagged += rows[i].flags != 0;
        }
    H5Dclose(fr);
    H5Tclose(t);
    hsize_t nc = 0;
    hid_t cu = H5Dopen2(f, "cuts", H5P_DEFAULT);
    sp = H5Dget_space(cu);
    H5Sget_simple_extent_dims(sp, &nc, NULL);
    H5Sclose(sp);
    H5Dclose(cu);
    hsize_t ntr = 0;
    hid_t g = H5Gopen2(f, "traces", H5P_DEFAULT);
    if (g >= 0) {
        H5G_info_t gi;
        if (H5Gget_info(g, &gi) >= 0)
            ntr = gi.nlinks;
        H5Gclose(g);
    }
    printf("{\"frames\": %llu, \"height\": %llu, \"width\": %llu, \"rows\": %llu, \"monotonic\": %d, "
           "\"flagged\": %d, \"cuts\": %llu, \"traces\": %llu, \"last_mean\": %.3f}\n",
           (unsigned long long)d[0], (unsigned long long)d[1], (unsigned long long)d[2],
           (unsigned long long)nr, mono, flagged, (unsigned long long)nc,
           (unsigned long long)ntr, mean);
    free(rows);
    H5Fclose(f);
    return 0;
}

static int read_tiff(const char *path)
{
    TIFFSetWarningHandler(NULL);
    TIFF *t = TIFFOpen(path, "r");
    if (!t) {
        printf("{\"error\": \"cannot open\"}\n");
        return 1;
    }
    uint32_t w = 0, h = 0;
    TIFFGetField(t, TIFFTAG_IMAGEWIDTH, &w);
    TIFFGetField(t, TIFFTAG_IMAGELENGTH, &h);
    char *desc = NULL;
    long size_t_ = -1;
    if (TIFFGetField(t, TIFFTAG_IMAGEDESCRIPTION, &desc) && desc) {
        const char *p = strstr(desc, "SizeT=\"");
        if (p)
            size_t_ = strtol(p + 7, NULL, 10);
    }
    int pages = 0;
    do
        pages++;
    while (TIFFReadDirectory(t));
    TIFFClose(t);
    printf("{\"pages\": %d, \"width\": %u, \"height\": %u, \"size_t\": %ld}\n", pages, w, h, size_t_);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc != 2)
        return 2;
    size_t n = strlen(argv[1]);
    return n > 3 && !strcmp(argv[1] + n - 3, ".h5") ? read_h5(argv[1]) : read_tiff(argv[1]);
}
