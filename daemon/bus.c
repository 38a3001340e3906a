/* bus.c — events to listeners (see bus.h). */
#include "bus.h"

#include "clock.h"

#include <stdlib.h>
#include <string.h>

int bus_listen(struct bus *b, bus_listener_fn fn, void *ctx)
{
    if (b->n == BUS_LISTENERS)
        return -1;
    b->l[b->n].fn = fn;
    b->l[b->n].ctx = ctx;
    b->n++;
    return 0;
}

void bus_unlisten(struct bus *b, bus_listener_fn fn, void *ctx)
{
    for (int i = 0; i < b->n; i++)
        if (b->l[i].fn == fn && b->l[i].ctx == ctx) {
            memmove(&b->l[i], &b->l[i + 1], (size_t)(b->n - i - 1) * sizeof b->l[0]);
            b->n--;
            return;
        }
}

uint64_t bus_next_seq(struct bus *b) { return ++b->seq; }

static void deliver(struct bus *b, const char *topic, const json_t *ev, const char *text,
                    size_t len)
{
    for (int i = 0; i < b->n; i++)
        b->l[i].fn(b->l[i].ctx, topic, ev, text, len);
}

void bus_publish(struct bus *b, const char *topic, json_t *ev)
{
    if (!ev)
        return;
    json_object_set_new(ev, "seq", json_integer((json_int_t)bus_next_seq(b)));
    json_object_set_new(ev, "t", json_real(wall_ns() * 1e-9));
    char *text = json_dumps(ev, JSON_COMPACT | JSON_ENSURE_ASCII);
    if (text)
        deliver(b, topic, ev, text, strlen(text));
    free(text);
    json_decref(ev);
}

void bus_publish_text(struct bus *b, const char *topic, const char *text, size_t len)
{
    deliver(b, topic, NULL, text, len);
}
