/* watchdog.h — the cut's watchdog: a device or an executor that falls silent during a cut.
 *
 * While a cut's beam may be on, the motion thread marks every device call it makes
 * (watchdog_call before, watchdog_alive after) and every turn of its loop. A thread of its own
 * (SCHED_FIFO above the motion thread when permitted) looks every millisecond: when the
 * last sign of life is older than [safety] device_timeout_ms (≤ 20 ms), it closes the beam by
 * every path itself, the picker, the shutter and the stage stop, through the drivers' safe(),
 * without waiting for the call that hangs, and latches the fault. The control thread takes
 * the report (watchdog_take) and raises the fault; the motion thread, when its call returns,
 * ends the cut as failed. Threads: motion (call/alive/arm/disarm), watchdog, control (take).
 */
#ifndef FESLAD_WATCHDOG_H
#define FESLAD_WATCHDOG_H

#include "instrument.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

enum watch_device { WATCH_EXECUTOR = 0, WATCH_STAGE, WATCH_SHUTTER, WATCH_GATE };

struct watchdog {
    pthread_t thread;
    struct instrument *in;
    atomic_int *fault;              /* the motion's fault latch */
    int timeout_ms;
    atomic_int quit;
    atomic_llong since_ns;          /* last sign of life; 0: not watching */
    atomic_int device;              /* the call in progress (enum watch_device) */
    atomic_uint cut_id;
    atomic_llong *_Atomic abort_ns; /* the running job's: when the beam was stopped, */
    atomic_llong *_Atomic abort_from_ns; /* from and by */
    atomic_llong tripped_ns;        /* when the watchdog stopped the beam, 0 if it did not */
    atomic_int tripped_device;
    atomic_int untaken;             /* a trip the control thread has not reported yet */
    int started;
};

int watchdog_start(struct watchdog *w, struct instrument *in, atomic_int *fault, int timeout_ms,
                   int rt_priority);
void watchdog_stop(struct watchdog *w);
/* Motion thread: watch from now (the cut's beam may come on), until disarm. */
void watchdog_arm(struct watchdog *w, uint32_t cut_id, atomic_llong *abort_ns,
                  atomic_llong *abort_from_ns);
void watchdog_disarm(struct watchdog *w);
void watchdog_call(struct watchdog *w, int device);
/* A call that may rightly wait inside until returns_at_ns (a stage's start at its instant):
 * the timeout counts from then. */
void watchdog_call_until(struct watchdog *w, int device, int64_t returns_at_ns);
void watchdog_alive(struct watchdog *w);
/* Motion thread: when it tripped (0: it did not) and the device it was waiting for. */
int64_t watchdog_tripped(struct watchdog *w, int *device);
const char *watchdog_device_name(int device);
/* Control thread: a trip not yet reported; its message. 1 if there was one. */
int watchdog_take(struct watchdog *w, char *msg, size_t n);

#endif
