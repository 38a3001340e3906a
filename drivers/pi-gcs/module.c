/* module.c — the pi-gcs module: PI GCS 2.0 controllers (E-727, E-709, E-712) as a stage and,
 * through one of their trigger outputs, as the gate of a pulse picker. The one exported symbol
 * is fesla_driver_entry. */
#include "pi.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char *const pi_transports[] = {"tcp", "serial", "usb", NULL};

static pthread_mutex_t registry_mu = PTHREAD_MUTEX_INITIALIZER;
static struct pi_ctl *registry[8];

static void key_of(const struct pi_link_opts *o, char *k, size_t n)
{
    if (o->transport == 0)
        snprintf(k, n, "tcp %s:%lld", o->host, (long long)o->port);
    else if (o->transport == 1)
        snprintf(k, n, "serial %s", o->device);
    else
        snprintf(k, n, "usb %s", o->usb_serial);
}

/* A link as the options say, errors naming the device. */
static struct gcs_link *open_link(const struct pi_link_opts *o, const char *name, struct fesla_derr *e)
{
    struct gcs_link *l = NULL;
    if (o->transport == 0 && !o->host[0])
        fesla_fail(e, FESLA_E_INVALID, "%s: host: needed for transport = tcp (got nothing)", name);
    else if (o->transport == 1 && !o->device[0])
        fesla_fail(e, FESLA_E_INVALID, "%s: device: needed for transport = serial (got nothing)", name);
    else if (o->transport == 0)
        l = gcs_tcp_open(o->host, (int)o->port, (int)o->timeout_ms, e);
    else if (o->transport == 1)
        l = gcs_serial_open(o->device, (int)o->baud, e);
    else
        l = gcs_usb_open(o->usb_serial, e);
    if (!l && e && strncmp(e->message, name, strlen(name))) { /* name the device */
        char m[sizeof e->message];
        snprintf(m, sizeof m, "%s: %.200s", name, e->message);
        memcpy(e->message, m, sizeof m);
    }
    return l;
}

int pi_ctl_reconnect(struct pi_ctl *c, struct fesla_derr *e)
{
    if (!atomic_load(&c->g.lost))
        return FESLA_OK;
    struct gcs_link *l = open_link(&c->opts, c->name, e);
    if (!l)
        return e->code;
    gcs_replace_link(&c->g, l);
    return FESLA_OK;
}

struct pi_ctl *pi_ctl_get(const struct pi_link_opts *o, const char *name, struct fesla_derr *e)
{
    char key[200];
    key_of(o, key, sizeof key);
    pthread_mutex_lock(&registry_mu);
    for (int i = 0; i < 8; i++)
        if (registry[i] && !strcmp(registry[i]->key, key)) {
            registry[i]->refs++;
            pthread_mutex_unlock(&registry_mu);
            return registry[i];
        }
    int slot = -1;
    for (int i = 0; i < 8 && slot < 0; i++)
        if (!registry[i])
            slot = i;
    struct gcs_link *l = NULL;
    if (slot < 0)
        fesla_fail(e, FESLA_E_INVALID, "%s: too many PI controllers", name);
    else
        l = open_link(o, name, e);
    struct pi_ctl *c = l ? calloc(1, sizeof *c) : NULL;
    if (!c) {
        pthread_mutex_unlock(&registry_mu);
        if (l)
            l->ops->close(l), fesla_fail(e, FESLA_E_NOMEM, "%s: out of memory", name);
        return NULL;
    }
    snprintf(c->key, sizeof c->key, "%s", key);
    snprintf(c->name, sizeof c->name, "%s", name);
    c->opts = *o;
    c->refs = 1;
    gcs_init(&c->g, l, name, (int)o->timeout_ms);
    registry[slot] = c;
    pthread_mutex_unlock(&registry_mu);
    return c;
}

void pi_ctl_put(struct pi_ctl *c)
{
    pthread_mutex_lock(&registry_mu);
    if (--c->refs == 0) {
        for (int i = 0; i < 8; i++)
            if (registry[i] == c)
                registry[i] = NULL;
        gcs_fini(&c->g);
        free(c);
    }
    pthread_mutex_unlock(&registry_mu);
}

void pi_ctl_pending(struct pi_ctl *c)
{
    if (!atomic_exchange(&c->clear_lines, 0))
        return;
    int lines[2] = {atomic_load(&c->gate_line), atomic_load(&c->shutter_line)};
    if (lines[0] <= 0 && lines[1] <= 0)
        return;
    /* a silent controller may only be slow: say it anyway, without waiting; the shutter's own
     * lease is what makes that case safe */
    int blind = atomic_load(&c->g.silent);
    struct fesla_derr e;
    if (blind)
        gcs_send_blind(&c->g, "TWC");
    else
        gcs_cmd(&c->g, &e, "TWC");
    for (int k = 0; k < 2; k++) {
        if (lines[k] <= 0)
            continue;
        if (blind)
            gcs_send_blind(&c->g, "DIO %d 0", lines[k]);
        else
            gcs_cmd(&c->g, &e, "DIO %d 0", lines[k]);
    }
}

void pi_ctl_gate_off(struct pi_ctl *c)
{
    atomic_store(&c->gate_enabled, 0);
    atomic_store(&c->clear_lines, 1);
    /* free link: now; busy: the transaction under way runs pi_ctl_pending when it ends */
    if (pthread_mutex_trylock(&c->g.tx) == 0) {
        pthread_mutex_unlock(&c->g.tx);
        pi_ctl_pending(c);
    }
}

static const struct fesla_factory *const factories[] = {&pi_stage_factory, &pi_gate_factory};

static const struct fesla_module module = {
    .abi_version = FESLA_DRIVER_ABI_VERSION,
    .size = sizeof(struct fesla_module),
    .name = "pi-gcs",
    .description = "PI GCS 2.0 piezo controllers (E-727 and kin) over TCP, RS-232 or USB: the "
                   "stage, and a pulse picker gated by a trigger output",
    .nfactories = sizeof factories / sizeof *factories,
    .factories = factories,
};

__attribute__((visibility("default"))) const struct fesla_module *fesla_driver_entry(void)
{
    return &module;
}
