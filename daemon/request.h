/* request.h — a request, its reply, and the argument checks every command file shares.
 *
 * This is the bottom of the command layer: it knows jansson and the socket a reply goes to,
 * and nothing of the daemon. A command gets a struct request, checks its arguments with the
 * helpers below (each replies invalid_argument naming the field and quoting the value, and
 * returns -1), and answers once with reply_ok() or reply_error(). An internal request (a
 * protocol's step) carries a capture instead of a route, and its reply lands there.
 * Control thread only.
 */
#ifndef FESLAD_REQUEST_H
#define FESLAD_REQUEST_H

#include <jansson.h>
#include <stddef.h>
#include <stdint.h>

/* No reply is longer than this (as sent: compact JSON, ASCII): a larger result is replaced by a
 * reply_too_large error naming its size, and the commands that can return much (plan's
 * samples) page through it instead. */
#define REPLY_MAX_BYTES (4 * 1024 * 1024)

/* Where the reply to an internal request goes instead of a socket. */
struct capture {
    json_t *reply; /* the whole reply object: {"id", "ok", "result"|"error"} */
    int done;
};

struct request {
    unsigned char ident[256];
    size_t ident_len;
    int delim;               /* the client is a REQ socket: an empty frame before the payload */
    void *sock;              /* the ROUTER socket the reply goes back on */
    json_t *id;              /* echoed in the reply (null when the request had none) */
    const char *cmd;
    json_t *args;            /* always an object */
    json_t *root;
    int role;                /* enum role (auth.h) */
    int64_t received_ns;
    struct capture *capture; /* not NULL: an internal request, answered into it */
    int dry;                 /* validate (and plan) only: nothing moves, fires or is written */
};

void reply_ok(const struct request *r, json_t *result); /* takes result */
/* reply_ok with the result already as compact JSON text (a reply that is cached) */
void reply_ok_text(const struct request *r, const char *result, size_t len);
void reply_error(const struct request *r, const char *code, const char *field, const char *fmt,
                 ...) __attribute__((format(printf, 4, 5)));
void request_release(struct request *r);
/* Replace every byte of s that is not part of a whole UTF-8 character by '?'. */
void utf8_clean(char *s);
/* What a reply needs later: the route back and the id (not the request's body). */
void request_keep(struct request *dst, const struct request *src);

/* ---- arguments: each returns -1 after replying with invalid_argument ---------------------- */

/* At most about 80 bytes of v as JSON, cut at a character boundary ("..." when cut). */
char *json_quote(const json_t *v, char *buf, size_t n);
int arg_bad(const struct request *r, const char *field, const json_t *v, const char *problem);
/* Every member of r->args is one of known (NULL-terminated). */
int arg_known(const struct request *r, const char *const *known);
/* 1 if given and good, 0 if absent (and not required), -1 after replying. */
int arg_number(const struct request *r, const json_t *obj, const char *name, const char *field,
               double *out, int required, double lo, double hi);
int arg_bool(const struct request *r, const char *name, int *out);
int arg_vector(const struct request *r, const json_t *v, const char *field, double *out,
               size_t n);

/* Option tables for arguments, like the drivers' tables for config keys: one line per argument
 * says its type, where it goes in the caller's struct and its range or choices. */
enum arg_type {
    ARG_NUMBER = 1, /* double */
    ARG_INTEGER,    /* int64_t, a whole number in [lo, hi] */
    ARG_BOOL,       /* int */
    ARG_CHOICE,     /* int: the index into choices */
    ARG_STRING,     /* const char * into the request (valid while it is) */
    ARG_VECTOR,     /* double[n] */
    ARG_ANY,        /* json_t * (borrowed), checked by the caller */
};

struct arg_spec {
    const char *name;
    int type;
    size_t offset;
    double lo, hi;               /* NUMBER, INTEGER */
    const char *const *choices;  /* CHOICE, NULL-terminated */
    int n;                       /* VECTOR */
    int required;
    const char *problem;         /* what a bad value is told (default: from the type) */
};

/* Check every argument of r against spec (unknown ones are errors too) and store the given
 * ones into out; *given (if not NULL) gets bit i set for spec[i] given. -1 after replying. */
int args_parse(const struct request *r, const struct arg_spec *spec, void *out, uint64_t *given);

#endif
