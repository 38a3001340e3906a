/* protocol.c — protocols (DESIGN §9): scripted experiments the daemon runs on its own clock.
 *
 * A protocol is {"protocol": 1, "name": S, "steps": [...]}; each step is an object with one
 * key naming it:
 *   {"acquire": {acquire.start args}}   start an acquisition (it runs on while the steps go on)
 *   {"wait": {"seconds": S} | {"frames": N} | {"event": TOPIC, "match": {...}, "timeout_s": S}}
 *                                        (the next event on TOPIC whose fields match)
 *   {"cut": {cut args}}                  arm for just this cut, cut, disarm
 *   {"move": {stage.move args}}
 *   {"mark": {"label": S}}               a `protocol` event, recorded in the run file
 *   {"stop": {}}                         stop the acquisition (its file is closed)
 *   {"repeat": {"count": N, "steps": [...]}}
 * Steps are carried out as internal requests through the same command handlers clients use
 * (their replies captured instead of sent), so a protocol can do exactly what a client can and
 * is checked the same way. Before the first step the whole protocol is validated: every step
 * is run dry (arguments checked, every cut planned, nothing moved, fired or written), and the
 * first error is reported with the step's path (`steps[2].cut.pattern.radius`). A dry run
 * stops there and returns the timeline. Arming: a protocol arms for each cut's planned
 * duration plus a second, right before it, and disarms after it; running a protocol with
 * cuts is the operator's consent to them. Parameters (protocol.run's `params`, the protocol's
 * declared defaults) and file-name templates are expanded first (protocol_params.h).
 */
#include "cuts.h"
#include "feslad.h"
#include "datapath.h"
#include "protocol_params.h"
#include "session.h"

#include "log.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum kind { K_ACQUIRE = 1, K_WAIT, K_CUT, K_MOVE, K_MARK, K_STOP, K_REPEAT };
static const char *const KIND[] = {"", "acquire", "wait", "cut", "move", "mark", "stop", "repeat"};

struct step {
    int kind;
    json_t *args;
    char path[96];
    struct step *sub;   /* repeat */
    size_t nsub;
    int count;
    double est_s;       /* from validation: planned duration of a cut, etc. */
};

enum pstate { P_VALIDATING = 1, P_RUNNING };

struct frame {
    struct step *list;
    size_t n, i;
    int rep, reps;
};

struct proto {
    char name[128];
    struct step *steps;
    size_t n;
    int state, dry;
    /* validation: a flat list of command steps run dry one after the other */
    struct step **checks;
    size_t nchecks, ci;
    /* running */
    struct frame stack[8];
    int depth;
    struct step *cur;
    int phase;               /* within a cut step: arm, cut, disarm */
    struct capture cap;
    int calling;
    int64_t t0, wait_until;
    int64_t frames_target;
    char wait_topic[32];
    json_t *wait_match;
    int event_seen;
    json_t *cuts, *acquisitions, *timeline;
    struct request origin;   /* the protocol.run request */
    int wait_reply;
    int replied;
};

/* The subsystem's state: one protocol at a time. */
struct protocols {
    struct proto *run;
};

static const struct subsystem protocol_subsystem;

static struct protocols *protos(struct daemon *d) { return subsystem_state(d, &protocol_subsystem); }

static void free_steps(struct step *s, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        json_decref(s[i].args);
        free_steps(s[i].sub, s[i].nsub);
    }
    free(s);
}

static void proto_free(struct proto *p)
{
    free_steps(p->steps, p->n);
    free(p->checks);
    json_decref(p->cap.reply);
    json_decref(p->wait_match);
    json_decref(p->cuts);
    json_decref(p->acquisitions);
    json_decref(p->timeline);
    request_release(&p->origin);
    free(p);
}

/* Bounds that keep a protocol's reply and the control thread's work small: the steps a
 * protocol expands to (repeats included), the timeline a reply lists (then one "truncated"
 * entry saying how many more), and the step arguments a timeline entry echoes (larger ones
 * are left out and their size given instead). */
