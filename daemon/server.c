/* server.c — the ZeroMQ side of the API (DESIGN §7): sockets, framing, replies, events.
 *
 * Commands arrive on a ROUTER: [identity, (empty,) payload] from DEALER or REQ clients. One
 * JSON frame per request; anything else (several frames, no frame, too large, not JSON, not
 * an object, no cmd) gets a bad_request reply, never silence and never a stall. Every send is
 * non-blocking: a client that does not read its replies, or a subscriber that falls behind,
 * loses messages (ROUTER and PUB drop at their high-water mark) and slows down nobody.
 */
#include "feslad.h"

#include "log.h"
#include "subsystem.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>
#include <zmq.h>

#define MAX_FRAMES 8

static int is_local(const char *ep)
{
    if (!strncmp(ep, "ipc://", 6) || !strncmp(ep, "inproc://", 9))
        return 1;
    if (strncmp(ep, "tcp://", 6))
        return 0;
    const char *h = ep + 6;
    return !strncmp(h, "127.", 4) || !strncmp(h, "localhost:", 10) || !strncmp(h, "[::1]:", 6);
}

/* An ipc endpoint's directory must exist, and a live daemon on it must not be displaced
 * (libzmq would silently take the path over). A stale socket file is fine. */
static int prepare_ipc(const char *ep, char *err, size_t n)
{
    if (strncmp(ep, "ipc://", 6) || ep[6] == '@')
        return 0;
    const char *path = ep + 6;
    char dir[512];
    snprintf(dir, sizeof dir, "%s", path);
    for (char *p = dir + 1; *p; p++)
        if (*p == '/') {
            *p = 0;
            if (mkdir(dir, 0770) && errno != EEXIST) {
                snprintf(err, n, "%s: cannot create %s: %s", ep, dir, strerror(errno));
                return -1;
            }
            *p = '/';
        }
    struct sockaddr_un sa = {.sun_family = AF_UNIX};
    if (strlen(path) >= sizeof sa.sun_path) {
        snprintf(err, n, "%s: path longer than %zu characters", ep, sizeof sa.sun_path - 1);
        return -1;
    }
    strcpy(sa.sun_path, path);
    int fd = socket(AF_UNIX, SOCK_STREAM, 0);
    if (fd >= 0) {
        int live = connect(fd, (struct sockaddr *)&sa, sizeof sa) == 0;
        close(fd);
        if (live) {
            snprintf(err, n, "%s: another process is serving this endpoint (another feslad?)", ep);
            return -1;
        }
    }
    return 0;
}

static void *open_socket(struct daemon *d, int type, const char *ep, char *err, size_t n)
{
    if (!is_local(ep) && !d->have_auth && !d->cfg.daemon.allow_remote) {
        snprintf(err, n,
                 "%s: not a local endpoint; set [daemon] auth = curve (or allow_remote = true) "
                 "to serve the network",
                 ep);
        return NULL;
    }
    if (prepare_ipc(ep, err, n))
        return NULL;
    void *s = zmq_socket(d->zctx, type);
    int linger = 0, hwm = 1000, one = 1;
    /* libzmq reads a message's length before it allocates, and drops a peer whose message is
     * larger than this without a word. The daemon runs under mlockall, so whatever libzmq
     * accepts is locked into RAM: twice [daemon] max_request_bytes, so a request a little too
     * large still gets its bad_request reply and a huge one costs no memory at all. */
    int64_t maxmsg = 2 * d->cfg.daemon.max_request_bytes;
    zmq_setsockopt(s, ZMQ_LINGER, &linger, sizeof linger);
    zmq_setsockopt(s, ZMQ_SNDHWM, &hwm, sizeof hwm);
    zmq_setsockopt(s, ZMQ_MAXMSGSIZE, &maxmsg, sizeof maxmsg);
    if (type == ZMQ_PUB)
        zmq_setsockopt(s, ZMQ_XPUB_NODROP, &(int){0}, sizeof(int));
    if (d->have_auth) {
        zmq_setsockopt(s, ZMQ_CURVE_SERVER, &one, sizeof one);
        zmq_setsockopt(s, ZMQ_CURVE_SECRETKEY, d->auth.server_secret, 40);
        zmq_setsockopt(s, ZMQ_ZAP_DOMAIN, "fesla", 5);
    }
    if (zmq_bind(s, ep)) {
        snprintf(err, n, "%s: cannot bind: %s", ep, zmq_strerror(zmq_errno()));
        zmq_close(s);
        return NULL;
    }
    return s;
}

