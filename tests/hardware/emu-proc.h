/* emu-proc.h — the hardware tests' side of an emulator: start one (tests/emulators/) as a
 * child with --log, read the "PTY /dev/pts/N" or "TCP PORT" line it prints, read its log, stop
 * it. Header-only: each test program is one file. */
#ifndef FESLA_TEST_EMU_PROC_H
#define FESLA_TEST_EMU_PROC_H

#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "devtest.h"

#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

struct emu {
    pid_t pid;
    char where[128]; /* the pty's path, or the TCP port */
    char log[256];
};

/* Start the emulator at $env_exe with args (NULL-terminated) plus --log; wait for its line. */
static inline void emu_vstart(struct emu *m, const char *env_exe, va_list ap)
{
    const char *argv[32];
    int n = 0;
    argv[n++] = getenv(env_exe);
    assert_non_null(argv[0]);
    const char *a;
    while ((a = va_arg(ap, const char *)) && n < 28)
        argv[n++] = a;
    snprintf(m->log, sizeof m->log, "/tmp/fesla-emu-%d-%lld.log", (int)getpid(), (long long)now_ns());
    argv[n++] = "--log";
    argv[n++] = m->log;
    argv[n] = NULL;
    int p[2];
    assert_int_equal(pipe(p), 0);
    fflush(stdout);
    m->pid = fork();
    if (m->pid == 0) {
        prctl(PR_SET_PDEATHSIG, SIGTERM); /* a failed assertion must not leave it serving */
        dup2(p[1], 1);
        close(p[0]);
        execv(argv[0], (char *const *)argv);
        _exit(127);
    }
    close(p[1]);
    FILE *f = fdopen(p[0], "r");
    char line[256] = "", kind[8] = "";
    assert_non_null(fgets(line, sizeof line, f));
    fclose(f);
    assert_int_equal(sscanf(line, "%7s %127s", kind, m->where), 2);
    assert_true(!strcmp(kind, "PTY") || !strcmp(kind, "TCP"));
}

static inline void emu_stop(struct emu *m)
{
    kill(m->pid, SIGTERM);
    waitpid(m->pid, NULL, 0);
    unlink(m->log);
}

/* The time (CLOCK_MONOTONIC, ns) of the n-th log line "T event" with this event (0-based), or
 * -1. */
static inline int64_t logged(struct emu *m, const char *event, int nth)
{
    FILE *f = fopen(m->log, "r");
    if (!f)
        return -1;
    char line[256];
    int64_t t = -1;
    while (fgets(line, sizeof line, f)) {
        double s;
        char ev[200];
        if (sscanf(line, "%lf %199[^\n]", &s, ev) == 2 && !strcmp(ev, event) && nth-- == 0) {
            t = (int64_t)(s * 1e9);
            break;
        }
    }
    fclose(f);
    return t;
}

static inline int count(struct emu *m, const char *event)
{
    int n = 0;
    while (logged(m, event, n) >= 0)
        n++;
    return n;
}

#endif
