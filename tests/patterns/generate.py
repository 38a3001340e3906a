#!/usr/bin/env python3
"""generate.py — random valid cut patterns, and each one judged: refused by name, or cut
completely at the corners of the stage model's box (issue #11).

A seeded generator draws patterns a new user could write (DESIGN §3): every type, lab and
oblique axes (including normals a degree or less from `up`), radii 0.5-90 um, spans
0.1-360 deg, heights and lengths from 0.5 um, tolerances 0.1-0.3 um, several spot sizes,
0-3 keep-outs on, across and near the surface, multis of 2-4 mixed parts, and patterns far
from the origin. Surfaces are kept below MAX_AREA um^2 so that the independent judge stays
cheap, and inside the stage's reach from the anchor.

Each pattern goes through `fesla-plan --format csv`. It passes if fesla-plan refuses it with
exit 2 and one line naming a field, or if judge.py, replaying the commanded samples through
the stage at the box's corners (x and y together, z on its own: judge.corners), finds
p99 <= tolerance, coverage >= 99.9 % nominal and >= 99.5 % at every corner, no pulse in a
keep-out, and the limits kept.

    generate.py [--count N] [--seed S] [--corners ci|all] [--shrink] [--json]
                [--min-pass P] [--min-class-pass Q]
    generate.py --case FILE.json...          judge given patterns (regression cases)

Prints one line per failure and a table of pass and refusal rates per class; exits 1 if
any accepted plan failed the judge, or a refusal named no field. Refusing is honest but it is
not a way out: a generated run also fails if fewer than P of all its patterns (default 0.9)
or fewer than Q of any class's (default 0.5, classes of 5 patterns or more) pass, and a
regression case (--case: each was shrunk from a pattern that must be cut) fails if it is
refused.
"""
import argparse
import json
import math
import os
import random
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import judge  # noqa: E402

PLAN = os.environ.get("FESLA_PLAN", "fesla-plan")
MAX_AREA = 250.0
REACH = 90.0  # um from the anchor that every point of a pattern stays within
REFUSAL = re.compile(r"^fesla-plan: (?P<field>[^ :][^:]*): (?P<problem>.+) \(got (?P<value>.*)\)$")
LIMITS = {"max_speed": 5000.0, "max_accel": 2e6, "max_jerk": 2e9}


# --- the generator ------------------------------------------------------------------------

def unit(rng):
    v = [rng.gauss(0, 1) for _ in range(3)]
    n = math.sqrt(sum(x * x for x in v))
    return [x / n for x in v]


def axis(rng):
    """Lab axes half the time, otherwise oblique; some almost along z."""
    r = rng.random()
    if r < 0.5:
        return rng.choice([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]])
    if r < 0.65:  # within a degree or so of z (up), never exactly along it
        t = math.radians(rng.uniform(0.05, 1.5))
        ph = rng.uniform(0, 2 * math.pi)
        return [math.sin(t) * math.cos(ph), math.sin(t) * math.sin(ph), math.cos(t)]
    return unit(rng)


def log_uniform(rng, lo, hi):
    return math.exp(rng.uniform(math.log(lo), math.log(hi)))


def r3(v):
    return [round(x, 4) for x in v]


