#!/usr/bin/env python3
"""draw_plan.py — an SVG of a plan: what was commanded, where the stage went, where it cut.

    draw_plan.py PATTERN.json PLAN.csv OUT.svg [--title TEXT]

PLAN.csv is `fesla-plan --format csv --simulate`. Three projections (top x-y, side x-z, end
y-z) show the commanded focus path (grey), the modelled actual path (blue) and the delivered
pulses (red), which are found exactly as the judge in tests/patterns finds them.
"""
import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "patterns"))
import judge  # noqa: E402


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


def panel(x0, y0, size, pts_cmd, pts_act, pul, ax, labels):
    a, b = ax
    allp = np.vstack([pts_cmd[:, [a, b]], pts_act[:, [a, b]]])
    lo, hi = allp.min(0), allp.max(0)
    span = max((hi - lo).max(), 1e-6) * 1.08
    mid = (lo + hi) / 2

    def xy(p):
        return (x0 + size / 2 + (p[:, 0] - mid[0]) / span * size,
                y0 + size / 2 - (p[:, 1] - mid[1]) / span * size)

    out = ['<rect x="%g" y="%g" width="%g" height="%g" fill="#fafafa" stroke="#ccc"/>'
           % (x0, y0, size, size)]
    for pts, col, w in ((pts_cmd, "#bbb", 0.8), (pts_act, "#3b6fb6", 0.6)):
        X, Y = xy(pts[::2, [a, b]])
        out.append('<polyline fill="none" stroke="%s" stroke-width="%g" points="%s"/>'
                   % (col, w, " ".join("%.1f,%.1f" % p for p in zip(X, Y))))
    if len(pul):
        X, Y = xy(pul[:, [a, b]])
        out += ['<circle cx="%.1f" cy="%.1f" r="0.9" fill="#d62728"/>' % p for p in zip(X, Y)]
    out.append('<text x="%g" y="%g" font-size="11" fill="#444">%s (%.3g um across)</text>'
               % (x0 + 4, y0 + size + 13, labels, span))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("pattern")
    ap.add_argument("csv")
    ap.add_argument("out")
    ap.add_argument("--title", default="")
    a = ap.parse_args()
    _, rows = judge.load_csv(a.csv)
    pul = pulses(rows)
    cmd = rows[:, 1:4]
    act = rows[:, 6:9] if rows.shape[1] >= 9 else cmd
    size, pad = 300, 20
    svg = ['<svg xmlns="http://www.w3.org/2000/svg" width="%d" height="%d" font-family="sans-serif">'
           % (3 * size + 4 * pad, size + 70),
           '<text x="%d" y="16" font-size="13">%s</text>' % (pad, a.title)]
    for i, (ax, lab) in enumerate((((0, 1), "top: x right, y up"), ((0, 2), "side: x right, z up"),
                                   ((1, 2), "end: y right, z up"))):
        svg += panel(pad + i * (size + pad), 26, size, cmd, act, pul, ax, lab)
    svg.append("</svg>")
    with open(a.out, "w") as f:
        f.write("\n".join(svg))


if __name__ == "__main__":
    main()
