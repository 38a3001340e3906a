/* test-commands — the daemon's commands and protocol steps, driven in-process.
 *
 * A whole daemon on the built-in sim configuration (its threads, the sim's physics, the
 * planner), opened with daemon_open on temporary ipc:// endpoints. Requests go through the
 * real request path from bytes (api_request) with their replies captured, and the test turns
 * the control loop until they are answered. The event bus gets one more listener, the test's,
 * so the events a command publishes are checked too. No assertion is about time: a deadline
 * only keeps a broken daemon from hanging the test.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "feslad.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static struct daemon D;
static char dir[256];
static json_t *events; /* [[topic, event], ...] */

static void on_event(void *ctx, const char *topic, const json_t *ev, const char *text, size_t len)
{
    (void)ctx, (void)text, (void)len;
    if (ev && strcmp(topic, "log") && strcmp(topic, "state"))
        json_array_append_new(events, json_pack("[sO]", topic, (json_t *)ev));
}

static int setup(void **x)
{
    (void)x;
    snprintf(dir, sizeof dir, "/tmp/fesla-test-commands-XXXXXX");
    if (!mkdtemp(dir))
        return -1;
    char err[640], ep[400];
    if (config_load(&D.cfg, NULL, err, sizeof err))
        return fprintf(stderr, "%s\n", err), -1;
    snprintf(ep, sizeof ep, "ipc://%s/command", dir);
    config_set(&D.cfg, "daemon", "command", ep, err, sizeof err);
    snprintf(ep, sizeof ep, "ipc://%s/events", dir);
    config_set(&D.cfg, "daemon", "events", ep, err, sizeof err);
    snprintf(ep, sizeof ep, "%s/data", dir);
    config_set(&D.cfg, "daemon", "data_dir", ep, err, sizeof err);
    config_set(&D.cfg, "daemon", "rt_priority", "0", err, sizeof err);
    D.plugin_dir = getenv("FESLA_PLUGIN_DIR");
    if (daemon_open(&D, err, sizeof err))
        return fprintf(stderr, "daemon_open: %s\n", err), -1;
    events = json_array();
    bus_listen(&D.bus, on_event, NULL);
    for (int i = 0; i < 30000 && !D.have_snap; i++)
        daemon_turn(&D, 1);
    return D.have_snap ? 0 : -1;
}

static int teardown(void **x)
{
    (void)x;
    bus_unlisten(&D.bus, on_event, NULL);
    daemon_close(&D);
    json_decref(events);
    char cmd[300];
    snprintf(cmd, sizeof cmd, "rm -rf %s", dir);
    return system(cmd) == 0 ? 0 : -1;
}

/* The reply to these bytes, sent with this role. */
static json_t *send_bytes(const char *bytes, size_t len, int role)
{
    struct capture cap = {NULL, 0};
    struct request r = {0};
    r.capture = &cap;
    r.role = role;
    r.received_ns = fesla_now_ns();
    api_request(&D, &r, bytes, len);
    int64_t deadline = fesla_now_ns() + 120000000000LL; /* only so that a hang fails */
    while (!cap.done && fesla_now_ns() < deadline)
        daemon_turn(&D, 5);
    assert_true(cap.done);
    return cap.reply;
}

/* {"id": 7, "cmd": cmd, "args": args}; args is JSON text or NULL. */
static json_t *call_as(int role, const char *cmd, const char *args)
{
    char buf[65536];
    int n = snprintf(buf, sizeof buf, "{\"id\": 7, \"cmd\": \"%s\"%s%s}", cmd,
                     args ? ", \"args\": " : "", args ? args : "");
    json_t *rep = send_bytes(buf, (size_t)n, role);
    assert_int_equal(json_integer_value(json_object_get(rep, "id")), 7);
    return rep;
}

static json_t *call(const char *cmd, const char *args) { return call_as(ROLE_OPERATOR, cmd, args); }