def surface(rng, kind):
    if kind == "plane":
        n = axis(rng)
        if abs(n[2]) > 0.9999:  # DESIGN: a normal parallel to up is refused, not drawn
            n = [0.02, 0.01, 1.0]
        w, h = log_uniform(rng, 0.5, 20), log_uniform(rng, 0.5, 12)
        while w * h > MAX_AREA:
            w, h = w * 0.8, h * 0.8
        return {"type": "plane", "normal": r3(n), "width": round(w, 3), "height": round(h, 3)}
    if kind == "arc":
        rad = log_uniform(rng, 0.5, 90)
        span = rng.choice([log_uniform(rng, 0.1, 360), rng.uniform(90, 360), 360.0])
        hgt = log_uniform(rng, 0.5, 8)
        while math.radians(span) * rad * hgt > MAX_AREA:
            if span > 10:
                span *= 0.7
            else:
                hgt *= 0.7
        return {"type": "arc", "radius": round(rad, 3), "start_deg": round(rng.uniform(-180, 180), 2),
                "span_deg": round(min(span, 360.0), 4), "height": round(max(hgt, 0.5), 3),
                "axis": r3(axis(rng))}
    if kind == "cylinder":
        rad = log_uniform(rng, 0.5, 20)
        ln = log_uniform(rng, 0.5, 10)
        while 2 * math.pi * rad * ln > MAX_AREA:
            rad, ln = rad * 0.85, ln * 0.9
        return {"type": "cylinder", "radius": round(rad, 3), "length": round(max(ln, 0.5), 3),
                "axis": r3(axis(rng))}
    if kind == "cup":
        rad = log_uniform(rng, 0.5, 6)
        return {"type": "cup", "radius": round(rad, 3), "opening": r3(axis(rng)),
                "opening_half_angle_deg": round(rng.uniform(10, 80), 2)}
    raise ValueError(kind)


def surface_point(d):
    """A point on the (unbounded-offset) surface of part d, relative to its centre."""
    s = judge.Surface(dict(d, center=[0, 0, 0]))
    pts = s.samples(g=max(0.3, math.sqrt(judge_area(d) / 400)))
    return pts


def judge_area(d):
    t = d["type"]
    if t == "plane":
        return d["width"] * d["height"]
    if t == "arc":
        return math.radians(d["span_deg"]) * d["radius"] * d["height"]
    if t == "cylinder":
        return 2 * math.pi * d["radius"] * d["length"]
    a = math.radians(d["opening_half_angle_deg"])
    return 2 * math.pi * d["radius"] ** 2 * (1 + math.cos(a))


def extent(d):
    """Radius of a sphere about the part's centre holding the whole surface."""
    t = d["type"]
    if t == "plane":
        return math.hypot(d["width"], d["height"]) / 2
    if t in ("arc", "cylinder"):
        return math.hypot(d["radius"], d.get("height", d.get("length", 0)) / 2)
    return d["radius"]


def keep_outs(rng, d, centre, n):
    pts = surface_point(d)
    out = []
    for _ in range(n):
        p = pts[rng.randrange(len(pts))] + np.asarray(centre)
        where = rng.random()
        r = log_uniform(rng, 0.3, max(0.31, min(3.0, extent(d))))
        if where < 0.5:  # on the surface
            c = p
        elif where < 0.8:  # across it: the centre a little off, the sphere still cuts it
            c = p + np.asarray(unit(rng)) * rng.uniform(0, 0.8) * r
        else:  # near it, missing or grazing
            c = p + np.asarray(unit(rng)) * rng.uniform(0.9, 3) * r
        out.append({"center": r3(c.tolist()), "radius": round(r, 3)})
    return out


def common(rng, d, centre):
    d["center"] = r3(centre)
    if rng.random() < 0.5:
        d["tolerance_um"] = round(rng.uniform(0.1, 0.3), 3)
    if rng.random() < 0.3:
        d["spot"] = rng.choice([{"lateral_um": 0.4, "axial_um": 1.2}, {"lateral_um": 0.5, "axial_um": 1.5},
                                {"lateral_um": 0.7, "axial_um": 2.0}, {"lateral_um": 0.35, "axial_um": 0.9}])
    return d


def place(rng, ext):
    """A centre: near the anchor mostly, sometimes far from it, always within reach."""
    room = max(0.0, REACH - ext)
    if rng.random() < 0.7:
        room = min(room, 8.0)
    v = unit(rng)
    s = rng.uniform(0, room)
    return [x * s for x in v]


KINDS = ["plane", "arc", "cylinder", "cup"]