#define MAX_EXPANDED 1000000
#define TIMELINE_MAX 1000
#define TIMELINE_ARGS_MAX 512

/* How many steps these expand to with their repeats, at most MAX_EXPANDED + 1. */
static size_t expanded(const struct step *s, size_t n)
{
    size_t total = 0;
    for (size_t i = 0; i < n && total <= MAX_EXPANDED; i++)
        total += s[i].kind == K_REPEAT ? (size_t)s[i].count * expanded(s[i].sub, s[i].nsub) : 1;
    return total > MAX_EXPANDED ? MAX_EXPANDED + 1 : total;
}

static json_t *timeline_entry(const struct step *s, double t)
{
    json_t *e = json_pack("{sfssss}", "t_s", t, "step", s->path, "kind", KIND[s->kind]);
    if (s->kind == K_CUT || s->kind == K_WAIT)
        json_object_set_new(e, "duration_s", json_real(s->est_s));
    if (s->kind == K_ACQUIRE)
        json_object_set_new(e, "acquires_s", json_real(s->est_s));
    size_t len = json_dumpb(s->args, NULL, 0, JSON_COMPACT);
    if (len <= TIMELINE_ARGS_MAX)
        json_object_set(e, "args", s->args);
    else
        json_object_set_new(e, "args_bytes", json_integer((json_int_t)len));
    return e;
}

/* ---- parsing ------------------------------------------------------------------------------------ */

static int parse_steps(struct daemon *d, const struct request *r, json_t *arr, const char *base,
                       struct step **out, size_t *n, int depth)
{
    char field[256];
    snprintf(field, sizeof field, "%s", base);
    if (!json_is_array(arr) || json_array_size(arr) == 0)
        return arg_bad(r, field, arr, "must be a non-empty array of steps");
    if (depth > 4)
        return arg_bad(r, field, arr, "repeats nest at most 4 deep");
    *n = json_array_size(arr);
    *out = calloc(*n, sizeof **out);
    if (!*out) {
        reply_error(r, "internal", NULL, "out of memory");
        return -1;
    }
    for (size_t i = 0; i < *n; i++) {
        struct step *s = &(*out)[i];
        json_t *st = json_array_get(arr, i);
        snprintf(s->path, sizeof s->path, "%s[%zu]", base, i);
        const char *key = NULL;
        json_t *args = NULL;
        if (json_is_object(st) && json_object_size(st) == 1) {
            void *it = json_object_iter(st);
            key = json_object_iter_key(it);
            args = json_object_iter_value(it);
        }
        for (int k = 1; key && k <= K_REPEAT && !s->kind; k++)
            if (!strcmp(key, KIND[k]))
                s->kind = k;
        if (!s->kind)
            return arg_bad(r, s->path, st,
                               "must be one of {acquire|wait|cut|move|mark|stop|repeat: {...}}");
        snprintf(field, sizeof field, "%s.%s", s->path, key ? key : "");
        if (!json_is_object(args))
            return arg_bad(r, field, args, "must be an object");
        s->args = json_incref(args);
        if (s->kind == K_WAIT) {
            json_t *sec = json_object_get(args, "seconds"), *fr = json_object_get(args, "frames"),
                   *ev = json_object_get(args, "event");
            int given = (sec != NULL) + (fr != NULL) + (ev != NULL);
            if (given != 1 || (sec && (!json_is_number(sec) || json_number_value(sec) < 0 ||
                                       json_number_value(sec) > 86400)) ||
                (fr && (!json_is_integer(fr) || json_integer_value(fr) < 1)) ||
                (ev && !json_is_string(ev)))
                return arg_bad(r, field, args,
                                   "must be {seconds: 0..86400}, {frames: N >= 1} or {event: TOPIC}");
            s->est_s = sec ? json_number_value(sec) : 0;
        } else if (s->kind == K_MARK) {
            if (!json_is_string(json_object_get(args, "label")))
                return arg_bad(r, field, args, "needs a label (a string)");
        } else if (s->kind == K_REPEAT) {
            json_t *c = json_object_get(args, "count");
            if (!json_is_integer(c) || json_integer_value(c) < 1 || json_integer_value(c) > 10000)
                return arg_bad(r, field, args, "needs count (1..10000) and steps");
            s->count = (int)json_integer_value(c);
            char sub[300];
            snprintf(sub, sizeof sub, "%s.steps", field);
            if (parse_steps(d, r, json_object_get(args, "steps"), sub, &s->sub, &s->nsub, depth + 1))
                return -1;
        }
    }
    return 0;
}

