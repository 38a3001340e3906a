/* cuts.h — what other subsystems may ask of the cuts subsystem (cuts.c). Control thread.
 *
 * A cut with a "trigger" (trigger.c, phase-triggered cuts) is handed to the registered trigger
 * at three moments: when the request is checked (begin: it parses the trigger and predicts the
 * anchor), when the plan is back (schedule: it holds the cut and starts it later with
 * cuts_launch) and when the cut's record is back (report: it adds what it measured). The
 * trigger is registered, not called by name, so cuts.c does not depend on it.
 */
#ifndef FESLAD_CUTS_H
#define FESLAD_CUTS_H

#include <jansson.h>
#include <stdint.h>

struct daemon;
struct request;
struct prepared;
struct job;

struct cut_trigger_ops {
    /* r->args has "trigger" (arg): check it (and, unless r->dry, the track), put the anchor to
     * plan with into anchor[]; a handle, or NULL after replying with the error. */
    void *(*begin)(struct daemon *d, struct request *r, const json_t *arg, double anchor[3]);
    /* The handle belongs to the cut whose pending reply has this token (it ends with it). */
    void (*bind)(void *t, uint64_t token);
    /* The plan is back and the cut allowed: 0 if the trigger holds it now (it calls
     * cuts_launch later, or replies), -1 after replying with an error. */
    int (*schedule)(struct daemon *d, void *t, struct prepared *P, json_t *facts);
    /* The cut's record is back: add to res. */
    void (*report)(struct daemon *d, void *t, const struct job *j, json_t *res);
};
void cuts_set_trigger(struct daemon *d, const struct cut_trigger_ops *ops);

/* Is the held cut (pending token) still allowed, with need_s of arming left? 0, or -1 after
 * replying (aborted, disarmed, fault, arming too short) and dropping it. */
int cuts_check_held(struct daemon *d, uint64_t token, double need_s);
/* Start a held cut: its wave starts at start_at_ns (CLOCK_MONOTONIC), and fails rather than
 * start after start_by_ns. facts (the plan's, for the reply) is taken. */
void cuts_launch(struct daemon *d, uint64_t token, struct prepared *P, json_t *facts,
                 int64_t start_at_ns, int64_t start_by_ns);

/* How long a cut with this "trigger" (or NULL) may wait for its phase: its timeout_s (60). */
static inline double trigger_wait_s(const json_t *trigger)
{
    if (!trigger)
        return 0;
    const json_t *t = json_object_get(trigger, "timeout_s");
    return json_is_number(t) ? json_number_value(t) : 60;
}

#endif
