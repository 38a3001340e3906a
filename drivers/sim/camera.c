/* camera.c — the simulated EM-CCD (a Hamamatsu C9100-13: 512 x 512, 16 bit).
 *
 * Frames come on time: in internal trigger, exposure k starts at acquisition start plus k
 * intervals (frame transfer: the next exposure runs during the readout); with a software
 * trigger, an exposure starts when triggered. After each exposure the camera thread looks the
 * stage's true position up at mid-exposure, hands the pulses delivered so far (with their
 * times) to the specimen, brings the specimen to mid-exposure (the living embryo moves in
 * simulated time: twin_embryo.c), renders the ROI (binned) at the focal plane the stage puts
 * in focus, and adds EM-CCD noise (emccd.c). Frames wait in a small ring; a host that reads too
 * slowly loses the oldest, and read_frame says so. Injected faults drop every N-th frame or
 * deliver frames late.
 *
 * Threads: the camera thread owns the specimen, the render buffer and the noise tables while
 * it exposes (busy, under mu); configure waits for that to end before it replaces them, and
 * every start opens a new generation, so an exposure begun before a stop never lands in the
 * next acquisition. While idle the thread still brings a living specimen along every half
 * second, so it is never far behind when frames are wanted.
 */
#include "emccd.h"
#include "sim.h"
#include "specimen.h"

#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

struct camera_opts {
    struct sim_common_opts c;
    int64_t width, height;
    double pixel_um, readout_s, max_em_gain;
    double exposure_ms, interval_ms, em_gain;
    int trigger;
    double qe, read_noise_e, cic, e_per_adu, bias_adu;
    int specimen;
    double flat_rate;
    fesla_twin_params twin;
    double twin_M_anterior, twin_dt, twin_y0_um, twin_warmup_s;
    int64_t twin_n_polar, twin_n_azimuth;
    int twin_stochastic;
    double voxel_lateral_um, voxel_axial_um;
    int64_t ring, seed;
    int64_t drop_every;
    double slow_ms;
    double image_angle_deg, focus_u, focus_v; /* the true view: calibration must find these */
    int image_flip;
};

static const char *const trigger_choices[] = {"internal", "software", NULL};
static const char *const specimen_choices[] = {"embryo", "flat", "dark", "twin", NULL};
static const char *const flip_choices[] = {"none", "x", "y", "xy", NULL};

