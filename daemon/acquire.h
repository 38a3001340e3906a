/* acquire.h — an acquisition: the camera thread, the frame ring, the writer thread.
 *
 * The camera thread is the only caller of the camera while an acquisition runs. It reads
 * frames into a preallocated ring and never waits for the disk: with overflow = drop (the
 * default) a frame that finds the ring full is counted and dropped; with overflow = block the
 * camera thread waits for room and the camera's own buffer decides (its drops are counted
 * too). The writer thread drains the ring into the store, flags each frame from the timeline
 * of stage motion, cuts and beam the control thread forwards (FRAME_* bits), files the cuts
 * with the frames they overlap, flushes at least once a second and sends a decimated
 * preview now and then. On a write error it stops the acquisition and closes the file, which
 * stays valid. The control thread talks to it over an inproc PAIR (struct acq_msg pointers,
 * both ways) and reads its counters.
 */
#ifndef FESLAD_ACQUIRE_H
#define FESLAD_ACQUIRE_H

#include "instrument.h"
#include "ring.h"
#include "store.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>

/* A frame tap (the tracker, tracker.h): offered every frame the camera thread reads, and asked
 * by the writer for the rows it has made of them (/tracks). Each call returns at once: a tap
 * that is busy drops the frame, never the camera. begin() and end() are the control thread's,
 * around an acquisition, before its threads start and after they are joined. */
struct acq_frame {
    uint64_t index;
    double t_camera_s;
    int64_t t_start_ns;       /* CLOCK_MONOTONIC */
    double exposure_s;
    double stage_um[3];
    int width, height;
    const uint16_t *px;
};
struct acq_tap {
    void (*begin)(void *ctx, const struct store_info *info, const double setpoint_um[3]);
    void (*frame)(void *ctx, const struct acq_frame *f);            /* camera thread */
    size_t (*rows)(void *ctx, struct store_track *out, size_t max);  /* writer thread, or NULL */
    int (*pending)(void *ctx);                     /* writer: frames offered, not yet rows */
    void (*end)(void *ctx);
    void *ctx;
};

#define ACQ_TAPS 4

struct acq_args {
    char path[4096];
    const struct store_ops *ops;
    int64_t frames;          /* 0: until stopped (or duration) */
    double duration_s;       /* 0: none */
    struct fesla_camera_settings cam;
    int drop;                /* overflow: 1 drop (default), 0 block */
    double preview_hz;
    int ring_frames;
    const struct acq_tap *taps[ACQ_TAPS]; /* the tracker's, the live image's */
    int ntaps;
};

enum acq_msg_type {
    ACQ_TIMELINE = 1,        /* control -> writer: an interval opens or closes */
    ACQ_CUT,                 /* control -> writer: a finished cut to file */
    ACQ_EVENT,               /* control -> writer: a published event */
    ACQ_PREVIEW,             /* writer -> control */
    ACQ_CUT_FILED,           /* writer -> control: cut `id` filed, frames t0_ns .. t1_ns (-1: none) */
};

enum span_kind { SPAN_MOVE = 1, SPAN_CUT };

struct acq_msg {
    int type;
    /* timeline */
    int kind;
    uint32_t id;             /* cut id, or a move's token */
    int64_t t0_ns, t1_ns;    /* CLOCK_MONOTONIC; t1 = INT64_MAX while open */
    double (*gate_runs)[2];  /* cut: gate-on spans, s from t0 */
    size_t nruns;
    /* cut */
    struct store_cut cut;
    char *pattern, *reason, *model_check;
    double (*trace)[6];
    float (*outline)[2];     /* cut: store_cut.outline */
    size_t noutline;
    int now;                 /* a running cut's row: filed and flushed at once, updated later */
    /* event */
    int64_t t_ns;
    char topic[16];
    char *json;
    /* preview */
    uint64_t index;
    double t_camera_s;
    int width, height, step;
    uint16_t *pixels;
};
void acq_msg_free(struct acq_msg *m);

struct acquisition {
    struct acq_args a;
    struct instrument *in;
    struct store *st;
    struct store_info info;
    struct ring ring;
    size_t frame_px;
    void *zctx, *sock;           /* the writer's end of the PAIR */
    pthread_t cam_thread, writer_thread;
    atomic_int stop;             /* control asks both threads to finish */
    atomic_int cam_done, writer_done;
    atomic_llong frames_read, frames_written, drops_ring, drops_device, bytes_written;
    atomic_llong t_start_ns;
    atomic_int failed;           /* the first thread to fail claims error[] */
    char error[512];
    int64_t file_bytes;
};

/* Open the store (errors: err, nothing started), then start both threads. */
int acquisition_start(struct acquisition *q, void *zctx, const char *endpoint,
                      struct instrument *in, const struct acq_args *a,
                      const struct store_info *info, char *err, size_t n);
/* Both threads finished: join them and free what they used (the store is closed). */
void acquisition_join(struct acquisition *q);

#endif
