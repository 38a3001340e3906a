/* cmd_info.c — the commands that only tell: hello, status, config.get (observer role).
 *
 * status is the core's part (state, arming, shutter, stage, fault, devices) plus what every
 * subsystem adds through its status() hook (the running cut, the acquisition, the protocol).
 * Control thread.
 */
#include "feslad.h"

#include "fesla-driver-util.h"

#include <string.h>

#ifndef FESLA_VERSION
#define FESLA_VERSION "0"
#endif

static json_t *vec3(const double v[3]) { return json_pack("[fff]", v[0], v[1], v[2]); }

static json_t *devices_json(const struct daemon *d)
{
    return json_pack("{ssssssss}", "stage", d->in.driver[0], "shutter", d->in.driver[1], "gate",
                     d->in.driver[2], "camera", d->in.camera ? d->in.driver[3] : "");
}

/* Every device as the motion thread last read it, the picker included. */
static json_t *health_json(const struct daemon *d)
{
    const struct motion_snapshot *s = &d->snap;
    int have = d->have_snap;
    json_t *o = json_pack("{s{sssbss}s{sssbsb}s{sssbsbsbsIsIsf}}",
        "stage", "driver", d->in.driver[0], "ok", have && s->stage_ok, "fault_latched",
        fesla_status_name(have && s->stage_ok ? s->stage.fault : 0),
        "shutter", "driver", d->in.driver[1], "ok", have && s->shutter_ok, "commanded_open",
        have && s->shutter_ok && s->shutter.commanded_open,
        "picker", "driver", d->in.driver[2], "ok", have && s->gate_ok, "enabled",
        have && s->gate_ok && s->gate.enabled, "line_gated", d->in.gate_info.external,
        "passed", (json_int_t)(have && s->gate_ok ? s->gate.passed : 0), "delivered",
        (json_int_t)(have && s->gate_ok ? s->gate.delivered : 0), "rep_rate_hz",
        d->in.gate_info.rep_rate_hz);
    if (o && d->in.camera)
        json_object_set_new(o, "camera", json_pack("{ss}", "driver", d->in.driver[3]));
    return o ? o : json_object();
}

static void cmd_hello(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (arg_known(r, known))
        return;
    reply_ok(r, json_pack("{sssssissssso}", "server", "feslad", "version", FESLA_VERSION, "api",
                          FESLA_API_VERSION, "role", role_name(r->role), "auth",
                          d->have_auth ? "curve" : "none", "devices", devices_json(d)));
}

static const char *shutter_name(const struct daemon *d)
{
    const struct motion_snapshot *s = &d->snap;
    if (!d->have_snap || !s->shutter_ok)
        return "unknown";
    return s->shutter.state == FESLA_SHUTTER_CLOSED ? "closed" : "open";
}

static json_t *status_json(struct daemon *d)
{
    const struct motion_snapshot *s = &d->snap;
    static const char *sh_state[] = {"closed", "opening", "open", "closing"};
    json_t *o = json_pack(
        "{sssbsfsss{sfsfsf}s{sfsfsf}sbsosfsI}", "state", supervisor_state(d), "armed",
        d->sup.armed_until_ns != 0, "arm_remaining_s", supervisor_arm_remaining(d), "shutter",
        shutter_name(d), "stage", "x", s->stage.position_um[0], "y", s->stage.position_um[1],
        "z", s->stage.position_um[2], "stage_target", "x", s->stage.target_um[0], "y",
        s->stage.target_um[1], "z", s->stage.target_um[2], "on_target",
        s->stage.on_target == 7, "devices", devices_json(d), "uptime_s",
        (fesla_now_ns() - d->started_ns) * 1e-9, "api", (json_int_t)FESLA_API_VERSION);
    if (d->have_snap && s->shutter_ok && s->shutter.state >= 0 && s->shutter.state <= 3)
        json_object_set_new(o, "shutter_state", json_string(sh_state[s->shutter.state]));
    json_object_set_new(o, "fault",
                        d->sup.fault ? json_pack("{sssssf}", "code",
                                                 fesla_status_name(d->sup.fault_code), "message",
                                                 d->sup.fault_msg, "t",
                                                 d->sup.fault_t_unix_ns * 1e-9)
                                     : json_null());
    json_object_set_new(o, "health", health_json(d));
    subsystems_status(d, o);
    return o;
}

/* When nothing has happened since the last status (no other command, no message from another
 * thread, no event: d->gen) and it is at most STATUS_REUSE_NS old, its text is sent again:
 * building and printing it is most of what a status costs, and many clients asking at once
 * would otherwise each pay for the same answer. What changes with the clock alone (uptime,
 * the arming's time left) is then that much older. */
#define STATUS_REUSE_NS 5000000
static void cmd_status(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (arg_known(r, known))
        return;
    if (r->capture) { /* an internal request wants it as JSON */
        reply_ok(r, status_json(d));
        return;
    }
    struct status_cache *c = &d->status_cache;
    int64_t now = fesla_now_ns();
    if (!c->text || c->gen + 1 != d->gen || now - c->built_ns > STATUS_REUSE_NS) {
        json_t *o = status_json(d);
        char *text = json_dumps(o, JSON_COMPACT | JSON_ENSURE_ASCII);
        json_decref(o);
        if (!text) {
            reply_error(r, "internal", NULL, "status: out of memory");
            return;
        }
        free(c->text);
        c->text = text, c->len = strlen(text), c->built_ns = now;
    }
    c->gen = d->gen;
    reply_ok_text(r, c->text, c->len);
}

static void cmd_config_get(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (arg_known(r, known))
        return;
    json_t *o = json_pack("{sososo}", "config", config_to_json(&d->cfg), "calibration",
                          calibration_to_json(&d->cal), "devices", devices_json(d));
    json_object_set_new(
        o, "instrument",
        json_pack("{sfsfsfsfsfsIsososb}", "servo_rate_hz", d->in.limits.servo_rate_hz,
                  "rep_rate_hz", d->in.gate_info.rep_rate_hz, "gate_delay_s",
                  d->in.gate_info.delay_s, "shutter_open_delay_s", d->in.shutter_info.open_delay_s,
                  "shutter_close_delay_s", d->in.shutter_info.close_delay_s, "max_wave",
                  (json_int_t)d->in.limits.max_wave, "stage_min_um", vec3(d->in.limits.min_um),
                  "stage_max_um", vec3(d->in.limits.max_um), "shutter_line",
                  d->in.shutter_info.external));
    json_object_set_new(o, "model", model_info_json(&d->cfg.model, d->cfg.model_source));
    reply_ok(r, o);
}

static const struct command commands[] = {
    {"hello", ROLE_OBSERVER, cmd_hello},           /* who am I talking to, and as what */
    {"status", ROLE_OBSERVER, cmd_status},         /* state, arming, shutter, stage, fault */
    {"config.get", ROLE_OBSERVER, cmd_config_get}, /* the configuration, the instrument's figures */
    {NULL, 0, NULL},
};

static const struct subsystem info_subsystem = {.name = "info", .order = 0, .commands = commands};
FESLAD_SUBSYSTEM(info_subsystem)
