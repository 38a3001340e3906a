/* internal.h — what the planner's files share and nobody else sees.
 *
 * The planner is a pipeline, one file per stage:
 *   pattern.c   JSON -> validated parts (surfaces in the sample frame)
 *   surface.c   bounded-surface distances, voxel radii
 *   model.c     stage model: discretisation, model family, robust feed-forward
 *   shaper.c    input shapers (ZV, ZVD, EI)
 *   profile.c   1-D jerk-limited time laws
 *   septic.c    gate-off connectors (degree-7 Hermite moves)
 *   traj.c      the raw trajectory: a list of pieces evaluated at any time
 *   raster.c    parts -> pieces (lines, rings, helices, spirals) and their speeds
 *   plan.c      pieces -> shaped, fed-forward samples with robust gating (the stream)
 *   verify.c    the plan replayed over the uncertainty box: complete, partial or refused
 *   coverage.c  surface sampling for the coverage measure
 *   placement.c judging delivered pulses: distance, keep-outs, coverage
 *   evaluate.c  replaying a plan through a (possibly wrong) model and judging the pulses
 */
#ifndef FESLA_PATTERNS_INTERNAL_H
#define FESLA_PATTERNS_INTERNAL_H

#include "fesla-patterns.h"

#include <complex.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* ---- 3-vectors -------------------------------------------------------------------------- */

static inline void v3_set(double r[3], double x, double y, double z) { r[0] = x, r[1] = y, r[2] = z; }
static inline void v3_copy(double r[3], const double a[3]) { r[0] = a[0], r[1] = a[1], r[2] = a[2]; }
static inline double v3_dot(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static inline double v3_norm(const double a[3]) { return sqrt(v3_dot(a, a)); }
static inline void v3_sub(double r[3], const double a[3], const double b[3])
{
    r[0] = a[0] - b[0], r[1] = a[1] - b[1], r[2] = a[2] - b[2];
}
static inline void v3_add(double r[3], const double a[3], const double b[3])
{
    r[0] = a[0] + b[0], r[1] = a[1] + b[1], r[2] = a[2] + b[2];
}
static inline void v3_scale(double r[3], const double a[3], double s)
{
    r[0] = a[0] * s, r[1] = a[1] * s, r[2] = a[2] * s;
}
/* r = a + s*b */
static inline void v3_axpy(double r[3], const double a[3], double s, const double b[3])
{
    r[0] = a[0] + s * b[0], r[1] = a[1] + s * b[1], r[2] = a[2] + s * b[2];
}
static inline void v3_cross(double r[3], const double a[3], const double b[3])
{
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2],
           z = a[0] * b[1] - a[1] * b[0];
    r[0] = x, r[1] = y, r[2] = z;
}
static inline double v3_dist(const double a[3], const double b[3])
{
    double d[3];
    v3_sub(d, a, b);
    return v3_norm(d);
}
static inline void v3_normalize(double r[3], const double a[3]) { v3_scale(r, a, 1.0 / v3_norm(a)); }

static inline double clampd(double x, double lo, double hi) { return x < lo ? lo : x > hi ? hi : x; }
static inline double sqr(double x) { return x * x; }

/* ---- errors ----------------------------------------------------------------------------- */

