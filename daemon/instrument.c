/* instrument.c — creating the configured devices and making them safe. */
#include "instrument.h"

#include "fesla-driver-util.h"
#include "log.h"

#include <stdio.h>
#include <string.h>

static const char *const SECTION[4] = {"stage", "shutter", "gate", "camera"};
static const uint32_t KIND[4] = {FESLA_KIND_STAGE, FESLA_KIND_SHUTTER, FESLA_KIND_GATE,
                                 FESLA_KIND_CAMERA};

static void host_log(void *data, int level, const char *device, const char *message)
{
    (void)data;
    static const int map[] = {LOG_ERR, LOG_WARNING, LOG_INFO, LOG_DEBUG};
    logf_(level >= 0 && level <= 3 ? map[level] : LOG_INFO, "%s: %s", device, message);
}

static struct fesla_loader *load(const char *plugin_dir, char *err, size_t n)
{
    struct fesla_loader *l = fesla_loader_new();
    struct fesla_derr de = {0, ""};
    if (!l || fesla_loader_scan(l, plugin_dir, &de) < 0) {
        snprintf(err, n, "plugin_dir %s: %s", plugin_dir, l ? de.message : "out of memory");
        fesla_loader_free(l);
        return NULL;
    }
    for (size_t i = 0; i < fesla_loader_failures(l); i++)
        log_warn("%s", fesla_loader_failure(l, i));
    return l;
}

const char *device_message(const char *device, const char *message)
{
    size_t n = strlen(device);
    while (!strncmp(message, device, n) && !strncmp(message + n, ": ", 2))
        message += n + 2;
    return message;
}

int instrument_check(const struct config *c, const char *plugin_dir, char *err, size_t n)
{
    struct fesla_loader *l = load(plugin_dir, err, n);
    if (!l)
        return -1;
    int rc = 0;
    for (int i = 0; i < 4 && !rc; i++) {
        const char *drv = config_get(c, SECTION[i], "driver");
        if (!drv)
            continue;
        struct fesla_option opts[64];
        struct fesla_options o = {config_device_options(c, SECTION[i], opts, 64), opts};
        struct fesla_derr de;
        if (fesla_loader_check_options(l, drv, KIND[i], SECTION[i], &o, &de))
            rc = config_option_error(c, SECTION[i], de.message, err, n);
    }
    fesla_loader_free(l);
    return rc;
}

int instrument_open(struct instrument *in, const struct config *c, const char *plugin_dir,
                    char *err, size_t n)
{
    memset(in, 0, sizeof *in);
    in->host = (struct fesla_host){FESLA_HOST_VERSION, in, host_log};
    if (!(in->loader = load(plugin_dir, err, n)))
        return -1;
    void **dev[4] = {(void **)&in->stage, (void **)&in->shutter, (void **)&in->gate,
                     (void **)&in->camera};
    for (int i = 0; i < 4; i++) {
        const char *drv = config_get(c, SECTION[i], "driver");
        if (!drv)
            continue;
        snprintf(in->driver[i], sizeof in->driver[i], "%s", drv);
        struct fesla_option opts[64];
        struct fesla_options o = {config_device_options(c, SECTION[i], opts, 64), opts};
        struct fesla_derr de = {0, ""};
        if (fesla_loader_create(in->loader, drv, KIND[i], &in->host, SECTION[i], &o, dev[i], &de)) {
            snprintf(err, n, "[%s] %s", SECTION[i], de.message);
            instrument_close(in);
            return -1;
        }
    }
    /* what planning needs to know, asked once; the motion thread owns the devices after this */
    struct fesla_derr de = {0, ""};
    if (in->stage->ops->limits(in->stage, &in->limits, &de) ||
        in->gate->ops->status(in->gate, &in->gate_info, &de) ||
        in->shutter->ops->status(in->shutter, &in->shutter_info, &de) ||
        (in->camera && in->camera->ops->info(in->camera, &in->camera_info, &de))) {
        snprintf(err, n, "device: %s", de.message);
        instrument_close(in);
        return -1;
    }
    instrument_safe(in);
    log_info("instrument: stage %s (%.0f Hz servo), shutter %s, gate %s (%.0f Hz%s), camera %s",
             in->driver[0], in->limits.servo_rate_hz, in->driver[1], in->driver[2],
             in->gate_info.rep_rate_hz, in->gate_info.external ? ", line-gated" : "",
             in->camera ? in->driver[3] : "none");
    return 0;
}

void instrument_beam_safe(struct instrument *in)
{
    if (in->gate)
        in->gate->ops->safe(in->gate);
    if (in->shutter)
        in->shutter->ops->safe(in->shutter);
}

void instrument_safe(struct instrument *in)
{
    instrument_beam_safe(in);
    if (in->stage)
        in->stage->ops->safe(in->stage);
    if (in->camera)
        in->camera->ops->safe(in->camera);
}

int instrument_make_safe(const struct config *c, const char *plugin_dir, char *err, size_t n)
{
    struct fesla_loader *l = load(plugin_dir, err, n);
    if (!l)
        return 3;
    static const int order[] = {1, 2, 0}; /* shutter, gate, stage */
    struct fesla_host host = {FESLA_HOST_VERSION, NULL, host_log};
    int failed = 0;
    for (int k = 0; k < 3; k++) {
        int i = order[k];
        const char *drv = config_get(c, SECTION[i], "driver");
        if (!drv)
            continue;
        struct fesla_option opts[64];
        struct fesla_options o = {config_device_options(c, SECTION[i], opts, 64), opts};
        struct fesla_derr de = {0, ""};
        void *dev = NULL;
        if (fesla_loader_create(l, drv, KIND[i], &host, SECTION[i], &o, &dev, &de)) {
            log_error("[%s] not made safe: %s", SECTION[i], de.message);
            if (!failed++)
                snprintf(err, n, "[%s] %s", SECTION[i], de.message);
            continue;
        }
        if (i == 1) {
            struct fesla_shutter *s = dev;
            s->ops->safe(s), s->ops->destroy(s);
        } else if (i == 2) {
            struct fesla_gate *g = dev;
            g->ops->safe(g), g->ops->destroy(g);
        } else {
            struct fesla_stage *s = dev;
            s->ops->safe(s), s->ops->destroy(s);
        }
        log_info("[%s] %s: made safe", SECTION[i], drv);
    }
    fesla_loader_free(l);
    return failed;
}

void instrument_close(struct instrument *in)
{
    instrument_safe(in);
    if (in->camera)
        in->camera->ops->destroy(in->camera);
    if (in->gate)
        in->gate->ops->destroy(in->gate);
    if (in->shutter)
        in->shutter->ops->destroy(in->shutter);
    if (in->stage)
        in->stage->ops->destroy(in->stage);
    in->camera = NULL, in->gate = NULL, in->shutter = NULL, in->stage = NULL;
    fesla_loader_free(in->loader);
    in->loader = NULL;
}