/* Static checks the dry calls cannot make: frames to wait for need an acquisition. */
static int check_order(struct daemon *d, const struct request *r, struct step *s, size_t n,
                       int *acquiring)
{
    for (size_t i = 0; i < n; i++) {
        if (s[i].kind == K_ACQUIRE) {
            if (*acquiring)
                return arg_bad(r, s[i].path, s[i].args,
                                   "an acquisition is already running here (stop it first)");
            *acquiring = 1;
        } else if (s[i].kind == K_STOP) {
            *acquiring = 0;
        } else if (s[i].kind == K_WAIT && json_object_get(s[i].args, "frames") && !*acquiring) {
            return arg_bad(r, s[i].path, s[i].args, "waits for frames but nothing acquires");
        } else if (s[i].kind == K_REPEAT && check_order(d, r, s[i].sub, s[i].nsub, acquiring)) {
            return -1;
        }
    }
    return 0;
}

static void collect_checks(struct proto *p, struct step *s, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        if (s[i].kind == K_ACQUIRE || s[i].kind == K_CUT || s[i].kind == K_MOVE) {
            struct step **c = realloc(p->checks, (p->nchecks + 1) * sizeof *c);
            if (!c)
                return;
            p->checks = c;
            c[p->nchecks++] = &s[i];
        } else if (s[i].kind == K_REPEAT) {
            collect_checks(p, s[i].sub, s[i].nsub);
        }
    }
}

/* ---- calls ---------------------------------------------------------------------------------------- */

static const char *command_of(int kind)
{
    return kind == K_ACQUIRE ? "acquire.start" : kind == K_CUT ? "cut" : kind == K_MOVE ? "stage.move"
                                                                                         : "acquire.stop";
}

/* Run a command as an internal request; its reply arrives in P->cap. */
static void call(struct daemon *d, const char *cmd, json_t *args, int dry)
{
    struct proto *P = protos(d)->run;
    json_decref(P->cap.reply);
    P->cap = (struct capture){NULL, 0};
    struct request r = {0};
    r.capture = &P->cap;
    r.dry = dry;
    r.role = ROLE_OPERATOR;
    r.received_ns = fesla_now_ns();
    r.cmd = cmd;
    r.root = json_pack("{so}", "args", args ? args : json_object()); /* takes args */
    r.args = json_object_get(r.root, "args");
    P->calling = 1;
    api_dispatch(d, &r);
    json_decref(r.root);
}

static void event(struct daemon *d, const char *state, const struct step *s, json_t *extra)
{
    struct proto *P = protos(d)->run;
    json_t *ev = json_pack("{ssss}", "name", P->name, "state", state);
    if (s) {
        json_object_set_new(ev, "step", json_string(s->path));
        json_object_set_new(ev, "kind", json_string(KIND[s->kind]));
    }
    if (P->state == P_RUNNING)
        json_object_set_new(ev, "t_s", json_real((fesla_now_ns() - P->t0) * 1e-9));
    if (extra)
        json_object_update(ev, extra);
    json_decref(extra);
    publish(d, "protocol", ev);
}