#define O(f) offsetof(struct camera_opts, f)
static const struct fesla_option_spec camera_spec[] = {
    SIM_COMMON_OPTIONS(struct camera_opts),
    {"width", FESLA_OPT_INT, O(width), "512", 8, 8192, NULL, "sensor width, pixels"},
    {"height", FESLA_OPT_INT, O(height), "512", 8, 8192, NULL, "sensor height, pixels"},
    {"pixel_um", FESLA_OPT_DOUBLE, O(pixel_um), "0.267", 0.01, 100, NULL,
     "pixel size in the sample plane (16 um pixels behind a 60x objective)"},
    {"readout_s", FESLA_OPT_DOUBLE, O(readout_s), "0.032", 0, 10, NULL,
     "full-frame readout time; a ROI reads out in proportion to its rows"},
    {"max_em_gain", FESLA_OPT_DOUBLE, O(max_em_gain), "1200", 1, 1e5, NULL, "highest EM gain"},
    {"exposure_ms", FESLA_OPT_DOUBLE, O(exposure_ms), "50", 0.1, 1e5, NULL, "default exposure"},
    {"interval_ms", FESLA_OPT_DOUBLE, O(interval_ms), "100", 0.1, 1e6, NULL, "default frame period"},
    {"em_gain", FESLA_OPT_DOUBLE, O(em_gain), "300", 1, 1e5, NULL, "default EM gain (1: off)"},
    {"trigger", FESLA_OPT_ENUM, O(trigger), "internal", 0, 0, trigger_choices, "default trigger"},
    {"qe", FESLA_OPT_DOUBLE, O(qe), "0.9", 0.01, 1, NULL, "quantum efficiency"},
    {"read_noise_e", FESLA_OPT_DOUBLE, O(read_noise_e), "40", 0, 1e4, NULL,
     "read noise at the output amplifier, electrons rms"},
    {"cic", FESLA_OPT_DOUBLE, O(cic), "0.005", 0, 10, NULL,
     "clock-induced charge, electrons per pixel per frame"},
    {"e_per_adu", FESLA_OPT_DOUBLE, O(e_per_adu), "12", 0.01, 1e5, NULL, "conversion gain"},
    {"bias_adu", FESLA_OPT_DOUBLE, O(bias_adu), "100", 0, 60000, NULL, "offset"},
    {"specimen", FESLA_OPT_ENUM, O(specimen), "twin", 0, 0, specimen_choices,
     "what is under the objective: a still embryo, a flat field, darkness, or the living "
     "embryo whose spindle moves as the paper's model says (docs/twin.md)"},
    {"flat_rate", FESLA_OPT_DOUBLE, O(flat_rate), "200", 0, 1e8, NULL,
     "photons per pixel per second of the flat field"},
    {"voxel_lateral_um", FESLA_OPT_DOUBLE, O(voxel_lateral_um), "0.5", 0.01, 100, NULL,
     "ablation voxel, full lateral diameter"},
    {"voxel_axial_um", FESLA_OPT_DOUBLE, O(voxel_axial_um), "1.5", 0.01, 100, NULL,
     "ablation voxel, full axial diameter"},
    /* the living embryo: Table S1 names (twin/, docs/twin.md) */
    {"twin_W", FESLA_OPT_DOUBLE, O(twin.W), "15", 0.1, 1e4, NULL, "twin: cell radius, um"},
    {"twin_Vg", FESLA_OPT_DOUBLE, O(twin.Vg), "0.5", 1e-9, 1e3, NULL, "twin: MT growth, um/s"},
    {"twin_lambda", FESLA_OPT_DOUBLE, O(twin.lambda), "0.025", 0, 1e3, NULL,
     "twin: catastrophe rate, 1/s"},
    {"twin_gamma", FESLA_OPT_DOUBLE, O(twin.gamma), "475", 1e-9, 1e9, NULL,
     "twin: MT nucleation rate, 1/s"},
    {"twin_kappa", FESLA_OPT_DOUBLE, O(twin.kappa), "0.08", 1e-9, 1e3, NULL,
     "twin: MT detachment rate, 1/s"},
    {"twin_r", FESLA_OPT_DOUBLE, O(twin.r), "0.65", 1e-9, 1e4, NULL,
     "twin: force-generator capture radius, um"},
    {"twin_f0", FESLA_OPT_DOUBLE, O(twin.f0), "10", 1e-9, 1e6, NULL,
     "twin: pull of one force generator, pN"},
    {"twin_eta", FESLA_OPT_DOUBLE, O(twin.eta), "150", 1e-9, 1e9, NULL,
     "twin: centrosome drag, pN s/um"},
    {"twin_M", FESLA_OPT_DOUBLE, O(twin.M), "700", 0, 1e7, NULL,
     "twin: force generators of the posterior cortex"},
    {"twin_M_anterior", FESLA_OPT_DOUBLE, O(twin_M_anterior), "520", 0, 1e7, NULL,
     "twin: force generators of the anterior cortex"},
    {"twin_stochastic", FESLA_OPT_BOOL, O(twin_stochastic), "false", 0, 0, NULL,
     "twin: discrete force generators (noisy) instead of the mean-field model"},
    {"twin_n_polar", FESLA_OPT_INT, O(twin_n_polar), "48", 4, 512, NULL,
     "twin: polar bands of the cortex"},
    {"twin_n_azimuth", FESLA_OPT_INT, O(twin_n_azimuth), "32", 1, 128, NULL,
     "twin: sectors about the axis of motion (a one-sided cut needs several)"},
    {"twin_dt", FESLA_OPT_DOUBLE, O(twin_dt), "0.1", 0.001, 1, NULL, "twin: time step, s"},
    {"twin_y0_um", FESLA_OPT_DOUBLE, O(twin_y0_um), "3", -100, 100, NULL,
     "twin: posterior start before the warm-up (the anterior starts opposite)"},
    {"twin_warmup_s", FESLA_OPT_DOUBLE, O(twin_warmup_s), "300", 0, 1e5, NULL,
     "twin: simulated before the camera's t = 0, so the spindle is already oscillating"},
    {"ring", FESLA_OPT_INT, O(ring), "8", 2, 4096, NULL, "frames buffered for the host"},
    {"seed", FESLA_OPT_INT, O(seed), "1", 0, 1e18, NULL, "noise seed"},
    {"fault_drop_every", FESLA_OPT_INT, O(drop_every), "0", 0, 1e9, NULL,
     "fault: drop every N-th frame (0: never)"},
    {"fault_slow_ms", FESLA_OPT_DOUBLE, O(slow_ms), "0", 0, 1e5, NULL,
     "fault: deliver every frame this much late"},
    /* the truth [calibration] describes, and calibration.run has to find */
    {"image_angle_deg", FESLA_OPT_DOUBLE, O(image_angle_deg), "0", -360, 360, NULL,
     "true rotation of the image on the stage axes (as [calibration] image_angle_deg)"},
    {"image_flip", FESLA_OPT_ENUM, O(image_flip), "none", 0, 0, flip_choices,
     "true mirroring of the image axes (as [calibration] image_flip)"},
    {"focus_u", FESLA_OPT_DOUBLE, O(focus_u), "-1", -1, 8192, NULL,
     "where the laser focus truly is on the sensor, column (-1: the centre)"},
    {"focus_v", FESLA_OPT_DOUBLE, O(focus_v), "-1", -1, 8192, NULL,
     "where the laser focus truly is on the sensor, row (-1: the centre)"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};
#undef O

struct slot {
    uint16_t *px;
    struct fesla_frame meta;
};

struct sim_camera {
    struct fesla_camera base;
    struct sim_dev d;
    struct camera_opts o;
    struct fesla_camera_settings set;
    struct specimen *spec;
    struct emccd em;
    double em_lambda_max;
    uint64_t rng;
    float *lam;
    int64_t t0_ns;          /* the specimen's clock starts here */
    /* acquisition, guarded by mu */
    pthread_mutex_t mu;
    pthread_cond_t cv;
    pthread_t thread;
    bool thread_up, acquiring, stop;
    bool busy;              /* the camera thread is using spec, lam, em and set */
    uint64_t gen;           /* acquisitions started: an exposure of an older one is dropped */
    int64_t target, k;
    int64_t t_acq;
    int triggers;
    struct slot *ring;
    int nring, head, count;
    bool overrun;
    uint64_t last_index;
    bool read_any;
};

#define CM(c) ((struct sim_camera *)(c))

static int64_t now_ns(void) { return fesla_now_ns(); }

static void sleep_until(int64_t t)
{
    struct timespec ts = {t / 1000000000, t % 1000000000};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR)
        ;
}

