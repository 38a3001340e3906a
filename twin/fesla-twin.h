/* fesla-twin.h — a digital twin of the embryo: the paper's coarse-grained cortical-pulling model.
 *
 * A centrosome nucleates microtubules (MTs) at rate gamma in all directions; they grow at Vg and
 * undergo catastrophe at rate lambda. M stoichiometric force generators (FGs) cover a spherical
 * cortex of radius W. A growing MT that reaches a free FG binds it and pulls the centrosome
 * toward the FG with f0; a bound MT detaches at rate kappa; an MT that reaches the cortex
 * anywhere else undergoes catastrophe. The centrosome moves along y against a drag eta. The
 * model, its linear stability analysis and its front-tracking scheme are the paper's (STAR
 * Methods, "Coarse-grained model of cortical pulling"); docs/twin.md says what is exact, what
 * the paper approximates and how a laser cut enters the model.
 *
 * Two versions share one geometry:
 *   mean-field     P(phi, azimuth), the probability that an FG is bound, on n_polar equal-area
 *                  bands (x n_azimuth sectors; 1 sector is the paper's axisymmetric model);
 *   stochastic     M discrete FGs at seeded random places on the cortex, each bound or free;
 *                  binding is a Poisson process at the MT impingement rate, unbinding at kappa.
 * Both track the front of the MT plus-ends in the centrosome's frame, so MTs that lose the
 * cortex (a centrosome moving away faster than Vg, or a cut) must regrow before they pull.
 *
 * The library is pure like patterns/: no I/O, no globals, no threads; randomness comes only from
 * the seed. Units: um, s, pN. Frame: cell centre at the origin, y the axis of motion, z the
 * optical axis; the centrosome is at (0, y, 0).
 */
#ifndef FESLA_TWIN_H
#define FESLA_TWIN_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FESLA_TWIN_VERSION 1

/* "kappa: must be > 0 (got -1)" */
typedef struct fesla_twin_error {
    char field[64];
    char problem[192];
    char value[64];
} fesla_twin_error;

/* Table S1 names. M is not in Table S1: the default (FESLA_TWIN_M_ANAPHASE) is ours, an
 * anaphase embryo that oscillates as in Figure 1B; see docs/twin.md. */
typedef struct fesla_twin_params {
    double W;      /* cell radius, um (Table S1: 15) */
    double Vg;     /* MT growth speed, um/s (0.5) */
    double lambda; /* catastrophe rate, 1/s (0.025) */
    double gamma;  /* nucleation rate, 1/s (475) */
    double kappa;  /* detachment rate, 1/s (0.08) */
    double r;      /* FG capture radius, um (0.65) */
    double f0;     /* pull of one bound FG, pN (10) */
    double eta;    /* centrosome drag, pN s/um (150) */
    double M;      /* number of force generators */
} fesla_twin_params;

#define FESLA_TWIN_M_ANAPHASE 700.0

/* Table S1 with M = FESLA_TWIN_M_ANAPHASE. */
void fesla_twin_params_default(fesla_twin_params *p);
/* The names, in Table S1 order, NULL-terminated: W Vg lambda gamma kappa r f0 eta M. */
const char *const *fesla_twin_param_names(void);
/* Set one parameter by name (the value is checked like fesla_twin_params_check does). */
int fesla_twin_param_set(fesla_twin_params *p, const char *name, double value, fesla_twin_error *err);
double fesla_twin_param_get(const fesla_twin_params *p, const char *name);
/* Every value finite and in range (r < W, rates > 0, ...). 0, or -1 with err filled in. */
int fesla_twin_params_check(const fesla_twin_params *p, fesla_twin_error *err);

/* ---- linear stability of the centred state (exact for the continuum model) ---------------- */

enum fesla_twin_regime {
    FESLA_TWIN_OVERDAMPED = 0, /* stable centre, two real decay rates */
    FESLA_TWIN_UNDERDAMPED,    /* stable centre, decays while it oscillates */
    FESLA_TWIN_OSCILLATING,    /* past the Hopf onset: oscillations grow to a limit cycle */
    FESLA_TWIN_DECENTERING,    /* a real root is positive: the centre is unstable */
};

typedef struct fesla_twin_linear {
    /* steady state at the centre */
    double omega_bar;       /* impingement rate on one FG, 1/s: Vg chi(W) psi(W), exact cone */
    double omega_bar_paper; /* the paper's gamma/4 (r/W)^2 exp(-W lambda/Vg) */
    double P_bar;           /* bound probability Omega/(Omega + kappa) */
    double B;               /* W lambda/Vg - W chi'(W)/chi(W) (the paper's ~ W lambda/Vg + 2) */
    /* sigma^2 + c sigma + k = 0 for the displacement */
    double c, k;
    double sigma_re[2], sigma_im[2]; /* the two roots, slowest first */
    int regime;
    /* the Hopf onset: M_c = inf when kappa W <= 2 Vg (no onset exists) */
    double M_c, omega_c, period_c_s;
    double omega_c_paper;   /* the paper's "~" expression sqrt(Omega(Omega+kappa)/(kappa W/2Vg - 1)) */
    double M_c_paper;       /* M_c with omega_bar_paper (the paper's "about 550") */
    /* at p->M */
    double k_s;             /* spring constant, pN/um: (2 M f0 P/3W)(1 - kappa B / 2(Omega+kappa)) */
    double k_s_paper;       /* the paper's approximation (2/3) M f0 P^2 / W */
    double tau_c_paper;     /* 2 / ((Omega + kappa)(1 - M/M_c)): the decay of an underdamped centre */
    double tau_slow_s;      /* 1 / (slowest decay rate): the centring time in every stable regime */
    double period_s;        /* 2 pi / Im(sigma) if the roots are complex, else 0 */
} fesla_twin_linear;

