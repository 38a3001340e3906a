/* stage.c — a PI GCS controller as a fesla stage, its trajectories run by the controller.
 *
 * A wave is uploaded as one wave table per axis (WAV PNT, in chunks), each connected to its
 * wave generator (WSL) at one point per servo cycle (WTR 1, no interpolation), one cycle
 * (WGC 1); the gate line's points are set as wave-point triggers (TWC, TWS); the data recorder
 * records each axis' actual position (DRC option 2), started by the wave generators (DRT 9),
 * every RTR cycles so that the whole wave fits its memory. WGO starts all generators with one
 * command, so the axes and the trigger line run on the controller's clock from the same cycle;
 * the trace is read back (DRL?, DRR?) while the wave runs and after. #24 aborts.
 *
 * Startup: *IDN?, SAI? ALL (the configured axes must exist), HLP? (every command above must be
 * there), servo on, FRF? (referenced, where the controller knows the notion), TMN?/TMX? (the
 * range), WMS? (the longest wave table). Controller errors come back typed, with their GCS code.
 */
#include "pi.h"

#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

struct stage_opts {
    struct pi_link_opts l;
    char axes[FESLA_OPT_STRLEN];
    double servo_rate_hz;
    int64_t recorder_points;
    int64_t chunk;
    double on_target_um;
    int64_t shutter_line;
};

