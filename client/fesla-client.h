/* fesla-client.h — talk to feslad from C (API v1, DESIGN §7).
 *
 * A client holds a command socket (DEALER) and, once subscribed, an event socket (SUB), plain
 * or CURVE. Every command has a typed call; each returns the reply's `result` object (a
 * jansson json_t the caller owns and json_decref()s) or NULL with the daemon's error in
 * *err (code, message, field) or a local one (code "timeout", "connection", "local").
 *
 * Thread safety: a fesla_client is not thread-safe (ZeroMQ sockets are not). Use one client
 * per thread, or serialise every call on a client yourself. Distinct clients may be used from
 * distinct threads freely.
 */
#ifndef FESLA_CLIENT_H
#define FESLA_CLIENT_H

#include <jansson.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FESLA_CLIENT_VERSION 1
#define FESLA_DEFAULT_COMMAND "ipc:///run/fesla/command"
#define FESLA_DEFAULT_EVENTS "ipc:///run/fesla/events"

typedef struct fesla_client fesla_client;

typedef struct fesla_client_error {
    char code[32];       /* the API's error code, or "timeout" (no reply in time), "connection"
                            (no daemon, or it refused the handshake), "local" */
    char message[640];
    char field[160];     /* the argument at fault, "" if none */
} fesla_client_error;

/* CURVE: the client's key pair and the server's public key, Z85 (40 characters each). */
typedef struct fesla_client_curve {
    char public_key[41], secret_key[41], server_key[41];
} fesla_client_curve;

/* Connect to the command endpoint (NULL: the default); events is used by subscribe (NULL:
 * the default). curve may be NULL. Connecting does not wait for the daemon. */
fesla_client *fesla_client_new(const char *command, const char *events,
                               const fesla_client_curve *curve, fesla_client_error *err);
void fesla_client_free(fesla_client *c);
/* Default reply timeout for the calls below (ms, default 30000). */
void fesla_client_set_timeout(fesla_client *c, int timeout_ms);
/* How long a call waits for a connection to the daemon before it fails with "connection"
 * (ms, default 1000): no daemon, or one that refuses this client's key, fails that fast. */
void fesla_client_set_connect_timeout(fesla_client *c, int timeout_ms);

/* Any command: args is taken (may be NULL). */
json_t *fesla_call(fesla_client *c, const char *cmd, json_t *args, fesla_client_error *err);

/* Anchors for plan and cut. */
typedef struct fesla_anchor {
    enum { FESLA_ANCHOR_HERE = 0, FESLA_ANCHOR_STAGE, FESLA_ANCHOR_PIXEL } kind;
    double v[3]; /* stage x, y, z (um) or pixel u, v */
} fesla_anchor;

json_t *fesla_hello(fesla_client *c, fesla_client_error *err);
json_t *fesla_status(fesla_client *c, fesla_client_error *err);
json_t *fesla_config_get(fesla_client *c, fesla_client_error *err);
/* axes: bit 0 x, bit 1 y, bit 2 z of target are given. */
json_t *fesla_stage_move(fesla_client *c, const double target[3], unsigned axes, int wait,
                         fesla_client_error *err);
/* pattern: a JSON object (taken). */
json_t *fesla_plan(fesla_client *c, json_t *pattern, const fesla_anchor *anchor, int detail,
                   fesla_client_error *err);
json_t *fesla_arm(fesla_client *c, double seconds, fesla_client_error *err);
json_t *fesla_disarm(fesla_client *c, fesla_client_error *err);
json_t *fesla_cut(fesla_client *c, json_t *pattern, const fesla_anchor *anchor, int wait,
                  fesla_client_error *err);
json_t *fesla_abort(fesla_client *c, fesla_client_error *err);
json_t *fesla_fault_clear(fesla_client *c, fesla_client_error *err);
/* args: the acquire.start arguments (taken; path required). */
json_t *fesla_acquire_start(fesla_client *c, json_t *args, fesla_client_error *err);
json_t *fesla_acquire_stop(fesla_client *c, fesla_client_error *err);
/* protocol: the protocol document (taken). */
json_t *fesla_protocol_run(fesla_client *c, json_t *protocol, int dry_run, int wait,
                           fesla_client_error *err);
json_t *fesla_protocol_abort(fesla_client *c, fesla_client_error *err);

/* Events. subscribe may be called for several topics ("" for all). next_event waits up to
 * timeout_ms (0: just look, -1: forever): 1 with *topic and *event (caller frees the event),
 * 0 on timeout, -1 on error. dispatch_events calls cb for every event that arrives within
 * timeout_ms and returns how many. */
int fesla_subscribe(fesla_client *c, const char *topic, fesla_client_error *err);
int fesla_next_event(fesla_client *c, char *topic, size_t topic_size, json_t **event,
                     int timeout_ms, fesla_client_error *err);
typedef void (*fesla_event_cb)(void *data, const char *topic, json_t *event);
int fesla_dispatch_events(fesla_client *c, fesla_event_cb cb, void *data, int timeout_ms,
                          fesla_client_error *err);

/* A CURVE key pair, Z85; the public key that belongs to a secret one. 0 on success. */
int fesla_keygen(char public_key[41], char secret_key[41]);
int fesla_key_public(char public_key[41], const char secret_key[41]);

#ifdef __cplusplus
}
#endif
#endif
