/* log.c — stderr lines for the journal and a bounded ring for the `log` events. */
#include "log.h"

#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#define RING 256
#define LINE 400

static struct {
    pthread_mutex_t mu;
    int journal, verbose;
    struct {
        int level;
        char text[LINE];
    } ring[RING];
    unsigned head, count, dropped;
} L = {.mu = PTHREAD_MUTEX_INITIALIZER};

void log_init(int verbose)
{
    /* systemd sets JOURNAL_STREAM when stderr is connected to the journal */
    L.journal = getenv("JOURNAL_STREAM") != NULL;
    L.verbose = verbose;
}

const char *log_level_name(int level)
{
    switch (level) {
    case LOG_EMERG:
    case LOG_ALERT:
    case LOG_CRIT:
    case LOG_ERR:
        return "error";
    case LOG_WARNING:
        return "warning";
    case LOG_NOTICE:
    case LOG_INFO:
        return "info";
    default:
        return "debug";
    }
}

void logf_(int level, const char *fmt, ...)
{
    if (level >= LOG_DEBUG && !L.verbose)
        return;
    char text[LINE];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    pthread_mutex_lock(&L.mu);
    if (L.journal) {
        fprintf(stderr, "<%d>%s\n", level, text);
    } else {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        struct tm tm;
        localtime_r(&ts.tv_sec, &tm);
        fprintf(stderr, "%02d:%02d:%02d.%03ld feslad %s: %s\n", tm.tm_hour, tm.tm_min, tm.tm_sec,
                ts.tv_nsec / 1000000, log_level_name(level), text);
    }
    unsigned slot = (L.head + L.count) % RING;
    if (L.count == RING) { /* full: the oldest line goes */
        L.head = (L.head + 1) % RING;
        L.dropped++;
    } else {
        L.count++;
    }
    L.ring[slot].level = level;
    memcpy(L.ring[slot].text, text, sizeof text);
    pthread_mutex_unlock(&L.mu);
}

int log_next(int *level, char *buf, size_t n, unsigned *dropped)
{
    pthread_mutex_lock(&L.mu);
    int got = L.count > 0;
    *dropped = L.dropped;
    L.dropped = 0;
    if (got) {
        *level = L.ring[L.head].level;
        snprintf(buf, n, "%s", L.ring[L.head].text);
        L.head = (L.head + 1) % RING;
        L.count--;
    }
    pthread_mutex_unlock(&L.mu);
    return got;
}