static int out_w(const struct fesla_camera_settings *s) { return s->roi[2] / s->binning; }
static int out_h(const struct fesla_camera_settings *s) { return s->roi[3] / s->binning; }

/* Hand the pulses delivered since last time (with their times) to the specimen and bring it to
 * t_ns; the stage's true position then into stage[] and its focus origin into origin[].
 * Camera thread, busy, without mu. */
static void sync_specimen(struct sim_camera *c, int64_t t_ns, double stage[3], double origin[3])
{
    struct sim_world *w = c->d.w;
    pthread_mutex_lock(&w->mu);
    world_position_at(w, t_ns, stage);
    memcpy(origin, w->specimen_origin_stage, sizeof w->specimen_origin_stage);
    size_t n = w->nabl;
    double(*q)[3] = n ? malloc(n * sizeof *q) : NULL;
    double *t = n ? malloc(n * sizeof *t) : NULL;
    if (q && t) {
        for (size_t i = 0; i < n; i++) {
            memcpy(q[i], w->abl[i].q, sizeof q[i]);
            t[i] = (w->abl[i].t_ns - c->t0_ns) * 1e-9;
        }
        w->nabl = 0; /* the specimen has them now: the world's list holds only what is new */
    }
    pthread_mutex_unlock(&w->mu);
    if (q && t)
        specimen_ablate(c->spec, (const double(*)[3])q, t, n, c->o.voxel_lateral_um,
                        c->o.voxel_axial_um);
    free(q), free(t);
    specimen_advance(c->spec, (t_ns - c->t0_ns) * 1e-9);
}

/* The true view: sensor pixel (u, v) sees the specimen at f + M ((u, v) - focus) pixel_um,
 * f the point under the laser focus, M the rotation and flip of [calibration]'s model
 * (daemon/calibration.h). */
static void view_map(const struct sim_camera *c, double M[4], double focus[2])
{
    double b = c->o.image_angle_deg * M_PI / 180, cb = cos(b), sb = sin(b);
    double fu = c->o.image_flip & 1 ? -1 : 1, fv = c->o.image_flip & 2 ? -1 : 1;
    M[0] = cb * fu, M[1] = -sb * fv, M[2] = sb * fu, M[3] = cb * fv;
    focus[0] = c->o.focus_u >= 0 ? c->o.focus_u : c->o.width / 2.0;
    focus[1] = c->o.focus_v >= 0 ? c->o.focus_v : c->o.height / 2.0;
}

