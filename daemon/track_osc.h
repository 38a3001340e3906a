/* track_osc.h — a tracked centrosome's oscillation, estimated online: period, amplitude, phase.
 *
 * Pure functions; the tracker thread fits after every frame and the control thread (trigger.c)
 * predicts from the latest fit. The record y(t) is fitted by least squares with a period and
 * its first OSC_HARMONICS harmonics, y = c + sum_k a_k cos(k w s) + b_k sin(k w s) with
 * s = t - t_ref (the newest sample), the period found first with one harmonic over a grid and
 * then refined with all of them (golden section). The limit cycle of a spindle is not a
 * sinusoid (the twin's peak reaches its descending midpoint after 0.22 of a period, not 0.25),
 * so the phase is defined on the fitted waveform's own events, not on its fundamental:
 *     0 deg   T_p, the peak (largest y, velocity zero);
 *     90 deg  T_m, the midpoint (halfway between peak and trough) on the way down, fastest;
 *     180 deg the trough;  270 deg the midpoint on the way up;
 * and linearly in time between consecutive events. Times are seconds on the daemon's clock
 * (fesla_now_ns() * 1e-9).
 */
#ifndef FESLAD_TRACK_OSC_H
#define FESLAD_TRACK_OSC_H

#define OSC_HARMONICS 3
#define OSC_MAX_SAMPLES 400     /* a longer record is thinned evenly before fitting */

struct osc_limits {
    double min_amplitude_um;    /* half the peak-to-trough, below which there is no phase */
    double min_periods;         /* of record needed (1: a whole period) */
    double min_record_s;        /* and at least this long, before weakness is judged */
    double max_resid;           /* residual rms over the amplitude, above which: no phase */
    double min_period_s, max_period_s;
};
void osc_limits_default(struct osc_limits *l);

struct osc_fit {
    int valid;                  /* a phase can be given */
    char why[160];              /* why not, for a refusal */
    double t_ref, span_s;       /* newest sample; the record's length */
    int n;
    double period_s, omega;
    double c, a[OSC_HARMONICS], b[OSC_HARMONICS];
    double amplitude_um;        /* half the fitted peak-to-trough */
    double resid_um;            /* rms of the residuals */
    double t_peak;              /* the latest fitted peak at or before t_ref */
    double ev[5];               /* event offsets from a peak: 0, mid down, trough, mid up, period */
};

/* Fit the record (t ascending). period_hint > 0: refine near it (a running fit), else search
 * from 2 s to the record's length. Returns 0 with f filled (f->valid says whether it may be
 * used for a phase), -1 if there is too little to fit at all. */
int osc_fit(const double *t, const double *y, int n, double period_hint,
            const struct osc_limits *lim, struct osc_fit *f);
double osc_y(const struct osc_fit *f, double t);
double osc_dy(const struct osc_fit *f, double t);
/* The phase (degrees, [0, 360)) at t. */
double osc_phase(const struct osc_fit *f, double t);
/* The first time >= after at which the phase is phase_deg. */
double osc_next(const struct osc_fit *f, double phase_deg, double after);
/* phase a - b wrapped into [-180, 180). */
double osc_wrap_deg(double d);

#endif
