/* gcs.c — GCS 2.0 transactions (see gcs.h). */
#include "gcs.h"

#include "fesla-driver-util.h"

#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static const struct {
    int code;
    const char *text;
} TEXTS[] = {
    {0, "no error"},
    {1, "parameter syntax error"},
    {2, "unknown command"},
    {5, "servo is off or the axis is not referenced"},
    {7, "position out of limits"},
    {10, "controller was stopped by command (#24)"},
    {15, "invalid axis identifier"},
    {17, "parameter out of range"},
    {54, "unknown parameter"},
    {57, "data recorder: table does not exist"},
    {58, "data recorder: invalid source"},
    {59, "data recorder: invalid option"},
    {67, "wave table too large"},
    {73, "wave generator is active"},
    {400, "wave generator: invalid parameters"},
    {401, "wave table: not enough memory"},
    {402, "wave table: invalid point range"},
    {403, "wave table: invalid table"},
    {404, "wave generator: invalid table"},
    {405, "wave generator: not connected to an axis"},
    {406, "wave generator: running"},
};

const char *gcs_error_text(int code)
{
    for (size_t i = 0; i < sizeof TEXTS / sizeof TEXTS[0]; i++)
        if (TEXTS[i].code == code)
            return TEXTS[i].text;
    return "controller error";
}

int gcs_init(struct gcs *g, struct gcs_link *link, const char *name, int timeout_ms)
{
    memset(g, 0, sizeof *g);
    g->link = link;
    g->timeout_ms = timeout_ms;
    snprintf(g->name, sizeof g->name, "%s", name);
    snprintf(g->where, sizeof g->where, "%s", link->desc);
    pthread_mutex_init(&g->tx, NULL);
    pthread_mutex_init(&g->wr, NULL);
    atomic_init(&g->lost, 0);
    atomic_init(&g->stopped, 0);
    atomic_init(&g->silent, 0);
    atomic_init(&g->sent, 0);
    return 0;
}

void gcs_fini(struct gcs *g)
{
    if (g->link)
        g->link->ops->close(g->link);
    g->link = NULL;
    pthread_mutex_destroy(&g->tx);
    pthread_mutex_destroy(&g->wr);
}

void gcs_replace_link(struct gcs *g, struct gcs_link *link)
{
    pthread_mutex_lock(&g->tx);
    pthread_mutex_lock(&g->wr);
    struct gcs_link *old = g->link;
    g->link = link;
    snprintf(g->where, sizeof g->where, "%s", link->desc);
    g->rxn = 0;
    g->dirty = 1;
    atomic_store(&g->silent, 0);
    atomic_store(&g->stopped, 0);
    atomic_store(&g->lost, 0);
    pthread_mutex_unlock(&g->wr);
    pthread_mutex_unlock(&g->tx);
    if (old)
        old->ops->close(old);
}

static int64_t now_ms(void) { return fesla_now_ns() / 1000000; }

/* A reply fit for a message: control bytes shown as \xNN, at most 40 of them. */
static const char *printable(const char *r, char *out, size_t n)
{
    size_t k = 0;
    for (size_t i = 0; r[i] && i < 40 && k + 5 < n; i++) {
        unsigned char c = (unsigned char)r[i];
        k += (size_t)(isprint(c) ? snprintf(out + k, n - k, "%c", c) : snprintf(out + k, n - k, "\\x%02x", c));
    }
    out[k] = 0;
    return out;
}

int gcs_bad_reply(struct gcs *g, struct fesla_derr *e, const char *what, const char *reply)
{
    char shown[200];
    pthread_mutex_lock(&g->tx);
    g->dirty = 1;
    pthread_mutex_unlock(&g->tx);
    return fesla_fail(e, FESLA_E_PROTOCOL, "%s: %s answered \"%s\"", g->name, what,
                      printable(reply, shown, sizeof shown));
}

static int lost(struct gcs *g, struct fesla_derr *e)
{
    return fesla_fail(e, FESLA_E_LOST, "%s: the controller is gone (%s)", g->name, g->where);
}

static int send_raw(struct gcs *g, const char *buf, size_t n, struct fesla_derr *e)
{
    if (atomic_load(&g->lost))
        return lost(g, e);
    struct fesla_derr le = {0, ""};
    pthread_mutex_lock(&g->wr);
    int rc = g->link->ops->write(g->link, buf, n, g->timeout_ms, &le);
    pthread_mutex_unlock(&g->wr);
    atomic_fetch_add(&g->sent, n);
    if (rc && le.code == FESLA_E_LOST)
        atomic_store(&g->lost, 1);
    return rc ? fesla_fail(e, le.code, "%s: %s", g->name, le.message) : FESLA_OK;
}