void fesla__error(fesla_error *e, const char *field, const char *value, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

/* ---- patterns (pattern.c) --------------------------------------------------------------- */

enum part_type { PART_PLANE, PART_ARC, PART_CYLINDER, PART_CUP };

struct keep_out {
    double c[3];
    double r;
};

/* One surface after flattening "multi". Angles in radians. */
struct part {
    enum part_type type;
    char path[96]; /* where it came from in the JSON, for messages: "parts[1]" or "" */
    double c[3];
    double lateral_um, axial_um; /* voxel full diameters */
    double spacing_um;           /* largest distance between consecutive pulses */
    double tol_um;
    /* plane: n normal, u along width, v along height */
    double n[3], u[3], v[3];
    double width, height;
    /* arc and cylinder: axis a, e1 at angle 0, e2 = a x e1; cup: a = opening */
    double a[3], e1[3], e2[3];
    double radius;
    double start, span;  /* arc: start angle and span; cylinder: 0 and 2 pi */
    double edge[2][2];   /* (cos, sin) of start and of start + span: the span's edges */
    double length;       /* arc height or cylinder length, along a */
    double half_angle;   /* cup opening half-angle */
    double cos_half, sin_half;
    int nkeep;
    struct keep_out *keep;
};

struct fesla_pattern {
    int nparts, cap;
    struct part *parts;
    char *json;
};
/* Override every part's tolerance (and the JSON that describes the pattern). */
void pattern_set_tolerance(fesla_pattern *p, double tol);

/* ---- surfaces (surface.c) --------------------------------------------------------------- */

double surface_distance(const struct part *p, const double x[3]);
bool part_in_keep_out(const struct part *p, const double x[3], double margin);
/* Radius of the ablation voxel (ellipsoid, z = optical axis) along unit direction d. */
double voxel_radius(const struct part *p, const double d[3]);
/* Surface area (ignoring keep-outs) and a point on the surface closest to the start side. */
double part_area(const struct part *p);

/* ---- model (model.c) -------------------------------------------------------------------- */

/* One axis discretised at the plan rate: x[n+1] = Ad x[n] + Bd u[n]. Inter-sample values come
 * from the same matrices computed for a fraction of the sample. */
struct axis_dt {
    double w, zeta;
    double Ad[2][2], Bd[2];
};
void axis_discretise(struct axis_dt *a, double f_hz, double zeta, double dt);

/* What one axis of one stage is: the model's parameters, or a point of its box. */
struct axis_params {
    double f_hz, zeta, gain, delay_s;
};

/* One axis simulated exactly with its input held per sample, delayed by (whole + frac)
 * samples and scaled by gain about a reference, in deviation coordinates y = x - ref, so
 * that the state is zero at rest at the reference:
 *   y[n+1] = Ad y[n] + c_old v[n - whole - 1] + c_new v[n - whole],  v = gain (u - ref). */
struct axis_sim {
    double w, zeta, gain;
    int whole;
    double frac;
    double Ad[2][2], c_old[2], c_new[2];
};
void axis_sim_init(struct axis_sim *s, const struct axis_params *p, double dt);
/* Position row at tau in [0, dt] into a sample: y(tau) = a.y + b_old v_old + b_new v_new. */
struct axis_phase {
    double a[2], b_old, b_new;
};
void axis_sim_phase(const struct axis_sim *s, double tau, double dt, struct axis_phase *ph);

/* The stages a plan must work for: the nominal one, every corner of the uncertainty box (all
 * axes at the same corner of their own box) and its centre (docs/planner.md "The box"). */
#define MAX_FAMILY 18
struct member {
    struct axis_params ax[3];
    char label[64]; /* "nominal", "f-10%,zeta-30%", "delay+10us", "centre", ... */
};
struct family {
    int n;
    struct member m[MAX_FAMILY];
};
void model_family(const fesla_model *m, struct family *fam);
/* The axis parameters of a model's nominal stage. */
void model_nominal(const fesla_model *m, struct member *out);

/* Feed-forward u = ref + (x + tau*v + kappa*a - ref) / gain per axis, centred on the family so
 * that the worst-case tracking error of the quasi-static terms is halved (docs/planner.md),
 * with the command evaluated `advance` seconds ahead (the family's middle delay plus half a
 * hold); each axis' own delay residual is folded into its tau and kappa. Also the spreads. */
struct feedforward {
    double advance;
    double tau[3], kappa[3], gain[3];
    double tau_spread[3];   /* max - min over the family of the velocity-lag coefficient (s) */
    double kappa_spread[3]; /* max - min of the acceleration coefficient (s^2) */
};
void model_feedforward(const fesla_model *m, const struct family *fam, double dt,
                       struct feedforward *ff);

/* ---- shapers (shaper.c) ----------------------------------------------------------------- */

#define MAX_IMPULSES 4
struct shaper {
    int n;
    double t[MAX_IMPULSES], A[MAX_IMPULSES];
};
/* Per-axis shapers sharing one mean delay, so a straight line stays on its line. */
struct shaping {
    fesla_shaper kind;
    struct shaper ax[3];
    double dbar;         /* common mean delay */
    double tmin, tmax;   /* earliest and latest impulse over all axes */
};
void shaping_design(struct shaping *s, fesla_shaper kind, const fesla_model *m);
/* S_axis(i w) = sum A_k exp(-i w t_k) */
double complex shaping_response(const struct shaping *s, int axis, double w);
const char *shaper_name(fesla_shaper k);

/* ---- 1-D time laws (profile.c) ---------------------------------------------------------- */

/* Piecewise constant jerk. Segments live in a pool shared by a trajectory. */
struct jseg {
    double t0, dur, j;
    double s, v, a; /* state at t0 */
};
struct segpool {
    struct jseg *seg;
    int n, cap;
    bool oom;
};
struct profile {
    int first, n; /* range in the pool */
    double s0, v0;
    double T;
};
void profile_begin(struct profile *p, struct segpool *pool, double s0, double v0);
void profile_push(struct profile *p, struct segpool *pool, double dur, double jerk);
/* Cruise at the current speed for a distance (or time). */
void profile_cruise_dist(struct profile *p, struct segpool *pool, double dist);
void profile_cruise_time(struct profile *p, struct segpool *pool, double t);
/* Jerk-limited change of speed to v1 with zero acceleration at both ends. */
void profile_change(struct profile *p, struct segpool *pool, double v1, double amax, double jmax);
/* Distance and time of such a change. */
void speed_change_cost(double v0, double v1, double amax, double jmax, double *dist, double *time);
/* Go a distance L starting and ending at speed ve, as fast as vcap, amax, jmax allow. */
void profile_bump(struct profile *p, struct segpool *pool, double L, double ve, double vcap,
                  double amax, double jmax);
void profile_end_state(const struct profile *p, const struct segpool *pool, double *s, double *v,
                       double *a);
/* dst = offset + scale * src, segments copied into dpool. */
void profile_copy(struct profile *dst, struct segpool *dpool, const struct profile *src,
                  const struct segpool *spool, double scale, double offset);
/* Evaluate at tau in [0, T]: s, v, a, j. */
void profile_eval(const struct profile *p, const struct segpool *pool, double tau, double out[4]);

/* ---- connectors (septic.c) -------------------------------------------------------------- */

struct kstate {
    double p[3], v[3], a[3], j[3];
};
struct septic {
    double c[3][8];
};
void septic_fit(struct septic *s, const struct kstate *a, const struct kstate *b, double T);
/* Shortest duration (>= tmin) for which the connector keeps |v|,|a|,|j| within limits. */
double septic_min_time(const struct kstate *a, const struct kstate *b, double vmax, double amax,
                       double jmax, double tmin);
void septic_eval(const struct septic *s, double tau, struct kstate *out);

/* ---- raw trajectory (traj.c) ------------------------------------------------------------ */

enum piece_kind { PIECE_HOLD, PIECE_SEPTIC, PIECE_LINE, PIECE_RING, PIECE_SPIRAL };

struct piece {
    enum piece_kind kind;
    double t0, T;
    int cut;  /* >= 0: gate may open while the shaped motion is inside this piece */
    double cut_T; /* > 0: only within its first cut_T seconds (a spiral's stop is not cut) */
    int part; /* index of the surface it cuts (or -1) */
    double lag; /* shaped position at time t is this piece's path at raw time t - lag */
    union {
        struct {
            double p[3];
        } hold;
        struct septic sep;
        struct {
            double p0[3], d[3];
            struct profile prof;
        } line;
        /* p = c + Re[A e^{i th}] + ax * h,  th = prof(t), h = axial(t) */
        struct {
            double c[3], Are[3], Aim[3], ax[3];
            struct profile prof, axial;
        } ring;
        /* p = c + R [cos th o + sin th Re[B e^{i ph}]],  ph = prof(t), th = colat(t) */
        struct {
            double c[3], o[3], Are[3], Aim[3], R;
            struct profile prof, colat;
        } spiral;
    };
};

struct traj {
    struct piece *p;
    int n, cap;
    double t; /* end time */
    struct segpool pool;
    bool oom;
};
void traj_init(struct traj *t);
void traj_free(struct traj *t);
struct piece *traj_push(struct traj *t, enum piece_kind kind);
/* Evaluate piece i at absolute time t (clamped into the piece). */
void piece_eval(const struct traj *tr, int i, double t, struct kstate *out);
/* Index of the piece containing t, searching forward from *cursor (times only increase). */
int traj_find(const struct traj *tr, double t, int *cursor);
void traj_eval(const struct traj *tr, double t, int *cursor, struct kstate *out);
void traj_end_state(const struct traj *tr, struct kstate *out);
/* Append a copy of piece i of src (profiles re-based into dst's pool) at dst's end time. */
int traj_adopt(struct traj *dst, const struct traj *src, int i);

/* ---- raster (raster.c) ------------------------------------------------------------------ */

/* The numbers that turn a model family and the options into speeds and margins. */
struct design {
    double vmax, amax, jmax;  /* limits on actual motion, with margin */
    double rep_hz;
    double tol_gate;          /* gate opens only if every model is this close to the surface */
    double tau_spread[3];     /* lag-coefficient spread over the family, per axis (s) */
    double kappa_spread[3];   /* acceleration-coefficient spread, per axis (s^2) */
    double speed;             /* user knob */
    double density;           /* >= 1: passes that much closer than the voxel needs */
    struct shaping shape;
    double t_pre, t_post;     /* settle time before an edge, margin after */
    double t_approach;        /* shortest robust approach to a cut */
    double normal_budget_um;  /* allowed normal error from curvature on the worst model */
    const fesla_model *model;
    const fesla_plan_options *opt;
    const struct family *fam;
    const struct feedforward *ff;
};

struct raster_out {
    char name[32];
    double cut_length_um; /* planned */
    bool stage_clipped;   /* part of the surface lies outside the stage range */
};

/* Append the pieces that cut part `pi`, starting from the trajectory's current end state.
 * Returns 0, or -1 with err filled in. */
int raster_part(struct traj *tr, const fesla_pattern *pat, int pi, const struct design *d,
                struct raster_out *ro, fesla_error *err);
/* A robust gate-off move to state b (approach, travel between parts, return). */
void traj_move(struct traj *tr, const struct kstate *b, const struct design *d, double tmin);

/* ---- coverage (coverage.c) -------------------------------------------------------------- */

struct coverage;
struct coverage *coverage_new(const fesla_pattern *pat, double grid_um, int64_t max_points);
/* The same with each grid point jittered inside its cell (stratified sampling). */
struct coverage *coverage_new_sampled(const fesla_pattern *pat, double grid_um,
                                      int64_t max_points, bool jitter);
int64_t coverage_part_points(const struct coverage *c, int part);
void coverage_mark(struct coverage *c, const double x[3]);
#define COVERAGE_SETS 16
void coverage_mark_sets(struct coverage *c, const double (*x)[3], int nsets);
/* n pulses of nsets sets each, x[k * nsets + s]: the same marks as n coverage_mark_sets(),
 * cheaper when pulses are dense (pulse by pulse when memory for that is short). */
void coverage_mark_many(struct coverage *c, const double (*x)[3], int64_t n, int nsets);
double coverage_value(const struct coverage *c);
double coverage_part_value(const struct coverage *c, int set, int part);
void coverage_free(struct coverage *c);

/* ---- verification over the box (verify.c) ----------------------------------------------- */

struct verify;
struct verify *verify_new(const fesla_pattern *pat, const struct family *fam);
void verify_pulse(struct verify *v, int part, const double (*pos)[3]);
int verify_result(struct verify *v, fesla_box_result *r, double *part_cov,
                  fesla_error *err);
void verify_free(struct verify *v);

/* ---- plan internals used by evaluate.c -------------------------------------------------- */

const fesla_pattern *plan_pattern(const fesla_plan *p);
const fesla_model *plan_model(const fesla_plan *p);
const fesla_plan_options *plan_options(const fesla_plan *p);
int plan_warnings(const fesla_plan *p, char (*w)[192], int max);

#endif
