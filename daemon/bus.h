/* bus.h — events: published once, delivered to every registered listener.
 *
 * DESIGN §7's events (topics state, cut, acquire, frame, protocol, fault, log, ...) go to
 * whoever registered for them: the PUB socket (server.c), the run file (session.c), a
 * protocol waiting for an event (protocol.c), and whatever is added later (a tracker, a phase
 * trigger). The publisher never names its listeners, so no layer includes the ones above it.
 * publish stamps `seq` (monotonic) and `t` (Unix seconds), serialises the event once and calls
 * each listener in the order they registered. Control thread only.
 */
#ifndef FESLAD_BUS_H
#define FESLAD_BUS_H

#include <jansson.h>
#include <stddef.h>
#include <stdint.h>

/* ev is the event (NULL for one published as text only, e.g. previews); text is its JSON. */
typedef void (*bus_listener_fn)(void *ctx, const char *topic, const json_t *ev, const char *text,
                                size_t len);

#define BUS_LISTENERS 16

struct bus {
    uint64_t seq;
    struct {
        bus_listener_fn fn;
        void *ctx;
    } l[BUS_LISTENERS];
    int n;
};

/* -1 when the table is full (BUS_LISTENERS). */
int bus_listen(struct bus *b, bus_listener_fn fn, void *ctx);
void bus_unlisten(struct bus *b, bus_listener_fn fn, void *ctx);
/* Takes ev. */
void bus_publish(struct bus *b, const char *topic, json_t *ev);
/* For an event built as text by the caller (who put bus_next_seq() in it). */
uint64_t bus_next_seq(struct bus *b);
void bus_publish_text(struct bus *b, const char *topic, const char *text, size_t len);

#endif
