/* fuzz-request — libFuzzer target: the API request path (daemon/server.c's api_request) on a
 * whole daemon with the sim's devices, in-process.
 *
 * The daemon is opened once (the built-in sim configuration, endpoints and data_dir in a
 * temporary directory, as test-commands.c does). Each input is one request's bytes, sent as an
 * operator or (by its length's parity) as an observer; the control loop is turned until the
 * reply comes (every third input arms first), and whatever the request started (a cut, an acquisition, a protocol) is stopped
 * before the next. Checked besides the sanitizers, for every input:
 *   - exactly one reply, and it comes: a request that is never answered traps;
 *   - the reply is an object with "id" and a boolean "ok", an error has a string code and a
 *     message, and a field when it names one;
 *   - the reply is bounded (REPLY_MAX_BYTES, request.h);
 *   - the control thread still answers `status` at once afterwards.
 */
#include "feslad.h"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static struct daemon D;
static char dir[256];
static unsigned long inputs;

static void die(const char *what)
{
    fprintf(stderr, "fuzz-request: %s\n", what);
    __builtin_trap();
}

static void rm_rf(const char *path)
{
    char cmd[600];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", path);
    if (system(cmd))
        fprintf(stderr, "fuzz-request: %s failed\n", cmd);
}

static void cleanup(void) { daemon_close(&D), rm_rf(dir); }

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc, (void)argv;
    snprintf(dir, sizeof dir, "/tmp/fesla-fuzz-request-XXXXXX");
    if (!mkdtemp(dir))
        die("mkdtemp");
    char err[640], v[400];
    if (config_load(&D.cfg, NULL, err, sizeof err))
        die(err);
    snprintf(v, sizeof v, "ipc://%s/command", dir);
    config_set(&D.cfg, "daemon", "command", v, err, sizeof err);
    snprintf(v, sizeof v, "ipc://%s/events", dir);
    config_set(&D.cfg, "daemon", "events", v, err, sizeof err);
    snprintf(v, sizeof v, "%s/data", dir);
    config_set(&D.cfg, "daemon", "data_dir", v, err, sizeof err);
    config_set(&D.cfg, "daemon", "rt_priority", "0", err, sizeof err);
    config_set(&D.cfg, "daemon", "lock_memory", "false", err, sizeof err);
    D.plugin_dir = getenv("FESLA_PLUGIN_DIR");
    if (daemon_open(&D, err, sizeof err))
        die(err);
    for (int i = 0; i < 30000 && !D.have_snap; i++)
        daemon_turn(&D, 1);
    atexit(cleanup);
    return 0;
}

/* The reply to these bytes; traps if none comes. */
static json_t *send(const void *data, size_t len, int role)
{
    struct capture cap = {NULL, 0};
    struct request r = {0};
    r.capture = &cap;
    r.role = role;
    r.received_ns = fesla_now_ns();
    api_request(&D, &r, data, len);
    int64_t t0 = fesla_now_ns();
    while (!cap.done && fesla_now_ns() - t0 < 20000000000LL)
        daemon_turn(&D, 5);
    if (!cap.done) { /* a long cut or acquisition: stopping it must still answer */
        supervisor_abort(&D, 0);
        t0 = fesla_now_ns();
        while (!cap.done && fesla_now_ns() - t0 < 20000000000LL)
            daemon_turn(&D, 5);
    }
    if (!cap.done)
        die("a request got no reply");
    return cap.reply;
}

static void check_reply(const json_t *rep)
{
    char *t = json_dumps(rep, JSON_COMPACT | JSON_ENSURE_ASCII);
    size_t len = t ? strlen(t) : 0;
    free(t);
    if (!json_is_object(rep) || !json_object_get(rep, "id") ||
        !json_is_boolean(json_object_get(rep, "ok")))
        die("a reply without id or ok");
    if (len > REPLY_MAX_BYTES)
        die("a reply over REPLY_MAX_BYTES");
    if (json_is_false(json_object_get(rep, "ok"))) {
        json_t *e = json_object_get(rep, "error"), *f = json_object_get(e, "field");
        if (!json_is_string(json_object_get(e, "code")) ||
            !json_is_string(json_object_get(e, "message")) || (f && !json_is_string(f)))
            die("an error without code or message");
    }
}

static void call(const char *text)
{
    json_decref(send(text, strlen(text), ROLE_OPERATOR));
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size % 3 == 0) /* so that cuts and protocols get past the arming check too */
        call("{\"cmd\": \"arm\", \"args\": {\"seconds\": 30}}");
    json_t *rep = send(data, size, size % 2 ? ROLE_OBSERVER : ROLE_OPERATOR);
    check_reply(rep);
    json_decref(rep);
    /* whatever it started ends before the next input */
    if (D.job || subsystems_state(&D)) {
        call("{\"cmd\": \"protocol.abort\"}");
        call("{\"cmd\": \"abort\"}");
        call("{\"cmd\": \"acquire.stop\"}");
    }
    call("{\"cmd\": \"disarm\"}");
    if (D.sup.fault)
        call("{\"cmd\": \"fault.clear\"}");
    json_t *st = send("{\"cmd\": \"status\"}", 17, ROLE_OBSERVER);
    if (!json_is_true(json_object_get(st, "ok")))
        die("status failed");
    json_decref(st);
    if (++inputs % 256 == 0 && !D.job && !subsystems_state(&D)) { /* run files pile up */
        char data_dir[300];
        snprintf(data_dir, sizeof data_dir, "%s/data", dir);
        rm_rf(data_dir);
    }
    return 0;
}
