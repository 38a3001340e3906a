"""test_analysis — fesla.analysis against motions whose answers are known in closed form.

A run file is written with h5py in the layout feslad writes (/tracks, /cuts: docs/storage.md):
a posterior moving with known velocities before and after each cut, rows of the other
centrosome, rows not found and rows exposed while the stage moved (which must be left out).
delta_vy must give the slopes of the paper's 2.7 s windows exactly, controls must find every
moment of a phase of a random waveform with harmonics, and phase_at must agree with the
waveform's own events.
"""
import os
import sys
import tempfile

import h5py
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "client", "python"))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "integration"))
from fesla import analysis  # noqa: E402
from harness import run_tests  # noqa: E402

TRACK = np.dtype([("frame", "<u8"), ("t_s", "<f8"), ("t_ns", "<i8"), ("target", "u1"), ("found", "u1"),
                  ("moving", "u1"), ("x_um", "<f8"), ("y_um", "<f8"), ("z_um", "<f8"), ("u_px", "<f8"),
                  ("v_px", "<f8"), ("vx_um_s", "<f8"), ("vy_um_s", "<f8"), ("signal", "<f8"),
                  ("sigma_um", "<f8"), ("amplitude_um", "<f8"), ("period_s", "<f8"), ("phase_deg", "<f8")])
CUT = np.dtype([("id", "<u4"), ("t_start_ns", "<i8"), ("t_end_ns", "<i8"), ("status", "S16"),
                ("pattern", "S64")])


def write(path, t, y, cuts, moving=None):
    rows = []
    for k, (ti, yi) in enumerate(zip(t, y)):
        mv = 1 if moving is not None and moving[k] else 0
        rows.append((k, ti, int(ti * 1e9), 0, 1, mv, 0.0, 9.0 if mv else yi, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        rows.append((k, ti, int(ti * 1e9), 1, 1, 0, -12.0, -yi, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        if k % 7 == 0:  # a frame where the posterior was not found
            rows.append((k, ti, int(ti * 1e9), 0, 0, 0, np.nan, np.nan, np.nan, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    with h5py.File(path, "w") as f:
        f["tracks"] = np.array(rows, dtype=TRACK)
        f["cuts"] = np.array([(i + 1, int(a * 1e9), int(b * 1e9), s, b'{"type": "arc"}')
                              for i, (a, b, s) in enumerate(cuts)], dtype=CUT)


def test_delta_vy_the_papers_way():
    rng = np.random.default_rng(5)
    t = 1.7e9 + np.arange(0, 60, 0.1)
    cuts, y = [], np.zeros_like(t)
    v = rng.uniform(-1, 1, 4)  # piecewise-constant velocities: before cut 1, between, ...
    edges = [(15.0, 15.4), (35.0, 35.3), (50.0, 50.2)]
    for (a, b) in edges:
        cuts.append((t[0] + a, t[0] + b, b"done"))
    seg = np.searchsorted([t[0] + a for a, _ in edges], t)
    dy = np.diff(t, prepend=t[0]) * v[seg]
    y = np.cumsum(dy) + 0.01 * rng.standard_normal(len(t)) * 0
    moving = np.zeros(len(t), bool)
    for (a, b) in edges:  # frames during each cut: flagged, placed wrongly, must be left out
        moving |= (t >= t[0] + a) & (t <= t[0] + b)
    path = os.path.join(tempfile.mkdtemp(), "run.h5")
    cuts.append((t[0] + 58, t[0] + 58.1, b"failed"))
    write(path, t, y, cuts, moving)
    run = analysis.load(path)
    assert len(run["t"]) == (~moving).sum(), (len(run["t"]), (~moving).sum())
    dv = analysis.delta_vy(run)
    assert [c["cut_id"] for c in dv] == [1, 2, 3], dv  # the failed cut is not counted
    for k, c in enumerate(dv):
        assert abs(c["v_before"] - v[k]) < 1e-6 and abs(c["v_after"] - v[k + 1]) < 1e-6, (c, v)
        assert abs(c["delta_vy"] - (v[k + 1] - v[k])) < 1e-6
    m, s = analysis.mean_sem([1.0, 2.0, 3.0])
    assert m == 2.0 and abs(s - 1 / np.sqrt(3)) < 1e-12
    assert np.isnan(analysis.mean_sem([1.0])[1])


def wave(t, P, phi, h3):
    u = 2 * np.pi * t / P + phi
    return 3.5 * (np.cos(u) + h3 * np.cos(3 * u + 0.7)) + 0.4


def test_phase_and_controls():
    rng = np.random.default_rng(11)
    for trial in range(8):
        P, phi, h3 = rng.uniform(10, 40), rng.uniform(0, 2 * np.pi), rng.uniform(0, 0.1)
        t = 1.7e9 + np.arange(0, 4 * P, 0.1)
        y = wave(t - t[0], P, phi, h3) + 0.01 * rng.standard_normal(len(t))
        fit = analysis.fit_oscillation(t, y)
        assert abs(fit["period_s"] / P - 1) < 0.005, (fit["period_s"], P)
        g = t[0] + np.linspace(P, 2 * P, 200001)  # the true events on a fine grid
        w = wave(g - t[0], P, phi, h3)
        tp = g[np.argmax(w)]
        assert abs(analysis.wrap(analysis.phase_at(fit, tp))) < 1.5, trial
        mid = 0.5 * (w.max() + w.min())
        after = (g > tp) & (w < mid)
        tm = g[after][0] if after.any() else g[np.argmax((g > tp - P) & (w < mid))]
        assert abs(analysis.wrap(analysis.phase_at(fit, tm) - 90)) < 1.5, trial
        path = os.path.join(tempfile.mkdtemp(), "run.h5")
        write(path, t, y, [])
        run = analysis.load(path)
        ctl = analysis.controls(run, 90, 0.3)
        assert len(ctl) >= 2, len(ctl)
        for c in ctl:  # each at a T_m of the waveform: the centrosome on its way down, fastest
            assert abs(wave(c["t_phase"] - t[0], P, phi, h3) - mid) < 0.1 * 3.5, c
            assert c["v_before"] < 0 and c["v_after"] < 0, c


if __name__ == "__main__":
    run_tests([test_delta_vy_the_papers_way, test_phase_and_controls])