def pattern(rng):
    """One random valid pattern and its class ("arc+keep-out", "multi", ...)."""
    if rng.random() < 0.2:
        n = rng.randint(2, 4)
        parts, area = [], 0.0
        base = place(rng, 30)
        for _ in range(n):
            d = surface(rng, rng.choice(KINDS))
            if area + judge_area(d) > MAX_AREA * 1.5:
                d = surface(rng, "plane")
                d["width"], d["height"] = min(d["width"], 4), min(d["height"], 4)
            area += judge_area(d)
            off = [x * rng.uniform(0, 12) for x in unit(rng)]
            c = [b + o for b, o in zip(base, off)]
            common(rng, d, c)
            if rng.random() < 0.3:
                d["keep_out"] = keep_outs(rng, d, c, rng.randint(1, 2))
            parts.append(d)
        return "multi", {"type": "multi", "parts": parts}
    kind = rng.choice(KINDS)
    d = surface(rng, kind)
    c = place(rng, extent(d))
    common(rng, d, c)
    nk = rng.choice([0, 0, 1, 2, 3])
    if nk:
        d["keep_out"] = keep_outs(rng, d, c, nk)
    return kind + ("+keep-out" if nk else ""), d


# --- judging ------------------------------------------------------------------------------

def plan(text):
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        f.write(text)
        path = f.name
    try:
        r = subprocess.run([PLAN, "--format", "csv", path], capture_output=True, text=True)
    finally:
        os.unlink(path)
    return r


def tolerance(p):
    tols = []

    def walk(q, inherited):
        t = q.get("tolerance_um", inherited)
        if q["type"] == "multi":
            for s in q["parts"]:
                walk(s, t)
        else:
            tols.append(t)
    walk(p, 0.2)
    return min(tols)


def verdict(p, corners):
    """("refused", line) | ("pass", worst) | ("FAIL", why)."""
    r = plan(json.dumps(p))
    if r.returncode != 0:
        line = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else ""
        m = REFUSAL.match(line)
        if r.returncode == 2 and m and not r.stdout:
            return "refused", line
        return "FAIL", "bad refusal (exit %d): %r" % (r.returncode, line)
    lines = r.stdout.splitlines()
    rows = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    tol = tolerance(p)
    worst = {"p99_um": 0.0, "coverage": 1.0}
    for label, f, z in judge.corners(corners):
        res = judge.judge(p, rows, f_axes=f, zeta_axes=z)
        need = 0.999 if label == "nominal" else 0.995
        # limits bind the modelled (nominal) motion; a stage both stiffer and less damped
        # than its model rings more on top of it
        slack = 1.0 if label == "nominal" else 1.3
        why = []
        if res["pulses"] == 0:
            why.append("no pulse")
        if res["p99_um"] > tol:
            why.append("p99 %.3f > %.3f" % (res["p99_um"], tol))
        if res["coverage"] < need:
            why.append("coverage %.4f < %.4f" % (res["coverage"], need))
        if res["keep_out_hits"]:
            why.append("%d pulses in a keep-out" % res["keep_out_hits"])
        for k, lim in LIMITS.items():
            if res[k] > lim * slack:
                why.append("%s %.4g > %.4g" % (k, res[k], lim * slack))
        worst["p99_um"] = max(worst["p99_um"], res["p99_um"])
        worst["coverage"] = min(worst["coverage"], res["coverage"])
        if why:
            return "FAIL", "on %s: %s" % (label, ", ".join(why))
    return "pass", worst


# --- shrinking ----------------------------------------------------------------------------

def simpler(p):
    """Candidate patterns a step simpler than p."""
    if p["type"] == "multi":
        for i in range(len(p["parts"])):
            rest = p["parts"][:i] + p["parts"][i + 1:]
            yield rest[0] if len(rest) == 1 else dict(p, parts=rest)
        for i, q in enumerate(p["parts"]):
            for s in simpler(q):
                yield dict(p, parts=p["parts"][:i] + [s] + p["parts"][i + 1:])
        return
    for i in range(len(p.get("keep_out", []))):
        ko = p["keep_out"][:i] + p["keep_out"][i + 1:]
        q = dict(p, keep_out=ko)
        if not ko:
            del q["keep_out"]
        yield q
    for k in ("tolerance_um", "spot"):
        if k in p:
            q = dict(p)
            del q[k]
            yield q
    if any(abs(x) > 1e-9 for x in p.get("center", [0, 0, 0])) and not p.get("keep_out"):
        yield dict(p, center=[0, 0, 0])
    for k in ("width", "height", "length", "span_deg", "radius"):
        if k in p and p[k] > 0.6:
            yield dict(p, **{k: round(max(0.5, p[k] * 0.6), 3)})