/* Drop what arrived late (a reply to a question given up on); bounded, since a port that never
 * stops sending is not a GCS controller. */
static void drain(struct gcs *g)
{
    struct fesla_derr e;
    g->rxn = 0;
    for (int i = 0; i < 64 && g->link->ops->read(g->link, g->rx, sizeof g->rx, 1, &e) > 0; i++)
        ;
    g->dirty = 0;
}

/* The start of every transaction (tx held). */
static int begin(struct gcs *g, struct fesla_derr *e)
{
    if (atomic_load(&g->lost))
        return lost(g, e);
    if (atomic_load(&g->silent))
        return fesla_fail(e, FESLA_E_TIMEOUT, "%s", g->silent_msg);
    /* GCS never speaks unasked: bytes left over from the last reply (a reply sent twice, a
     * line noise burst) mean the link is out of step */
    if (g->dirty || g->rxn)
        drain(g);
    return FESLA_OK;
}

static int out_of_step(struct gcs *g, int rc)
{
    g->dirty = 1;
    return rc;
}

/* One reply to `what` (named in errors): through the LF that has no space before it. */
static int read_reply(struct gcs *g, const char *what, char *out, size_t n, struct fesla_derr *e)
{
    int64_t end = now_ms() + g->timeout_ms;
    for (;;) {
        for (size_t i = 0; i < g->rxn; i++)
            if (g->rx[i] == '\n' && (i == 0 || g->rx[i - 1] != ' ')) {
                size_t len = i + 1;
                if (len >= n) {
                    memmove(g->rx, g->rx + len, g->rxn - len);
                    g->rxn -= len;
                    return out_of_step(g, fesla_fail(e, FESLA_E_PROTOCOL, "%s: %s: a reply longer than %zu bytes",
                                                     g->name, what, n));
                }
                memcpy(out, g->rx, len);
                out[len] = 0;
                memmove(g->rx, g->rx + len, g->rxn - len);
                g->rxn -= len;
                return FESLA_OK;
            }
        int64_t left = end - now_ms();
        if (left <= 0) {
            snprintf(g->silent_msg, sizeof g->silent_msg, "%s: %s: no reply in %d ms (silent since)",
                     g->name, what, g->timeout_ms);
            atomic_store(&g->silent, 1);
            return out_of_step(g, fesla_fail(e, FESLA_E_TIMEOUT, "%s: %s: no reply in %d ms", g->name,
                                             what, g->timeout_ms));
        }
        if (g->rxn == sizeof g->rx) {
            g->rxn = 0;
            return out_of_step(g, fesla_fail(e, FESLA_E_PROTOCOL, "%s: %s: a reply without an end", g->name, what));
        }
        struct fesla_derr le = {0, ""};
        int got = g->link->ops->read(g->link, g->rx + g->rxn, sizeof g->rx - g->rxn, (int)left, &le);
        if (got < 0) {
            if (le.code == FESLA_E_LOST)
                atomic_store(&g->lost, 1);
            return fesla_fail(e, le.code, "%s: %s: %s", g->name, what, le.message);
        }
        g->rxn += (size_t)got;
    }
}

static int vquery(struct gcs *g, char *out, size_t n, struct fesla_derr *e, const char *fmt, va_list ap)
{
    char cmd[1024];
    int len = vsnprintf(cmd, sizeof cmd - 1, fmt, ap);
    if (len < 0 || len >= (int)sizeof cmd - 1)
        return fesla_fail(e, FESLA_E_INVALID, "%s: command too long", g->name);
    cmd[len++] = '\n';
    int rc = begin(g, e);
    if (!rc)
        rc = send_raw(g, cmd, (size_t)len, e);
    cmd[strcspn(cmd, " \n")] = 0;
    return rc ? rc : read_reply(g, cmd, out, n, e);
}

/* ERR? as the second half of a transaction (begin() already done). */
static int read_error(struct gcs *g, int *code, struct fesla_derr *e)
{
    char r[64], shown[200];
    int rc = 0;
    char cmd[] = "ERR?\n";
    if ((rc = send_raw(g, cmd, 5, e)) || (rc = read_reply(g, "ERR?", r, sizeof r, e)))
        return rc;
    char *end;
    long v = strtol(r, &end, 10);
    while (*end == ' ' || *end == '\n')
        end++;
    if (end == r || *end)
        return out_of_step(g, fesla_fail(e, FESLA_E_PROTOCOL, "%s: ERR? answered \"%s\", not a number",
                                         g->name, printable(r, shown, sizeof shown)));
    *code = (int)v;
    if (*code == 10 && atomic_exchange(&g->stopped, 0)) /* ours: gcs_stop_now asked for it */
        *code = 0;
    return FESLA_OK;
}

