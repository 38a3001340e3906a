/* client.c — libfesla-client (see fesla-client.h).
 *
 * The command socket is a DEALER with ZMQ_IMMEDIATE: a request is queued only on a connection
 * that has completed its handshake (and, with CURVE, been admitted by the daemon's ZAP
 * handler). So a call first waits up to the connect timeout (1 s by default) for the socket to
 * become writable, and a missing daemon fails in about a second instead of after the reply
 * timeout. A socket monitor tells why a connection did not come: nothing listening, or the
 * daemon refused the handshake (a key it does not list, plain against CURVE).
 */
#include "fesla-client.h"

#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

struct fesla_client {
    void *ctx, *cmd, *sub, *mon;
    char command[512], events[512];
    fesla_client_curve curve;
    int has_curve;
    int timeout_ms, connect_timeout_ms;
    unsigned long next_id;
    int refused; /* the last handshake failure the monitor saw: a ZMQ_EVENT_HANDSHAKE_* bit */
};

static void set_err(fesla_client_error *e, const char *code, const char *field, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static void set_err(fesla_client_error *e, const char *code, const char *field, const char *fmt, ...)
{
    if (!e)
        return;
    snprintf(e->code, sizeof e->code, "%s", code);
    snprintf(e->field, sizeof e->field, "%s", field ? field : "");
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(e->message, sizeof e->message, fmt, ap);
    va_end(ap);
}

static void *socket_for(fesla_client *c, int type)
{
    void *s = zmq_socket(c->ctx, type);
    int zero = 0;
    zmq_setsockopt(s, ZMQ_LINGER, &zero, sizeof zero);
    if (c->has_curve) {
        zmq_setsockopt(s, ZMQ_CURVE_SERVERKEY, c->curve.server_key, 40);
        zmq_setsockopt(s, ZMQ_CURVE_PUBLICKEY, c->curve.public_key, 40);
        zmq_setsockopt(s, ZMQ_CURVE_SECRETKEY, c->curve.secret_key, 40);
    }
    return s;
}

fesla_client *fesla_client_new(const char *command, const char *events,
                               const fesla_client_curve *curve, fesla_client_error *err)
{
    fesla_client *c = calloc(1, sizeof *c);
    if (!c) {
        set_err(err, "local", NULL, "out of memory");
        return NULL;
    }
    c->timeout_ms = 30000;
    c->connect_timeout_ms = 1000;
    snprintf(c->command, sizeof c->command, "%s", command ? command : FESLA_DEFAULT_COMMAND);
    snprintf(c->events, sizeof c->events, "%s", events ? events : FESLA_DEFAULT_EVENTS);
    if (curve) {
        if (strlen(curve->public_key) != 40 || strlen(curve->secret_key) != 40 ||
            strlen(curve->server_key) != 40) {
            set_err(err, "local", "curve", "CURVE keys must be 40 Z85 characters");
            free(c);
            return NULL;
        }
        c->curve = *curve;
        c->has_curve = 1;
    }
    c->ctx = zmq_ctx_new();
    c->cmd = socket_for(c, ZMQ_DEALER);
    int one = 1;
    zmq_setsockopt(c->cmd, ZMQ_IMMEDIATE, &one, sizeof one);
    if (zmq_socket_monitor(c->cmd, "inproc://fesla-client-monitor",
                           ZMQ_EVENT_HANDSHAKE_FAILED_AUTH | ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL |
                               ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL) == 0) {
        c->mon = zmq_socket(c->ctx, ZMQ_PAIR);
        zmq_setsockopt(c->mon, ZMQ_LINGER, &(int){0}, sizeof(int));
        zmq_connect(c->mon, "inproc://fesla-client-monitor");
    }
    if (zmq_connect(c->cmd, c->command)) {
        set_err(err, "connection", NULL, "%s: %s", c->command, zmq_strerror(zmq_errno()));
        fesla_client_free(c);
        return NULL;
    }
    return c;
}

void fesla_client_free(fesla_client *c)
{
    if (!c)
        return;
    if (c->cmd)
        zmq_close(c->cmd);
    if (c->sub)
        zmq_close(c->sub);
    if (c->mon)
        zmq_close(c->mon);
    zmq_ctx_term(c->ctx);
    free(c);
}

void fesla_client_set_timeout(fesla_client *c, int timeout_ms) { c->timeout_ms = timeout_ms; }

void fesla_client_set_connect_timeout(fesla_client *c, int timeout_ms)
{
    c->connect_timeout_ms = timeout_ms;
}

static long long now_ms(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1000LL + t.tv_nsec / 1000000;
}

/* What the monitor says: remember the last handshake failure. */
static void read_monitor(fesla_client *c)
{
    for (;;) {
        unsigned char ev[6];
        if (!c->mon || zmq_recv(c->mon, ev, sizeof ev, ZMQ_DONTWAIT) < (int)sizeof ev)
            return;
        char addr[256];
        zmq_recv(c->mon, addr, sizeof addr, ZMQ_DONTWAIT); /* the endpoint, second frame */
        uint16_t kind;
        memcpy(&kind, ev, sizeof kind);
        c->refused = kind;
    }
}

/* Wait until a request can go out on a completed connection; -1 with err set if none comes
 * within the connect timeout. */
static int wait_connected(fesla_client *c, const char *cmd, fesla_client_error *err)
{
    long long end = now_ms() + c->connect_timeout_ms;
    for (;;) {
        zmq_pollitem_t it[2] = {{c->cmd, 0, ZMQ_POLLOUT, 0}, {c->mon, 0, ZMQ_POLLIN, 0}};
        long long left = end - now_ms();
        int rc = zmq_poll(it, c->mon ? 2 : 1, left > 0 ? left : 0);
        if (rc > 0 && (it[0].revents & ZMQ_POLLOUT))
            return 0;
        if (rc > 0 && (it[1].revents & ZMQ_POLLIN))
            read_monitor(c);
        if (left > 0)
            continue;
        if (c->refused == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH)
            set_err(err, "connection", NULL,
                    "%s: feslad at %s refused this client's CURVE key (not in its clients file)",
                    cmd, c->command);
        else if (c->refused)
            set_err(err, "connection", NULL,
                    "%s: feslad at %s refused the handshake (CURVE on one side only, or the wrong "
                    "server key?)", cmd, c->command);
        else
            set_err(err, "connection", NULL,
                    "%s: no feslad at %s (nothing accepted the connection within %.1f s; is it "
                    "running, with these endpoints?)", cmd, c->command,
                    c->connect_timeout_ms / 1000.0);
        return -1;
    }
}

json_t *fesla_call(fesla_client *c, const char *cmd, json_t *args, fesla_client_error *err)
{
    if (wait_connected(c, cmd, err)) {
        json_decref(args);
        return NULL;
    }
    unsigned long id = ++c->next_id;
    json_t *req = json_pack("{sIssso}", "id", (json_int_t)id, "cmd", cmd, "args",
                            args ? args : json_object());
    char *text = req ? json_dumps(req, JSON_COMPACT) : NULL;
    json_decref(req);
    if (!text) {
        set_err(err, "local", NULL, "%s: arguments cannot be encoded as JSON", cmd);
        return NULL;
    }
    int rc = zmq_send(c->cmd, text, strlen(text), 0);
    free(text);
    if (rc < 0) {
        set_err(err, "connection", NULL, "%s: %s", cmd, zmq_strerror(zmq_errno()));
        return NULL;
    }
    long long end = now_ms() + c->timeout_ms;
    for (;;) {
        long long left = end - now_ms();
        zmq_pollitem_t it = {c->cmd, 0, ZMQ_POLLIN, 0};
        if (left <= 0 || zmq_poll(&it, 1, left) <= 0) {
            set_err(err, "timeout", NULL, "%s: no reply from feslad in %d ms (is it running?)", cmd,
                    c->timeout_ms);
            return NULL;
        }
        zmq_msg_t m;
        zmq_msg_init(&m);
        if (zmq_msg_recv(&m, c->cmd, 0) < 0) {
            zmq_msg_close(&m);
            continue;
        }
        json_error_t je;
        json_t *rep = json_loadb(zmq_msg_data(&m), zmq_msg_size(&m), 0, &je);
        zmq_msg_close(&m);
        json_t *rid = rep ? json_object_get(rep, "id") : NULL;
        if (!rep || !json_is_integer(rid) || (unsigned long)json_integer_value(rid) != id) {
            json_decref(rep); /* a late reply to an earlier call that timed out */
            continue;
        }
        json_t *res = NULL;
        if (json_is_true(json_object_get(rep, "ok"))) {
            res = json_incref(json_object_get(rep, "result"));
        } else {
            json_t *e = json_object_get(rep, "error");
            const char *code = json_string_value(json_object_get(e, "code"));
            const char *msg = json_string_value(json_object_get(e, "message"));
            set_err(err, code ? code : "internal", json_string_value(json_object_get(e, "field")),
                    "%s", msg ? msg : "(no message)");
        }
        json_decref(rep);
        return res;
    }
}

static json_t *anchor_json(const fesla_anchor *a)
{
    if (!a || a->kind == FESLA_ANCHOR_HERE)
        return NULL;
    if (a->kind == FESLA_ANCHOR_STAGE)
        return json_pack("{s[fff]}", "stage", a->v[0], a->v[1], a->v[2]);
    return json_pack("{s[ff]}", "pixel", a->v[0], a->v[1]);
}

json_t *fesla_hello(fesla_client *c, fesla_client_error *e) { return fesla_call(c, "hello", NULL, e); }
json_t *fesla_status(fesla_client *c, fesla_client_error *e) { return fesla_call(c, "status", NULL, e); }
json_t *fesla_config_get(fesla_client *c, fesla_client_error *e) { return fesla_call(c, "config.get", NULL, e); }
json_t *fesla_disarm(fesla_client *c, fesla_client_error *e) { return fesla_call(c, "disarm", NULL, e); }
json_t *fesla_abort(fesla_client *c, fesla_client_error *e) { return fesla_call(c, "abort", NULL, e); }
json_t *fesla_fault_clear(fesla_client *c, fesla_client_error *e) { return fesla_call(c, "fault.clear", NULL, e); }
json_t *fesla_acquire_stop(fesla_client *c, fesla_client_error *e) { return fesla_call(c, "acquire.stop", NULL, e); }
json_t *fesla_protocol_abort(fesla_client *c, fesla_client_error *e) { return fesla_call(c, "protocol.abort", NULL, e); }

json_t *fesla_stage_move(fesla_client *c, const double t[3], unsigned axes, int wait,
                         fesla_client_error *e)
{
    json_t *a = json_pack("{sb}", "wait", wait);
    static const char *n[3] = {"x", "y", "z"};
    for (int k = 0; k < 3; k++)
        if (axes & (1u << k))
            json_object_set_new(a, n[k], json_real(t[k]));
    return fesla_call(c, "stage.move", a, e);
}

json_t *fesla_plan(fesla_client *c, json_t *pattern, const fesla_anchor *anchor, int detail,
                   fesla_client_error *e)
{
    json_t *a = json_pack("{sosb}", "pattern", pattern, "detail", detail);
    json_t *an = anchor_json(anchor);
    if (an)
        json_object_set_new(a, "anchor", an);
    return fesla_call(c, "plan", a, e);
}

json_t *fesla_arm(fesla_client *c, double seconds, fesla_client_error *e)
{
    return fesla_call(c, "arm", json_pack("{sf}", "seconds", seconds), e);
}

json_t *fesla_cut(fesla_client *c, json_t *pattern, const fesla_anchor *anchor, int wait,
                  fesla_client_error *e)
{
    json_t *a = json_pack("{sosb}", "pattern", pattern, "wait", wait);
    json_t *an = anchor_json(anchor);
    if (an)
        json_object_set_new(a, "anchor", an);
    return fesla_call(c, "cut", a, e);
}

json_t *fesla_acquire_start(fesla_client *c, json_t *args, fesla_client_error *e)
{
    return fesla_call(c, "acquire.start", args, e);
}

json_t *fesla_protocol_run(fesla_client *c, json_t *protocol, int dry_run, int wait,
                           fesla_client_error *e)
{
    return fesla_call(c, "protocol.run",
                      json_pack("{sosbsb}", "protocol", protocol, "dry_run", dry_run, "wait", wait), e);
}

int fesla_subscribe(fesla_client *c, const char *topic, fesla_client_error *err)
{
    if (!c->sub) {
        c->sub = socket_for(c, ZMQ_SUB);
        if (zmq_connect(c->sub, c->events)) {
            set_err(err, "connection", NULL, "%s: %s", c->events, zmq_strerror(zmq_errno()));
            zmq_close(c->sub);
            c->sub = NULL;
            return -1;
        }
    }
    return zmq_setsockopt(c->sub, ZMQ_SUBSCRIBE, topic ? topic : "", topic ? strlen(topic) : 0) ? -1 : 0;
}

int fesla_next_event(fesla_client *c, char *topic, size_t tn, json_t **event, int timeout_ms,
                     fesla_client_error *err)
{
    if (!c->sub) {
        set_err(err, "local", NULL, "subscribe to a topic first");
        return -1;
    }
    zmq_pollitem_t it = {c->sub, 0, ZMQ_POLLIN, 0};
    int rc = zmq_poll(&it, 1, timeout_ms);
    if (rc <= 0)
        return rc < 0 ? -1 : 0;
    char t[64] = "";
    int n = zmq_recv(c->sub, t, sizeof t - 1, 0);
    if (n < 0)
        return -1;
    t[n < (int)sizeof t - 1 ? n : (int)sizeof t - 1] = 0;
    zmq_msg_t m;
    zmq_msg_init(&m);
    if (zmq_msg_recv(&m, c->sub, 0) < 0) {
        zmq_msg_close(&m);
        return -1;
    }
    json_t *ev = json_loadb(zmq_msg_data(&m), zmq_msg_size(&m), 0, NULL);
    zmq_msg_close(&m);
    if (!ev) {
        set_err(err, "local", NULL, "an event that is not JSON on topic %s", t);
        return -1;
    }
    snprintf(topic, tn, "%s", t);
    *event = ev;
    return 1;
}

int fesla_dispatch_events(fesla_client *c, fesla_event_cb cb, void *data, int timeout_ms,
                          fesla_client_error *err)
{
    long long end = now_ms() + timeout_ms;
    int n = 0;
    for (;;) {
        long long left = end - now_ms();
        char topic[64];
        json_t *ev;
        int rc = fesla_next_event(c, topic, sizeof topic, &ev, left > 0 ? (int)left : 0, err);
        if (rc < 0)
            return -1;
        if (rc == 0)
            return n;
        cb(data, topic, ev);
        json_decref(ev);
        n++;
    }
}

int fesla_keygen(char pub[41], char sec[41]) { return zmq_curve_keypair(pub, sec); }

int fesla_key_public(char pub[41], const char sec[41]) { return zmq_curve_public(pub, sec); }
