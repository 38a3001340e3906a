"""fesla.analysis — the centrosome's motion around each cut, from a run file's /tracks.

    from fesla import analysis
    run = analysis.load("run.h5")              # the posterior's track and the cuts
    for c in analysis.delta_vy(run):           # the paper's way (STAR Methods, Figure S2B-C)
        print(c["cut_id"], c["v_before"], c["v_after"], c["delta_vy"])
    fit = analysis.fit_oscillation(t, y)       # period, amplitude, and its events
    analysis.phase_at(fit, t0)                 # degrees: 0 T_p (peak), 90 T_m (midpoint, down)

v_y before a cut is the slope of a least-squares line through the transverse positions in
the window_s (2.7 s, the paper's mean) before the cut's start; v_y after is the same over the
window_s after its end (the ablation's own time, tau_w, lies between). At least 3 positions are
needed in each window. Positions are those the tracker filed (docs/tracking.md): the sample
frame, y transverse, frames exposed while the stage moved left out. Times are the rows'
t_ns (Unix, mid-exposure) against /cuts' t_start_ns and t_end_ns. Needs numpy and h5py.
"""
import json

import numpy as np

__all__ = ["load", "velocity", "delta_vy", "controls", "fit_oscillation", "phase_at", "mean_sem"]

WINDOW_S = 2.7


def load(path):
    """The posterior's track and the cuts of an HDF5 run file: {"t", "x", "y", "cuts"}, t in s
    (Unix), cuts as dicts with cut_id, status, t_start, t_end (s) and pattern."""
    import h5py
    with h5py.File(path, "r") as f:
        tr = f["tracks"][:]
        cuts = f["cuts"][:]
    p = tr[(tr["target"] == 0) & (tr["found"] == 1) & (tr["moving"] == 0)]
    p = p[np.argsort(p["t_ns"])]
    out = []
    for c in cuts:
        out.append({"cut_id": int(c["id"]), "status": c["status"].decode(),
                    "t_start": c["t_start_ns"] * 1e-9, "t_end": c["t_end_ns"] * 1e-9,
                    "pattern": json.loads(c["pattern"].decode() or "null")})
    return {"t": p["t_ns"] * 1e-9, "x": p["x_um"], "y": p["y_um"], "cuts": out}


def velocity(t, y, t0, t1):
    """Slope (um/s) of a line through the positions with t0 <= t <= t1; NaN with fewer than 3."""
    w = (t >= t0) & (t <= t1)
    if w.sum() < 3:
        return float("nan")
    return float(np.polyfit(t[w] - t0, y[w], 1)[0])


def delta_vy(run, window_s=WINDOW_S, status=("done",)):
    """Per cut (of the given statuses): v_y before, after, and their difference."""
    out = []
    for c in run["cuts"]:
        if c["status"] not in status:
            continue
        vb = velocity(run["t"], run["y"], c["t_start"] - window_s, c["t_start"])
        va = velocity(run["t"], run["y"], c["t_end"], c["t_end"] + window_s)
        out.append(dict(c, v_before=vb, v_after=va, delta_vy=va - vb))
    return out


