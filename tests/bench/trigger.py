"""tests/bench/trigger — how close phase-triggered cuts come to their phase, on the twin.

    FESLAD=build-release/daemon/feslad PYTHONPATH=client/python \
        python3 tests/bench/trigger.py [--cuts 60] [--slow]

A feslad --sim films the living embryo (by default the fast twin of test_trigger.py: Table S1
with every rate doubled and the drag halved, the same limit cycle in a 7.4 s period; --slow:
the default twin, 29.8 s). After a period of tracking it runs --cuts cuts in a row, cycling
through T_p, T_m, 180 and 270 degrees, each on a pattern 25 um above the centrosome (no MT
there, so the oscillation goes on as if uncut). Each cut's phase is then measured
independently of the daemon: a fit of the posterior's /tracks positions within 0.75 of a
period on both sides of the middle of its delivery (fesla.analysis), read at that middle.
Reported: the error's p50, p95 and max as a share of the period, the daemon's own reported
error (from frames before the first pulse) beside it, and the misses (cuts the motion thread
could not start on time, which fire nothing).
"""
import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "integration"))
sys.path.insert(0, os.path.join(HERE, "..", "..", "client", "python"))
from harness import Daemon  # noqa: E402
from fesla import analysis  # noqa: E402

FAST = "twin_Vg = 2\ntwin_lambda = 0.1\ntwin_kappa = 0.32\ntwin_gamma = 1900\ntwin_eta = 37.5\n"
FAR = {"type": "arc", "center": [0, 0, 25], "radius": 4.5, "start_deg": -135, "span_deg": 90,
       "height": 2}
PHASES = [("T_p", 0.0), ("T_m", 90.0), (180, 180.0), (270, 270.0)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cuts", type=int, default=60)
    ap.add_argument("--slow", action="store_true")
    a = ap.parse_args()
    cam = "" if a.slow else FAST
    conf = "".join("[%s]\ndriver = sim\nworld = bench\n%s" % (s, cam if s == "camera" else "")
                   for s in ("stage", "shutter", "gate", "camera"))
    period = 29.8 if a.slow else 7.45
    results = []
    with Daemon(config=conf) as d:
        run = d.ok("acquire.start", path="bench.h5", duration_s=3600)
        end = time.time() + 3 * period + 30
        while time.time() < end:
            lat = d.ok("status")["track"]["latest"]
            if lat and lat["oscillation"]["valid"]:
                break
            time.sleep(0.5)
        for i in range(a.cuts):
            name, deg = PHASES[i % len(PHASES)]
            d.ok("arm", seconds=2 * period + 5)
            r = d.call("cut", timeout=3 * period + 10, pattern=FAR,
                       trigger={"phase": name, "timeout_s": 2 * period})
            results.append((deg, r))
            res = r.get("result", {})
            print("cut %2d %-4s %s %s" % (i + 1, name, res.get("status", r.get("error")),
                  "%+.3f %%" % (100 * res["trigger"]["phase_error_period"])
                  if "phase_error_period" in res.get("trigger", {}) else ""), flush=True)
        time.sleep(period)  # the frames after the last cut
        d.ok("acquire.stop", timeout=60)
        track = analysis.load(run["path"])
    errs, own, missed, refused = [], [], 0, 0
    for deg, r in results:
        if not r["ok"]:
            refused += 1
            continue
        res = r["result"]
        if res["status"] != "done":
            missed += 1
            continue
        tr = res["trigger"]
        mid = res["t_start_ns"] * 1e-9 + tr["delivery_middle_s"]
        P = tr["period_s"]
        w = np.abs(track["t"] - mid) <= 0.75 * P
        fit = analysis.fit_oscillation(track["t"][w], track["y"][w], period=P)
        errs.append(analysis.wrap(analysis.phase_at(fit, mid) - deg) / 360)
        own.append(tr["phase_error_period"])
    e, o = np.abs(errs), np.abs(own)
    print("period %.2f s; %d cuts: %d done, %d missed (nothing fired), %d refused"
          % (period, len(results), len(errs), missed, refused))
    print("phase error, two-sided fit of /tracks: p50 %.3f %%  p95 %.3f %%  max %.3f %% of a period"
          % (100 * np.percentile(e, 50), 100 * np.percentile(e, 95), 100 * e.max()))
    print("phase error, as the daemon reported it: p50 %.3f %%  p95 %.3f %%  max %.3f %%"
          % (100 * np.percentile(o, 50), 100 * np.percentile(o, 95), 100 * o.max()))
    print("target: p95 <= 2 %% of a period: %s" % ("met" if np.percentile(e, 95) <= 0.02 else "NOT met"))


if __name__ == "__main__":
    main()
