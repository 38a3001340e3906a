#!/usr/bin/env python3
"""test_judge.py — plans judged by the independent judge, on the nominal stage and on stages
that are off their model (f -10 %, f +10 %, zeta -30 %).

    test_judge.py PATTERN.json...        shared patterns: the issue's accuracy targets
    test_judge.py --orientations         the same surfaces turned every which way
    test_judge.py --judge-self-check     the judge's two integrators agree

Targets (issue #2): nominal p99 <= tolerance and coverage >= 99.9 %; off-model p99 <=
tolerance and coverage >= 99.5 %; no pulse in a keep-out; limits respected.
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import judge  # noqa: E402

PLAN = os.environ.get("FESLA_PLAN", "fesla-plan")
LIMITS = {"max_speed": 5000.0, "max_accel": 2e6, "max_jerk": 2e9}
OFF = [("f-10%", 0.9, 1.0), ("f+10%", 1.1, 1.0), ("zeta-30%", 1.0, 0.7)]


def plan_csv(pattern_text, *args):
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        f.write(pattern_text)
        path = f.name
    try:
        out = subprocess.run([PLAN, "--format", "csv", *args, path], check=True,
                             capture_output=True, text=True).stdout
    finally:
        os.unlink(path)
    lines = out.splitlines()
    rows = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    return lines[0], rows


def check(name, pattern, rows, models, nominal_cov=0.999, off_cov=0.995):
    tol = min(s.get("tolerance_um", 0.2) for s in flatten(pattern))
    failures = []
    for label, fs, zs in models:
        r = judge.judge(pattern, rows, fs, zs)
        cov_min = nominal_cov if label == "nominal" else off_cov
        line = "%-28s %-9s pulses %6d p99 %.3f max %.3f cov %.5f ko %d v %.0f a %.3g j %.3g" % (
            name, label, r["pulses"], r["p99_um"], r["max_um"], r["coverage"],
            r["keep_out_hits"], r["max_speed"], r["max_accel"], r["max_jerk"])
        print(line)
        if r["pulses"] == 0:
            failures.append("%s %s: no pulse delivered" % (name, label))
        if r["p99_um"] > tol:
            failures.append("%s %s: p99 %.3f > tolerance %.3f" % (name, label, r["p99_um"], tol))
        if r["coverage"] < cov_min:
            failures.append("%s %s: coverage %.5f < %.4f" % (name, label, r["coverage"], cov_min))
        if r["keep_out_hits"]:
            failures.append("%s %s: %d pulses in a keep-out" % (name, label, r["keep_out_hits"]))
        slack = 1.0 if label == "nominal" else 1.25  # limits bind the modelled (nominal) motion
        for k, lim in LIMITS.items():
            if r[k] > lim * slack:
                failures.append("%s %s: %s %.4g > %.4g" % (name, label, k, r[k], lim * slack))
    return failures


def flatten(p):
    if p["type"] == "multi":
        out = []
        for q in p["parts"]:
            d = dict(q)
            if "tolerance_um" in p and "tolerance_um" not in d:
                d["tolerance_um"] = p["tolerance_um"]
            out += flatten(d)
        return out
    return [p]


def shared(paths):
    failures = []
    for path in paths:
        with open(path) as f:
            text = f.read()
        pattern = json.loads(text)
        _, rows = plan_csv(text)
        failures += check(os.path.basename(path), pattern, rows,
                          [("nominal", 1.0, 1.0)] + OFF)
    return failures


def orientations():
    """Surfaces in axis-aligned, oblique and nearly-degenerate orientations."""
    cases = [
        {"type": "plane", "normal": [0, 0, 1], "up": [0, 1, 0], "width": 6, "height": 4},
        {"type": "plane", "normal": [0.3, -0.2, 0.9], "width": 5, "height": 4},
        {"type": "plane", "normal": [1, 1, 0], "width": 6, "height": 3, "center": [2, -1, 1]},
        {"type": "plane", "normal": [0, 1, 0.001], "width": 5, "height": 3},
        {"type": "arc", "radius": 4, "start_deg": 0, "span_deg": 120, "height": 3, "axis": [1, 0, 0]},
        {"type": "arc", "radius": 3, "start_deg": 45, "span_deg": 90, "height": 3, "axis": [0, 1, 0]},
        {"type": "arc", "radius": 5, "start_deg": -60, "span_deg": 60, "height": 2, "axis": [1, 1, 1]},
        {"type": "cylinder", "radius": 2.5, "length": 4, "axis": [0, 0, 1]},
        {"type": "cylinder", "radius": 2, "length": 3, "axis": [1, 0, 0]},
        {"type": "cup", "radius": 2.5, "opening": [0, 0, 1], "opening_half_angle_deg": 40},
        {"type": "cup", "radius": 2.5, "opening": [-1, 0.5, 0.3], "opening_half_angle_deg": 60},
    ]
    failures = []
    for i, pattern in enumerate(cases):
        text = json.dumps(pattern)
        _, rows = plan_csv(text)
        failures += check("orientation[%d] %s" % (i, pattern["type"]), pattern, rows,
                          [("nominal", 1.0, 1.0), OFF[0], OFF[2]])
    return failures


def judge_self_check(path):
    with open(path) as f:
        text = f.read()
    _, rows = plan_csv(text)
    u = rows[:, 1:4]
    for fs, zs in [(1.0, 1.0), (0.9, 0.7)]:
        f = [x * fs for x in judge.P545["f"]]
        z = [x * zs for x in judge.P545["zeta"]]
        a = judge.simulate(u, f, z)
        b = judge.simulate_rk4(u, f, z, sub=judge.fine_steps())
        d = float(np.abs(a - b).max())
        print("ZOH vs RK4, f x%.1f zeta x%.1f: max difference %.3g um" % (fs, zs, d))
        if d > 1e-6:
            return ["judge integrators disagree by %.3g um" % d]
    return []


def main(argv):
    if argv and argv[0] == "--orientations":
        failures = orientations()
    elif argv and argv[0] == "--judge-self-check":
        failures = judge_self_check(argv[1])
    else:
        failures = shared(argv)
    for f in failures:
        print("FAIL:", f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