static void finish(struct daemon *d, const char *state, const char *code, const char *field,
                   const char *message)
{
    struct proto *P = protos(d)->run;
    json_t *summary = json_pack("{sssssOsOsf}", "name", P->name, "state", state, "cuts", P->cuts,
                                "acquisitions", P->acquisitions, "elapsed_s",
                                P->t0 ? (fesla_now_ns() - P->t0) * 1e-9 : 0.0);
    if (message)
        json_object_set_new(summary, "reason", json_string(message));
    if (!P->replied) {
        if (code)
            reply_error(&P->origin, code, field, "%s", message);
        else
            reply_ok(&P->origin, json_incref(summary));
    }
    if (P->state == P_RUNNING)
        event(d, state, NULL, json_incref(summary));
    log_info("protocol %s %s%s%s", P->name, state, message ? ": " : "", message ? message : "");
    json_decref(summary);
    pending_orphan_capture(&d->pending, &P->cap); /* a cut or a stop still under way answers into nothing */
    proto_free(P);
    protos(d)->run = NULL;
}

/* A step's call failed: stop everything the protocol started, then report. */
static void stop_what_it_started(struct daemon *d);

static void fail(struct daemon *d, const struct step *s, const char *code, const char *field,
                 const char *message)
{
    struct proto *P = protos(d)->run;
    char f[256], m[700];
    snprintf(f, sizeof f, "%s.%s%s%s", s->path, KIND[s->kind], field && *field ? "." : "",
             field ? field : "");
    snprintf(m, sizeof m, "%s.%s: %s", s->path, KIND[s->kind], message);
    if (P->state == P_RUNNING)
        stop_what_it_started(d);
    finish(d, P->state == P_RUNNING ? "failed" : "invalid", code, f, m);
}

/* ---- validation ------------------------------------------------------------------------------------- */

static void validate_next(struct daemon *d)
{
    struct proto *P = protos(d)->run;
    if (P->calling) {
        if (!P->cap.done)
            return;
        P->calling = 0;
        struct step *s = P->checks[P->ci - 1];
        json_t *rep = P->cap.reply;
        if (!json_is_true(json_object_get(rep, "ok"))) {
            json_t *e = json_object_get(rep, "error");
            fail(d, s, json_string_value(json_object_get(e, "code")),
                 json_string_value(json_object_get(e, "field")),
                 json_string_value(json_object_get(e, "message")));
            return;
        }
        json_t *res = json_object_get(rep, "result");
        if (s->kind == K_CUT)
            s->est_s = json_number_value(json_object_get(res, "duration_s"));
        if (s->kind == K_ACQUIRE)
            s->est_s = json_number_value(json_object_get(res, "duration_s"));
    }
    if (P->ci < P->nchecks) {
        struct step *s = P->checks[P->ci++];
        call(d, command_of(s->kind), json_incref(s->args), 1); /* the reply may come later */
        return;
    }
    /* all valid: the timeline, then run (or stop there) */
    P->timeline = json_array();
    double t = 0, interval = 0.1;
    struct frame st[8] = {{P->steps, P->n, 0, 0, 1}};
    int depth = 1;
    size_t walked = 0; /* every step is walked for the estimate (at most MAX_EXPANDED) */
    while (depth > 0) {
        struct frame *f = &st[depth - 1];
        if (f->i >= f->n) {
            if (++f->rep < f->reps) {
                f->i = 0;
                continue;
            }
            depth--;
            continue;
        }
        struct step *s = &f->list[f->i++];
        if (s->kind == K_REPEAT) {
            st[depth++] = (struct frame){s->sub, s->nsub, 0, 0, s->count};
            continue;
        }
        if (s->kind == K_ACQUIRE && json_is_number(json_object_get(s->args, "interval_s")))
            interval = json_number_value(json_object_get(s->args, "interval_s"));
        if (s->kind == K_WAIT && json_object_get(s->args, "frames"))
            s->est_s = json_integer_value(json_object_get(s->args, "frames")) * interval;
        if (walked++ < TIMELINE_MAX)
            json_array_append_new(P->timeline, timeline_entry(s, t));
        t += s->kind == K_ACQUIRE ? 0 : s->est_s;
    }
    if (walked > TIMELINE_MAX) /* said, not silently cut: the estimate still covers them all */
        json_array_append_new(P->timeline, json_pack("{sfsssssI}", "t_s", t, "step", "", "kind", "truncated",
                                                     "steps_left", (json_int_t)(walked - TIMELINE_MAX)));
    if (P->dry) {
        json_t *res = json_pack("{sssOsf}", "name", P->name, "timeline", P->timeline,
                                "estimated_s", t);
        reply_ok(&P->origin, res);
        P->replied = 1;
        finish(d, "checked", NULL, NULL, NULL);
        return;
    }
    P->state = P_RUNNING;
    P->t0 = fesla_now_ns();
    P->stack[0] = (struct frame){P->steps, P->n, 0, 0, 1};
    P->depth = 1;
    json_t *res = json_pack("{sssssOsf}", "name", P->name, "state", "running", "timeline",
                            P->timeline, "estimated_s", t);
    if (!P->wait_reply) {
        reply_ok(&P->origin, res);
        P->replied = 1;
    } else {
        json_decref(res);
    }
    event(d, "started", NULL, json_pack("{sf}", "estimated_s", t));
}