static json_t *ok(json_t *rep)
{
    if (!json_is_true(json_object_get(rep, "ok"))) {
        char *t = json_dumps(rep, 0);
        fail_msg("not ok: %s", t);
    }
    return json_object_get(rep, "result");
}

static void succeeds(json_t *rep)
{
    ok(rep);
    json_decref(rep);
}

/* The reply is an error with this code and field, whose message contains `says`. */
static void refused(json_t *rep, const char *code, const char *field, const char *says)
{
    json_t *e = json_object_get(rep, "error");
    char *t = json_dumps(rep, 0);
    if (json_is_true(json_object_get(rep, "ok")) || strcmp(json_string_value(json_object_get(e, "code")), code) ||
        (field && strcmp(json_string_value(json_object_get(e, "field")) ?: "", field)) ||
        (says && !strstr(json_string_value(json_object_get(e, "message")), says)))
        fail_msg("wanted %s (field %s, saying %s), got %s", code, field ? field : "-",
                 says ? says : "-", t);
    free(t);
    json_decref(rep);
}

static char *example(const char *name)
{
    char path[1024];
    snprintf(path, sizeof path, "%s/%s", getenv("FESLA_EXAMPLES"), name);
    json_t *p = json_load_file(path, 0, NULL);
    assert_non_null(p);
    char *t = json_dumps(p, JSON_COMPACT);
    json_decref(p);
    return t;
}

static void test_request_path(void **x)
{
    (void)x;
    json_t *r = send_bytes("{\"id\": 3, \"cmd\": ", 16, ROLE_OPERATOR);
    refused(r, "bad_request", NULL, "not JSON");
    refused(send_bytes("[1, 2]", 6, ROLE_OPERATOR), "bad_request", NULL, "JSON object");
    refused(send_bytes("{\"id\": 1}", 9, ROLE_OPERATOR), "bad_request", "cmd", "missing");
    refused(send_bytes("{\"cmd\": \"status\", \"idd\": 1}", 27, ROLE_OPERATOR), "bad_request",
            "idd", "unknown member");
    refused(call("status", "[]"), "invalid_argument", "args", "must be an object");
    refused(call("teleport", NULL), "unknown_command", "cmd", "status");
    refused(call("status", "{\"verbose\": true}"), "invalid_argument", "verbose", "unknown argument");
    size_t big = (size_t)D.cfg.daemon.max_request_bytes + 10;
    char *b = malloc(big);
    memset(b, ' ', big);
    refused(send_bytes(b, big, ROLE_OPERATOR), "bad_request", NULL, "exceeds");
    free(b);
}

static void test_roles_and_info(void **x)
{
    (void)x;
    json_t *r = call_as(ROLE_OBSERVER, "hello", NULL);
    assert_string_equal(json_string_value(json_object_get(ok(r), "role")), "observer");
    json_decref(r);
    refused(call_as(ROLE_OBSERVER, "arm", "{\"seconds\": 1}"), "not_permitted", NULL, "observer");
    refused(call_as(ROLE_OBSERVER, "protocol.run", "{}"), "not_permitted", NULL, NULL);
    r = call_as(ROLE_OBSERVER, "status", NULL);
    json_t *s = ok(r);
    assert_string_equal(json_string_value(json_object_get(s, "state")), "idle");
    /* every subsystem adds its part */
    const char *parts[] = {"acquisition", "protocol", "cut", "last_cut", "fault", "devices"};
    for (size_t i = 0; i < sizeof parts / sizeof parts[0]; i++)
        assert_non_null(json_object_get(s, parts[i]));
    json_decref(r);
    r = call_as(ROLE_OBSERVER, "config.get", NULL);
    assert_true(json_number_value(json_object_get(json_object_get(ok(r), "instrument"), "servo_rate_hz")) > 0);
    json_decref(r);
}