/* A rotated or mirrored view: render the specimen on an axis-aligned grid that holds the ROI's
 * footprint, then sample it bilinearly at every output pixel's centre. */
static int render_turned(struct sim_camera *c, const double f[3], const double M[4],
                         const double focus[2], double bp, int W, int H)
{
    const struct fesla_camera_settings *s = &c->set;
    double pix = c->o.pixel_um, lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
    for (int k = 0; k < 4; k++) {
        double du = (s->roi[0] + (k & 1 ? s->roi[2] : 0) - focus[0]) * pix;
        double dv = (s->roi[1] + (k & 2 ? s->roi[3] : 0) - focus[1]) * pix;
        double p[2] = {f[0] + M[0] * du + M[1] * dv, f[1] + M[2] * du + M[3] * dv};
        for (int i = 0; i < 2; i++)
            lo[i] = fmin(lo[i], p[i]), hi[i] = fmax(hi[i], p[i]);
    }
    double gx0 = lo[0] - 2 * bp, gy0 = lo[1] - 2 * bp;
    int gw = (int)ceil((hi[0] - lo[0]) / bp) + 4, gh = (int)ceil((hi[1] - lo[1]) / bp) + 4;
    float *g = malloc((size_t)gw * gh * sizeof *g);
    if (!g || specimen_render(c->spec, gx0, gy0, bp, gw, gh, f[2], g)) {
        free(g);
        return -1;
    }
    for (int j = 0; j < H; j++)
        for (int i = 0; i < W; i++) {
            double du = (s->roi[0] + (i + 0.5) * s->binning - focus[0]) * pix;
            double dv = (s->roi[1] + (j + 0.5) * s->binning - focus[1]) * pix;
            double x = (f[0] + M[0] * du + M[1] * dv - gx0) / bp - 0.5;
            double y = (f[1] + M[2] * du + M[3] * dv - gy0) / bp - 0.5;
            int x0 = (int)floor(x), y0 = (int)floor(y);
            x0 = x0 < 0 ? 0 : x0 > gw - 2 ? gw - 2 : x0, y0 = y0 < 0 ? 0 : y0 > gh - 2 ? gh - 2 : y0;
            double ax = fmin(fmax(x - x0, 0), 1), ay = fmin(fmax(y - y0, 0), 1);
            const float *r0 = g + (size_t)y0 * gw + x0, *r1 = r0 + gw;
            c->lam[(size_t)j * W + i] = (float)((1 - ay) * ((1 - ax) * r0[0] + ax * r0[1]) +
                                                ay * ((1 - ax) * r1[0] + ax * r1[1]));
        }
    free(g);
    return 0;
}

/* Render and add noise for an exposure starting at t_s. Camera thread, busy, without mu. */
static void expose(struct sim_camera *c, int64_t t_s, uint16_t *px, struct fesla_frame *meta)
{
    const struct fesla_camera_settings *s = &c->set;
    int64_t mid = t_s + (int64_t)(s->exposure_s * 0.5e9);
    double stage[3], origin[3], M[4], focus[2];
    sync_specimen(c, mid, stage, origin);
    view_map(c, M, focus);
    /* the focus is fixed in the microscope; the stage carries the specimen under it */
    double pix = c->o.pixel_um, bp = pix * s->binning;
    double f[3] = {origin[0] - stage[0], origin[1] - stage[1], origin[2] - stage[2]};
    int W = out_w(s), H = out_h(s);
    if (M[0] == 1 && M[3] == 1) { /* the stage's own axes: one grid, no resampling */
        double x0 = f[0] + (s->roi[0] - focus[0]) * pix, y0 = f[1] + (s->roi[1] - focus[1]) * pix;
        specimen_render(c->spec, x0, y0, bp, W, H, f[2], c->lam);
    } else if (render_turned(c, f, M, focus, bp, W, H)) {
        for (size_t i = 0; i < (size_t)W * H; i++)
            c->lam[i] = 0;
    }
    /* photons/s per binned pixel -> expected electrons, CIC per sensor pixel */
    float k = (float)(s->exposure_s * c->o.qe), cic = (float)(c->o.cic * s->binning * s->binning);
    for (size_t i = 0; i < (size_t)W * H; i++)
        c->lam[i] = c->lam[i] * k + cic;
    emccd_apply(&c->em, c->lam, px, (size_t)W * H, &c->rng);
    meta->width = W;
    meta->height = H;
    meta->t_start_ns = t_s;
    meta->t_camera_s = (t_s - c->t_acq) * 1e-9;
    meta->exposure_s = s->exposure_s;
    memcpy(meta->stage_um, stage, sizeof stage);
}

