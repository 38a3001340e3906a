/* gcs.h — PI's General Command Set 2.0 over a link: framing, errors, replies.
 *
 * Commands are ASCII lines ending in LF; nothing acknowledges them, so every command is followed
 * by `ERR?` and a non-zero code becomes a typed error naming the command, the code and its
 * text. Replies end at an LF that has no space before it ("1=10.0 \n2=5.0\n"); an unknown
 * query gets no reply at all (a timeout). Single-byte commands (#5 moving, #7 ready, #9 wave
 * generators running, #24 stop all) have no LF. One transaction at a time (tx); gcs_stop_now
 * may interrupt from any thread: its one byte goes out between two writes, never inside one.
 *
 * A controller that let one reply time out is taken as silent: every later transaction fails at
 * once with the first one's message, so that making the beam safe and reporting the fault are
 * not held up by a timeout per command, until gcs_probe hears it answer again. After a timeout or
 * a garbled reply the link is out of step; the next transaction first throws away whatever
 * arrived late, so that a late reply is never taken for the answer to a new question.
 */
#ifndef PI_GCS_H
#define PI_GCS_H

#include "link.h"

#include <pthread.h>
#include <stdarg.h>
#include <stdatomic.h>

struct gcs {
    struct gcs_link *link;
    pthread_mutex_t tx;   /* a command and its reply */
    pthread_mutex_t wr;   /* bytes on the wire */
    int timeout_ms;
    char rx[1 << 16];
    size_t rxn;
    atomic_int lost;      /* sticky: the controller is gone */
    atomic_int stopped;   /* a #24 of ours is pending: its error 10 is not news */
    atomic_int silent;    /* a reply timed out: fail fast until gcs_probe (message: silent_msg) */
    char silent_msg[256]; /* under tx */
    int dirty;            /* under tx: late bytes may be on the way; drain before the next */
    atomic_ullong sent;   /* bytes written, for the upload figures in the log */
    char name[64];
    char where[160];      /* the link's description, kept here so that messages never touch a
                           * link being replaced */
};

int gcs_init(struct gcs *g, struct gcs_link *link, const char *name, int timeout_ms);
void gcs_fini(struct gcs *g);
/* Put a fresh link in place of a lost one (tx and wr are taken, so no transaction sees the
 * swap); the old one is closed. The silence, the stray bytes and the loss are forgotten. */
void gcs_replace_link(struct gcs *g, struct gcs_link *link);

/* A command, then ERR?: FESLA_OK, or the GCS error as a typed one. Holds tx itself. */
int gcs_cmd(struct gcs *g, struct fesla_derr *e, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
/* A query: the whole reply (LF-terminated lines, the last without a space before its LF). */
int gcs_query(struct gcs *g, char *out, size_t n, struct fesla_derr *e, const char *fmt, ...)
    __attribute__((format(printf, 5, 6)));
/* A single-byte query (#5, #7, #9): its one-line reply. */
int gcs_byte_query(struct gcs *g, unsigned char c, char *out, size_t n, struct fesla_derr *e);
/* #24, from any thread, without waiting for a transaction to end. */
void gcs_stop_now(struct gcs *g);
/* Read and clear the error code (ERR?); tx held by the caller. */
int gcs_error(struct gcs *g, int *code, struct fesla_derr *e);
/* Whether a silent controller answers again (ERR?, its code read and cleared into *code); ends
 * the silence if it does. tx held by the caller. */
int gcs_probe(struct gcs *g, int *code, struct fesla_derr *e);
/* A command without ERR? and without waiting: for making things safe on a controller that may
 * not answer. Its error, if any, stays in the controller for the next ERR?. */
void gcs_send_blind(struct gcs *g, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* A reply that makes no sense (the link is out of step): FESLA_E_PROTOCOL naming what and the
 * reply, control bytes escaped; the next transaction drains first. Without tx held. */
int gcs_bad_reply(struct gcs *g, struct fesla_derr *e, const char *what, const char *reply);
/* "1=10.0 \n2=5.0\n" -> the value for each key in keys (space-separated), in order. */
int gcs_values(const char *reply, const char *keys, double *out, int n);
const char *gcs_error_text(int code);

#endif