static void test_argument_checks(void **x)
{
    (void)x;
    refused(call("arm", "{\"seconds\": \"soon\"}"), "invalid_argument", "seconds", "\"soon\"");
    refused(call("arm", "{\"seconds\": -1}"), "invalid_argument", "seconds", "-1");
    refused(call("stage.move", "{}"), "invalid_argument", "x", "at least one");
    refused(call("stage.move", "{\"x\": 1000000}"), "invalid_argument", "x", "1000000");
    refused(call("acquire.start", "{\"path\": \"a\", \"format\": \"tif\"}"), "invalid_argument",
            "format", "\"tif\"");
    refused(call("acquire.start", "{\"path\": \"a\", \"frames\": 1.5}"), "invalid_argument",
            "frames", "whole number");
    refused(call("acquire.start", "{\"path\": \"a\", \"roi\": [0, 0, 99999, 10]}"),
            "invalid_argument", "roi", "sensor");
    refused(call("acquire.start", "{\"frames\": 3}"), "invalid_argument", "path", "required");
    refused(call("acquire.start", "{\"path\": \"a\", \"colour\": 1}"), "invalid_argument",
            "colour", "unknown argument of acquire.start");
    refused(call("plan", "{\"pattern\": {\"type\": \"arc\", \"radius\": -2}}"), "invalid_argument",
            "pattern.radius", "-2");
    /* a dry run of acquire.start says what it would do, and writes nothing */
    struct capture cap = {NULL, 0};
    struct request rq = {.capture = &cap, .role = ROLE_OPERATOR, .dry = 1};
    rq.root = json_pack("{s{sssi}}", "args", "path", "dry/run", "frames", 3);
    rq.args = json_object_get(rq.root, "args");
    rq.cmd = "acquire.start";
    api_dispatch(&D, &rq);
    json_decref(rq.root);
    json_t *res = ok(cap.reply);
    assert_int_equal(json_integer_value(json_object_get(res, "frames_expected")), 3);
    assert_non_null(strstr(json_string_value(json_object_get(res, "path")), "/data/dry/run.h5"));
    char made[400];
    snprintf(made, sizeof made, "%s/data/dry/run.h5", dir);
    assert_int_not_equal(access(made, F_OK), 0);
    json_decref(cap.reply);
}

static size_t count_events(const char *topic, const char *key, const char *value)
{
    size_t n = 0, i;
    json_t *e;
    json_array_foreach(events, i, e)
    {
        json_t *ev = json_array_get(e, 1);
        if (!strcmp(json_string_value(json_array_get(e, 0)), topic) &&
            (!key || (json_is_string(json_object_get(ev, key)) &&
                      !strcmp(json_string_value(json_object_get(ev, key)), value))))
            n++;
    }
    return n;
}

static void test_plan_then_cut(void **x)
{
    (void)x;
    char *pat = example("arc_front_Tm.json"), args[8192];
    snprintf(args, sizeof args, "{\"pattern\": %s}", pat);
    json_t *r = call_as(ROLE_OBSERVER, "plan", args);
    json_t *plan = ok(r);
    int64_t planned = json_integer_value(json_object_get(plan, "pulses"));
    assert_true(planned > 100);
    json_decref(r);
    snprintf(args, sizeof args, "{\"pattern\": %s, \"anchor\": {\"stage\": [100, 100, 100]}}", pat);
    refused(call("cut", args), "not_armed", NULL, "not armed");
    succeeds(call("arm", "{\"seconds\": 30}"));
    json_array_clear(events);
    r = call("cut", args);
    json_t *c = ok(r);
    assert_string_equal(json_string_value(json_object_get(c, "status")), "done");
    int64_t pulses = json_integer_value(json_object_get(c, "pulses"));
    assert_true(pulses > 100);
    assert_int_equal(pulses, json_integer_value(json_object_get(c, "pulses_counted")));
    assert_true(json_number_value(json_object_get(c, "coverage")) > 0.99);
    /* the cut's events: running, then its result, through the bus */
    assert_int_equal(count_events("cut", "status", "running"), 1);
    assert_int_equal(count_events("cut", "status", "done"), 1);
    json_decref(r);
    r = call("status", NULL);
    json_t *lc = json_object_get(ok(r), "last_cut");
    assert_int_equal(json_integer_value(json_object_get(lc, "pulses")), pulses);
    json_decref(r);
    succeeds(call("disarm", NULL));
    free(pat);
}