static const struct fesla_option_spec stage_spec[] = {
    PI_LINK_OPTIONS(struct stage_opts),
    {"axes", FESLA_OPT_STRING, offsetof(struct stage_opts, axes), "1 2 3", 0, 0, NULL,
     "the controller's names for x, y and z"},
    {"servo_rate_hz", FESLA_OPT_DOUBLE, offsetof(struct stage_opts, servo_rate_hz), "20000", 100,
     1e6, NULL, "servo cycles per second (the E-727: 20 kHz)"},
    {"recorder_points", FESLA_OPT_INT, offsetof(struct stage_opts, recorder_points), "262144", 1024,
     1e9, NULL, "data recorder memory, shared by its tables"},
    {"chunk", FESLA_OPT_INT, offsetof(struct stage_opts, chunk), "64", 1, 1000, NULL,
     "wave points per WAV command"},
    {"on_target_um", FESLA_OPT_DOUBLE, offsetof(struct stage_opts, on_target_um), "0.02", 0, 100,
     NULL, "within this of the target counts as on target (for status)"},
    {"shutter_line", FESLA_OPT_INT, offsetof(struct stage_opts, shutter_line), "0", 0, 3, NULL,
     "the trigger output wired to a line-driven shutter's gate input (OUT1..3; 0: none)"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};

struct pi_stage {
    struct fesla_stage base;
    const struct fesla_host *host;
    char name[64];
    struct pi_ctl *c;
    struct stage_opts o;
    char ax[3][16];
    char idn[256];
    double min[3], max[3];
    size_t wave_max;
    double (*pos)[3];
    uint8_t *lines;
    size_t n;
    int rtr, loaded;
    atomic_int started; /* cleared by safe(), from any thread */
    int64_t started_ns;
    double (*rec)[3];
    size_t nrec;
    char *drr; /* DRR? replies, 1 MiB, allocated on the first read */
};

#define ST(s) ((struct pi_stage *)(s))

static int done_tx(struct pi_stage *st, int rc)
{
    pi_ctl_pending(st->c); /* a safe() that came while we held the link */
    return rc;
}

static int values3(struct pi_stage *st, const char *q, double v[3], struct fesla_derr *e)
{
    char r[512], keys[64];
    int rc = gcs_query(&st->c->g, r, sizeof r, e, "%s %s %s %s", q, st->ax[0], st->ax[1], st->ax[2]);
    if (rc)
        return rc;
    snprintf(keys, sizeof keys, "%s %s %s", st->ax[0], st->ax[1], st->ax[2]);
    if (gcs_values(r, keys, v, 3))
        return gcs_bad_reply(&st->c->g, e, q, r);
    return FESLA_OK;
}

static int hex_mask(struct pi_stage *st, unsigned char c, unsigned *out, struct fesla_derr *e)
{
    char r[64];
    int rc = gcs_byte_query(&st->c->g, c, r, sizeof r, e);
    if (rc)
        return rc;
    char *end;
    unsigned long v = strtoul(r, &end, 16);
    while (*end == ' ' || *end == '\n')
        end++;
    if (end == r || *end) {
        char what[8];
        snprintf(what, sizeof what, "#%u", c);
        return gcs_bad_reply(&st->c->g, e, what, r);
    }
    *out = (unsigned)v;
    return FESLA_OK;
}

static void stage_safe(struct fesla_stage *s)
{
    struct pi_stage *st = ST(s);
    gcs_stop_now(&st->c->g);
    pi_ctl_gate_off(st->c);
    atomic_store(&st->started, 0);
}

static void stage_destroy(struct fesla_stage *s)
{
    struct pi_stage *st = ST(s);
    stage_safe(s);
    pi_ctl_put(st->c);
    free(st->pos), free(st->lines), free(st->rec), free(st->drr);
    free(st);
}

static int stage_limits(struct fesla_stage *s, struct fesla_stage_limits *o, struct fesla_derr *e)
{
    (void)e;
    struct pi_stage *st = ST(s);
    memcpy(o->min_um, st->min, sizeof st->min);
    memcpy(o->max_um, st->max, sizeof st->max);
    o->servo_rate_hz = st->o.servo_rate_hz;
    o->max_wave = st->wave_max;
    o->max_trace = st->wave_max;
    return FESLA_OK;
}

static int stage_status(struct fesla_stage *s, struct fesla_stage_status *o, struct fesla_derr *e)
{
    struct pi_stage *st = ST(s);
    memset(o, 0, sizeof *o);
    unsigned moving = 0, gens = 0;
    int rc = values3(st, "POS?", o->position_um, e);
    if (!rc)
        rc = values3(st, "MOV?", o->target_um, e);
    if (!rc)
        rc = hex_mask(st, 5, &moving, e);
    if (!rc)
        rc = hex_mask(st, 9, &gens, e);
    if (rc)
        return done_tx(st, rc);
    for (int k = 0; k < 3; k++) {
        o->following_um[k] = o->target_um[k] - o->position_um[k];
        if (fabs(o->following_um[k]) <= st->o.on_target_um)
            o->on_target |= 1u << k;
    }
    o->moving = moving & 7;
    o->wave_running = gens != 0;
    o->wave_sample = gens && atomic_load(&st->started)
                         ? (int64_t)((double)(fesla_now_ns() - st->started_ns) * 1e-9 * st->o.servo_rate_hz)
                         : -1;
    return done_tx(st, FESLA_OK);
}

static int stage_move(struct fesla_stage *s, const double t[3], struct fesla_derr *e)
{
    struct pi_stage *st = ST(s);
    for (int k = 0; k < 3; k++)
        if (!(t[k] >= st->min[k] && t[k] <= st->max[k]))
            return fesla_fail(e, FESLA_E_RANGE, "%s: move: axis %s to %g um is outside %g..%g", st->name,
                              st->ax[k], t[k], st->min[k], st->max[k]);
    return done_tx(st, gcs_cmd(&st->c->g, e, "MOV %s %.12g %s %.12g %s %.12g", st->ax[0], t[0], st->ax[1],
                               t[1], st->ax[2], t[2]));
}

/* Send "HEAD v v v ..." in chunks of at most `chunk` values per command. */
static int wave_table(struct pi_stage *st, int table, const double (*pos)[3], int k, size_t n,
                      struct fesla_derr *e)
{
    char buf[8192];
    size_t chunk = (size_t)st->o.chunk;
    for (size_t i = 0; i < n; i += chunk) {
        size_t m = n - i < chunk ? n - i : chunk;
        int len = snprintf(buf, sizeof buf, "WAV %d %c PNT %zu %zu", table, i ? '&' : 'X', i + 1, m);
        for (size_t j = 0; j < m && len < (int)sizeof buf - 32; j++)
            len += snprintf(buf + len, sizeof buf - len, " %.9g", pos[i + j][k]);
        int rc = gcs_cmd(&st->c->g, e, "%s", buf);
        if (rc)
            return rc;
    }
    return FESLA_OK;
}

/* The wave-point triggers: the wave's gate samples on the picker's output (when the picker may
 * follow this wave), its shutter samples on shutter_line, every other point low. */
static int triggers(struct pi_stage *st, int gate_on, struct fesla_derr *e)
{
    int rc = gcs_cmd(&st->c->g, e, "TWC");
    const struct {
        int line;
        uint8_t mask;
    } outs[2] = {{gate_on ? atomic_load(&st->c->gate_line) : 0, FESLA_LINE_GATE},
                 {(int)st->o.shutter_line, FESLA_LINE_SHUTTER}};
    for (int k = 0; k < 2 && !rc; k++) {
        char buf[8192];
        int len = 0, points = 0;
        for (size_t i = 0; outs[k].line > 0 && i < st->n && !rc; i++) {
            if (!(st->lines[i] & outs[k].mask))
                continue;
            if (!len)
                len = snprintf(buf, sizeof buf, "TWS");
            len += snprintf(buf + len, sizeof buf - len, " %d %zu 1", outs[k].line, i + 1);
            if (++points == 60) {
                rc = gcs_cmd(&st->c->g, e, "%s", buf);
                len = points = 0;
            }
        }
        if (!rc && len)
            rc = gcs_cmd(&st->c->g, e, "%s", buf);
    }
    return rc;
}

static int stage_load(struct fesla_stage *s, const struct fesla_wave *w, struct fesla_derr *e)
{
    struct pi_stage *st = ST(s);
    if (w->n < 2 || w->n > st->wave_max)
        return fesla_fail(e, FESLA_E_RANGE, "%s: load: %zu samples (the controller takes 2..%zu)",
                          st->name, w->n, st->wave_max);
    for (size_t i = 0; i < w->n; i++)
        for (int k = 0; k < 3; k++)
            if (!(w->pos_um[i][k] >= st->min[k] && w->pos_um[i][k] <= st->max[k]))
                return fesla_fail(e, FESLA_E_RANGE,
                                  "%s: load: sample %zu axis %s = %g um is outside %g..%g", st->name, i,
                                  st->ax[k], w->pos_um[i][k], st->min[k], st->max[k]);
    free(st->pos), free(st->lines), free(st->rec);
    st->pos = malloc(w->n * sizeof *st->pos);
    st->lines = calloc(w->n, 1);
    st->rec = NULL;
    st->nrec = 0;
    if (!st->pos || !st->lines)
        return fesla_fail(e, FESLA_E_NOMEM, "%s: load: out of memory", st->name);
    memcpy(st->pos, w->pos_um, w->n * sizeof *st->pos);
    if (w->lines)
        memcpy(st->lines, w->lines, w->n);
    st->n = w->n;
    st->loaded = 0;
    atomic_store(&st->started, 0);
    /* the recorder holds 3 tables in its memory: record every rtr-th cycle if it must */
    st->rtr = (int)((3 * w->n + (size_t)st->o.recorder_points - 1) / (size_t)st->o.recorder_points);
    if (st->rtr < 1)
        st->rtr = 1;
    struct gcs *g = &st->c->g;
    int64_t t0 = fesla_now_ns();
    unsigned long long sent0 = atomic_load(&g->sent);
    int rc = gcs_cmd(g, e, "WCL 1 2 3");
    for (int k = 0; k < 3 && !rc; k++)
        rc = wave_table(st, k + 1, w->pos_um, k, w->n, e);
    for (int k = 0; k < 3 && !rc; k++)
        rc = gcs_cmd(g, e, "WSL %d %d", k + 1, k + 1);
    if (!rc)
        rc = gcs_cmd(g, e, "WTR 1 1 0 2 1 0 3 1 0");
    if (!rc)
        rc = gcs_cmd(g, e, "WGC 1 1 2 1 3 1");
    int line = atomic_load(&st->c->gate_line);
    if (!rc && line > 0 && line == st->o.shutter_line)
        rc = fesla_fail(e, FESLA_E_INVALID, "%s: shutter_line: OUT%d is the picker's gate line already",
                        st->name, line);
    if (!rc && (line > 0 || st->o.shutter_line > 0))
        rc = triggers(st, 1, e);
    if (!rc)
        rc = gcs_cmd(g, e, "RTR %d", st->rtr);
    for (int k = 0; k < 3 && !rc; k++)
        rc = gcs_cmd(g, e, "DRC %d %s 2", k + 1, st->ax[k]);
    if (!rc)
        rc = gcs_cmd(g, e, "DRT 1 9 0");
    st->loaded = !rc;
    if (!rc && st->host && st->host->log) {
        /* over RS-232 this is what a cut waits for: 115200 baud moves about 11 kB/s */
        char msg[400];
        double ms = (double)(fesla_now_ns() - t0) * 1e-6;
        snprintf(msg, sizeof msg, "wave of %zu samples uploaded: %.1f kB in %.1f ms over %s%s", w->n,
                 (double)(atomic_load(&g->sent) - sent0) / 1e3, ms, g->where,
                 ms > 1000 ? " (slow: use TCP or USB for cuts)" : "");
        st->host->log(st->host->data, ms > 1000 ? FESLA_LOG_WARN : FESLA_LOG_DEBUG, st->name, msg);
    }
    return done_tx(st, rc);
}

static int stage_start(struct fesla_stage *s, int64_t start_ns, int64_t *started, struct fesla_derr *e)
{
    struct pi_stage *st = ST(s);
    if (!st->loaded)
        return fesla_fail(e, FESLA_E_STATE, "%s: start: no wave loaded", st->name);
    int line = atomic_load(&st->c->gate_line), rc = FESLA_OK;
    if (line > 0 && !atomic_load(&st->c->gate_enabled))
        rc = triggers(st, 0, e); /* the picker is not to follow this wave; the shutter may */
    if (start_ns > 0) {
        struct timespec ts = {start_ns / 1000000000, start_ns % 1000000000};
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL))
            ;
    }
    if (!rc)
        rc = gcs_cmd(&st->c->g, e, "WGO 1 1 2 1 3 1");
    if (!rc) {
        st->started_ns = fesla_now_ns();
        atomic_store(&st->started, 1);
        st->nrec = 0;
        if (started)
            *started = st->started_ns;
    }
    return done_tx(st, rc);
}

