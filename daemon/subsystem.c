/* subsystem.c — the table of subsystems and their commands (see subsystem.h). */
#include "subsystem.h"

#include "feslad.h"
#include "log.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Filled by constructors before main(), read-only afterwards: the table of contents, not
 * state. Each daemon keeps its subsystems' states in d->sub_state. */
static const struct subsystem *table[SUBSYSTEMS_MAX];
static size_t ntable;

void subsystem_register(const struct subsystem *s)
{
    if (ntable == SUBSYSTEMS_MAX) {
        fprintf(stderr, "feslad: more than %d subsystems (SUBSYSTEMS_MAX)\n", SUBSYSTEMS_MAX);
        abort();
    }
    size_t i = ntable++;
    while (i > 0 && table[i - 1]->order > s->order) { /* sorted by order, stable */
        table[i] = table[i - 1];
        i--;
    }
    table[i] = s;
}

const struct subsystem *const *subsystems(size_t *n)
{
    *n = ntable;
    return table;
}

static size_t index_of(const struct subsystem *s)
{
    for (size_t i = 0; i < ntable; i++)
        if (table[i] == s)
            return i;
    return SUBSYSTEMS_MAX;
}

void *subsystem_state(struct daemon *d, const struct subsystem *s)
{
    size_t i = index_of(s);
    return i < SUBSYSTEMS_MAX ? d->sub_state[i] : NULL;
}

int subsystems_start(struct daemon *d, char *err, size_t n)
{
    for (size_t i = 0; i < ntable; i++) /* a name given twice would hide one of the two */
        for (const struct command *c = table[i]->commands; c && c->name; c++)
            if (command_find(c->name) != c) {
                snprintf(err, n, "command %s: registered twice (subsystem %s)", c->name,
                         table[i]->name);
                return -1;
            }
    for (size_t i = 0; i < ntable; i++) {
        if (!table[i]->start)
            continue;
        if (table[i]->start(d, &d->sub_state[i], err, n)) {
            d->sub_started = i;
            subsystems_stop(d);
            return -1;
        }
    }
    d->sub_started = ntable;
    return 0;
}

void subsystems_tick(struct daemon *d)
{
    for (size_t i = 0; i < d->sub_started; i++)
        if (table[i]->tick)
            table[i]->tick(d, d->sub_state[i]);
}

void subsystems_status(struct daemon *d, json_t *status)
{
    for (size_t i = 0; i < d->sub_started; i++)
        if (table[i]->status)
            table[i]->status(d, d->sub_state[i], status);
}

const char *subsystems_state(struct daemon *d)
{
    for (size_t i = 0; i < d->sub_started; i++) {
        const char *s = table[i]->state ? table[i]->state(d, d->sub_state[i]) : NULL;
        if (s)
            return s;
    }
    return NULL;
}

void subsystems_stop(struct daemon *d)
{
    for (size_t i = d->sub_started; i-- > 0;) {
        if (table[i]->stop)
            table[i]->stop(d, d->sub_state[i]);
        d->sub_state[i] = NULL;
    }
    d->sub_started = 0;
}

const struct command *command_find(const char *name)
{
    for (size_t i = 0; i < ntable; i++)
        for (const struct command *c = table[i]->commands; c && c->name; c++)
            if (!strcmp(c->name, name))
                return c;
    return NULL;
}

static int by_name(const void *a, const void *b)
{
    return strcmp(*(const char *const *)a, *(const char *const *)b);
}

void command_names(char *buf, size_t n)
{
    const char *names[256];
    size_t k = 0;
    for (size_t i = 0; i < ntable; i++)
        for (const struct command *c = table[i]->commands; c && c->name && k < 256; c++)
            names[k++] = c->name;
    qsort(names, k, sizeof names[0], by_name);
    buf[0] = 0;
    for (size_t i = 0; i < k; i++)
        snprintf(buf + strlen(buf), n - strlen(buf), "%s%s", i ? ", " : "", names[i]);
}
