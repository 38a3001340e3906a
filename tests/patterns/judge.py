#!/usr/bin/env python3
"""judge.py — an independent judge of fesla plans (shares no code with the planner).

Reads `fesla-plan --format csv` output, drives a stage model with the commanded samples
(per axis x'' = w^2 (u - x) - 2 zeta w x', u held per sample and delayed by one sample;
scipy's ZOH discretisation on a grid fine enough to hold every pulse time, or RK4 for the
cross-check; neither is the planner's own matrix exponential),
delivers pulses on the grid t_k = k / rep when the gate was on at t_k - 5 us and the shutter
open at t_k - 1.5 ms (DESIGN §4), and measures them against the pattern's bounded surface,
written out again here from the DESIGN §3 table.

    judge.py PATTERN.json PLAN.csv [--f-scale S] [--zeta-scale S] [--json]
"""
import argparse
import csv
import json
import math
import sys

import numpy as np
from scipy.signal import cont2discrete, lfilter
from scipy.spatial import cKDTree

RATE, REP = 20000.0, 16000.0
GATE_DELAY, SHUTTER_DELAY = 5e-6, 1.5e-3
P545 = {"f": [100.0, 100.0, 150.0], "zeta": [0.3, 0.3, 0.3]}


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def frame_x_orth(axis):
    """DESIGN §3: angle 0 along x made orthogonal to the axis (y if the axis is x)."""
    a = unit(axis)
    ref = np.array([1.0, 0, 0])
    if np.linalg.norm(np.cross(a, ref)) < 1e-9:
        ref = np.array([0, 1.0, 0])
    e1 = unit(ref - a * (ref @ a))
    return a, e1, np.cross(a, e1)


