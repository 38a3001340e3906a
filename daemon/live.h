/* live.h — the live image: frames at display size for watching, whether or not anything
 * records (live_thread.c for live.c; the API is docs/daemon.md's live.start).
 *
 * Two sources, one thread. When no acquisition or calibration needs the camera, the live
 * thread owns it (the control thread configures and starts it, then hands it over) and reads
 * every frame itself. While an acquisition runs, its camera thread offers each frame to the
 * live tap (acquire.h: a copy into a triple buffer, never a wait) and the live thread takes
 * the newest. Either way the thread bins the frame to the requested size, makes it 8 or 16
 * bit, and sends the control thread the `live` event's JSON text (an inproc PAIR, pointers),
 * at most fps a second; frames it has no time for are dropped and counted.
 */
#ifndef FESLAD_LIVE_H
#define FESLAD_LIVE_H

#include "fesla-driver.h"

#include <stddef.h>
#include <stdint.h>

struct live_settings {
    int max_side;        /* the image's larger side at most this (binning) */
    int bits;            /* 8 or 16 */
    int lo, hi;          /* 8 bit: counts shown as 0 and 255; lo < 0: each frame's own window */
    double fps;          /* at most this many frames a second */
};

/* What the thread sends: the event's text, with room for seq and t (live_stamp). */
struct live_msg {
    char *text;
    size_t len;
    size_t seq_at, t_at; /* offsets of LIVE_STAMP_W blanks each */
};
#define LIVE_STAMP_W 24
void live_msg_free(struct live_msg *m);
/* Write seq and t into the blanks (the control thread, which owns the event counter). */
void live_stamp(struct live_msg *m, uint64_t seq, double t);

struct live;
struct acq_tap;
struct trail;
struct live *live_new(void *zctx, const char *endpoint, struct fesla_camera *cam,
                      const struct trail *trail, int sensor_w, int sensor_h);
/* Stop the thread; with an acquisition running, its tap's end() frees the rest. */
void live_free(struct live *l, int acquisition_running);
/* The tap every acquisition offers its frames to (acquire.h). */
const struct acq_tap *live_tap(struct live *l);
/* Control thread. New settings take effect with the next frame; on 0 frames are not taken. */
void live_set(struct live *l, const struct live_settings *s, int on);
/* The camera, configured and started by the caller, is the thread's to read now. */
void live_own(struct live *l);
/* The thread lets go of the camera (returns once it has; the caller stops the camera). */
void live_release(struct live *l);
/* The thread read the camera and it failed: why (copied into why), and the camera let go. */
int live_failed(struct live *l, char *why, size_t n);
/* Counters: frames sent, frames dropped (the thread was busy, or the control thread was). */
void live_counts(struct live *l, int64_t *sent, int64_t *dropped);

#endif
