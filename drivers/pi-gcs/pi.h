/* pi.h — what the pi-gcs module's devices share: one controller connection each.
 *
 * The stage and the gate (a pulse picker whose TTL gate input is wired to one of the
 * controller's trigger outputs) are configured in their own sections with the same transport
 * options; devices naming the same transport and address share one struct pi_ctl, as the
 * two functions of one controller must.
 */
#ifndef PI_GCS_PI_H
#define PI_GCS_PI_H

#include "fesla-driver-util.h"
#include "gcs.h"

#include <pthread.h>
#include <stdatomic.h>
#include <time.h>

struct pi_link_opts {
    int transport;                 /* 0 tcp, 1 serial, 2 usb */
    char host[FESLA_OPT_STRLEN];
    int64_t port;
    char device[FESLA_OPT_STRLEN];
    int64_t baud;
    char usb_serial[FESLA_OPT_STRLEN];
    int64_t timeout_ms;
};

#define PI_LINK_OPTIONS(type)                                                                      \
    {"transport", FESLA_OPT_ENUM, offsetof(type, l.transport), "tcp", 0, 0, pi_transports,      \
     "how the controller is reached"},                                                             \
    {"host", FESLA_OPT_STRING, offsetof(type, l.host), "", 0, 0, NULL, "tcp: its address"},     \
    {"port", FESLA_OPT_INT, offsetof(type, l.port), "50000", 1, 65535, NULL, "tcp: its port"},  \
    {"device", FESLA_OPT_STRING, offsetof(type, l.device), "", 0, 0, NULL,                      \
     "serial: the port (e.g. /dev/fesla/stage)"},                                                  \
    {"baud", FESLA_OPT_INT, offsetof(type, l.baud), "115200", 1200, 4000000, NULL,             \
     "serial: the rate"},                                                                          \
    {"usb_serial", FESLA_OPT_STRING, offsetof(type, l.usb_serial), "", 0, 0, NULL,              \
     "usb: the controller's serial number (empty: the first PI controller)"},                      \
    {"timeout_ms", FESLA_OPT_INT, offsetof(type, l.timeout_ms), "1000", 10, 60000, NULL,        \
     "how long a reply may take"}

extern const char *const pi_transports[];

struct pi_ctl {
    char key[200], name[64];
    struct pi_link_opts opts;      /* to connect again */
    int refs;
    struct gcs g;
    /* the gate's part: whether the picker may follow the wave's trigger points */
    atomic_int gate_enabled;
    atomic_int gate_line;          /* 0: no gate configured */
    atomic_int shutter_line;       /* the stage's output to a line-driven shutter, 0: none */
    atomic_int clear_lines;        /* safe() asked for the line low while tx was busy */
};

/* Connect (or share) the controller named by these options. */
struct pi_ctl *pi_ctl_get(const struct pi_link_opts *o, const char *name, struct fesla_derr *e);
void pi_ctl_put(struct pi_ctl *c);
/* A lost controller (unplugged, rebooted, its TCP connection dropped): connect again with the
 * same options. FESLA_OK if it was not lost or is back. */
int pi_ctl_reconnect(struct pi_ctl *c, struct fesla_derr *e);
/* Drive the gate's output low and forget its trigger points, now if the link is free, else as
 * soon as the transaction under way ends. Any thread. */
void pi_ctl_gate_off(struct pi_ctl *c);
/* Called by whoever ends a transaction: carries out a pending gate_off. */
void pi_ctl_pending(struct pi_ctl *c);

extern const struct fesla_factory pi_stage_factory, pi_gate_factory;

#endif