/* Idle: the specimen is brought along every half second (never while exposing): a living one
 * moves on, and every specimen takes the pulses delivered meanwhile, so that the world's
 * ablation list never outgrows half a second of cutting. */
static void idle(struct sim_camera *c)
{
    int64_t until = now_ns() + 500000000;
    struct timespec ts = {until / 1000000000, until % 1000000000};
    if (pthread_cond_timedwait(&c->cv, &c->mu, &ts) != ETIMEDOUT || c->acquiring || c->stop)
        return;
    c->busy = true;
    pthread_mutex_unlock(&c->mu);
    double stage[3], origin[3];
    sync_specimen(c, now_ns(), stage, origin);
    pthread_mutex_lock(&c->mu);
    c->busy = false;
    pthread_cond_broadcast(&c->cv);
}

static void *camera_thread(void *arg)
{
    struct sim_camera *c = arg;
    pthread_mutex_lock(&c->mu);
    while (!c->stop) {
        if (!c->acquiring) {
            idle(c);
            continue;
        }
        int64_t t_s;
        if (c->set.trigger == FESLA_TRIGGER_SOFTWARE) {
            if (!c->triggers) {
                pthread_cond_wait(&c->cv, &c->mu);
                continue;
            }
            c->triggers--;
            t_s = now_ns();
        } else {
            t_s = c->t_acq + (int64_t)llround(c->k * c->set.interval_s * 1e9);
        }
        double readout = c->o.readout_s * c->set.roi[3] / c->o.height;
        int64_t ready = t_s + (int64_t)((c->set.exposure_s + readout) * 1e9);
        int64_t k = c->k;
        uint64_t gen = c->gen;
        size_t npx = (size_t)out_w(&c->set) * out_h(&c->set);
        c->busy = true; /* configure waits until this exposure is done with lam and set */
        pthread_mutex_unlock(&c->mu);
        sleep_until(ready);
        struct slot tmp;
        tmp.px = malloc(npx * sizeof *tmp.px);
        if (tmp.px)
            expose(c, t_s, tmp.px, &tmp.meta);
        if (c->o.slow_ms > 0)
            sleep_until(now_ns() + (int64_t)(c->o.slow_ms * 1e6));
        pthread_mutex_lock(&c->mu);
        c->busy = false;
        pthread_cond_broadcast(&c->cv);
        if (!c->acquiring || c->stop || gen != c->gen) { /* stopped, or a later acquisition */
            free(tmp.px);
            continue;
        }
        tmp.meta.index = (uint64_t)k;
        bool drop = !tmp.px || (c->o.drop_every > 0 && (k + 1) % c->o.drop_every == 0);
        if (!drop) {
            if (c->count == c->nring) { /* the host is behind: lose the oldest */
                free(c->ring[c->head].px);
                c->head = (c->head + 1) % c->nring;
                c->count--;
                c->overrun = true;
            }
            c->ring[(c->head + c->count) % c->nring] = tmp;
            c->count++;
        } else {
            free(tmp.px);
        }
        c->k++;
        if (c->target > 0 && c->k >= c->target)
            c->acquiring = false;
        pthread_cond_broadcast(&c->cv);
    }
    pthread_mutex_unlock(&c->mu);
    return NULL;
}

static void drain(struct sim_camera *c)
{
    for (int i = 0; i < c->count; i++)
        free(c->ring[(c->head + i) % c->nring].px);
    c->count = 0;
    c->head = 0;
}

static void camera_safe(struct fesla_camera *cam)
{
    struct sim_camera *c = CM(cam);
    pthread_mutex_lock(&c->mu);
    c->acquiring = false;
    pthread_cond_broadcast(&c->cv);
    pthread_mutex_unlock(&c->mu);
}

static void camera_destroy(struct fesla_camera *cam)
{
    struct sim_camera *c = CM(cam);
    pthread_mutex_lock(&c->mu);
    c->stop = true;
    c->acquiring = false;
    pthread_cond_broadcast(&c->cv);
    pthread_mutex_unlock(&c->mu);
    if (c->thread_up)
        pthread_join(c->thread, NULL);
    drain(c);
    free(c->ring);
    free(c->lam);
    specimen_free(c->spec);
    emccd_free(&c->em);
    pthread_mutex_destroy(&c->mu);
    pthread_cond_destroy(&c->cv);
    sim_dev_fini(&c->d);
    free(c);
}