def shrink(p, corners, budget=60):
    """The smallest pattern found that still fails, within `budget` trials."""
    best = p
    improved = True
    while improved and budget > 0:
        improved = False
        for q in simpler(best):
            budget -= 1
            if verdict(q, corners)[0] == "FAIL":
                best, improved = q, True
                break
            if budget <= 0:
                break
    return best


# --- the run ------------------------------------------------------------------------------

def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=300)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--corners", choices=["ci", "all"], default="ci")
    ap.add_argument("--shrink", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--case", nargs="*")
    ap.add_argument("--min-pass", type=float, default=0.9)
    ap.add_argument("--min-class-pass", type=float, default=0.5)
    a = ap.parse_args(argv)
    cases = []
    if a.case is not None:
        for path in a.case:
            with open(path) as f:
                cases.append((os.path.basename(path), json.load(f)))
    else:
        rng = random.Random(a.seed)
        cases = [pattern(rng) for _ in range(a.count)]
    stats, fails = {}, []
    t0 = time.time()
    for i, (cls, p) in enumerate(cases):
        v, detail = verdict(p, a.corners)
        if v == "refused" and a.case is not None:
            v, detail = "FAIL", "refused, and this case must be cut: " + detail
        s = stats.setdefault(cls, {"n": 0, "pass": 0, "refused": 0, "empty": 0, "fail": 0})
        s["n"] += 1
        s[{"pass": "pass", "refused": "refused", "FAIL": "fail"}[v]] += 1
        # refused because no surface lies outside the pattern's own keep-outs
        s["empty"] += v == "refused" and "nothing to cut" in detail
        if v == "FAIL":
            small = shrink(p, a.corners) if a.shrink else p
            fails.append((cls, detail, small))
            print("FAIL %s #%d: %s\n  %s" % (cls, i, detail, json.dumps(small)), flush=True)
        elif v == "refused" and a.case is None and os.environ.get("GENERATE_VERBOSE"):
            print("refused %s #%d: %s\n  %s" % (cls, i, detail, json.dumps(p)), flush=True)
    tot = {"n": 0, "pass": 0, "refused": 0, "empty": 0, "fail": 0}
    print("%-20s %6s %7s %8s %6s %6s" % ("class", "n", "pass%", "refused%", "empty%", "fail"))

    def row(name, s, tail=""):
        n = max(1, s["n"])
        print("%-20s %6d %7.1f %8.1f %6.1f %6d%s" % (name, s["n"], 100.0 * s["pass"] / n,
                                                     100.0 * s["refused"] / n,
                                                     100.0 * s["empty"] / n, s["fail"], tail))
    for cls in sorted(stats):
        for k in tot:
            tot[k] += stats[cls][k]
        row(cls, stats[cls])
    row("all", tot, "   (%.0f s; empty: refused as nothing to cut, part of refused)" %
        (time.time() - t0))
    if a.json:
        print(json.dumps({"seed": a.seed, "count": tot["n"], "classes": stats, "total": tot}))
    low = []
    if a.case is None:
        if tot["pass"] < a.min_pass * tot["n"]:
            low.append("all: %d of %d pass, below %.2f" % (tot["pass"], tot["n"], a.min_pass))
        for cls in sorted(stats):
            s = stats[cls]
            if s["n"] >= 5 and s["pass"] < a.min_class_pass * s["n"]:
                low.append("%s: %d of %d pass, below %.2f" % (cls, s["pass"], s["n"],
                                                             a.min_class_pass))
    for line in low:
        print("TOO MANY REFUSED " + line)
    return 1 if fails or low else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