static int stage_wait(struct fesla_stage *s, int timeout_ms, struct fesla_derr *e)
{
    struct pi_stage *st = ST(s);
    int64_t until = fesla_now_ns() + (int64_t)timeout_ms * 1000000;
    for (;;) {
        unsigned gens;
        int rc = hex_mask(st, 9, &gens, e);
        if (rc)
            return done_tx(st, rc);
        if (!gens) {
            int code = 0;
            pthread_mutex_lock(&st->c->g.tx);
            rc = gcs_error(&st->c->g, &code, e);
            pthread_mutex_unlock(&st->c->g.tx);
            if (!rc && code)
                rc = fesla_fail(e, code == 10 ? FESLA_E_STATE : FESLA_E_PROTOCOL,
                                "%s: the wave ended with GCS error %d: %s", st->name, code, gcs_error_text(code));
            if (!rc && !atomic_load(&st->started))
                rc = fesla_fail(e, FESLA_E_STATE, "%s: the wave was aborted", st->name);
            return done_tx(st, rc);
        }
        if (fesla_now_ns() >= until)
            return done_tx(st, fesla_fail(e, FESLA_E_TIMEOUT, "%s: wave still running after %d ms",
                                          st->name, timeout_ms));
        struct timespec ts = {0, 500000};
        nanosleep(&ts, NULL);
    }
}

