/* session.h — what other subsystems may ask of the acquisition subsystem (session.c).
 * Control thread. */
#ifndef FESLAD_SESSION_H
#define FESLAD_SESSION_H

#include <stdint.h>

struct daemon;
struct acq_tap;

/* An acquisition is running (its file is open). */
int session_running(struct daemon *d);
/* Frames written to the running acquisition's file so far (0 if none runs). */
int64_t session_frames_written(struct daemon *d);
/* Ask the running acquisition to stop; its file is closed with everything so far. */
void session_request_stop(struct daemon *d);
/* Every acquisition from now on offers its frames to tap too (the tracker, the live image;
 * acquire.h), or no longer; -1 when ACQ_TAPS are taken. A running one keeps its taps. */
int session_add_tap(struct daemon *d, const struct acq_tap *tap);
void session_remove_tap(struct daemon *d, const struct acq_tap *tap);

#endif
