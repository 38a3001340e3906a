/* jobs.c — submitting jobs and hearing them back (see jobs.h). */
#include "jobs.h"

#include "feslad.h"

#include <string.h>

int jobs_listen(struct daemon *d, const struct job_listener *l)
{
    if (d->njob_listeners == JOB_LISTENERS)
        return -1;
    d->job_listeners[d->njob_listeners++] = l;
    return 0;
}

void jobs_unlisten(struct daemon *d, const struct job_listener *l)
{
    for (int i = 0; i < d->njob_listeners; i++)
        if (d->job_listeners[i] == l) {
            memmove(&d->job_listeners[i], &d->job_listeners[i + 1],
                    (size_t)(d->njob_listeners - i - 1) * sizeof d->job_listeners[0]);
            d->njob_listeners--;
            return;
        }
}

int jobs_busy(const struct daemon *d)
{
    return d->job || pending_of_kind(&d->pending, PENDING_CUT_PLAN);
}

void jobs_submit(struct daemon *d, struct job *j)
{
    d->job = j;
    for (int i = 0; i < d->njob_listeners; i++)
        if (d->job_listeners[i]->submitted)
            d->job_listeners[i]->submitted(d->job_listeners[i]->ctx, d, j);
    daemon_send_ptr(d->motion_sock, j);
}

void jobs_started(struct daemon *d, struct job *j)
{
    for (int i = 0; i < d->njob_listeners; i++)
        if (d->job_listeners[i]->started)
            d->job_listeners[i]->started(d->job_listeners[i]->ctx, d, j);
}

void jobs_progress(struct daemon *d, struct job *j, const double (*rows)[6], size_t n)
{
    for (int i = 0; i < d->njob_listeners; i++)
        if (d->job_listeners[i]->progress)
            d->job_listeners[i]->progress(d->job_listeners[i]->ctx, d, j, rows, n);
}

void jobs_finished(struct daemon *d, struct job *j)
{
    if (d->job == j)
        d->job = NULL;
    if (j->complete)
        j->complete(d, j);
    for (int i = 0; i < d->njob_listeners; i++)
        if (d->job_listeners[i]->finished)
            d->job_listeners[i]->finished(d->job_listeners[i]->ctx, d, j);
    job_free(j);
    supervisor_publish_state(d, NULL);
}
