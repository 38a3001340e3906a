/* tests/bench/simd.c — the simulated feslad the benchmarks measure (simd.h).
 *
 * latency.c and load.c both drive a real feslad over its sockets, on the same simulated
 * instrument with the same configuration: one place to say what that is, so that their
 * numbers stay comparable. Each benchmark checks for itself that the daemon answers.
 */
#include "simd.h"

#include <fcntl.h>
#include <spawn.h>
#include <stdio.h>

extern char **environ;

pid_t simd_spawn(const char *feslad, const char *dir, const char *cmd_ep, const char *ev_ep,
                 char *log, size_t n)
{
    char conf[512], data[512];
    snprintf(conf, sizeof conf, "%s/feslad.conf", dir);
    snprintf(data, sizeof data, "%s/data", dir);
    snprintf(log, n, "%s/feslad.log", dir);
    FILE *f = fopen(conf, "w");
    if (!f)
        return -1;
    fprintf(f, "[stage]\ndriver = sim\n[shutter]\ndriver = sim\n[gate]\ndriver = sim\n"
               "[camera]\ndriver = sim\nreadout_s = 0.008\n");
    fclose(f);
    char *args[] = {(char *)feslad, "--config", conf, "--command", (char *)cmd_ep, "--events",
                    (char *)ev_ep, "--data-dir", data, NULL};
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 2, log, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    pid_t pid;
    int rc = posix_spawn(&pid, feslad, &fa, NULL, args, environ);
    posix_spawn_file_actions_destroy(&fa);
    return rc ? -1 : pid;
}
