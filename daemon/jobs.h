/* jobs.h — work for the motion thread, and who hears about it.
 *
 * A command makes a struct job (motion.h), sets its complete() callback (its own: reply to the
 * client, keep the result) and submits it. The motion thread runs one job at a time and sends
 * it back; jobs_finished() then calls complete() and every registered listener, so that the
 * run file, a tracker or a protocol learn of moves and cuts without the command files calling
 * them by name. Control thread only.
 */
#ifndef FESLAD_JOBS_H
#define FESLAD_JOBS_H

#include <stddef.h>

struct daemon;
struct job;

struct job_listener {
    void *ctx;
    void (*submitted)(void *ctx, struct daemon *d, const struct job *j); /* to the motion thread */
    void (*started)(void *ctx, struct daemon *d, const struct job *j);   /* a cut's wave started */
    void (*finished)(void *ctx, struct daemon *d, const struct job *j);  /* back, with results */
    /* a running cut's trace so far, in order: the next n rows of what job->trace will be */
    void (*progress)(void *ctx, struct daemon *d, const struct job *j, const double (*rows)[6],
                     size_t n);
};

#define JOB_LISTENERS 8

/* l must outlive the daemon's loop (it is kept by pointer); -1 when the table is full. */
int jobs_listen(struct daemon *d, const struct job_listener *l);
void jobs_unlisten(struct daemon *d, const struct job_listener *l);
/* The job runs next: d->job is set, listeners hear of it, the motion thread gets it. */
void jobs_submit(struct daemon *d, struct job *j);
void jobs_started(struct daemon *d, struct job *j);
void jobs_progress(struct daemon *d, struct job *j, const double (*rows)[6], size_t n);
/* Back from the motion thread: complete(), the listeners, then the job is freed. */
void jobs_finished(struct daemon *d, struct job *j);
/* A job runs, or a cut is being planned. */
int jobs_busy(const struct daemon *d);

#endif
