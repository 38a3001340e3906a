/* pending.h — replies owed once another thread has finished (a plan, a job, a closing file).
 *
 * A command that cannot answer at once keeps the route back (request_keep) in a pending
 * entry with a token; the work it started carries the token, and whoever finishes it finds
 * the entry, replies and drops it. An internal request's capture can go away first (a
 * protocol that ended): its entries are then pointed at a capture nobody reads.
 * Control thread only.
 */
#ifndef FESLAD_PENDING_H
#define FESLAD_PENDING_H

#include "request.h"

#include <jansson.h>
#include <stdint.h>

enum pending_kind {
    PENDING_PLAN = 1, /* a dry run, or a plan; answered by the planner's result */
    PENDING_CUT_PLAN, /* a cut being planned: the instrument counts as cutting */
    PENDING_JOB,      /* a job on the motion thread */
    PENDING_STOP,     /* acquire.stop: answered once the run file is closed */
};

struct pending {
    struct pending *next;
    int kind;
    uint64_t token;
    struct request req; /* ident, delim and a reference to id */
    int wait;           /* cut: reply when it has run (else when it starts) */
    int replied;
    int aborted;        /* cut: aborted while still being planned (enum abort_reason) */
    uint32_t cut_id;
    json_t *extra;      /* what the reply adds (e.g. a plan's anchor and from) */
    void *trigger;      /* cut: its phase trigger's handle (cuts.h), or NULL */
};

struct pending_list {
    struct pending *head;
    uint64_t next_token;
    struct capture orphan; /* where replies to a vanished capture go */
};

struct pending *pending_new(struct pending_list *l, const struct request *r, int kind);
struct pending *pending_find(struct pending_list *l, uint64_t token);
/* The first entry of this kind, or NULL. */
struct pending *pending_of_kind(const struct pending_list *l, int kind);
void pending_drop(struct pending_list *l, struct pending *p);
/* The owner of a capture is going away: replies still owed to it are dropped instead. */
void pending_orphan_capture(struct pending_list *l, struct capture *c);
void pending_free_all(struct pending_list *l);

#endif