static int stage_abort(struct fesla_stage *s, struct fesla_derr *e)
{
    (void)e;
    stage_safe(s);
    return FESLA_OK;
}

/* New data recorder rows (DRR?, a GCS array: "# ..." header lines, then rows). */
static int fetch_records(struct pi_stage *st, struct fesla_derr *e)
{
    char r[256];
    int rc = gcs_query(&st->c->g, r, sizeof r, e, "DRL? 1");
    if (rc)
        return rc;
    double have;
    if (gcs_values(r, "1", &have, 1) || !(have >= 0 && have <= 1e9)) /* not a count: no cast */
        return gcs_bad_reply(&st->c->g, e, "DRL?", r);
    size_t want = (size_t)have, cap = st->n / (size_t)st->rtr + 2;
    if (want > cap)
        want = cap;
    if (!st->rec && !(st->rec = malloc(cap * sizeof *st->rec)))
        return fesla_fail(e, FESLA_E_NOMEM, "%s: out of memory for the trace", st->name);
    const size_t big_n = 1 << 20;
    if (!st->drr && !(st->drr = malloc(big_n)))
        return fesla_fail(e, FESLA_E_NOMEM, "%s: out of memory for the trace", st->name);
    char *big = st->drr;
    while (st->nrec < want) {
        /* 512 rows keep a reply well inside the link's 64 KiB buffer at any number format */
        size_t m = want - st->nrec < 512 ? want - st->nrec : 512;
        if ((rc = gcs_query(&st->c->g, big, big_n, e, "DRR? %zu %zu 1 2 3", st->nrec + 1, m)))
            return rc;
        size_t got = 0;
        for (char *line = big; *line && got < m;) {
            char *next = strchr(line, '\n');
            if (*line != '#') {
                double v[3];
                char *p = line, *end;
                int ok = 1;
                for (int k = 0; k < 3 && ok; k++) {
                    v[k] = strtod(p, &end);
                    ok = end != p && isfinite(v[k]); /* a NaN position is no position */
                    p = end;
                }
                if (ok) {
                    memcpy(st->rec[st->nrec + got], v, sizeof v);
                    got++;
                }
            }
            line = next ? next + 1 : line + strlen(line);
        }
        if (got != m)
            return fesla_fail(e, FESLA_E_PROTOCOL, "%s: DRR? gave %zu of %zu rows", st->name, got, m);
        st->nrec += got;
    }
    return FESLA_OK;
}

