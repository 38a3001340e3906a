#!/usr/bin/env python3
"""draw_plan.py — an SVG of a plan: what was commanded, where the stage went, where it cut.

    draw_plan.py PATTERN.json PLAN.csv OUT.svg [--title TEXT] [--calibration JSON|FILE]

PLAN.csv is `fesla-plan --format csv --simulate`. The drawing (fesla.draw.plan_svg, the same
layout and colours as `feslactl plan --svg` and fesla-view) shows the pattern's surface, the
commanded focus path, the modelled actual path and the delivered pulses, which are found
exactly as the judge in tests/patterns finds them: once as the camera shows them (through the
calibration, config.get's "calibration"; the default one when none is given) and from two
sides of the sample frame, with a legend and scale bars in µm.
"""
import argparse
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "patterns"))
sys.path.insert(0, os.path.join(HERE, "..", "client", "python"))
import judge  # noqa: E402
from fesla import draw  # noqa: E402


def pulses(rows):
    n = len(rows)
    k = np.arange(int(n / judge.RATE * judge.REP))
    tk = k / judge.REP
    gi = np.floor((tk - judge.GATE_DELAY) * judge.RATE + 1e-9).astype(int)
    si = np.floor((tk - judge.SHUTTER_DELAY) * judge.RATE + 1e-9).astype(int)
    ok = (gi >= 0) & (si >= 0)
    on = np.zeros(len(k), bool)
    on[ok] = (rows[gi[ok], 4] > 0.5) & (rows[si[ok], 5] > 0.5)
    sub = judge.fine_steps()
    act = judge.simulate(rows[:, 1:4], judge.P545["f"], judge.P545["zeta"], sub)
    return act[np.rint(tk[on] * judge.RATE * sub).astype(int)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("pattern")
    ap.add_argument("csv")
    ap.add_argument("out")
    ap.add_argument("--title", default="")
    ap.add_argument("--calibration", help="config.get's calibration (JSON text or file)")
    a = ap.parse_args()
    _, rows = judge.load_csv(a.csv)
    with open(a.pattern) as f:
        pattern = json.load(f)
    cal = None
    if a.calibration:
        cal = json.loads(a.calibration) if a.calibration.lstrip().startswith("{") else json.load(open(a.calibration))
    pul = pulses(rows)
    cmd = rows[:, 1:4]
    act = rows[:, 6:9] if rows.shape[1] >= 9 else None
    sub = "%d pulses in %.1f ms (p545 model)%s" % (len(pul), 1e3 * len(rows) / judge.RATE,
                                                  "" if cal else "; camera view with the default calibration")
    with open(a.out, "w") as f:
        f.write(draw.plan_svg(pattern, cmd[::2], act[::2] if act is not None else None, pul, cal,
                              a.title, sub))


if __name__ == "__main__":
    main()