/* ---- running ------------------------------------------------------------------------------------------ */

static int matches(const json_t *match, const json_t *ev)
{
    const char *k;
    json_t *v;
    json_object_foreach((json_t *)match, k, v)
    {
        if (!json_equal(json_object_get(ev, k), v))
            return 0;
    }
    return 1;
}

/* The step's call has answered: 1 the step is done, 0 it goes on (a cut's next phase), -1
 * the protocol failed. */
static int call_returned(struct daemon *d, struct proto *P, struct step *s)
{
    json_t *rep = P->cap.reply;
    if (!json_is_true(json_object_get(rep, "ok"))) {
        if (s->kind == K_CUT && P->phase == 2) /* a disarm that failed changes nothing */
            return 1;
        json_t *e = json_object_get(rep, "error");
        fail(d, s, json_string_value(json_object_get(e, "code")),
             json_string_value(json_object_get(e, "field")),
             json_string_value(json_object_get(e, "message")));
        return -1;
    }
    json_t *res = json_object_get(rep, "result");
    if (s->kind == K_CUT && P->phase == 1) {
        json_array_append(P->cuts, res);
        const char *st = json_string_value(json_object_get(res, "status"));
        if (st && strcmp(st, "done")) {
            const char *why = json_string_value(json_object_get(res, "reason"));
            fail(d, s, "device_error", NULL, why ? why : st);
            return -1;
        }
        event(d, "step", s, json_pack("{sOsOsO}", "cut_id", json_object_get(res, "cut_id"),
                                      "status", json_object_get(res, "status"), "pulses",
                                      json_object_get(res, "pulses")));
    }
    if (s->kind == K_ACQUIRE)
        json_array_append(P->acquisitions, json_object_get(res, "path"));
    if (s->kind != K_CUT)
        return 1;
    return ++P->phase == 3;
}

/* A wait step: 1 when it is over, 0 not yet, -1 the protocol failed. */
static int wait_progress(struct daemon *d, struct proto *P, struct step *s)
{
    json_t *sec = json_object_get(s->args, "seconds"), *fr = json_object_get(s->args, "frames");
    if (sec) {
        if (!P->wait_until)
            P->wait_until = fesla_now_ns() + (int64_t)(json_number_value(sec) * 1e9);
        if (fesla_now_ns() < P->wait_until)
            return 0;
        P->wait_until = 0;
        return 1;
    }
    if (fr) {
        if (!session_running(d)) { /* it ended (its frames were all taken): no more will come */
            P->frames_target = 0;
            return 1;
        }
        int64_t now = session_frames_written(d);
        if (!P->frames_target)
            P->frames_target = now + json_integer_value(fr);
        if (now < P->frames_target)
            return 0;
        P->frames_target = 0;
        return 1;
    }
    if (!P->wait_topic[0]) {
        snprintf(P->wait_topic, sizeof P->wait_topic, "%s",
                 json_string_value(json_object_get(s->args, "event")));
        json_decref(P->wait_match);
        P->wait_match = json_incref(json_object_get(s->args, "match"));
        P->event_seen = 0;
        json_t *to = json_object_get(s->args, "timeout_s");
        P->wait_until = json_is_number(to) ? fesla_now_ns() + (int64_t)(json_number_value(to) * 1e9) : 0;
    }
    if (!P->event_seen && P->wait_until && fesla_now_ns() >= P->wait_until) {
        P->wait_topic[0] = 0;
        P->wait_until = 0;
        fail(d, s, "device_error", NULL, "the event did not come in time (timeout_s)");
        return -1;
    }
    if (!P->event_seen)
        return 0;
    P->wait_topic[0] = 0;
    P->wait_until = 0;
    return 1;
}