static int stage_read_trace(struct fesla_stage *s, size_t first, struct fesla_trace_sample *buf,
                            size_t max, size_t *n, struct fesla_derr *e)
{
    struct pi_stage *st = ST(s);
    *n = 0;
    if (!st->n || !st->started_ns)
        return FESLA_OK;
    int rc = fetch_records(st, e);
    if (rc)
        return done_tx(st, rc);
    /* one sample per wave sample: the recorder's points, linearly between them if rtr > 1 */
    size_t avail = st->nrec ? (st->nrec - 1) * (size_t)st->rtr + 1 : 0;
    if (avail > st->n)
        avail = st->n;
    for (size_t i = first; i < avail && *n < max; i++) {
        size_t j = i / (size_t)st->rtr;
        double f = (double)(i % (size_t)st->rtr) / st->rtr;
        struct fesla_trace_sample *t = &buf[(*n)++];
        t->n = (int64_t)i;
        for (int k = 0; k < 3; k++) {
            double a = st->rec[j][k], b = j + 1 < st->nrec ? st->rec[j + 1][k] : a;
            t->act_um[k] = a + f * (b - a);
            t->cmd_um[k] = st->pos[i][k];
        }
        t->lines = st->lines[i];
    }
    return done_tx(st, FESLA_OK);
}