static int camera_info(struct fesla_camera *cam, struct fesla_camera_info *o, struct fesla_derr *err)
{
    struct sim_camera *c = CM(cam);
    int rc = sim_check(&c->d, err);
    if (rc)
        return rc;
    o->sensor_width = (int)c->o.width;
    o->sensor_height = (int)c->o.height;
    o->pixel_um = c->o.pixel_um;
    o->min_exposure_s = 1e-4;
    o->readout_s = c->o.readout_s;
    o->max_em_gain = c->o.max_em_gain;
    o->default_exposure_s = c->o.exposure_ms * 1e-3;
    o->default_interval_s = c->o.interval_ms * 1e-3;
    o->default_em_gain = c->o.em_gain;
    return FESLA_OK;
}

static int check_settings(struct sim_camera *c, const struct fesla_camera_settings *s,
                          struct fesla_derr *err)
{
    const char *n = c->d.name;
    if (!(s->exposure_s >= 1e-4 && s->exposure_s <= 100))
        return fesla_fail(err, FESLA_E_INVALID, "%s: exposure_s: must be in [1e-4, 100] (got %g)", n,
                          s->exposure_s);
    if (s->binning != 1 && s->binning != 2 && s->binning != 4 && s->binning != 8)
        return fesla_fail(err, FESLA_E_INVALID, "%s: binning: must be 1, 2, 4 or 8 (got %d)", n,
                          s->binning);
    if (s->roi[0] < 0 || s->roi[1] < 0 || s->roi[2] < s->binning || s->roi[3] < s->binning ||
        s->roi[0] + s->roi[2] > c->o.width || s->roi[1] + s->roi[3] > c->o.height)
        return fesla_fail(err, FESLA_E_INVALID, "%s: roi: [%d, %d, %d, %d] is not inside the %lldx%lld sensor",
                          n, s->roi[0], s->roi[1], s->roi[2], s->roi[3], (long long)c->o.width,
                          (long long)c->o.height);
    if (s->roi[2] % s->binning || s->roi[3] % s->binning)
        return fesla_fail(err, FESLA_E_INVALID, "%s: roi: %dx%d is not a multiple of binning %d", n,
                          s->roi[2], s->roi[3], s->binning);
    if (!(s->em_gain >= 1 && s->em_gain <= c->o.max_em_gain))
        return fesla_fail(err, FESLA_E_INVALID, "%s: em_gain: must be in [1, %g] (got %g)", n,
                          c->o.max_em_gain, s->em_gain);
    if (s->trigger != FESLA_TRIGGER_INTERNAL && s->trigger != FESLA_TRIGGER_SOFTWARE)
        return fesla_fail(err, FESLA_E_INVALID, "%s: trigger: must be internal or software (got %d)",
                          n, s->trigger);
    double readout = c->o.readout_s * s->roi[3] / c->o.height;
    double min_interval = fmax(s->exposure_s, readout);
    if (s->trigger == FESLA_TRIGGER_INTERNAL && !(s->interval_s >= min_interval * 0.999999))
        return fesla_fail(err, FESLA_E_INVALID,
                          "%s: interval_s: must be at least the exposure and the readout, %g s (got %g)",
                          n, min_interval, s->interval_s);
    return FESLA_OK;
}

static int apply_settings(struct sim_camera *c, const struct fesla_camera_settings *s,
                          struct fesla_derr *err)
{
    double lmax = specimen_max_rate(c->spec, c->o.pixel_um * s->binning) * s->exposure_s * c->o.qe *
                      1.5 + 20;
    if (!c->em.table || c->em.p.em_gain != s->em_gain || lmax > c->em_lambda_max) {
        struct emccd_params p = {s->em_gain, c->o.read_noise_e, c->o.e_per_adu, c->o.bias_adu,
                                 (uint64_t)c->o.seed};
        if (emccd_build(&c->em, &p, lmax))
            return fesla_fail(err, FESLA_E_NOMEM, "%s: out of memory for noise tables", c->d.name);
        c->em_lambda_max = lmax;
    }
    float *lam = realloc(c->lam, (size_t)out_w(s) * out_h(s) * sizeof *lam);
    if (!lam)
        return fesla_fail(err, FESLA_E_NOMEM, "%s: out of memory", c->d.name);
    c->lam = lam;
    c->set = *s;
    return FESLA_OK;
}

