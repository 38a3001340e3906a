/* traj.c — the raw trajectory: an ordered list of pieces, each a closed-form function of time.
 *
 * Pieces are holds, septic connectors, straight lines, rings/helices and spherical spirals.
 * Everything the plan needs (position, velocity, acceleration, jerk) is evaluated exactly from
 * the piece's formula at any time, so sampling, shaping (which looks back in time) and the
 * feed-forward never differentiate numerically. Time inside a piece is measured from the
 * piece's start; the plan converts integer sample indices to seconds itself.
 */
#include "internal.h"

#include <stdlib.h>
#include <string.h>

void traj_init(struct traj *t) { memset(t, 0, sizeof *t); }

void traj_free(struct traj *t)
{
    free(t->p);
    free(t->pool.seg);
    memset(t, 0, sizeof *t);
}

struct piece *traj_push(struct traj *t, enum piece_kind kind)
{
    if (t->n == t->cap) {
        int cap = t->cap ? t->cap * 2 : 64;
        struct piece *p = realloc(t->p, cap * sizeof *p);
        if (!p) {
            t->oom = true;
            return NULL;
        }
        t->p = p;
        t->cap = cap;
    }
    struct piece *p = &t->p[t->n++];
    memset(p, 0, sizeof *p);
    p->kind = kind;
    p->t0 = t->t;
    p->cut = -1;
    p->part = -1;
    return p;
}

static void ring_eval(const struct piece *pc, const double pr[4], const double h[4],
                      struct kstate *o)
{
    double th = pr[0], w = pr[1], al = pr[2], je = pr[3];
    double c = cos(th), s = sin(th);
    for (int k = 0; k < 3; k++) {
        double R0 = pc->ring.Are[k] * c - pc->ring.Aim[k] * s;  /* Re[A e^{i th}] */
        double R1 = -pc->ring.Are[k] * s - pc->ring.Aim[k] * c; /* d/dth */
        double ax = pc->ring.ax[k];
        o->p[k] = pc->ring.c[k] + R0 + ax * h[0];
        o->v[k] = R1 * w + ax * h[1];
        o->a[k] = -R0 * w * w + R1 * al + ax * h[2];
        o->j[k] = -R1 * w * w * w - 3 * R0 * w * al + R1 * je + ax * h[3];
    }
}

/* q = cos th o + sin th W(ph), both angles functions of time; derivatives by the chain rule. */
static void spiral_eval(const struct piece *pc, const double ph[4], const double th[4],
                        struct kstate *o)
{
    double f = ph[0], f1 = ph[1], f2 = ph[2], f3 = ph[3];
    double t = th[0], t1 = th[1], t2 = th[2], t3 = th[3];
    double ct = cos(t), st = sin(t), cf = cos(f), sf = sin(f), R = pc->spiral.R;
    double al = -(ct * t1 * t1 + st * t2);
    double be = ct * t2 - st * t1 * t1 - st * f1 * f1;
    double ga = 2 * ct * t1 * f1 + st * f2;
    double al1 = st * t1 * t1 * t1 - 3 * ct * t1 * t2 - st * t3;
    double be1 = -3 * st * t1 * t2 + ct * t3 - ct * t1 * t1 * t1 - ct * t1 * f1 * f1 -
                 2 * st * f1 * f2;
    double ga1 = -2 * st * t1 * t1 * f1 + 2 * ct * t2 * f1 + 3 * ct * t1 * f2 + st * f3;
    for (int i = 0; i < 3; i++) {
        double W = pc->spiral.Are[i] * cf - pc->spiral.Aim[i] * sf;
        double W1 = -pc->spiral.Are[i] * sf - pc->spiral.Aim[i] * cf;
        double oo = pc->spiral.o[i];
        o->p[i] = pc->spiral.c[i] + R * (ct * oo + st * W);
        o->v[i] = R * (-st * t1 * oo + ct * t1 * W + st * W1 * f1);
        o->a[i] = R * (al * oo + be * W + ga * W1);
        o->j[i] = R * (al1 * oo + (be1 - ga * f1) * W + (ga1 + be * f1) * W1);
    }
}

void piece_eval(const struct traj *tr, int i, double t, struct kstate *o)
{
    const struct piece *pc = &tr->p[i];
    double tau = clampd(t - pc->t0, 0, pc->T);
    double pr[4];
    switch (pc->kind) {
    case PIECE_HOLD:
        v3_copy(o->p, pc->hold.p);
        memset(o->v, 0, sizeof o->v);
        memset(o->a, 0, sizeof o->a);
        memset(o->j, 0, sizeof o->j);
        break;
    case PIECE_SEPTIC:
        septic_eval(&pc->sep, tau, o);
        break;
    case PIECE_LINE:
        profile_eval(&pc->line.prof, &tr->pool, tau, pr);
        for (int k = 0; k < 3; k++) {
            o->p[k] = pc->line.p0[k] + pr[0] * pc->line.d[k];
            o->v[k] = pr[1] * pc->line.d[k];
            o->a[k] = pr[2] * pc->line.d[k];
            o->j[k] = pr[3] * pc->line.d[k];
        }
        break;
    case PIECE_RING: {
        double h[4];
        profile_eval(&pc->ring.prof, &tr->pool, tau, pr);
        profile_eval(&pc->ring.axial, &tr->pool, tau, h);
        ring_eval(pc, pr, h, o);
        break;
    }
    case PIECE_SPIRAL: {
        double th[4];
        profile_eval(&pc->spiral.prof, &tr->pool, tau, pr);
        profile_eval(&pc->spiral.colat, &tr->pool, tau, th);
        spiral_eval(pc, pr, th, o);
        break;
    }
    }
}

int traj_find(const struct traj *tr, double t, int *cursor)
{
    int i = *cursor;
    if (i < 0 || i >= tr->n)
        i = 0;
    while (i > 0 && t < tr->p[i].t0)
        i--;
    while (i + 1 < tr->n && t >= tr->p[i + 1].t0)
        i++;
    *cursor = i;
    return i;
}

void traj_eval(const struct traj *tr, double t, int *cursor, struct kstate *o)
{
    piece_eval(tr, traj_find(tr, t, cursor), t, o);
}

void traj_end_state(const struct traj *tr, struct kstate *o)
{
    if (tr->n == 0) {
        memset(o, 0, sizeof *o);
        return;
    }
    piece_eval(tr, tr->n - 1, tr->t, o);
}

int traj_adopt(struct traj *dst, const struct traj *src, int i)
{
    const struct piece *sp = &src->p[i];
    struct piece copy = *sp;
    switch (sp->kind) {
    case PIECE_LINE:
        profile_copy(&copy.line.prof, &dst->pool, &sp->line.prof, &src->pool, 1, 0);
        break;
    case PIECE_RING:
        profile_copy(&copy.ring.prof, &dst->pool, &sp->ring.prof, &src->pool, 1, 0);
        profile_copy(&copy.ring.axial, &dst->pool, &sp->ring.axial, &src->pool, 1, 0);
        break;
    case PIECE_SPIRAL:
        profile_copy(&copy.spiral.prof, &dst->pool, &sp->spiral.prof, &src->pool, 1, 0);
        profile_copy(&copy.spiral.colat, &dst->pool, &sp->spiral.colat, &src->pool, 1, 0);
        break;
    default:
        break;
    }
    struct piece *pc = traj_push(dst, sp->kind);
    if (!pc || dst->pool.oom)
        return -1;
    double t0 = pc->t0;
    *pc = copy;
    pc->t0 = t0;
    dst->t = t0 + pc->T;
    return 0;
}