int fesla_twin_linearise(const fesla_twin_params *p, fesla_twin_linear *out, fesla_twin_error *err);

/* ---- simulation ---------------------------------------------------------------------------- */

typedef struct fesla_twin_config {
    int n_polar;    /* equal-area bands in cos(phi), 2..4096 */
    int n_azimuth;  /* sectors around y, 1..512; 1 is the paper's axisymmetric model */
    double dt;      /* time step, s; 0: the default for these parameters (fesla_twin_default_dt) */
    int stochastic; /* 0 mean-field, 1 discrete force generators */
    uint64_t seed;  /* FG places and binding (stochastic only) */
} fesla_twin_config;

/* n_polar 64, n_azimuth 1, dt 0 (default), mean-field, seed 1. */
void fesla_twin_config_default(fesla_twin_config *c);
/* A time step for which the model is accurate to the targets of docs/twin.md. */
double fesla_twin_default_dt(const fesla_twin_params *p, int stochastic);
/* The largest stable time step (the explicit scheme's limit, with a margin). */
double fesla_twin_max_dt(const fesla_twin_params *p, int stochastic);

typedef struct fesla_twin fesla_twin;

/* The centrosome held at y0 until every MT array and FG is at steady state, released at t = 0. */
fesla_twin *fesla_twin_new(const fesla_twin_params *p, const fesla_twin_config *c, double y0,
                           fesla_twin_error *err);
void fesla_twin_free(fesla_twin *t);

/* Take over the state of src, an axisymmetric (n_azimuth 1) mean-field twin with the same
 * parameters and n_polar: time, position, and P and the fronts copied into every sector (a
 * stochastic dst draws each FG's state from P where it sits). A 3-D twin can so start from a
 * cheap axisymmetric warm-up. */
int fesla_twin_take_state(fesla_twin *dst, const fesla_twin *src, fesla_twin_error *err);
/* Advance to time t_s (steps of dt; a last partial step lands on t_s exactly). */
void fesla_twin_advance(fesla_twin *t, double t_s);
/* A constant external force on the centrosome along y, pN (0 by default). */
void fesla_twin_set_force(fesla_twin *t, double f_pN);

typedef struct fesla_twin_state {
    double t_s;
    double y_um;        /* centrosome position */
    double v_um_s;      /* its velocity */
    double bound;       /* fraction of FGs bound */
    double force_up_pN, force_down_pN; /* pulls of the upper (y > y_c) and lower cortex, along y */
    double front_lost;  /* fraction of MT directions whose front is short of the cortex */
} fesla_twin_state;

void fesla_twin_state_get(const fesla_twin *t, fesla_twin_state *s);

/* A laser cut: every MT crossing one of the n ablation voxels (ellipsoids centred at q, with
 * semi-axes a across z and c along z, in the twin frame) is severed there at this moment.
 * The fronts of the cut directions move back to the cut; bound MTs through a voxel lose their
 * force generators. Returns the fraction of MT directions severed. */
double fesla_twin_sever(fesla_twin *t, const double (*q)[3], size_t n, double a, double c);

/* Distance from the centrosome to the MT front in direction dir (a unit vector, twin frame),
 * and to the cortex along it. For drawing: no MT in that direction is longer than the front. */
double fesla_twin_front(const fesla_twin *t, const double dir[3]);
double fesla_twin_cortex_distance(const fesla_twin *t, const double dir[3]);
/* Probability that the FG where direction dir meets the cortex is bound. */
double fesla_twin_bound_at(const fesla_twin *t, const double dir[3]);

/* ---- measurements (pure functions of simulations) ------------------------------------------ */

/* The two modes of a sampled signal y[0..n) at interval dt: a least-squares fit of
 * y[k+1] = a y[k] + b y[k-1] (exact for a linear two-mode system). Roots slowest first. */
typedef struct fesla_twin_modes {
    double sigma_re[2], sigma_im[2];
    double residual; /* rms of the fit relative to rms of y */
} fesla_twin_modes;
int fesla_twin_fit_modes(const double *y, size_t n, double dt, fesla_twin_modes *out);

typedef struct fesla_twin_onset {
    double M_c;          /* where small oscillations neither grow nor decay */
    double period_s;     /* their period there */
    int iterations;
    double growth_at_M;  /* growth rate (1/s) of small oscillations at p->M */
} fesla_twin_onset;
/* Mean-field only. Fails (err) when the parameters have no Hopf onset. */
int fesla_twin_find_onset(const fesla_twin_params *p, const fesla_twin_config *c,
                          fesla_twin_onset *out, fesla_twin_error *err);

/* The centring spring: the steady displacement under a small constant force f (pN), k_s = f / y.
 * Fails if the centre is not stable at p->M. */
int fesla_twin_measure_spring(const fesla_twin_params *p, const fesla_twin_config *c, double f,
                              double *k_s, fesla_twin_error *err);

typedef struct fesla_twin_relax {
    double tau_s;        /* the slowest decay time of the return to the centre */
    double period_s;     /* 0 if the return does not oscillate */
    double t_fit_s[2];   /* the stretch of the record that was fitted */
} fesla_twin_relax;
/* Release from y0 (held there until steady) and fit the approach to the centre. Fails if the
 * centre is not stable at p->M. */
int fesla_twin_measure_relax(const fesla_twin_params *p, const fesla_twin_config *c, double y0,
                             fesla_twin_relax *out, fesla_twin_error *err);

#ifdef __cplusplus
}
#endif

#endif
