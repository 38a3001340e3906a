/* tests/bench/storage — how fast the run-file writers are, against the disk itself.
 *
 * For 512x512 and 2048x2048 uint16 frames, writes the same noisy frames through the HDF5 and
 * OME-TIFF stores (daemon/store_*.c, exactly as the writer thread calls them, flushing once a
 * second) and, in the same run and directory, the same bytes with plain write() and with
 * `dd ... conv=fsync`. Each measurement ends with the file on disk (fsync), so the page cache
 * flatters none of them. The four are interleaved, three rounds each, and the median is
 * reported (the disk is shared and noisy). Reported: MB/s, the ratio to raw write() and to
 * dd, and writer CPU time per frame. Goal: >= 90 % of raw.
 *
 *   storage [--dir DIR] [--mb MB]      (default: a fresh directory under /var/tmp, 512 MB each)
 */
#include "store.h"

#include <fcntl.h>
#include <hdf5.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

static double wall(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static double cpu(void)
{
    struct timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static void sync_file(const char *path)
{
    int fd = open(path, O_RDONLY);
    if (fd >= 0) {
        fsync(fd);
        close(fd);
    }
}

struct result {
    double mb_s, cpu_ms;
};

static struct result raw(const char *path, const uint16_t *px, size_t bytes, int n)
{
    double t0 = wall(), c0 = cpu();
    int fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    for (int i = 0; i < n; i++)
        if (write(fd, px, bytes) != (ssize_t)bytes)
            fprintf(stderr, "raw write failed\n");
    fsync(fd);
    close(fd);
    double t = wall() - t0;
    unlink(path);
    return (struct result){bytes * (double)n / t / 1e6, (cpu() - c0) * 1e3 / n};
}

static double dd(const char *path, size_t bytes, int n)
{
    char cmd[8192];
    snprintf(cmd, sizeof cmd, "dd if=/dev/zero of='%s' bs=%zu count=%d conv=fsync 2>/dev/null", path,
             bytes, n);
    double t0 = wall();
    int rc = system(cmd);
    double t = wall() - t0;
    unlink(path);
    return rc == 0 ? bytes * (double)n / t / 1e6 : 0;
}

static struct result store(const struct store_ops *ops, const char *path, const uint16_t *px,
                           int w, int h, int n)
{
    struct store_info info = {w, h, {0, 0, w, h}, 1, 0.267, 0.01, 0.01, 300, n, 0, "bench", "{}",
                              "{}"};
    struct store *s;
    char err[512];
    double t0 = wall(), c0 = cpu(), last_flush = t0;
    if (ops->open(&s, path, &info, err, sizeof err)) {
        fprintf(stderr, "%s\n", err);
        return (struct result){0, 0};
    }
    for (int i = 0; i < n; i++) {
        struct store_frame f = {(uint64_t)i, i * 0.01, 0, {100, 100, 100}, 0,
                                px + (size_t)(i % 4) * w * h};
        if (ops->frame(s, &f, err, sizeof err)) {
            fprintf(stderr, "%s\n", err);
            break;
        }
        if (wall() - last_flush >= 1) {
            ops->flush(s, err, sizeof err);
            last_flush = wall();
        }
    }
    int64_t bytes;
    ops->close(s, &bytes, err, sizeof err);
    double c = cpu() - c0;
    sync_file(path);
    double t = wall() - t0;
    unlink(path);
    char side[4200];
    snprintf(side, sizeof side, "%s", path);
    char *dot = strstr(side, ".ome.tif");
    if (dot) {
        strcpy(dot, ".events.jsonl");
        unlink(side);
    }
    return (struct result){(double)w * h * 2 * n / t / 1e6, c * 1e3 / n};
}

static double median3(double a, double b, double c)
{
    return a > b ? (b > c ? b : a > c ? c : a) : (a > c ? a : b > c ? c : b);
}

int main(int argc, char **argv)
{
    H5dont_atexit();
    char dir[4096] = "";
    double mb = 512;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--dir") && i + 1 < argc)
            snprintf(dir, sizeof dir, "%s", argv[++i]);
        else if (!strcmp(argv[i], "--mb") && i + 1 < argc)
            mb = atof(argv[++i]);
        else {
            fprintf(stderr, "usage: storage [--dir DIR] [--mb MB]\n");
            return 2;
        }
    }
    if (!dir[0]) {
        snprintf(dir, sizeof dir, "/var/tmp/fesla-bench-XXXXXX");
        if (!mkdtemp(dir)) {
            perror("mkdtemp");
            return 1;
        }
    }
    printf("%-10s %-9s %7s %9s %9s %9s %8s %8s\n", "frame", "writer", "frames", "MB/s", "raw MB/s",
           "dd MB/s", "vs raw", "cpu ms");
    int sizes[2] = {512, 2048};
    for (int k = 0; k < 2; k++) {
        int w = sizes[k], h = sizes[k];
        size_t bytes = (size_t)w * h * 2;
        int n = (int)(mb * 1e6 / bytes);
        if (n < 8)
            n = 8;
        uint16_t *px = malloc(bytes * 4); /* four different noisy frames */
        uint64_t x = 88172645463325252ull;
        for (size_t i = 0; i < (size_t)w * h * 4; i++) {
            x ^= x << 13, x ^= x >> 7, x ^= x << 17;
            px[i] = (uint16_t)(100 + (x >> 58));
        }
        char p[4200];
        const struct store_ops *ops[2] = {&store_hdf5, &store_tiff};
        struct result rr[3], ss[2][3];
        double dr[3];
        for (int round = 0; round < 3; round++) {
            snprintf(p, sizeof p, "%s/raw.bin", dir);
            rr[round] = raw(p, px, bytes, n);
            dr[round] = dd(p, bytes, n);
            for (int o = 0; o < 2; o++) {
                snprintf(p, sizeof p, "%s/bench%s", dir, ops[o]->extension);
                ss[o][round] = store(ops[o], p, px, w, h, n);
            }
        }
        double raw_mb = median3(rr[0].mb_s, rr[1].mb_s, rr[2].mb_s), dd_mb = median3(dr[0], dr[1], dr[2]);
        for (int o = 0; o < 2; o++) {
            double mbs = median3(ss[o][0].mb_s, ss[o][1].mb_s, ss[o][2].mb_s);
            double c = median3(ss[o][0].cpu_ms, ss[o][1].cpu_ms, ss[o][2].cpu_ms);
            printf("%4dx%-5d %-9s %7d %9.0f %9.0f %9.0f %7.0f%% %8.3f\n", w, h, ops[o]->name, n,
                   mbs, raw_mb, dd_mb, 100 * mbs / raw_mb, c);
            fflush(stdout);
        }
        free(px);
    }
    rmdir(dir);
    return 0;
}
