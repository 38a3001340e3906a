/* aravis.c — GenICam cameras (GigE Vision, USB3 Vision) through libaravis: the aravis module.
 *
 * Settings map onto the standard features (SFNC): BinningHorizontal/Vertical, then the region
 * (Width, Height, OffsetX/Y, in binned pixels), ExposureTime, Gain, AcquisitionFrameRate for
 * the internal trigger or TriggerMode On + TriggerSource Software for the software trigger, and
 * PixelFormat Mono16 (or Mono12/Mono10, which share its 16-bit container; Mono8 is widened).
 * What the camera actually took is read back: cameras round exposures and rates to their own
 * steps, and a frame reports the exposure it got. em_gain is a linear factor, so with a gain in
 * dB (the SFNC unit) it becomes 20 log10(em_gain).
 *
 * Frames arrive on aravis's stream thread into `buffers` preallocated buffers; read_frame pops
 * one, copies it out and gives the buffer back, so a slow host makes the camera drop, and the
 * frame id gap says so. GigE frame ids are 16 bits and skip 0; they are unwrapped here. The
 * device clock gives t_camera_s; CLOCK_MONOTONIC exposure starts are estimated from the host's
 * arrival time minus exposure and readout. A camera that stops answering its heartbeat
 * (aravis's control-lost signal) is FESLA_E_LOST on the next call.
 *
 * Threads: the daemon's camera thread calls everything but safe(), which may come from the
 * control thread; mu serialises them. aravis's own stream thread only touches the buffers.
 */
#include "fesla-driver.h"
#include "fesla-driver-util.h"

#include <arv.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

struct arv_opts {
    char device[FESLA_OPT_STRLEN];
    double pixel_um, readout_s;
    int64_t buffers, packet_size;
    int gain_db;
};

