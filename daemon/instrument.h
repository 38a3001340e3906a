/* instrument.h — the devices, created from the config through the driver loader.
 *
 * Ownership: the motion thread makes every call on the stage, shutter and gate; the camera
 * thread on the camera. Any thread may call the *_safe functions (they only use the drivers'
 * safe(), which the ABI makes callable from anywhere): that is how the supervisor closes the
 * beam without waiting for the thread that owns the device.
 */
#ifndef FESLAD_INSTRUMENT_H
#define FESLAD_INSTRUMENT_H

#include "config.h"
#include "fesla-driver.h"
#include "loader.h"
#include "trail.h"

struct instrument {
    struct fesla_loader *loader;
    struct fesla_host host;
    struct fesla_stage *stage;
    struct fesla_shutter *shutter;
    struct fesla_gate *gate;
    struct fesla_camera *camera;           /* NULL: no [camera] section */
    char driver[4][64];                    /* stage, shutter, gate, camera */
    struct fesla_stage_limits limits;
    struct fesla_camera_info camera_info;
    struct fesla_gate_status gate_info;    /* at start: rate, delay, line-gated or not */
    struct fesla_shutter_status shutter_info;
    struct trail trail;                    /* written by the motion thread only */
    int camera_claimed;                    /* control thread: a motion job (calibration.run)
                                              films; no acquisition may start */
    /* control thread: a background user of the camera (the live image, live.c) that lets go
     * of it when an acquisition or calibration.run needs it; NULL if none */
    void (*camera_yield)(void *ctx);
    void *camera_yield_ctx;
};

/* Control thread, before using the camera: whoever watches it in the background lets go. */
static inline void instrument_camera_yield(struct instrument *in)
{
    if (in->camera_yield)
        in->camera_yield(in->camera_yield_ctx);
}

/* Load modules from plugin_dir and create every configured device; on failure everything
 * created so far is made safe and destroyed, and err names the section and the problem. */
int instrument_open(struct instrument *in, const struct config *c, const char *plugin_dir,
                    char *err, size_t n);
/* Check every device section's driver and options without creating devices. */
int instrument_check(const struct config *c, const char *plugin_dir, char *err, size_t n);
/* Beam first: the picker, then the shutter. Any thread. */
void instrument_beam_safe(struct instrument *in);
/* The beam, then motion and the camera. Any thread. */
void instrument_safe(struct instrument *in);
void instrument_close(struct instrument *in);
/* After a crash (systemd's ExecStopPost): open each beam device the config names on its own,
 * call its safe() and close it; the shutter first, because it is the quickest to reach and
 * blocks the beam by itself, then the gate, then the stage. A device that cannot be opened does
 * not stop the others. The number that could not be made safe (0: all); err names the first. */
int instrument_make_safe(const struct config *c, const char *plugin_dir, char *err, size_t n);

/* A driver's message without its own "device: " prefix (drivers name themselves), so that
 * "camera: %s" never reads "camera: camera: ...". */
const char *device_message(const char *device, const char *message);

#endif
