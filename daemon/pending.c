/* pending.c — replies owed (see pending.h). */
#include "pending.h"

#include <stdlib.h>

struct pending *pending_new(struct pending_list *l, const struct request *r, int kind)
{
    struct pending *p = calloc(1, sizeof *p);
    if (!p)
        return NULL;
    p->kind = kind;
    p->token = ++l->next_token;
    request_keep(&p->req, r);
    p->next = l->head;
    l->head = p;
    return p;
}

struct pending *pending_find(struct pending_list *l, uint64_t token)
{
    for (struct pending *p = l->head; p; p = p->next)
        if (p->token == token)
            return p;
    return NULL;
}

struct pending *pending_of_kind(const struct pending_list *l, int kind)
{
    for (struct pending *p = l->head; p; p = p->next)
        if (p->kind == kind)
            return p;
    return NULL;
}

void pending_drop(struct pending_list *l, struct pending *p)
{
    for (struct pending **q = &l->head; *q; q = &(*q)->next)
        if (*q == p) {
            *q = p->next;
            break;
        }
    request_release(&p->req);
    json_decref(p->extra);
    free(p);
}

void pending_orphan_capture(struct pending_list *l, struct capture *c)
{
    for (struct pending *p = l->head; p; p = p->next)
        if (p->req.capture == c)
            p->req.capture = &l->orphan;
    json_decref(l->orphan.reply);
    l->orphan.reply = NULL;
}

void pending_free_all(struct pending_list *l)
{
    while (l->head)
        pending_drop(l, l->head);
    json_decref(l->orphan.reply);
    l->orphan.reply = NULL;
}