/* The PUB socket is one listener of the event bus. */
static void to_subscribers(void *ctx, const char *topic, const json_t *ev, const char *text,
                           size_t len)
{
    (void)ev;
    void *pub = ctx;
    zmq_send(pub, topic, strlen(topic), ZMQ_SNDMORE | ZMQ_DONTWAIT);
    zmq_send(pub, text, len, ZMQ_DONTWAIT);
}

int server_open(struct daemon *d, char *err, size_t n)
{
    if (d->cfg.daemon.auth == 1) {
        if (auth_load(&d->auth, d->cfg.daemon.server_key, d->cfg.daemon.clients, err, n))
            return -1;
        d->have_auth = 1;
        /* the handler first: no socket may accept a connection before it can be asked */
        d->zap = zmq_socket(d->zctx, ZMQ_REP);
        if (zmq_bind(d->zap, "inproc://zeromq.zap.01")) {
            snprintf(err, n, "ZAP handler: %s", zmq_strerror(zmq_errno()));
            return -1;
        }
    }
    if (!(d->cmd = open_socket(d, ZMQ_ROUTER, d->cfg.daemon.command, err, n)))
        return -1;
    if (!(d->pub = open_socket(d, ZMQ_PUB, d->cfg.daemon.events, err, n)))
        return -1;
    bus_listen(&d->bus, to_subscribers, d->pub);
    log_info("serving commands on %s, events on %s%s", d->cfg.daemon.command, d->cfg.daemon.events,
             d->have_auth ? " (CURVE)" : "");
    return 0;
}

void server_close(struct daemon *d)
{
    if (d->pub)
        bus_unlisten(&d->bus, to_subscribers, d->pub);
    if (d->cmd)
        zmq_close(d->cmd);
    if (d->pub)
        zmq_close(d->pub);
    if (d->zap)
        zmq_close(d->zap);
    d->cmd = d->pub = d->zap = NULL;
    if (d->have_auth)
        auth_free(&d->auth);
}

/* Printable excerpt of a client's bytes for an error message. */
static void excerpt(const void *data, size_t len, char *out, size_t n)
{
    const unsigned char *p = data;
    size_t k = 0;
    for (size_t i = 0; i < len && k + 5 < n && i < 40; i++)
        k += (size_t)snprintf(out + k, n - k, p[i] >= 32 && p[i] < 127 && p[i] != '"' && p[i] != '\\' ? "%c" : "\\x%02x", p[i]);
    if (len > 40 && k + 4 < n)
        strcpy(out + k, "...");
    else
        out[k] = 0;
}

/* ---- the API request path --------------------------------------------------------------- */

static int bad_request(struct daemon *d, const struct request *r, const char *field,
                       const char *message)
{
    d->bad_requests++;
    reply_error(r, "bad_request", field, "%s", message);
    return -1;
}

/* The first string in v holding a NUL byte (\u0000, which C strings cannot carry): 1 with its
 * place ("args.path", "args.steps[2].label") in at. */
static int find_nul(const json_t *v, char *at, size_t n)
{
    size_t len = strlen(at);
    if (json_is_string(v))
        return strlen(json_string_value(v)) != json_string_length(v);
    if (json_is_array(v)) {
        size_t i;
        const json_t *x;
        json_array_foreach(v, i, x)
        {
            snprintf(at + len, n - len, "[%zu]", i);
            if (find_nul(x, at, n))
                return 1;
        }
    } else if (json_is_object(v)) {
        const char *k;
        const json_t *x;
        json_object_foreach((json_t *)v, k, x)
        {
            snprintf(at + len, n - len, "%s%.60s", len ? "." : "", k);
            if (find_nul(x, at, n))
                return 1;
        }
    }
    at[len] = 0;
    return 0;
}