static int camera_configure(struct fesla_camera *cam, const struct fesla_camera_settings *s,
                            struct fesla_derr *err)
{
    struct sim_camera *c = CM(cam);
    int rc = sim_check(&c->d, err);
    if (rc)
        return rc;
    if ((rc = check_settings(c, s, err)))
        return rc;
    pthread_mutex_lock(&c->mu);
    /* a stop ends the acquisition, not the exposure in flight: wait for it to let go */
    while (c->busy && !c->acquiring)
        pthread_cond_wait(&c->cv, &c->mu);
    if (c->acquiring) {
        pthread_mutex_unlock(&c->mu);
        return fesla_fail(err, FESLA_E_BUSY, "%s: configure: acquiring; stop first", c->d.name);
    }
    rc = apply_settings(c, s, err); /* under mu: the thread cannot start an exposure meanwhile */
    pthread_mutex_unlock(&c->mu);
    return rc;
}

static int camera_start(struct fesla_camera *cam, int64_t frames, struct fesla_derr *err)
{
    struct sim_camera *c = CM(cam);
    int rc = sim_check(&c->d, err);
    if (rc)
        return rc;
    if (frames < 0)
        return fesla_fail(err, FESLA_E_INVALID, "%s: start: frames must be >= 0 (got %lld)",
                          c->d.name, (long long)frames);
    pthread_mutex_lock(&c->mu);
    if (c->acquiring) {
        pthread_mutex_unlock(&c->mu);
        return fesla_fail(err, FESLA_E_BUSY, "%s: start: already acquiring", c->d.name);
    }
    drain(c);
    c->gen++;
    c->target = frames;
    c->k = 0;
    c->triggers = 0;
    c->overrun = false;
    c->read_any = false;
    c->t_acq = now_ns();
    c->acquiring = true;
    pthread_cond_broadcast(&c->cv);
    pthread_mutex_unlock(&c->mu);
    return FESLA_OK;
}

static int camera_stop(struct fesla_camera *cam, struct fesla_derr *err)
{
    struct sim_camera *c = CM(cam);
    int rc = sim_check(&c->d, err);
    camera_safe(cam);
    return rc;
}

static int camera_trigger(struct fesla_camera *cam, struct fesla_derr *err)
{
    struct sim_camera *c = CM(cam);
    int rc = sim_check(&c->d, err);
    if (rc)
        return rc;
    pthread_mutex_lock(&c->mu);
    if (!c->acquiring || c->set.trigger != FESLA_TRIGGER_SOFTWARE)
        rc = fesla_fail(err, FESLA_E_STATE, "%s: trigger: not acquiring with a software trigger",
                        c->d.name);
    else
        c->triggers++;
    pthread_cond_broadcast(&c->cv);
    pthread_mutex_unlock(&c->mu);
    return rc;
}

static int camera_read_frame(struct fesla_camera *cam, struct fesla_frame *f, int timeout_ms,
                             struct fesla_derr *err)
{
    struct sim_camera *c = CM(cam);
    int rc = sim_check(&c->d, err);
    if (rc)
        return rc;
    int64_t until = now_ns() + (int64_t)timeout_ms * 1000000;
    struct timespec ts = {until / 1000000000, until % 1000000000};
    pthread_mutex_lock(&c->mu);
    while (c->count == 0 && (c->acquiring || c->triggers) && now_ns() < until)
        pthread_cond_timedwait(&c->cv, &c->mu, &ts);
    if (c->count == 0) {
        bool acq = c->acquiring;
        pthread_mutex_unlock(&c->mu);
        return acq ? fesla_fail(err, FESLA_E_TIMEOUT, "%s: no frame within %d ms", c->d.name, timeout_ms)
                   : fesla_fail(err, FESLA_E_STATE, "%s: not acquiring", c->d.name);
    }
    struct slot *s = &c->ring[c->head];
    size_t n = (size_t)s->meta.width * s->meta.height;
    if (f->capacity < n) {
        pthread_mutex_unlock(&c->mu);
        return fesla_fail(err, FESLA_E_INVALID, "%s: read_frame: buffer holds %zu pixels, frame has %zu",
                          c->d.name, f->capacity, n);
    }
    uint16_t *px = f->pixels;
    size_t cap = f->capacity;
    *f = s->meta;
    f->pixels = px;
    f->capacity = cap;
    memcpy(px, s->px, n * sizeof *px);
    free(s->px);
    c->head = (c->head + 1) % c->nring;
    c->count--;
    bool gap = c->overrun || (c->read_any ? f->index != c->last_index + 1 : f->index != 0);
    c->overrun = false;
    uint64_t prev = c->last_index;
    bool first = !c->read_any;
    c->last_index = f->index;
    c->read_any = true;
    pthread_mutex_unlock(&c->mu);
    if (gap)
        return fesla_fail(err, FESLA_E_OVERRUN, "%s: frames dropped before frame %llu (after %s%llu)",
                          c->d.name, (unsigned long long)f->index, first ? "start, " : "",
                          first ? 0ull : (unsigned long long)prev);
    return FESLA_OK;
}

