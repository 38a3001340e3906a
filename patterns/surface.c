/* surface.c — the exact geometry every accuracy claim is measured against.
 *
 * Distances are to the *bounded* surface: a pulse 0.3 µm past the end of a plane is 0.3 µm off
 * the intended surface even though it lies in the plane's extension. The planner's robust gate
 * and the evaluator both use these functions; the test suite checks them against an
 * independent implementation.
 */
#include "internal.h"

static double plane_distance(const struct part *p, const double x[3])
{
    double q[3];
    v3_sub(q, x, p->c);
    double dn = v3_dot(q, p->n);
    double du = fmax(fabs(v3_dot(q, p->u)) - p->width / 2, 0);
    double dv = fmax(fabs(v3_dot(q, p->v)) - p->height / 2, 0);
    return sqrt(dn * dn + du * du + dv * dv);
}

/* Part of a cylinder: inside the angular span the nearest point shares the point's angle;
 * outside it lies on the nearer straight edge of the patch. Which side of the span's edges the
 * point lies on is told by cross products, without the atan2 that used to cost as much as the
 * rest of the planner's gate on arcs. */
static double arc_distance(const struct part *p, const double x[3])
{
    double q[3];
    v3_sub(q, x, p->c);
    double h = v3_dot(q, p->a);
    double dh = fmax(fabs(h) - p->length / 2, 0);
    double r1 = v3_dot(q, p->e1), r2 = v3_dot(q, p->e2);
    double rho = sqrt(r1 * r1 + r2 * r2);
    if (p->span >= 2 * M_PI - 1e-12)
        return sqrt(sqr(rho - p->radius) + dh * dh);
    const double *d0 = p->edge[0], *d1 = p->edge[1];
    double after_start = d0[0] * r2 - d0[1] * r1, before_end = r1 * d1[1] - r2 * d1[0];
    bool inside = p->span <= M_PI ? after_start >= 0 && before_end >= 0
                                  : !(after_start < 0 && before_end < 0);
    if (inside)
        return sqrt(sqr(rho - p->radius) + dh * dh);
    /* the nearer edge is the one at the smaller angle from the point's */
    const double *d = r1 * d1[0] + r2 * d1[1] > r1 * d0[0] + r2 * d0[1] ? d1 : d0;
    double e[3];
    double hc = clampd(h, -p->length / 2, p->length / 2);
    for (int i = 0; i < 3; i++)
        e[i] = p->c[i] + p->radius * (d[0] * p->e1[i] + d[1] * p->e2[i]) + hc * p->a[i];
    return v3_dist(x, e);
}

/* Sphere minus the cap within half_angle of the opening: inside the cone the nearest point is
 * on the rim circle. The cone test is sin(beta - half_angle) >= 0 for beta the angle from the
 * opening, written without the atan2 that used to dominate the planner's profile. */
static double cup_distance(const struct part *p, const double x[3])
{
    double q[3];
    v3_sub(q, x, p->c);
    double along = v3_dot(q, p->a);
    double perp[3];
    v3_axpy(perp, q, -along, p->a);
    double rp = v3_norm(perp);
    if (rp * p->cos_half - along * p->sin_half >= 0)
        return fabs(v3_norm(q) - p->radius);
    return sqrt(sqr(along - p->radius * p->cos_half) + sqr(rp - p->radius * p->sin_half));
}

double surface_distance(const struct part *p, const double x[3])
{
    switch (p->type) {
    case PART_PLANE:
        return plane_distance(p, x);
    case PART_ARC:
    case PART_CYLINDER:
        return arc_distance(p, x);
    case PART_CUP:
        return cup_distance(p, x);
    }
    return INFINITY;
}

bool part_in_keep_out(const struct part *p, const double x[3], double margin)
{
    for (int i = 0; i < p->nkeep; i++)
        if (v3_dist(x, p->keep[i].c) < p->keep[i].r + margin)
            return true;
    return false;
}

double voxel_radius(const struct part *p, const double d[3])
{
    double a = p->lateral_um / 2, c = p->axial_um / 2;
    double q = (d[0] * d[0] + d[1] * d[1]) / (a * a) + d[2] * d[2] / (c * c);
    return 1.0 / sqrt(q / v3_dot(d, d));
}

double part_area(const struct part *p)
{
    switch (p->type) {
    case PART_PLANE:
        return p->width * p->height;
    case PART_ARC:
    case PART_CYLINDER:
        return p->radius * p->span * p->length;
    case PART_CUP:
        return 2 * M_PI * p->radius * p->radius * (1 + cos(p->half_angle));
    }
    return 0;
}