def controls(run, phase_deg, tau_w, window_s=WINDOW_S, skip_s=5.0):
    """Uncut controls: every moment of the track at this phase (0 T_p, 90 T_m) with room for
    both windows, each treated as a cut of duration tau_w centred on it (as a triggered cut's
    delivery is). The phase comes from a fit of the whole record after its first skip_s."""
    t, y = run["t"], run["y"]
    keep = t >= t[0] + skip_s
    fit = fit_oscillation(t[keep], y[keep])
    ev, P = fit["events"], fit["period_s"]
    k = int(phase_deg // 90) % 4
    off = ev[k] + (phase_deg / 90.0 - int(phase_deg // 90)) * (ev[k + 1] - ev[k])
    first = fit["t_peak"] + off
    first -= np.ceil((first - t[keep][0]) / P) * P
    out = []
    m = first
    while m < t[-1]:
        t0, t1 = m - tau_w / 2, m + tau_w / 2
        if t0 - window_s >= t[keep][0] and t1 + window_s <= t[-1]:
            vb = velocity(t, y, t0 - window_s, t0)
            va = velocity(t, y, t1, t1 + window_s)
            out.append({"t_phase": m, "t_start": t0, "t_end": t1, "v_before": vb, "v_after": va,
                        "delta_vy": va - vb, "period_s": P, "amplitude_um": fit["amplitude_um"]})
        m += P
    return out


def mean_sem(values):
    """Mean and standard error of the mean (NaN when fewer than 2)."""
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if len(v) < 2:
        return (float(v.mean()) if len(v) else float("nan")), float("nan")
    return float(v.mean()), float(v.std(ddof=1) / np.sqrt(len(v)))


def _design(t, w, harmonics):
    cols = [np.ones_like(t)]
    for k in range(1, harmonics + 1):
        cols += [np.cos(k * w * t), np.sin(k * w * t)]
    return np.column_stack(cols)


def _lsq(t, y, period, harmonics):
    X = _design(t, 2 * np.pi / period, harmonics)
    c, *_ = np.linalg.lstsq(X, y, rcond=None)
    return c, float(np.mean((X @ c - y) ** 2))


def fit_oscillation(t, y, period=None, harmonics=3):
    """A period and `harmonics` harmonics fitted to y(t) (least squares, the period searched
    over a grid with one harmonic unless given, then refined), with the waveform's events."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    t0 = t[-1]
    s = t - t0
    span = s[-1] - s[0]
    if period is None:
        grid = np.geomspace(2.0, max(span, 2.5), 200)
        period = grid[np.argmin([_lsq(s, y, P, 1)[1] for P in grid])]
    lo, hi = 0.93 * period, 1.07 * period
    for _ in range(40):  # golden section
        a, b = hi - 0.618 * (hi - lo), lo + 0.618 * (hi - lo)
        if _lsq(s, y, a, harmonics)[1] < _lsq(s, y, b, harmonics)[1]:
            hi = b
        else:
            lo = a
    P = 0.5 * (lo + hi)
    c, ms = _lsq(s, y, P, harmonics)
    fit = {"t0": t0, "period_s": P, "coef": c, "harmonics": harmonics, "resid_um": ms ** 0.5}
    g = t0 - P + P * np.arange(7200) / 7200
    v = value(fit, g)
    tp, tt = g[np.argmax(v)], g[np.argmin(v)]
    if tt < tp:
        tt += P
    hi_, lo_ = value(fit, tp), value(fit, tt)
    mid = 0.5 * (hi_ + lo_)
    down = np.linspace(tp, tt, 4000)
    up = np.linspace(tt, tp + P, 4000)
    t_down = down[np.argmax(value(fit, down) < mid)]
    t_up = up[np.argmax(value(fit, up) > mid)]
    fit.update(amplitude_um=0.5 * (hi_ - lo_), center_um=mid, t_peak=tp,
               events=[0.0, t_down - tp, tt - tp, t_up - tp, P])
    return fit


def value(fit, t):
    """The fitted waveform at t."""
    t = np.asarray(t, float)
    return _design(t - fit["t0"], 2 * np.pi / fit["period_s"], fit["harmonics"]) @ fit["coef"]


def phase_at(fit, t):
    """The phase (degrees) at t on the waveform's events: 0 peak (T_p), 90 the midpoint on the
    way down (T_m), 180 trough, 270 the midpoint on the way up; linear in time between."""
    ev, P = fit["events"], fit["period_s"]
    s = (t - fit["t_peak"]) % P
    for k in range(4):
        if s < ev[k + 1] or k == 3:
            return 90.0 * (k + (s - ev[k]) / (ev[k + 1] - ev[k]))


def wrap(deg):
    """An angle difference in [-180, 180)."""
    return (deg + 180.0) % 360.0 - 180.0