class Surface:
    """One part, in closed form, with the distance to its bounded surface and samples of it."""

    def __init__(self, d, offset=(0, 0, 0)):
        self.type = d["type"]
        self.c = np.asarray(d.get("center", [0, 0, 0]), float) + np.asarray(offset, float)
        spot = d.get("spot", {})
        self.lat = spot.get("lateral_um", 0.5)
        self.ax = spot.get("axial_um", 1.5)
        self.keep = [(np.asarray(k["center"], float), k["radius"]) for k in d.get("keep_out", [])]
        t = self.type
        if t == "plane":
            self.n = unit(d["normal"])
            up = unit(d.get("up", [0, 0, 1]))
            self.v = unit(up - self.n * (up @ self.n))
            self.u = np.cross(self.v, self.n)
            self.w, self.h = d["width"], d["height"]
        elif t in ("arc", "cylinder"):
            self.a, self.e1, self.e2 = frame_x_orth(d.get("axis", [0, 0, 1] if t == "arc" else [0, 1, 0]))
            self.r = d["radius"]
            if t == "arc":
                self.start = math.radians(d["start_deg"])
                self.span = math.radians(d["span_deg"])
                self.len = d["height"]
            else:
                self.start, self.span, self.len = 0.0, 2 * math.pi, d["length"]
        elif t == "cup":
            self.o = unit(d.get("opening", [0, 1, 0]))
            self.r = d["radius"]
            self.alpha = math.radians(d["opening_half_angle_deg"])
        else:
            raise ValueError(t)

    def distance(self, p):
        q = np.asarray(p, float) - self.c
        if self.type == "plane":
            dn = q @ self.n
            du = np.maximum(np.abs(q @ self.u) - self.w / 2, 0)
            dv = np.maximum(np.abs(q @ self.v) - self.h / 2, 0)
            return np.sqrt(dn ** 2 + du ** 2 + dv ** 2)
        if self.type in ("arc", "cylinder"):
            hgt = q @ self.a
            x1, x2 = q @ self.e1, q @ self.e2
            rho = np.hypot(x1, x2)
            dh = np.maximum(np.abs(hgt) - self.len / 2, 0)
            inside = np.hypot(rho - self.r, dh)
            if self.span >= 2 * math.pi - 1e-12:
                return inside
            # outside the span: distance to the nearest point of the patch, searched directly
            ang = np.mod(np.arctan2(x2, x1) - self.start, 2 * math.pi)
            out = ang > self.span
            res = inside.copy()
            if out.any():
                best = np.full(out.sum(), np.inf)
                for th in (self.start, self.start + self.span):
                    edge = self.c + self.r * (math.cos(th) * self.e1 + math.sin(th) * self.e2)
                    hc = np.clip(hgt[out], -self.len / 2, self.len / 2)
                    pts = edge[None, :] + hc[:, None] * self.a[None, :]
                    best = np.minimum(best, np.linalg.norm(p[out] - pts, axis=1))
                res[out] = best
            return res
        # cup
        r = np.linalg.norm(q, axis=-1)
        cosb = np.clip((q @ self.o) / np.maximum(r, 1e-300), -1, 1)
        beta = np.arccos(cosb)
        on = np.abs(r - self.r)
        # inside the opening cone: nearest rim point
        along = q @ self.o
        perp = np.sqrt(np.maximum(r ** 2 - along ** 2, 0))
        rim = np.hypot(along - self.r * math.cos(self.alpha), perp - self.r * math.sin(self.alpha))
        return np.where(beta >= self.alpha, on, rim)

    def area(self):
        if self.type == "plane":
            return self.w * self.h
        if self.type in ("arc", "cylinder"):
            return self.span * self.r * self.len
        return 2 * math.pi * self.r ** 2 * (1 + math.cos(self.alpha))

    def samples(self, g=0.05, keep=None):
        """Surface points on a g grid (at least one across any extent), minus the keep-outs
        (this part's, or `keep`: every keep-out of the pattern, since no pulse may land in
        any of them)."""
        def grid(lo, hi):
            n = max(1, int(math.ceil((hi - lo) / g - 1e-9)))
            return lo + (np.arange(n) + 0.5) * (hi - lo) / n
        if self.type == "plane":
            uu = grid(-self.w / 2, self.w / 2)
            vv = grid(-self.h / 2, self.h / 2)
            U, V = np.meshgrid(uu, vv)
            pts = self.c + U.reshape(-1, 1) * self.u + V.reshape(-1, 1) * self.v
        elif self.type in ("arc", "cylinder"):
            th = self.start + grid(0, self.span * self.r) / self.r
            hh = grid(-self.len / 2, self.len / 2)
            T, H = np.meshgrid(th, hh)
            T, H = T.reshape(-1, 1), H.reshape(-1, 1)
            pts = self.c + self.r * (np.cos(T) * self.e1 + np.sin(T) * self.e2) + H * self.a
        else:
            # equal-area sampling of the sphere minus the cap, in a frame around the opening
            o = self.o
            ref = np.array([0, 0, 1.0]) if abs(o[2]) < 0.9 else np.array([1.0, 0, 0])
            f1 = unit(np.cross(o, ref))
            f2 = np.cross(o, f1)
            out = []
            for th in np.arange(self.alpha + g / (2 * self.r), math.pi, g / self.r):
                nph = max(1, int(round(2 * math.pi * self.r * math.sin(th) / g)))
                ph = (np.arange(nph) + 0.5) * 2 * math.pi / nph
                ring = (math.cos(th) * o[None, :]
                        + math.sin(th) * (np.cos(ph)[:, None] * f1 + np.sin(ph)[:, None] * f2))
                out.append(self.c + self.r * ring)
            pts = np.concatenate(out)
        for kc, kr in (self.keep if keep is None else keep):
            pts = pts[np.linalg.norm(pts - kc, axis=1) >= kr]
        return pts


def surfaces(pat, offset=(0, 0, 0), inherited_keep=()):
    """Flatten multi; a multi's centre translates its parts, keep-outs are absolute."""
    keep = list(inherited_keep) + pat.get("keep_out", [])
    if pat["type"] == "multi":
        off = np.asarray(offset, float) + np.asarray(pat.get("center", [0, 0, 0]), float)
        out = []
        for part in pat["parts"]:
            d = dict(part)
            for k in ("spot", "pulse_spacing_um", "tolerance_um"):
                if k in pat and k not in d:
                    d[k] = pat[k]
            out += surfaces(d, off, keep)
        return out
    d = dict(pat)
    d["keep_out"] = keep
    return [Surface(d, offset)]