/* The current step is done when this returns 1 (0: not yet, -1: the protocol failed). */
static int step_progress(struct daemon *d, struct step *s)
{
    struct proto *P = protos(d)->run;
    if (P->calling) {
        if (!P->cap.done)
            return 0;
        P->calling = 0;
        int rc = call_returned(d, P, s);
        if (rc)
            return rc;
    }
    switch (s->kind) {
    case K_ACQUIRE:
    case K_MOVE:
    case K_STOP:
        if (s->kind == K_STOP && !session_running(d))
            return 1;
        call(d, command_of(s->kind), json_incref(s->args), 0);
        return 0;
    case K_CUT:
        if (P->phase == 0) {
            /* a phase-triggered cut may wait up to its timeout first */
            double wait = trigger_wait_s(json_object_get(s->args, "trigger"));
            call(d, "arm", json_pack("{sf}", "seconds", fmin(s->est_s + wait + 1.0, d->cfg.safety.max_arm_s)), 0);
        } else if (P->phase == 1) {
            json_t *a = json_deep_copy(s->args);
            json_object_set_new(a, "wait", json_true());
            call(d, "cut", a, 0);
        } else {
            call(d, "disarm", json_object(), 0);
        }
        return 0;
    case K_MARK:
        event(d, "mark", s, json_pack("{sO}", "label", json_object_get(s->args, "label")));
        return 1;
    case K_WAIT:
        return wait_progress(d, P, s);
    }
    return 1;
}

static void run_next(struct daemon *d)
{
    struct proto *P;
    for (int guard = 0; guard < 64 && (P = protos(d)->run); guard++) {
        if (!P->cur) {
            struct frame *f = &P->stack[P->depth - 1];
            if (f->i >= f->n) {
                if (++f->rep < f->reps) {
                    f->i = 0;
                    continue;
                }
                if (--P->depth == 0) {
                    finish(d, "done", NULL, NULL, NULL);
                    return;
                }
                continue;
            }
            struct step *s = &f->list[f->i++];
            if (s->kind == K_REPEAT) {
                P->stack[P->depth++] = (struct frame){s->sub, s->nsub, 0, 0, s->count};
                continue;
            }
            P->cur = s;
            P->phase = 0;
            event(d, "step", s, NULL);
        }
        int r = step_progress(d, P->cur);
        if (r < 0 || !protos(d)->run)
            return;
        if (r == 0)
            return; /* waiting: the next loop turn goes on */
        P->cur = NULL;
    }
}

/* ---- the commands and the hooks ---------------------------------------------------------------------- */

/* A protocol file inside data_dir; NULL after replying. It is read through datapath.c (no
 * links, no FIFOs or devices: nothing outside data_dir, nothing that blocks), and a file that
 * is not JSON is refused by where, never by quoting what it holds. */