static int startup(struct pi_stage *st, struct fesla_derr *e);

static int stage_clear_fault(struct fesla_stage *s, struct fesla_derr *e)
{
    struct pi_stage *st = ST(s);
    if (atomic_load(&st->c->g.lost)) {
        /* back after a loss: connect again and check it is the same controller, set up as
         * before (axes, servo, referencing, range) */
        char idn[sizeof st->idn];
        memcpy(idn, st->idn, sizeof idn);
        int rc = pi_ctl_reconnect(st->c, e);
        if (!rc)
            rc = startup(st, e);
        if (!rc && strcmp(idn, st->idn))
            rc = fesla_fail(e, FESLA_E_STATE, "%s: a different controller answers (%.*s): restart feslad",
                            st->name, (int)strcspn(st->idn, "\n"), st->idn);
        if (rc)
            return done_tx(st, rc);
        if (st->host && st->host->log)
            st->host->log(st->host->data, FESLA_LOG_INFO, st->name, "connected again");
    }
    int code = 0;
    pthread_mutex_lock(&st->c->g.tx);
    int rc = gcs_probe(&st->c->g, &code, e); /* the error the fault left is cleared with it */
    pthread_mutex_unlock(&st->c->g.tx);
    if (!rc)
        rc = gcs_cmd(&st->c->g, e, "SVO %s 1 %s 1 %s 1", st->ax[0], st->ax[1], st->ax[2]);
    return done_tx(st, rc);
}

static const struct fesla_stage_ops stage_ops = {
    .version = FESLA_STAGE_OPS_VERSION,
    .destroy = stage_destroy,
    .safe = stage_safe,
    .limits = stage_limits,
    .status = stage_status,
    .move = stage_move,
    .load = stage_load,
    .start = stage_start,
    .wait = stage_wait,
    .abort = stage_abort,
    .read_trace = stage_read_trace,
    .clear_fault = stage_clear_fault,
};

/* Every command a trajectory needs, as HLP? lists them. */
static int supports(const char *hlp, const char *cmd)
{
    size_t n = strlen(cmd);
    for (const char *p = hlp; (p = strstr(p, cmd)); p += n) {
        int before = p == hlp || !isalnum((unsigned char)p[-1]);
        int after = !isalnum((unsigned char)p[n]) && p[n] != '?';
        if (before && after)
            return 1;
    }
    return 0;
}

