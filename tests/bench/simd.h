/* tests/bench/simd.h — start a feslad on the simulated instrument for a benchmark (simd.c). */
#ifndef FESLA_BENCH_SIMD_H
#define FESLA_BENCH_SIMD_H

#include <stddef.h>
#include <sys/types.h>

/* Write dir/feslad.conf (every device simulated, the sim camera's readout 8 ms so that full
 * frames stream at 100 fps) and start feslad on it with the given endpoints, data in
 * dir/data, stderr to dir/feslad.log (its path into log). The pid, or -1 (errno set). */
pid_t simd_spawn(const char *feslad, const char *dir, const char *cmd_ep, const char *ev_ep,
                 char *log, size_t n);

#endif
