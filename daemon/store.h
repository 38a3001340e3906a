/* store.h — run files: one backend per format behind one table (DESIGN §8).
 *
 * The writer thread is the only user of a store. Backends must leave a readable file at
 * every flush (a crash costs at most what came after the last one) and a complete, valid
 * file at close, also after a write error: then they stop writing, keep what is on disk
 * consistent and report the error. store_hdf5.c writes `.h5` (SWMR), store_tiff.c writes
 * `.ome.tif` (BigTIFF) with its `.events.jsonl` sidecar.
 */
#ifndef FESLAD_STORE_H
#define FESLAD_STORE_H

#include <stddef.h>
#include <stdint.h>

struct store_info {
    int width, height;             /* of every frame (after binning) */
    int roi[4], binning;
    double pixel_um;               /* in the sample plane, binned */
    double exposure_s, interval_s, em_gain;
    int64_t frames_expected;       /* 0: unknown */
    int deflate;                   /* 0: raw frames; 1-9: deflate (gzip) at that level */
    const char *fesla_version;
    const char *config_json, *calibration_json;
};

#define FRAME_STAGE_MOVING 0x1u
#define FRAME_BEAM_ON 0x2u
#define FRAME_CUT_ACTIVE 0x4u

struct store_frame {
    uint64_t index;
    double t_camera_s;
    int64_t t_host_ns;             /* Unix */
    double stage_um[3];
    uint32_t flags;
    const uint16_t *pixels;        /* width x height */
};

struct store_cut {
    uint32_t id;
    int64_t t_start_ns, t_end_ns;  /* Unix */
    int64_t frame_first, frame_last; /* -1 if none */
    const char *status, *pattern_json, *reason;
    uint64_t pulses;                /* reconstructed from the trace */
    int64_t pulses_counted;         /* by the picker itself, -1 if unknown */
    double err_p99_um, err_max_um, coverage;
    const double (*trace)[6];      /* t_s, x, y, z (sample frame), gate, shutter */
    size_t ntrace;
    /* the trace against the plan's model (model_check.h): the worst axis' rms and max of the
     * difference, whether the stage left the model's box, the whole check as JSON (or NULL) */
    double model_rms_um, model_max_um;
    int model_drift;
    const char *model_check_json;
    /* where the delivered pulses appear in the image (outline.h): full-sensor pixels, seen
     * from the imaging position; a NaN point between beam-on runs */
    const float (*outline)[2];
    size_t noutline;
    /* A running cut is filed when it starts, with its trace as it comes (running = 1: these
     * rows are new), then once more when it ends (running = 0: the whole trace, of which the
     * first trace_from rows were filed while it ran). A store that can update a row in place
     * (HDF5) keeps one row per cut; one that cannot (the TIFF sidecar) files it when it ends. */
    int running;
    size_t trace_from;
};

/* A tracked centrosome in one frame (tracker.c): /tracks. */
struct store_track {
    uint64_t frame;
    double t_s;                    /* mid-exposure, camera clock (t_camera_s + exposure / 2) */
    int64_t t_ns;                  /* mid-exposure, Unix */
    uint8_t target;                /* 0 posterior, 1 anterior */
    uint8_t found;                 /* 0: not found in this frame (positions NaN) */
    uint8_t moving;                /* the stage moved (a move or a cut) during the exposure */
    double x_um, y_um, z_um;       /* sample frame */
    double u_px, v_px;             /* full-sensor pixel */
    double vx_um_s, vy_um_s;
    double signal, sigma_um;       /* fitted peak (ADU) and width */
    double amplitude_um, period_s, phase_deg; /* the oscillation of y so far; NaN if none */
};

struct store;

struct store_ops {
    const char *name;              /* "hdf5", "ome-tiff" */
    const char *extension;         /* added to a path that has none */
    int (*open)(struct store **s, const char *path, const struct store_info *info, char *err,
                size_t n);
    int (*frame)(struct store *s, const struct store_frame *f, char *err, size_t n);
    int (*cut)(struct store *s, const struct store_cut *c, char *err, size_t n);
    int (*event)(struct store *s, int64_t t_ns, const char *topic, const char *json, char *err,
                 size_t n);
    int (*track)(struct store *s, const struct store_track *rows, size_t n, char *err, size_t en);
    int (*flush)(struct store *s, char *err, size_t n);
    /* Finish the file (also after an error) and free the store; returns its size on disk. */
    int (*close)(struct store *s, int64_t *bytes, char *err, size_t n);
};

extern const struct store_ops store_hdf5;
extern const struct store_ops store_tiff;

#endif