int gcs_error(struct gcs *g, int *code, struct fesla_derr *e)
{
    int rc = begin(g, e);
    return rc ? rc : read_error(g, code, e);
}

int gcs_probe(struct gcs *g, int *code, struct fesla_derr *e)
{
    atomic_store(&g->silent, 0);
    g->dirty = 1;
    return gcs_error(g, code, e);
}

void gcs_send_blind(struct gcs *g, const char *fmt, ...)
{
    char cmd[256];
    va_list ap;
    va_start(ap, fmt);
    int len = vsnprintf(cmd, sizeof cmd - 1, fmt, ap);
    va_end(ap);
    if (len < 0 || len >= (int)sizeof cmd - 1)
        return;
    cmd[len++] = '\n';
    struct fesla_derr e;
    send_raw(g, cmd, (size_t)len, &e);
}

static int status_of(int code)
{
    switch (code) {
    case 7:
    case 17:
    case 67:
    case 401:
    case 402:
        return FESLA_E_RANGE;
    case 5:
    case 10:
    case 73:
    case 406:
        return FESLA_E_STATE;
    case 2:
        return FESLA_E_UNSUPPORTED;
    default:
        return FESLA_E_PROTOCOL;
    }
}

int gcs_cmd(struct gcs *g, struct fesla_derr *e, const char *fmt, ...)
{
    char cmd[8192];
    va_list ap;
    va_start(ap, fmt);
    int len = vsnprintf(cmd, sizeof cmd - 1, fmt, ap);
    va_end(ap);
    if (len < 0 || len >= (int)sizeof cmd - 1)
        return fesla_fail(e, FESLA_E_INVALID, "%s: command too long", g->name);
    cmd[len] = '\n';
    pthread_mutex_lock(&g->tx);
    int rc = begin(g, e), code = 0;
    if (!rc)
        rc = send_raw(g, cmd, (size_t)len + 1, e);
    if (!rc)
        rc = read_error(g, &code, e);
    pthread_mutex_unlock(&g->tx);
    if (rc)
        return rc;
    if (code) {
        char shown[64];
        snprintf(shown, sizeof shown, "%.*s%s", len < 48 ? len : 48, cmd, len > 48 ? "..." : "");
        return fesla_fail(e, status_of(code), "%s: %s: GCS error %d: %s", g->name, shown, code,
                          gcs_error_text(code));
    }
    return FESLA_OK;
}

int gcs_query(struct gcs *g, char *out, size_t n, struct fesla_derr *e, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    pthread_mutex_lock(&g->tx);
    int rc = vquery(g, out, n, e, fmt, ap);
    pthread_mutex_unlock(&g->tx);
    va_end(ap);
    return rc;
}

int gcs_byte_query(struct gcs *g, unsigned char c, char *out, size_t n, struct fesla_derr *e)
{
    char what[8];
    snprintf(what, sizeof what, "#%u", c);
    pthread_mutex_lock(&g->tx);
    int rc = begin(g, e);
    if (!rc)
        rc = send_raw(g, (const char *)&c, 1, e);
    if (!rc)
        rc = read_reply(g, what, out, n, e);
    pthread_mutex_unlock(&g->tx);
    return rc;
}

void gcs_stop_now(struct gcs *g)
{
    static const char stop = 24;
    struct fesla_derr e;
    atomic_store(&g->stopped, 1); /* the 10 it causes is expected, not a new error */
    send_raw(g, &stop, 1, &e);
}

int gcs_values(const char *reply, const char *keys, double *out, int n)
{
    char k[64];
    const char *kp = keys;
    for (int i = 0; i < n; i++) {
        while (*kp == ' ')
            kp++;
        int kl = 0;
        while (*kp && *kp != ' ' && kl < 63)
            k[kl++] = *kp++;
        k[kl] = 0;
        const char *p = reply;
        int found = 0;
        while (p && *p) {
            const char *eq = strchr(p, '=');
            if (!eq)
                break;
            const char *ks = p;
            while (*ks == ' ')
                ks++;
            if ((size_t)(eq - ks) == strlen(k) && !strncmp(ks, k, (size_t)(eq - ks))) {
                char *end;
                out[i] = strtod(eq + 1, &end);
                if (end == eq + 1 || !isfinite(out[i])) /* "nan" and "inf" are not readings */
                    return -1;
                found = 1;
                break;
            }
            p = strchr(eq, '\n');
            if (p)
                p++;
        }
        if (!found)
            return -1;
    }
    return 0;
}