static void test_protocol_steps(void **x)
{
    (void)x;
    char *pat = example("plane_xz_below.json"), args[16384];
    /* a dry run: every step checked, the cut planned, the timeline returned */
    snprintf(args, sizeof args,
             "{\"dry_run\": true, \"protocol\": {\"protocol\": 1, \"name\": \"t\", \"steps\": ["
             "{\"mark\": {\"label\": \"a\"}}, {\"wait\": {\"seconds\": 0.05}},"
             "{\"move\": {\"x\": 101}}, {\"cut\": {\"pattern\": %s, \"anchor\": {\"stage\": [100, 100, 100]}}}]}}",
             pat);
    json_t *r = call("protocol.run", args);
    json_t *tl = json_object_get(ok(r), "timeline");
    assert_int_equal(json_array_size(tl), 4);
    assert_string_equal(json_string_value(json_object_get(json_array_get(tl, 3), "kind")), "cut");
    assert_true(json_number_value(json_object_get(json_array_get(tl, 3), "duration_s")) > 0);
    json_decref(r);
    /* errors carry the step's path */
    refused(call("protocol.run", "{\"protocol\": {\"protocol\": 1, \"name\": \"t\", \"steps\": ["
                                 "{\"mark\": {\"label\": \"a\"}}, {\"cut\": {\"pattern\": {\"type\": \"arc\", "
                                 "\"radius\": -1}, \"anchor\": {\"stage\": [100, 100, 100]}}}]}}"),
            "invalid_argument", "steps[1].cut.pattern.radius", "-1");
    refused(call("protocol.run", "{\"protocol\": {\"protocol\": 1, \"name\": \"t\", \"steps\": ["
                                 "{\"wait\": {\"frames\": 3}}]}}"),
            "invalid_argument", "steps[0]", "nothing acquires");
    refused(call("protocol.run", "{\"protocol\": {\"protocol\": 1, \"name\": \"t\", \"steps\": ["
                                 "{\"repeat\": {\"count\": 2, \"steps\": [{\"jump\": {}}]}}]}}"),
            "invalid_argument", "steps[0].repeat.steps[0]", "must be one of");
    /* a run: marks and moves, answered when it has finished */
    json_array_clear(events);
    r = call("protocol.run", "{\"wait\": true, \"protocol\": {\"protocol\": 1, \"name\": \"run\", \"steps\": ["
                             "{\"repeat\": {\"count\": 2, \"steps\": [{\"mark\": {\"label\": \"m\"}}]}},"
                             "{\"wait\": {\"seconds\": 0.02}}, {\"move\": {\"x\": 102}}]}}");
    assert_string_equal(json_string_value(json_object_get(ok(r), "state")), "done");
    json_decref(r);
    assert_int_equal(count_events("protocol", "state", "mark"), 2);
    assert_int_equal(count_events("protocol", "state", "done"), 1);
    r = call("status", NULL);
    assert_true(json_is_null(json_object_get(ok(r), "protocol")));
    assert_true(fabs(json_number_value(json_object_get(json_object_get(ok(r), "stage_target"), "x")) - 102) < 1e-9);
    json_decref(r);
    free(pat);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_request_path),
        cmocka_unit_test(test_roles_and_info),
        cmocka_unit_test(test_argument_checks),
        cmocka_unit_test(test_plan_then_cut),
        cmocka_unit_test(test_protocol_steps),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