/* The payload as a request object: root, id, cmd and args set, or -1 after replying. */
static int parse_request(struct daemon *d, struct request *r, const void *data, size_t len)
{
    char m[480];
    if ((int64_t)len > d->cfg.daemon.max_request_bytes) {
        snprintf(m, sizeof m,
                 "request of %zu bytes exceeds the limit of %lld bytes ([daemon] max_request_bytes)",
                 len, (long long)d->cfg.daemon.max_request_bytes);
        return bad_request(d, r, NULL, m);
    }
    json_error_t je;
    r->root = json_loadb(data, len, JSON_ALLOW_NUL, &je);
    if (!r->root) {
        char ex[200];
        excerpt(data, len, ex, sizeof ex);
        snprintf(m, sizeof m, "not JSON: %s at byte %d (got \"%s\")", je.text, je.position, ex);
        return bad_request(d, r, NULL, m);
    }
    if (!json_is_object(r->root))
        return bad_request(d, r, NULL, "a request must be a JSON object");
    r->id = json_incref(json_object_get(r->root, "id"));
    char at[256] = "";
    if (find_nul(r->root, at, sizeof at)) {
        snprintf(m, sizeof m, "%s: a string may not hold a NUL character (\\u0000)", at);
        return bad_request(d, r, at, m);
    }
    json_t *cmd = json_object_get(r->root, "cmd");
    if (!json_is_string(cmd))
        return bad_request(d, r, "cmd", cmd ? "cmd: must be a string" : "cmd: missing");
    r->cmd = json_string_value(cmd);
    json_t *args = json_object_get(r->root, "args");
    if (args && !json_is_object(args) && !json_is_null(args)) {
        reply_error(r, "invalid_argument", "args", "args: must be an object");
        return -1;
    }
    const char *key;
    json_t *v;
    json_object_foreach(r->root, key, v) /* a misspelt member is a client bug worth naming */
    {
        (void)v;
        if (strcmp(key, "id") && strcmp(key, "cmd") && strcmp(key, "args")) {
            snprintf(m, sizeof m, "%.200s: unknown member of a request (known: id, cmd, args)", key);
            return bad_request(d, r, key, m);
        }
    }
    if (!args || json_is_null(args)) {
        json_object_set_new(r->root, "args", json_object());
        args = json_object_get(r->root, "args");
    }
    r->args = args;
    return 0;
}

void api_request(struct daemon *d, struct request *r, const void *data, size_t len)
{
    d->requests++;
    if (parse_request(d, r, data, len) == 0)
        api_dispatch(d, r);
    request_release(r);
}

void api_dispatch(struct daemon *d, struct request *r)
{
    const struct command *c = command_find(r->cmd);
    if (!c) {
        char list[1024], q[96];
        command_names(list, sizeof list);
        json_t *name = json_string(r->cmd);
        reply_error(r, "unknown_command", "cmd", "cmd: no such command (got %s; known: %s)",
                    json_quote(name, q, sizeof q), list);
        json_decref(name);
        return;
    }
    if (r->role < c->role) {
        reply_error(r, "not_permitted", NULL, "%s: not permitted for the %s role", r->cmd,
                    role_name(r->role));
        return;
    }
    d->gen++;
    c->run(d, r);
}

/* One message from the ROUTER: [identity, (empty,) payload]. */
void server_handle_command(struct daemon *d)
{
    zmq_msg_t f[MAX_FRAMES];
    int nf = 0, more = 1, extra = 0;
    while (more) {
        zmq_msg_t *m = nf < MAX_FRAMES ? &f[nf] : NULL, scratch;
        if (!m)
            m = &scratch;
        zmq_msg_init(m);
        if (zmq_msg_recv(m, d->cmd, ZMQ_DONTWAIT) < 0) {
            zmq_msg_close(m);
            break;
        }
        more = zmq_msg_more(m);
        if (m == &scratch) {
            extra++;
            zmq_msg_close(m);
        } else {
            nf++;
        }
    }
    if (nf == 0)
        return;
    struct request r = {0};
    r.sock = d->cmd;
    r.received_ns = fesla_now_ns();
    r.ident_len = zmq_msg_size(&f[0]) < sizeof r.ident ? zmq_msg_size(&f[0]) : sizeof r.ident;
    memcpy(r.ident, zmq_msg_data(&f[0]), r.ident_len);
    int first = 1;
    if (nf >= 3 && zmq_msg_size(&f[1]) == 0) { /* REQ envelope */
        r.delim = 1;
        first = 2;
    }
    int payloads = nf - first + extra;
    r.role = ROLE_OPERATOR;
    if (d->have_auth && nf > first) {
        const char *uid = zmq_msg_gets(&f[first], "User-Id");
        r.role = uid && !strcmp(uid, "operator") ? ROLE_OPERATOR : ROLE_OBSERVER;
    }
    if (payloads != 1) {
        d->requests++;
        d->bad_requests++;
        reply_error(&r, "bad_request", NULL,
                    "a request is one frame of JSON (got %d frames after the envelope)", payloads);
    } else {
        api_request(d, &r, zmq_msg_data(&f[first]), zmq_msg_size(&f[first]));
    }
    for (int i = 0; i < nf; i++)
        zmq_msg_close(&f[i]);
}