static json_t *load_file(struct daemon *d, const struct request *r, json_t *path)
{
    const char *p = json_string_value(path);
    char why[600];
    size_t cap = (size_t)d->cfg.daemon.max_request_bytes + 1;
    char *text = malloc(cap);
    ssize_t len = text ? datapath_read(d->cfg.daemon.data_dir, p, text, cap, why, sizeof why) : -2;
    if (len == DATAPATH_SERVER || !text) {
        reply_error(r, "storage_error", "path", "path: %s", text ? why : "out of memory");
        free(text);
        return NULL;
    }
    if (len < 0) {
        free(text);
        arg_bad(r, "path", path, why);
        return NULL;
    }
    json_error_t je;
    json_t *loaded = json_loadb(text, (size_t)len, JSON_REJECT_DUPLICATES, &je);
    free(text);
    if (!loaded) {
        char m[300];
        snprintf(m, sizeof m, "not a JSON protocol: malformed at line %d, column %d", je.line,
                 je.column);
        arg_bad(r, "path", path, m);
    }
    return loaded;
}

/* The document's header and steps into a new protocol; NULL after replying. */
static struct proto *parse_protocol(struct daemon *d, const struct request *r, json_t *doc)
{
    if (!json_is_object(doc)) {
        arg_bad(r, "protocol", doc, "required: {\"protocol\": 1, \"name\": ..., \"steps\": [...]} (or path)");
        return NULL;
    }
    json_t *ver = json_object_get(doc, "protocol"), *name = json_object_get(doc, "name");
    if (!json_is_integer(ver) || json_integer_value(ver) != 1) {
        arg_bad(r, "protocol.protocol", ver, "must be 1");
        return NULL;
    }
    if (!json_is_string(name) || !*json_string_value(name)) {
        arg_bad(r, "protocol.name", name, "must be a non-empty string");
        return NULL;
    }
    struct proto *p = calloc(1, sizeof *p);
    if (!p) {
        reply_error(r, "internal", NULL, "out of memory");
        return NULL;
    }
    snprintf(p->name, sizeof p->name, "%s", json_string_value(name));
    int acquiring = 0;
    if (parse_steps(d, r, json_object_get(doc, "steps"), "steps", &p->steps, &p->n, 0) ||
        check_order(d, r, p->steps, p->n, &acquiring)) {
        proto_free(p);
        return NULL;
    }
    if (expanded(p->steps, p->n) > MAX_EXPANDED) {
        char m[120];
        snprintf(m, sizeof m, "its repeats expand to more than %d steps", MAX_EXPANDED);
        arg_bad(r, "protocol.steps", json_object_get(doc, "steps"), m);
        proto_free(p);
        return NULL;
    }
    return p;
}

/* Would acquire.start with these arguments find its file taken? (Its own dry run says.) */
static int path_taken(void *ctx, json_t *args)
{
    struct capture cap = {NULL, 0};
    struct request q = {0};
    q.capture = &cap;
    q.dry = 1;
    q.role = ROLE_OPERATOR;
    q.received_ns = fesla_now_ns();
    q.cmd = "acquire.start";
    q.root = json_pack("{sO}", "args", args);
    q.args = json_object_get(q.root, "args");
    api_dispatch(ctx, &q);
    json_decref(q.root);
    json_t *e = json_object_get(cap.reply, "error");
    const char *field = json_string_value(json_object_get(e, "field"));
    const char *msg = json_string_value(json_object_get(e, "message"));
    int taken = field && !strcmp(field, "path") && msg && strstr(msg, "exists");
    json_decref(cap.reply);
    return taken;
}

static void cmd_protocol_run(struct daemon *d, struct request *r)
{
    static const char *const known[] = {"protocol", "path", "params", "dry_run", "wait", NULL};
    int dry = 0, wait = 0;
    if (arg_known(r, known) || arg_bool(r, "dry_run", &dry) < 0 || arg_bool(r, "wait", &wait) < 0)
        return;
    struct protocols *ps = protos(d);
    if (ps->run) {
        reply_error(r, "busy", NULL, "protocol.run: protocol %s is running", ps->run->name);
        return;
    }
    json_t *doc = json_object_get(r->args, "protocol"), *path = json_object_get(r->args, "path");
    json_t *loaded = NULL;
    if (!doc && json_is_string(path) && !(doc = loaded = load_file(d, r, path)))
        return;
    json_t *params = json_object_get(r->args, "params"), *expanded = NULL;
    if (json_is_object(doc) && !(doc = expanded = protocol_expand(r, doc, params, path_taken, d))) {
        json_decref(loaded);
        return;
    }
    struct proto *p = parse_protocol(d, r, doc);
    json_decref(loaded);
    json_decref(expanded);
    if (!p)
        return;
    p->dry = dry;
    p->wait_reply = wait;
    p->state = P_VALIDATING;
    p->cuts = json_array();
    p->acquisitions = json_array();
    request_keep(&p->origin, r);
    collect_checks(p, p->steps, p->n);
    ps->run = p;
    log_info("protocol %s: %s %zu steps", p->name, dry ? "checking" : "validating", p->n);
    validate_next(d);
}