static const struct fesla_camera_ops camera_ops = {
    .version = FESLA_CAMERA_OPS_VERSION,
    .destroy = camera_destroy,
    .safe = camera_safe,
    .info = camera_info,
    .configure = camera_configure,
    .start = camera_start,
    .stop = camera_stop,
    .trigger = camera_trigger,
    .read_frame = camera_read_frame,
};

static int camera_create(const struct fesla_host *host, const char *name,
                         const struct fesla_options *opts, void **out, struct fesla_derr *err)
{
    (void)host;
    struct sim_camera *c = calloc(1, sizeof *c);
    if (!c)
        return fesla_fail(err, FESLA_E_NOMEM, "%s: out of memory", name);
    int rc = fesla_options_parse(camera_spec, opts, &c->o, name, err);
    if (rc) {
        free(c);
        return rc;
    }
    if ((rc = sim_dev_init(&c->d, name, &c->o.c, err))) {
        free(c);
        return rc;
    }
    c->base.ops = &camera_ops;
    pthread_mutex_init(&c->mu, NULL);
    pthread_condattr_t ca;
    pthread_condattr_init(&ca);
    pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
    pthread_cond_init(&c->cv, &ca);
    pthread_condattr_destroy(&ca);
    c->rng = (uint64_t)c->o.seed * 0x9e3779b97f4a7c15ull + 1;
    c->nring = (int)c->o.ring;
    c->ring = calloc(c->nring, sizeof *c->ring);
    fesla_twin_error te = {"", "", ""};
    struct specimen_twin_opts to;
    specimen_twin_opts_default(&to);
    to.posterior = c->o.twin;
    to.M_anterior = c->o.twin_M_anterior;
    to.grid.n_polar = (int)c->o.twin_n_polar, to.grid.n_azimuth = (int)c->o.twin_n_azimuth;
    to.grid.dt = c->o.twin_dt, to.grid.stochastic = c->o.twin_stochastic;
    to.y0_posterior = c->o.twin_y0_um, to.y0_anterior = -c->o.twin_y0_um;
    to.warmup_s = c->o.twin_warmup_s;
    c->spec = specimen_new(c->o.specimen, c->o.flat_rate / (c->o.pixel_um * c->o.pixel_um),
                           (uint64_t)c->o.seed, &to, &te);
    c->t0_ns = now_ns(); /* the specimen's t = 0: made (and warmed up) now */
    if (!c->spec && te.field[0]) {
        rc = fesla_fail(err, FESLA_E_INVALID, "%s: twin_%s%s: %s (got %s)", name, te.field,
                        strcmp(te.field, "y0") ? "" : "_um", te.problem, te.value);
        free(c->ring);
        pthread_mutex_destroy(&c->mu), pthread_cond_destroy(&c->cv);
        sim_dev_fini(&c->d);
        free(c);
        return rc;
    }
    struct fesla_camera_settings s = {c->o.exposure_ms * 1e-3, c->o.interval_ms * 1e-3,
                                      {0, 0, (int)c->o.width, (int)c->o.height}, 1, c->o.em_gain,
                                      c->o.trigger};
    if (!c->ring || !c->spec || (rc = check_settings(c, &s, err)) || (rc = apply_settings(c, &s, err)) ||
        pthread_create(&c->thread, NULL, camera_thread, c)) {
        if (!rc)
            rc = fesla_fail(err, FESLA_E_NOMEM, "%s: cannot set up the camera", name);
        free(c->ring), free(c->lam), specimen_free(c->spec), emccd_free(&c->em);
        sim_dev_fini(&c->d);
        free(c);
        return rc;
    }
    c->thread_up = true;
    *out = c;
    return FESLA_OK;
}

const struct fesla_factory sim_camera_factory = {
    .version = FESLA_FACTORY_VERSION,
    .kind = FESLA_KIND_CAMERA,
    .description = "512x512 EM-CCD imaging a synthetic embryo, with EM-CCD noise",
    .options = camera_spec,
    .create = camera_create,
};