def load_csv(path):
    with open(path) as f:
        rd = csv.reader(f)
        head = next(rd)
        rows = np.array([[float(x) for x in r] for r in rd])
    return head, rows


def fine_steps(rate=RATE, rep=REP):
    """Sub-steps per sample such that every pulse time k / rep falls on the fine grid."""
    return int(np.lcm(int(rate), int(rep)) // int(rate))


def simulate(u, f, zeta, sub=None, delay=1):
    """Actual position at every fine step (exact ZOH response), input held and delayed."""
    sub = sub or fine_steps()
    n = len(u)
    ud = np.vstack([u[:1].repeat(delay, 0), u[:-delay]]) if delay else u
    out = np.empty((n * sub + 1, 3))
    h = 1.0 / RATE / sub
    for ax in range(3):
        w = 2 * math.pi * f[ax]
        num, den, _ = cont2discrete(([w * w], [1, 2 * zeta[ax] * w, w * w]), h, method="zoh")
        # y[k] is the position at time k h, driven by the inputs held before it
        fine = np.append(np.repeat(ud[:, ax] - u[0, ax], sub), 0.0)
        out[:, ax] = lfilter(num.ravel(), den, fine) + u[0, ax]
    return out


def simulate_rk4(u, f, zeta, sub=8, delay=1):
    """Actual position at every sub-step (RK4), with the input held per sample and delayed."""
    n = len(u)
    h = 1.0 / RATE / sub
    ud = np.vstack([u[:1].repeat(delay, 0), u[:-delay]]) if delay else u
    out = np.empty((n * sub + 1, 3))
    for ax in range(3):
        w = 2 * math.pi * f[ax]
        z = zeta[ax]
        x, v = u[0, ax], 0.0
        col = np.empty(n * sub + 1)
        col[0] = x
        k = 1
        for i in range(n):
            uu = ud[i, ax]

            def acc(x_, v_):
                return w * w * (uu - x_) - 2 * z * w * v_

            for _ in range(sub):
                k1x, k1v = v, acc(x, v)
                k2x, k2v = v + h / 2 * k1v, acc(x + h / 2 * k1x, v + h / 2 * k1v)
                k3x, k3v = v + h / 2 * k2v, acc(x + h / 2 * k2x, v + h / 2 * k2v)
                k4x, k4v = v + h * k3v, acc(x + h * k3x, v + h * k3v)
                x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
                v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
                col[k] = x
                k += 1
        out[:, ax] = col
    return out


CORNERS = [(0.9, 0.7), (0.9, 1.0), (1.1, 0.7), (1.1, 1.0)]  # p545's box: f +-10 %, zeta -30 %..0


def corners(which="ci"):
    """Stages of p545's box as (label, f scale per axis, zeta scale per axis). x and y move
    together (one flexure), z on its own. "ci": nominal, the 4 corners on every axis at once
    and the 2 cross corners that shear the path most; "all": nominal, all 16 combinations of
    an (x, y) corner with a z corner, and the centre."""
    def name(fz):
        f, z = fz
        parts = (["f%+d%%" % round((f - 1) * 100)] if f != 1 else []) + \
                (["zeta%+d%%" % round((z - 1) * 100)] if z != 1 else [])
        return ",".join(parts) or "nominal"
    out = [("nominal", [1.0] * 3, [1.0] * 3)]
    if which == "all":
        pairs = [(a, b) for a in CORNERS for b in CORNERS] + [((1.0, 0.85), (1.0, 0.85))]
    else:
        pairs = [(c, c) for c in CORNERS] + [((0.9, 1.0), (1.1, 0.7)), ((1.1, 0.7), (0.9, 1.0))]
    for xy, z in pairs:
        label = name(xy) if xy == z else "xy %s, z %s" % (name(xy), name(z))
        out.append((label, [xy[0], xy[0], z[0]], [xy[1], xy[1], z[1]]))
    return out


def judge(pattern, rows, f_scale=1.0, zeta_scale=1.0, model=P545, tol=None, f_axes=None,
          zeta_axes=None):
    """Replay the plan's rows through the stage; f_axes / zeta_axes (scales per axis) override
    the common f_scale / zeta_scale."""
    u = rows[:, 1:4]
    gate = rows[:, 4] > 0.5
    shutter = rows[:, 5] > 0.5
    n = len(rows)
    fs = f_axes or [f_scale] * 3
    zs = zeta_axes or [zeta_scale] * 3
    f = [x * k for x, k in zip(model["f"], fs)]
    z = [x * k for x, k in zip(model["zeta"], zs)]
    sub = fine_steps()
    act = simulate(u, f, z, sub)
    kmax = int(math.floor((n / RATE) * REP))
    k = np.arange(kmax)
    tk = k / REP
    gi = np.floor((tk - GATE_DELAY) * RATE + 1e-9).astype(int)
    si = np.floor((tk - SHUTTER_DELAY) * RATE + 1e-9).astype(int)
    ok = (gi >= 0) & (si >= 0) & (gi < n) & (si < n)
    on = np.zeros(kmax, bool)
    on[ok] = gate[gi[ok]] & shutter[si[ok]]
    idx = np.rint(tk[on] * RATE * sub).astype(int)
    pulses = act[idx]
    surfs = surfaces(pattern)
    if len(pulses):
        dist = np.min([s.distance(pulses) for s in surfs], axis=0)
    else:
        dist = np.zeros(0)
    in_keep = 0
    for s in surfs:
        for kc, kr in s.keep:
            in_keep += int(np.sum(np.linalg.norm(pulses - kc, axis=1) < kr)) if len(pulses) else 0
    # coverage: surface points inside at least one delivered voxel (ellipsoid, z optical axis)
    covs = []
    every_keep = [k for s in surfs for k in s.keep]
    for s in surfs:
        # 0.05 um, or finer on small surfaces so that one point is never a large share
        g = min(0.05, math.sqrt(max(s.area(), 1e-12) / 20000))
        pts = s.samples(g=g, keep=every_keep)
        if len(pulses) == 0 or len(pts) == 0:
            covs.append((0, len(pts)))
            continue
        scale = np.array([1, 1, s.lat / s.ax])
        tree = cKDTree(pulses * scale)
        d, _ = tree.query(pts * scale, distance_upper_bound=s.lat / 2 * (1 + 1e-9))
        covs.append((int(np.isfinite(d).sum()), len(pts)))
    cov = sum(c for c, _ in covs) / max(1, sum(t for _, t in covs))
    # limits on the modelled actual motion, finite differences at the plan rate
    xs = act[::sub][:n]
    dt = 1 / RATE
    vel = np.diff(xs, axis=0) / dt
    accel = np.diff(xs, 2, axis=0) / dt ** 2
    jerk = np.diff(xs, 3, axis=0) / dt ** 3
    return {
        "pulses": int(len(pulses)),
        "p99_um": float(np.percentile(dist, 99)) if len(dist) else 0.0,
        "max_um": float(dist.max()) if len(dist) else 0.0,
        "rms_um": float(np.sqrt(np.mean(dist ** 2))) if len(dist) else 0.0,
        "coverage": cov,
        "keep_out_hits": in_keep,
        "max_speed": float(np.linalg.norm(vel, axis=1).max()),
        "max_accel": float(np.linalg.norm(accel, axis=1).max()),
        "max_jerk": float(np.linalg.norm(jerk, axis=1).max()),
        "duration_s": n / RATE,
        "cmd_min": u.min(0).tolist(),
        "cmd_max": u.max(0).tolist(),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("pattern")
    ap.add_argument("plan_csv")
    ap.add_argument("--f-scale", type=float, default=1.0)
    ap.add_argument("--zeta-scale", type=float, default=1.0)
    args = ap.parse_args()
    with open(args.pattern) as fh:
        pat = json.load(fh)
    _, rows = load_csv(args.plan_csv)
    print(json.dumps(judge(pat, rows, args.f_scale, args.zeta_scale)))


if __name__ == "__main__":
    sys.exit(main())