static int startup(struct pi_stage *st, struct fesla_derr *e)
{
    struct gcs *g = &st->c->g;
    char r[1 << 14];
    int rc = gcs_query(g, st->idn, sizeof st->idn, e, "*IDN?");
    if (!rc)
        rc = gcs_query(g, r, sizeof r, e, "SAI? ALL");
    for (int k = 0; k < 3 && !rc; k++) {
        int found = 0;
        for (char *l = r; *l && !found;) {
            size_t len = strcspn(l, " \n");
            found = len == strlen(st->ax[k]) && !strncmp(l, st->ax[k], len);
            l += len;
            l += strspn(l, " \n");
        }
        if (!found)
            rc = fesla_fail(e, FESLA_E_INVALID, "%s: axes: the controller has no axis %s (it has: %.80s)",
                            st->name, st->ax[k], r);
    }
    if (!rc)
        rc = gcs_query(g, r, sizeof r, e, "HLP?");
    static const char *const needed[] = {"MOV", "POS?", "MOV?", "SVO", "WAV", "WSL", "WTR", "WGC",
                                         "WGO", "WCL", "TWC", "TWS", "DRC", "DRT", "RTR", "DRR?",
                                         "DRL?", "ERR?", NULL};
    for (int i = 0; needed[i] && !rc; i++) {
        char word[16];
        snprintf(word, sizeof word, "%s", needed[i]);
        size_t wl = strlen(word);
        int q = word[wl - 1] == '?';
        int ok = q ? strstr(r, word) != NULL : supports(r, word);
        if (!ok)
            rc = fesla_fail(e, FESLA_E_UNSUPPORTED, "%s: the controller lacks %s (HLP?), which waves need",
                            st->name, needed[i]);
    }
    if (!rc)
        rc = gcs_cmd(g, e, "SVO %s 1 %s 1 %s 1", st->ax[0], st->ax[1], st->ax[2]);
    if (!rc && strstr(r, "FRF?")) {
        double ref[3];
        char q[128];
        rc = gcs_query(g, q, sizeof q, e, "FRF? %s %s %s", st->ax[0], st->ax[1], st->ax[2]);
        char keys[64];
        snprintf(keys, sizeof keys, "%s %s %s", st->ax[0], st->ax[1], st->ax[2]);
        if (!rc && (gcs_values(q, keys, ref, 3) || !ref[0] || !ref[1] || !ref[2]))
            rc = fesla_fail(e, FESLA_E_STATE, "%s: not referenced (FRF? answered %.60s): reference the stage first",
                            st->name, q);
    }
    if (!rc)
        rc = values3(st, "TMN?", st->min, e);
    if (!rc)
        rc = values3(st, "TMX?", st->max, e);
    st->wave_max = 262144;
    if (!rc && strstr(r, "WMS?")) {
        double wm;
        if (!(rc = gcs_query(g, r, sizeof r, e, "WMS? 1")) && !gcs_values(r, "1", &wm, 1) && wm >= 2 &&
            wm <= 1e9)
            st->wave_max = (size_t)wm;
    }
    return rc;
}

static int stage_create(const struct fesla_host *host, const char *name, const struct fesla_options *opts,
                        void **out, struct fesla_derr *e)
{
    struct pi_stage *st = calloc(1, sizeof *st);
    if (!st)
        return fesla_fail(e, FESLA_E_NOMEM, "%s: out of memory", name);
    st->host = host;
    snprintf(st->name, sizeof st->name, "%s", name);
    int rc = fesla_options_parse(stage_spec, opts, &st->o, name, e);
    if (!rc && sscanf(st->o.axes, "%15s %15s %15s", st->ax[0], st->ax[1], st->ax[2]) != 3)
        rc = fesla_fail(e, FESLA_E_INVALID, "%s: axes: needs three names (got %s)", name, st->o.axes);
    if (!rc && !(st->c = pi_ctl_get(&st->o.l, name, e)))
        rc = e->code;
    if (!rc)
        rc = startup(st, e);
    if (rc) {
        if (st->c)
            pi_ctl_put(st->c);
        free(st);
        return rc;
    }
    st->base.ops = &stage_ops;
    atomic_store(&st->c->shutter_line, (int)st->o.shutter_line);
    if (host && host->log) {
        char msg[400];
        snprintf(msg, sizeof msg, "%.*s over %s; axes %s %s %s, %g..%g / %g..%g / %g..%g um, waves up to %zu points",
                 (int)strcspn(st->idn, "\n"), st->idn, st->c->g.where, st->ax[0], st->ax[1], st->ax[2],
                 st->min[0], st->max[0], st->min[1], st->max[1], st->min[2], st->max[2], st->wave_max);
        host->log(host->data, FESLA_LOG_INFO, name, msg);
    }
    *out = st;
    return FESLA_OK;
}

const struct fesla_factory pi_stage_factory = {
    .version = FESLA_FACTORY_VERSION,
    .kind = FESLA_KIND_STAGE,
    .description = "a PI GCS 2.0 controller (E-727 + P-545): waves on its generators, traces from its recorder",
    .options = stage_spec,
    .create = stage_create,
};