#define O(f) offsetof(struct arv_opts, f)
static const struct fesla_option_spec arv_spec[] = {
    {"device", FESLA_OPT_STRING, O(device), "", 0, 0, NULL,
     "the camera: its aravis id (Vendor-Model-Serial), its IP address, or empty for the first"},
    {"pixel_um", FESLA_OPT_DOUBLE, O(pixel_um), "0.1", 1e-3, 100, NULL,
     "pixel size in the sample plane (sensor pixel / magnification: the camera cannot know it)"},
    {"readout_s", FESLA_OPT_DOUBLE, O(readout_s), "0", 0, 10, NULL,
     "full-frame readout time (the data sheet), used to date exposures on the host clock"},
    {"buffers", FESLA_OPT_INT, O(buffers), "16", 2, 1024, NULL, "frames the stream can hold"},
    {"packet_size", FESLA_OPT_INT, O(packet_size), "0", 0, 65536, NULL,
     "GigE Vision: the stream packet size in bytes (0: negotiate the largest that works)"},
    {"gain_db", FESLA_OPT_BOOL, O(gain_db), "true", 0, 0, NULL,
     "the camera's Gain is in dB (SFNC); false: a linear factor"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};
#undef O

struct acam {
    struct fesla_camera base;
    struct arv_opts o;
    char name[64];
    ArvCamera *cam;
    ArvStream *stream;
    pthread_mutex_t mu;
    atomic_int lost;
    gulong lost_handler;
    struct fesla_camera_settings set;
    ArvPixelFormat format;
    int sensor_w, sensor_h, max_binning;
    double min_exposure_s, gain_min, gain_max;
    bool acquiring;
    int64_t target, delivered;
    bool have_first;
    uint64_t first_ts, last_raw, index;
};

#define AC(c) ((struct acam *)(c))

/* A GError as a typed failure; the error is freed. */
static int gfail(struct acam *a, struct fesla_derr *e, GError *g, int code, const char *what)
{
    if (atomic_load(&a->lost))
        code = FESLA_E_LOST;
    int rc = fesla_fail(e, code, "%s: %s: %s", a->name, what, g ? g->message : "failed");
    g_clear_error(&g);
    return rc;
}

static void on_control_lost(ArvDevice *d, gpointer data)
{
    (void)d;
    atomic_store(&AC(data)->lost, 1);
}

static int check_lost(struct acam *a, struct fesla_derr *e)
{
    if (atomic_load(&a->lost))
        return fesla_fail(e, FESLA_E_LOST, "%s: the camera stopped answering (control lost)", a->name);
    return FESLA_OK;
}

/* Stop and drop the stream; mu held. */
static void stop_locked(struct acam *a)
{
    if (a->acquiring)
        arv_camera_stop_acquisition(a->cam, NULL);
    a->acquiring = false;
    if (a->stream) {
        arv_stream_set_emit_signals(a->stream, FALSE);
        g_clear_object(&a->stream);
    }
}

static void acam_safe(struct fesla_camera *c)
{
    struct acam *a = AC(c);
    pthread_mutex_lock(&a->mu);
    stop_locked(a);
    pthread_mutex_unlock(&a->mu);
}

static void acam_destroy(struct fesla_camera *c)
{
    struct acam *a = AC(c);
    acam_safe(c);
    if (a->lost_handler)
        g_signal_handler_disconnect(arv_camera_get_device(a->cam), a->lost_handler);
    g_clear_object(&a->cam);
    pthread_mutex_destroy(&a->mu);
    free(a);
}

static int acam_info(struct fesla_camera *c, struct fesla_camera_info *o, struct fesla_derr *e)
{
    struct acam *a = AC(c);
    int rc = check_lost(a, e);
    if (rc)
        return rc;
    o->sensor_width = a->sensor_w;
    o->sensor_height = a->sensor_h;
    o->pixel_um = a->o.pixel_um;
    o->min_exposure_s = a->min_exposure_s;
    o->readout_s = a->o.readout_s;
    o->max_em_gain = a->o.gain_db ? pow(10, a->gain_max / 20) : fmax(a->gain_max, 1);
    return FESLA_OK;
}

static double gain_value(const struct acam *a, double em_gain)
{
    return a->o.gain_db ? 20 * log10(em_gain) : em_gain;
}

static int check_settings(struct acam *a, const struct fesla_camera_settings *s, struct fesla_derr *e)
{
    const char *n = a->name;
    if (!(s->exposure_s >= a->min_exposure_s && s->exposure_s <= 100))
        return fesla_fail(e, FESLA_E_INVALID, "%s: exposure_s: must be in [%g, 100] (got %g)", n,
                          a->min_exposure_s, s->exposure_s);
    if (s->binning < 1 || s->binning > a->max_binning)
        return fesla_fail(e, FESLA_E_INVALID, "%s: binning: must be in [1, %d] (got %d)", n,
                          a->max_binning, s->binning);
    if (s->roi[0] < 0 || s->roi[1] < 0 || s->roi[2] < s->binning || s->roi[3] < s->binning ||
        s->roi[0] + s->roi[2] > a->sensor_w || s->roi[1] + s->roi[3] > a->sensor_h)
        return fesla_fail(e, FESLA_E_INVALID, "%s: roi: [%d, %d, %d, %d] is not inside the %dx%d sensor", n,
                          s->roi[0], s->roi[1], s->roi[2], s->roi[3], a->sensor_w, a->sensor_h);
    if (s->roi[0] % s->binning || s->roi[1] % s->binning || s->roi[2] % s->binning ||
        s->roi[3] % s->binning)
        return fesla_fail(e, FESLA_E_INVALID, "%s: roi: [%d, %d, %d, %d] is not a multiple of binning %d", n,
                          s->roi[0], s->roi[1], s->roi[2], s->roi[3], s->binning);
    double g = s->em_gain >= 1 ? gain_value(a, s->em_gain) : -1;
    if (!(s->em_gain >= 1) || g > a->gain_max * (1 + 1e-9) + 1e-12)
        return fesla_fail(e, FESLA_E_INVALID, "%s: em_gain: must be in [1, %g] (got %g)", n,
                          a->o.gain_db ? pow(10, a->gain_max / 20) : a->gain_max, s->em_gain);
    if (s->trigger != FESLA_TRIGGER_INTERNAL && s->trigger != FESLA_TRIGGER_SOFTWARE)
        return fesla_fail(e, FESLA_E_INVALID, "%s: trigger: must be internal or software (got %d)", n,
                          s->trigger);
    if (s->trigger == FESLA_TRIGGER_INTERNAL && !(s->interval_s >= s->exposure_s * 0.999999))
        return fesla_fail(e, FESLA_E_INVALID, "%s: interval_s: must be at least the exposure, %g s (got %g)",
                          n, s->exposure_s, s->interval_s);
    return FESLA_OK;
}

static const char *format_name(ArvPixelFormat f)
{
    return f == ARV_PIXEL_FORMAT_MONO_16   ? "Mono16"
           : f == ARV_PIXEL_FORMAT_MONO_12 ? "Mono12"
           : f == ARV_PIXEL_FORMAT_MONO_10 ? "Mono10"
                                           : "Mono8 (widened to 16 bits)";
}

/* The deepest 16-bit-container mono format the camera has, else Mono8. */
static int pick_format(struct acam *a, struct fesla_derr *e)
{
    static const ArvPixelFormat prefer[] = {ARV_PIXEL_FORMAT_MONO_16, ARV_PIXEL_FORMAT_MONO_12,
                                            ARV_PIXEL_FORMAT_MONO_10, ARV_PIXEL_FORMAT_MONO_8};
    guint n = 0;
    GError *g = NULL;
    gint64 *have = arv_camera_dup_available_pixel_formats(a->cam, &n, &g);
    if (!have)
        return gfail(a, e, g, FESLA_E_PROTOCOL, "PixelFormat");
    for (size_t k = 0; k < sizeof prefer / sizeof *prefer; k++)
        for (guint i = 0; i < n; i++)
            if ((ArvPixelFormat)have[i] == prefer[k]) {
                a->format = prefer[k];
                g_free(have);
                return FESLA_OK;
            }
    g_free(have);
    return fesla_fail(e, FESLA_E_UNSUPPORTED, "%s: PixelFormat: no Mono16, Mono12, Mono10 or Mono8", a->name);
}

static int acam_configure(struct fesla_camera *c, const struct fesla_camera_settings *s, struct fesla_derr *e)
{
    struct acam *a = AC(c);
    int rc = check_lost(a, e);
    if (rc || (rc = check_settings(a, s, e)))
        return rc;
    pthread_mutex_lock(&a->mu);
    if (a->acquiring) {
        pthread_mutex_unlock(&a->mu);
        return fesla_fail(e, FESLA_E_BUSY, "%s: configure: acquiring; stop first", a->name);
    }
    GError *g = NULL;
    ArvCamera *k = a->cam;
    const char *what = "PixelFormat";
    int b = s->binning;
    /* binning first: the region is in binned pixels, and its limits follow the binning */
    if (arv_camera_set_pixel_format(k, a->format, &g), !g) {
        what = "Binning";
        if (arv_camera_is_binning_available(k, NULL) || b != 1)
            arv_camera_set_binning(k, b, b, &g);
    }
    if (!g) {
        what = "region";
        arv_camera_set_region(k, 0, 0, s->roi[2] / b, s->roi[3] / b, &g);
        if (!g)
            arv_camera_set_region(k, s->roi[0] / b, s->roi[1] / b, s->roi[2] / b, s->roi[3] / b, &g);
    }
    if (!g)
        what = "ExposureTime", arv_camera_set_exposure_time(k, s->exposure_s * 1e6, &g);
    if (!g && arv_camera_is_gain_available(k, NULL))
        what = "Gain", arv_camera_set_gain(k, gain_value(a, s->em_gain), &g);
    else if (!g && s->em_gain != 1)
        rc = fesla_fail(e, FESLA_E_UNSUPPORTED, "%s: em_gain: the camera has no Gain (got %g)", a->name, s->em_gain);
    if (!g && !rc && s->trigger == FESLA_TRIGGER_SOFTWARE) {
        what = "TriggerSource Software";
        if (arv_camera_is_software_trigger_supported(k, NULL))
            arv_camera_set_trigger(k, "Software", &g);
        else
            rc = fesla_fail(e, FESLA_E_UNSUPPORTED, "%s: trigger: the camera has no software trigger", a->name);
    } else if (!g && !rc) {
        what = "TriggerMode Off";
        arv_camera_clear_triggers(k, &g);
        if (!g && arv_camera_is_frame_rate_available(k, NULL))
            what = "AcquisitionFrameRate", arv_camera_set_frame_rate(k, 1 / s->interval_s, &g);
    }
    gint x = 0, y = 0, w = 0, h = 0;
    if (!g && !rc)
        what = "region", arv_camera_get_region(k, &x, &y, &w, &h, &g);
    if (!g && !rc && (x * b != s->roi[0] || y * b != s->roi[1] || w * b != s->roi[2] || h * b != s->roi[3]))
        rc = fesla_fail(e, FESLA_E_INVALID, "%s: roi: the camera took [%d, %d, %d, %d] for [%d, %d, %d, %d] "
                        "(its region steps)", a->name, x * b, y * b, w * b, h * b, s->roi[0], s->roi[1],
                        s->roi[2], s->roi[3]);
    if (g)
        rc = gfail(a, e, g, FESLA_E_INVALID, what);
    if (!rc) {
        a->set = *s;
        a->set.exposure_s = arv_camera_get_exposure_time(k, NULL) * 1e-6;
    }
    pthread_mutex_unlock(&a->mu);
    return rc;
}

static int acam_start(struct fesla_camera *c, int64_t frames, struct fesla_derr *e)
{
    struct acam *a = AC(c);
    int rc = check_lost(a, e);
    if (rc)
        return rc;
    if (frames < 0)
        return fesla_fail(e, FESLA_E_INVALID, "%s: start: frames must be >= 0 (got %lld)", a->name,
                          (long long)frames);
    pthread_mutex_lock(&a->mu);
    if (a->acquiring) {
        pthread_mutex_unlock(&a->mu);
        return fesla_fail(e, FESLA_E_BUSY, "%s: start: already acquiring", a->name);
    }
    GError *g = NULL;
    const char *what = "stream";
    if (ARV_IS_GV_DEVICE(arv_camera_get_device(a->cam))) {
        if (a->o.packet_size > 0)
            arv_camera_gv_set_packet_size(a->cam, (int)a->o.packet_size, &g);
        else
            arv_camera_gv_auto_packet_size(a->cam, &g);
        what = "GevSCPSPacketSize";
    }
    if (!g)
        what = "stream", a->stream = arv_camera_create_stream(a->cam, NULL, NULL, &g);
    guint payload = 0;
    if (!g)
        what = "PayloadSize", payload = arv_camera_get_payload(a->cam, &g);
    for (int64_t i = 0; !g && i < a->o.buffers; i++)
        arv_stream_push_buffer(a->stream, arv_buffer_new(payload, NULL));
    if (!g)
        what = "AcquisitionMode", arv_camera_set_acquisition_mode(a->cam, ARV_ACQUISITION_MODE_CONTINUOUS, &g);
    if (!g)
        what = "AcquisitionStart", arv_camera_start_acquisition(a->cam, &g);
    if (g) {
        rc = gfail(a, e, g, FESLA_E_IO, what);
        g_clear_object(&a->stream);
    } else {
        a->acquiring = true;
        a->target = frames;
        a->delivered = 0;
        a->have_first = false;
    }
    pthread_mutex_unlock(&a->mu);
    return rc;
}

static int acam_stop(struct fesla_camera *c, struct fesla_derr *e)
{
    acam_safe(c);
    return check_lost(AC(c), e);
}

static int acam_trigger(struct fesla_camera *c, struct fesla_derr *e)
{
    struct acam *a = AC(c);
    int rc = check_lost(a, e);
    if (rc)
        return rc;
    pthread_mutex_lock(&a->mu);
    GError *g = NULL;
    if (!a->acquiring || a->set.trigger != FESLA_TRIGGER_SOFTWARE)
        rc = fesla_fail(e, FESLA_E_STATE, "%s: trigger: not acquiring with a software trigger", a->name);
    else if (arv_camera_software_trigger(a->cam, &g), g)
        rc = gfail(a, e, g, FESLA_E_IO, "TriggerSoftware");
    pthread_mutex_unlock(&a->mu);
    return rc;
}

/* 16-bit GVSP frame ids count 1..65535 and wrap past 0; USB3 ids are 64-bit. */
static uint64_t unwrap(struct acam *a, guint64 raw)
{
    if (!a->have_first)
        return 0;
    uint64_t step = raw >= a->last_raw ? raw - a->last_raw : raw + 65535 - a->last_raw;
    return a->index + step;
}

static int acam_read_frame(struct fesla_camera *c, struct fesla_frame *f, int timeout_ms, struct fesla_derr *e)
{
    struct acam *a = AC(c);
    int rc = check_lost(a, e);
    if (rc)
        return rc;
    pthread_mutex_lock(&a->mu);
    if (!a->acquiring || (a->target > 0 && a->delivered >= a->target)) {
        pthread_mutex_unlock(&a->mu);
        return fesla_fail(e, FESLA_E_STATE, "%s: not acquiring", a->name);
    }
    ArvStream *st = g_object_ref(a->stream);
    pthread_mutex_unlock(&a->mu);
    /* popping needs no lock: safe() only drops our reference, and the buffers are ours */
    int64_t until = fesla_now_ns() + (int64_t)timeout_ms * 1000000;
    ArvBuffer *buf = NULL;
    int failed = 0;
    for (;;) {
        int64_t left_us = (until - fesla_now_ns()) / 1000;
        buf = left_us > 0 ? arv_stream_timeout_pop_buffer(st, (guint64)left_us) : NULL;
        if (!buf || arv_buffer_get_status(buf) == ARV_BUFFER_STATUS_SUCCESS)
            break;
        failed++; /* incomplete frames (lost packets): given back, counted by the id gap */
        arv_stream_push_buffer(st, buf);
    }
    if (!buf) {
        g_object_unref(st);
        if ((rc = check_lost(a, e)))
            return rc;
        return fesla_fail(e, FESLA_E_TIMEOUT, "%s: no frame within %d ms%s", a->name, timeout_ms,
                          failed ? " (only incomplete ones)" : "");
    }
    int w = arv_buffer_get_image_width(buf), h = arv_buffer_get_image_height(buf);
    size_t n = (size_t)w * (size_t)h, size = 0;
    const void *data = arv_buffer_get_data(buf, &size);
    ArvPixelFormat pf = arv_buffer_get_image_pixel_format(buf);
    size_t bpp = pf == ARV_PIXEL_FORMAT_MONO_8 ? 1 : 2;
    if (f->capacity < n || size < n * bpp || (pf != a->format)) {
        arv_stream_push_buffer(st, buf);
        g_object_unref(st);
        if (pf != a->format)
            return fesla_fail(e, FESLA_E_PROTOCOL, "%s: a frame in pixel format 0x%08x, not the configured one",
                              a->name, (unsigned)pf);
        return fesla_fail(e, FESLA_E_INVALID, "%s: read_frame: buffer holds %zu pixels, frame has %zu (%zu bytes)",
                          a->name, f->capacity, n, size);
    }
    if (bpp == 2)
        memcpy(f->pixels, data, n * 2);
    else
        for (size_t i = 0; i < n; i++)
            f->pixels[i] = (uint16_t)(((const uint8_t *)data)[i] << 8);
    guint64 raw = arv_buffer_get_frame_id(buf), ts = arv_buffer_get_timestamp(buf);
    gint64 sys = arv_buffer_get_system_timestamp(buf); /* the host's real-time clock, ns */
    arv_stream_push_buffer(st, buf);
    g_object_unref(st);

    pthread_mutex_lock(&a->mu);
    uint64_t index = unwrap(a, raw), expected = a->have_first ? a->index + 1 : 0;
    if (!a->have_first)
        a->first_ts = ts;
    a->have_first = true;
    a->last_raw = raw, a->index = index;
    a->delivered++;
    double exposure = a->set.exposure_s, readout = a->o.readout_s * a->set.roi[3] / a->sensor_h;
    pthread_mutex_unlock(&a->mu);

    struct timespec rt;
    clock_gettime(CLOCK_REALTIME, &rt);
    int64_t age = (int64_t)rt.tv_sec * 1000000000 + rt.tv_nsec - sys;
    f->width = w, f->height = h;
    f->index = index;
    f->t_camera_s = (double)(ts - a->first_ts) * 1e-9;
    f->t_start_ns = fesla_now_ns() - age - (int64_t)((exposure + readout) * 1e9);
    f->exposure_s = exposure;
    f->stage_um[0] = f->stage_um[1] = f->stage_um[2] = NAN;
    if (index != expected)
        return fesla_fail(e, FESLA_E_OVERRUN, "%s: frames dropped before frame %llu (expected %llu)", a->name,
                          (unsigned long long)index, (unsigned long long)expected);
    return FESLA_OK;
}

static const struct fesla_camera_ops acam_ops = {
    .version = FESLA_CAMERA_OPS_VERSION,
    .destroy = acam_destroy,
    .safe = acam_safe,
    .info = acam_info,
    .configure = acam_configure,
    .start = acam_start,
    .stop = acam_stop,
    .trigger = acam_trigger,
    .read_frame = acam_read_frame,
};

static int acam_create(const struct fesla_host *host, const char *name, const struct fesla_options *opts,
                       void **out, struct fesla_derr *e)
{
    (void)host;
    struct acam *a = calloc(1, sizeof *a);
    if (!a)
        return fesla_fail(e, FESLA_E_NOMEM, "%s: out of memory", name);
    snprintf(a->name, sizeof a->name, "%s", name);
    int rc = fesla_options_parse(arv_spec, opts, &a->o, name, e);
    if (rc) {
        free(a);
        return rc;
    }
    a->base.ops = &acam_ops;
    pthread_mutex_init(&a->mu, NULL);
    GError *g = NULL;
    a->cam = arv_camera_new(a->o.device[0] ? a->o.device : NULL, &g);
    if (!a->cam) {
        rc = fesla_fail(e, FESLA_E_LOST, "%s: device: no GenICam camera \"%s\" (%s)", name,
                        a->o.device[0] ? a->o.device : "(the first one)", g ? g->message : "not found");
        g_clear_error(&g);
        pthread_mutex_destroy(&a->mu);
        free(a);
        return rc;
    }
    a->lost_handler = g_signal_connect(arv_camera_get_device(a->cam), "control-lost",
                                       G_CALLBACK(on_control_lost), a);
    const char *what = "SensorWidth/Height";
    arv_camera_get_sensor_size(a->cam, &a->sensor_w, &a->sensor_h, &g);
    gint bmin = 1, bmax = 1;
    if (!g && arv_camera_is_binning_available(a->cam, NULL))
        what = "BinningHorizontal", arv_camera_get_x_binning_bounds(a->cam, &bmin, &bmax, &g);
    a->max_binning = bmax > 0 ? bmax : 1;
    double emin = 0, emax = 0;
    if (!g)
        what = "ExposureTime", arv_camera_get_exposure_time_bounds(a->cam, &emin, &emax, &g);
    a->min_exposure_s = fmax(emin * 1e-6, 1e-6);
    a->gain_min = a->gain_max = a->o.gain_db ? 0 : 1;
    if (!g && arv_camera_is_gain_available(a->cam, NULL))
        what = "Gain", arv_camera_get_gain_bounds(a->cam, &a->gain_min, &a->gain_max, &g);
    if (g)
        rc = gfail(a, e, g, FESLA_E_PROTOCOL, what);
    if (!rc)
        rc = pick_format(a, e);
    /* start from a known state: the whole sensor, 100 ms, no gain, internal trigger */
    struct fesla_camera_settings s = {0.1, 0.1, {0, 0, a->sensor_w, a->sensor_h}, 1, 1, FESLA_TRIGGER_INTERNAL};
    if (!rc)
        rc = acam_configure(&a->base, &s, e);
    if (rc) {
        acam_destroy(&a->base);
        return rc;
    }
    if (host && host->log) {
        char msg[256];
        snprintf(msg, sizeof msg, "%s %s %s, %dx%d, %s", arv_camera_get_vendor_name(a->cam, NULL),
                 arv_camera_get_model_name(a->cam, NULL), arv_camera_get_device_serial_number(a->cam, NULL),
                 a->sensor_w, a->sensor_h, format_name(a->format));
        host->log(host->data, FESLA_LOG_INFO, name, msg);
    }
    *out = a;
    return FESLA_OK;
}

static const struct fesla_factory acam_factory = {
    .version = FESLA_FACTORY_VERSION,
    .kind = FESLA_KIND_CAMERA,
    .description = "a GenICam camera (GigE Vision, USB3 Vision) through aravis: ROI, binning, exposure, "
                   "gain, internal or software trigger, Mono16",
    .options = arv_spec,
    .create = acam_create,
};

static const struct fesla_factory *const factories[] = {&acam_factory};

static const struct fesla_module module = {
    .abi_version = FESLA_DRIVER_ABI_VERSION,
    .size = sizeof(struct fesla_module),
    .name = "aravis",
    .description = "GenICam cameras through libaravis",
    .nfactories = 1,
    .factories = factories,
};

__attribute__((visibility("default"))) const struct fesla_module *fesla_driver_entry(void)
{
    return &module;
}
