/* fuzz-gcs — libFuzzer target: the PI GCS 2.0 reply parser (drivers/pi-gcs/gcs.c) and the
 * stage's readings of replies (drivers/pi-gcs/stage.c), on a controller that says anything.
 *
 * The input's first byte picks the size of each read and what silence is (the link lost, or
 * failing, by its top bit); the rest is the controller's answers, one per write the driver
 * makes, separated by NUL bytes (an empty one: no answer). An answer is heard only after its
 * write, as on the wire; one that runs out is silence at once, so no input waits for a
 * timeout, and the drain before a transaction sees only late bytes of the answer before. Each input opens a stage through stage_create (*IDN?, SAI?, HLP?, SVO, FRF?,
 * TMN?, TMX?, WMS?), then reads its status, its trace (DRL?, DRR?), the byte queries and
 * clears a fault. stage.c and gcs.c are compiled into this file so that their static parsers
 * are reached exactly as the module runs them; the controller connection (module.c) is
 * replaced by one on the fuzz link.
 */
#include "../../drivers/pi-gcs/gcs.c"
#include "../../drivers/pi-gcs/stage.c"

#include <stdint.h>

static struct {
    const uint8_t *p, *end; /* the answers not yet unlocked */
    const uint8_t *seg;     /* the current answer's unread bytes, up to seg_end */
    const uint8_t *seg_end;
    size_t chunk;
    int fail_code;
} in;

/* A write unlocks the next answer. */
static int fz_write(struct gcs_link *l, const void *buf, size_t n, int timeout_ms, struct fesla_derr *e)
{
    (void)l, (void)buf, (void)n, (void)timeout_ms, (void)e;
    const uint8_t *nul = memchr(in.p, 0, (size_t)(in.end - in.p));
    in.seg = in.p;
    in.seg_end = nul ? nul : in.end;
    in.p = nul ? nul + 1 : in.end;
    return FESLA_OK;
}

static int fz_read(struct gcs_link *l, void *buf, size_t max, int timeout_ms, struct fesla_derr *e)
{
    (void)l;
    size_t left = (size_t)(in.seg_end - in.seg);
    if (!left) /* the drain (1 ms) hears nothing; a reply's wait is silence */
        return timeout_ms <= 1 ? 0 : (fesla_fail(e, in.fail_code, "fuzz: no more answer"), -1);
    size_t k = left < max ? left : max;
    if (k > in.chunk)
        k = in.chunk;
    memcpy(buf, in.seg, k);
    in.seg += k;
    return (int)k;
}

static void fz_close(struct gcs_link *l) { (void)l; }

static const struct gcs_link_ops fz_ops = {fz_write, fz_read, fz_close};
static struct gcs_link fz_link = {&fz_ops, "fuzz"};
static struct pi_ctl ctl;

/* module.c's part, on the fuzz link */
const char *const pi_transports[] = {"tcp", "serial", "usb", NULL};
struct pi_ctl *pi_ctl_get(const struct pi_link_opts *o, const char *name, struct fesla_derr *e)
{
    (void)o, (void)e;
    memset(&ctl, 0, sizeof ctl);
    snprintf(ctl.name, sizeof ctl.name, "%s", name);
    gcs_init(&ctl.g, &fz_link, name, 1000); /* never waited for: silence fails at once */
    ctl.refs = 1;
    return &ctl;
}
void pi_ctl_put(struct pi_ctl *c) { gcs_fini(&c->g); }
int pi_ctl_reconnect(struct pi_ctl *c, struct fesla_derr *e)
{
    (void)e;
    gcs_replace_link(&c->g, &fz_link);
    return FESLA_OK;
}
void pi_ctl_gate_off(struct pi_ctl *c) { (void)c; }
void pi_ctl_pending(struct pi_ctl *c) { (void)c; }

static void exercise(struct pi_stage *st)
{
    struct fesla_derr e;
    struct fesla_stage *s = &st->base;
    struct fesla_stage_status ss;
    struct fesla_stage_limits lim;
    s->ops->status(s, &ss, &e);
    s->ops->limits(s, &lim, &e);
    unsigned mask;
    hex_mask(st, 5, &mask, &e);
    /* a trace as if a wave of 40 samples had run, recorded every rtr-th */
    size_t n = 40;
    st->pos = calloc(n, sizeof *st->pos);
    st->lines = calloc(n, 1);
    st->n = n, st->rtr = 1 + (int)(in.chunk % 3), st->started_ns = 1;
    struct fesla_trace_sample buf[64];
    size_t got;
    s->ops->read_trace(s, 0, buf, 64, &got, &e);
    s->ops->clear_fault(s, &e);
    int code;
    gcs_error(&st->c->g, &code, &e);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    in.chunk = 1 + data[0] % 97;
    in.fail_code = data[0] & 0x80 ? FESLA_E_LOST : FESLA_E_IO;
    in.p = data + 1, in.end = data + size;
    in.seg = in.seg_end = in.p;
    struct fesla_option o[] = {{"axes", "1 2 3"}, {"host", "fuzz"}};
    struct fesla_options opts = {2, o};
    void *dev = NULL;
    struct fesla_derr e;
    if (stage_create(NULL, "stage", &opts, &dev, &e) == FESLA_OK) {
        exercise(dev);
        stage_destroy(dev);
    } else if (getenv("FUZZ_VERBOSE")) { /* why a seed stops where it does */
        fprintf(stderr, "stage_create: %s\n", e.message);
    }
    return 0;
}
