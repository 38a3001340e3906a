/* ring.h — a single-producer, single-consumer ring of preallocated slots.
 *
 * The camera thread fills slots and the writer thread drains them; neither ever waits for
 * the other: a full ring is the producer's to handle (its overflow policy), an empty one
 * the consumer's. Head and tail are the only shared state, each written by one side, with
 * release/acquire ordering so a slot's contents are visible before its index is.
 */
#ifndef FESLAD_RING_H
#define FESLAD_RING_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

struct ring {
    size_t nslots, slot_size;
    unsigned char *mem;
    _Alignas(64) atomic_size_t head; /* next slot to fill (producer) */
    _Alignas(64) atomic_size_t tail; /* next slot to drain (consumer) */
};

static inline int ring_init(struct ring *r, size_t nslots, size_t slot_size)
{
    r->nslots = nslots;
    r->slot_size = slot_size;
    r->mem = calloc(nslots, slot_size);
    atomic_init(&r->head, 0);
    atomic_init(&r->tail, 0);
    return r->mem ? 0 : -1;
}

static inline void ring_free(struct ring *r)
{
    free(r->mem);
    r->mem = NULL;
}

/* Producer: the slot to fill next, or NULL if the ring is full. */
static inline void *ring_reserve(struct ring *r)
{
    size_t h = atomic_load_explicit(&r->head, memory_order_relaxed);
    size_t t = atomic_load_explicit(&r->tail, memory_order_acquire);
    if (h - t >= r->nslots)
        return NULL;
    return r->mem + (h % r->nslots) * r->slot_size;
}

static inline void ring_commit(struct ring *r)
{
    atomic_fetch_add_explicit(&r->head, 1, memory_order_release);
}

/* Consumer: the oldest filled slot, or NULL if the ring is empty. */
static inline void *ring_peek(struct ring *r)
{
    size_t t = atomic_load_explicit(&r->tail, memory_order_relaxed);
    size_t h = atomic_load_explicit(&r->head, memory_order_acquire);
    if (t == h)
        return NULL;
    return r->mem + (t % r->nslots) * r->slot_size;
}

static inline void ring_release(struct ring *r)
{
    atomic_fetch_add_explicit(&r->tail, 1, memory_order_release);
}

static inline size_t ring_used(struct ring *r)
{
    return atomic_load_explicit(&r->head, memory_order_acquire) -
           atomic_load_explicit(&r->tail, memory_order_acquire);
}

#endif