/* Everything a running protocol started stops: the beam, the arming, the acquisition (its
 * file is closed with everything so far). */
static void stop_what_it_started(struct daemon *d)
{
    supervisor_abort(d, ABORT_CLIENT);
    supervisor_disarm(d, ABORT_DISARMED);
    session_request_stop(d);
}

static void cmd_protocol_abort(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (arg_known(r, known))
        return;
    struct proto *P = protos(d)->run;
    if (!P) {
        reply_ok(r, json_pack("{sb}", "aborted", 0));
        return;
    }
    char name[128];
    snprintf(name, sizeof name, "%s", P->name);
    if (P->state == P_RUNNING)
        stop_what_it_started(d);
    finish(d, "aborted", NULL, NULL, "aborted by a client");
    reply_ok(r, json_pack("{sbss}", "aborted", 1, "name", name));
}

/* ---- the subsystem ------------------------------------------------------------------------ */

static void protocol_tick(struct daemon *d, void *st)
{
    struct proto *P = ((struct protocols *)st)->run;
    if (!P)
        return;
    if (P->state == P_VALIDATING)
        validate_next(d);
    else
        run_next(d);
}

/* A wait step for an event: the next one on its topic whose fields match. */
static void on_event(void *ctx, const char *topic, const json_t *ev, const char *text, size_t len)
{
    (void)text, (void)len;
    struct proto *P = ((struct protocols *)ctx)->run;
    if (P && ev && P->wait_topic[0] && !strcmp(topic, P->wait_topic) &&
        (!P->wait_match || matches(P->wait_match, ev)))
        P->event_seen = 1;
}

static void protocol_status(struct daemon *d, void *st, json_t *o)
{
    (void)d;
    struct proto *P = ((struct protocols *)st)->run;
    json_object_set_new(o, "protocol",
                        !P ? json_null()
                           : json_pack("{sssssssf}", "name", P->name, "state",
                                       P->state == P_RUNNING ? "running" : "validating", "step",
                                       P->cur ? P->cur->path : "", "elapsed_s",
                                       P->t0 ? (fesla_now_ns() - P->t0) * 1e-9 : 0.0));
}

static int protocol_start(struct daemon *d, void **st, char *err, size_t n)
{
    struct protocols *ps = calloc(1, sizeof *ps);
    if (!ps) {
        snprintf(err, n, "protocols: out of memory");
        return -1;
    }
    bus_listen(&d->bus, on_event, ps);
    *st = ps;
    return 0;
}

static void protocol_stop(struct daemon *d, void *st)
{
    struct protocols *ps = st;
    if (ps->run)
        finish(d, "aborted", NULL, NULL, "the daemon is stopping");
    bus_unlisten(&d->bus, on_event, ps);
    free(ps);
}

static const struct command commands[] = {
    {"protocol.run", ROLE_OPERATOR, cmd_protocol_run},     /* validate, plan, then run one */
    {"protocol.abort", ROLE_OPERATOR, cmd_protocol_abort}, /* stop it and what it started */
    {NULL, 0, NULL},
};

static const struct subsystem protocol_subsystem = {
    .name = "protocols",
    .order = 40,
    .commands = commands,
    .start = protocol_start,
    .tick = protocol_tick,
    .status = protocol_status,
    .stop = protocol_stop,
};
FESLAD_SUBSYSTEM(protocol_subsystem)
