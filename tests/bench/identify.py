#!/usr/bin/env python3
"""identify.py — issue 12's benchmark: identify true stages through feslad, then cut every
example pattern on each and judge it from its recorded trace.

    python3 tests/bench/identify.py --build BUILD_DIR [--stages default,slow-light,...]
                                    [--patterns DIR] [--no-prior] [--json FILE]

For each true stage (the default `feslad --sim` stage and three others within +-15 % f and
+-40 % zeta, each with its own gain and delay, all with the default's weak second mode and
coupling), a feslad runs on a [stage] sim section that sets the truth; the daemon sees only
waves and traces. Per stage:
  1. (unless --no-prior) every pattern cut with the p545 prior, for the durations before;
  2. stage.identify (accept: true where the stage lies outside the prior box: the bench says
     so), the fit against the sim's truth (f within 1 %, zeta within 5 %, delay within 10 us);
  3. every pattern cut with the identified model, into an HDF5 run file, and each cut judged
     twice: by the daemon (from the trace, as it reports) and here, independently, from the
     run file's /traces/<id> (pulses on k / rep where the recorded gate and shutter were on,
     at the recorded position, against tests/patterns/judge.py's surfaces): p99 <= tolerance
     and coverage >= 99.5 %.
Then the duration of every pattern against the width of the box in f (+-1, 2, 5, 10 %; the
other ranges as identified), from fesla-plan, on the default stage's identified model.
Prints tables; --json writes every number. Exit 1 if a target is missed.
"""
import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "integration"))
sys.path.insert(0, os.path.join(HERE, "..", "patterns"))

# true stages: per axis (f_hz, zeta, gain, delay_us); the default is docs/drivers.md's
STAGES = {
    "default": None,
    "slow-light": {"x": (86, 0.18, 1.01, 44), "y": (88, 0.19, 0.995, 44), "z": (128, 0.17, 1.0, 47)},
    "fast-damped": {"x": (114, 0.40, 0.99, 66), "y": (112, 0.41, 1.005, 63), "z": (171, 0.38, 1.0, 60)},
    "mixed": {"x": (108, 0.22, 0.99, 58), "y": (91, 0.38, 1.01, 42), "z": (160, 0.30, 1.004, 55)},
}
DEFAULT_TRUTH = {"x": (96, 0.26, 1, 50), "y": (98, 0.25, 1, 50), "z": (144, 0.27, 1, 50)}
ANCHOR = {"stage": [100, 100, 100]}
REP = 16000.0


def config(truth):
    conf = "[stage]\ndriver = sim\nworld = feslad\n"
    for a, (f, z, g, d) in (truth or {}).items():
        conf += "f_%s_hz = %g\nzeta_%s = %g\ngain_%s = %g\ndelay_%s_us = %g\n" % (a, f, a, z, a, g, a, d)
    for s in ("shutter", "gate", "camera"):
        conf += "[%s]\ndriver = sim\nworld = feslad\n" % s
    return conf


def judge_trace(pattern, trace):
    """Pulses from the recorded trace (t, x, y, z, and the gate and shutter as they acted on the
    beam, their delays already applied, DESIGN §8), judged pessimistically: the trace resolves
    an edge of the gate only to a servo sample, so a pulse between a sample with the beam on and
    one with it off counts as delivered for placement (it may have landed) and as missing for
    coverage (it may not have). Each lands where the trace puts the focus at its instant
    (linear between samples)."""
    import judge
    from scipy.spatial import cKDTree
    t = trace[:, 0]
    if len(t) < 2:
        return {"pulses": 0, "p99_um": 0.0, "coverage": 0.0}
    rate = 1 / np.median(np.diff(t))
    tk = np.arange(0, t[-1], 1 / REP)
    beam = (trace[:, 4] > 0.5) & (trace[:, 5] > 0.5)
    i0 = np.minimum(np.floor(tk * rate + 1e-9).astype(int), len(t) - 1)
    i1 = np.minimum(i0 + 1, len(t) - 1)
    maybe, sure = beam[i0] | beam[i1], beam[i0] & beam[i1]
    pos = np.stack([np.interp(tk, t, trace[:, 1 + a]) for a in range(3)], axis=1)
    surfs = judge.surfaces(pattern)
    placed = pos[maybe]
    dist = np.min([s.distance(placed) for s in surfs], axis=0) if len(placed) else np.zeros(0)
    hit, tot = 0, 0
    for s in surfs:
        pts = s.samples()
        tot += len(pts)
        if sure.any() and len(pts):
            scale = np.array([1, 1, s.lat / s.ax])
            d, _ = cKDTree(pos[sure] * scale).query(pts * scale, distance_upper_bound=s.lat / 2 * (1 + 1e-9))
            hit += int(np.isfinite(d).sum())
    return {"pulses": int(sure.sum()), "edge_pulses": int((maybe & ~sure).sum()),
            "p99_um": float(np.percentile(dist, 99)) if len(dist) else 0.0, "coverage": hit / max(1, tot)}


def cut_all(d, patterns):
    out = {}
    for path in patterns:
        name = os.path.basename(path)[:-5]
        with open(path) as f:
            pat = json.load(f)
        r = d.call("cut", pattern=pat, anchor=ANCHOR, timeout=60)
        if not r["ok"]:
            out[name] = {"error": r["error"]}
            continue
        c = r["result"]
        if d.ok("status")["state"] == "fault":  # the supervisor stopped it: clear and go on
            d.ok("fault.clear", timeout=30)
            d.ok("arm", seconds=600)
        out[name] = {"cut_id": c["cut_id"], "status": c["status"], "duration_ms": 1e3 * c["planned"]["duration_s"],
                     "p99_um": c["err_p99_um"], "coverage": c["coverage"], "tolerance_um": pat.get("tolerance_um", 0.2),
                     "model_rms_um": max(c["model_check"]["rms_um"]) if c.get("model_check") else None,
                     "drift": c["model_check"]["outside_box"] if c.get("model_check") else None,
                     "reason": c.get("reason", ""),
                     "pattern": pat}
    return out


def fit_errors(fit, truth):
    res = {}
    for a, (f, z, g, dl) in truth.items():
        x = fit[a]
        res[a] = {"f_err_pct": 100 * (x["f_hz"] / f - 1), "zeta_err_pct": 100 * (x["zeta"] / z - 1),
                  "gain_err": x["gain"] - g, "delay_err_us": x["delay_us"] - dl,
                  "validation_rms_um": x["validation_rms_um"]}
    return res


def bench_stage(name, truth, patterns, prior, build):
    from harness import Daemon
    data = tempfile.mkdtemp(prefix="fesla-bench-identify-")
    row = {"stage": name, "truth": truth or DEFAULT_TRUTH}
    with Daemon(config(truth), args=("--data-dir", data)) as d:
        if prior:  # a stage outside the prior box may not be cut well with the prior: recorded
            d.ok("arm", seconds=600)
            row["prior"] = cut_all(d, patterns)
            d.ok("disarm")
        t0 = time.time()
        r = d.call("stage.identify", timeout=120)
        if not r["ok"] and r["error"]["code"] == "outside_prior":
            row["outside_prior"] = r["error"]["message"]
            r = d.call("stage.identify", timeout=120, accept=True)
        assert r["ok"], r
        row["identify_wall_s"] = time.time() - t0
        res = r["result"]
        row["identify"] = {"duration_s": res["duration_s"], "file": res["file"], "fit": res["fit"],
                           "model": res["model"]["axes"], "cross_motion_um": res["cross_motion_um"]}
        row["fit_errors"] = fit_errors(res["fit"], truth or DEFAULT_TRUTH)
        row["delay_effective_us"] = {a: res["model"]["axes"][a]["delay_us"] for a in "xyz"}
        d.ok("acquire.start", path="cuts", frames=100000, interval_s=0.1, exposure_ms=5)
        d.ok("arm", seconds=600)
        row["identified"] = cut_all(d, patterns)
        d.ok("acquire.stop", timeout=60)
        with h5py.File(os.path.join(data, "cuts.h5"), "r") as f:
            for c in row["identified"].values():
                if "cut_id" in c:
                    c["judge"] = judge_trace(c["pattern"], f["traces/%d" % c["cut_id"]][:])
    for part in ("prior", "identified"):
        for c in row.get(part, {}).values():
            c.pop("pattern", None)
    return row


def box_table(model_axes, patterns, build, param, widths):
    """Durations (fesla-plan) against the width of the box in one parameter (f_hz or zeta,
    +- a share of the nominal value), the other ranges as identified."""
    out = {}
    for w in widths:
        m = {"name": "box-%s-%g" % (param, w), "axes": {}, "delay_us": 50}
        for a, ax in model_axes.items():
            b = dict(ax["box"])
            b[param] = [ax[param] * (1 - w), ax[param] * (1 + w)]
            m["axes"][a] = {"f_hz": ax["f_hz"], "zeta": ax["zeta"], "gain": ax["gain"], "delay_us": ax["delay_us"],
                            "box": b}
        fd, path = tempfile.mkstemp(suffix=".json")
        with os.fdopen(fd, "w") as f:
            json.dump(m, f)
        for p in patterns:
            r = subprocess.run([os.path.join(build, "patterns", "fesla-plan"), "--model", path, p],
                               capture_output=True, text=True)
            name = os.path.basename(p)[:-5]
            out.setdefault(name, {})["%g" % (100 * w)] = (
                1e3 * json.loads(r.stdout)["duration_s"] if r.returncode == 0 else r.stderr.strip()[:120])
        os.unlink(path)
    return out


def print_box_table(table, what, widths):
    keys = ["%g" % (100 * w) for w in widths]
    print("\n== duration (ms, fesla-plan) against the box's width in %s" % what)
    print("  %-22s" % "pattern" + "".join("%9s" % ("+-%s %%" % k) for k in keys))
    for name, w in table.items():
        print("  %-22s" % name + "".join("%9s" % ("%.1f" % w[k] if isinstance(w[k], float) else "refused")
                                          for k in keys))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build", required=True)
    ap.add_argument("--stages", default=",".join(STAGES))
    ap.add_argument("--patterns", default=os.path.join(HERE, "..", "..", "patterns", "examples"))
    ap.add_argument("--no-prior", action="store_true")
    ap.add_argument("--json")
    a = ap.parse_args()
    b = os.path.abspath(a.build)
    os.environ.setdefault("FESLAD", os.path.join(b, "daemon", "feslad"))
    os.environ.setdefault("FESLA_PLUGIN_DIR", os.path.join(b, "drivers"))
    os.environ.setdefault("FESLA_EXAMPLES", a.patterns)
    patterns = sorted(glob.glob(os.path.join(a.patterns, "*.json")))
    rows, missed = [], 0
    for s in a.stages.split(","):
        row = bench_stage(s, STAGES[s], patterns, not a.no_prior, b)
        rows.append(row)
        print("\n== stage %s%s (identification %.1f s of waves, %.1f s in all)" % (
            s, " — outside the prior box, accepted: " + row["outside_prior"] if "outside_prior" in row else "",
            row["identify"]["duration_s"], row["identify_wall_s"]))
        for ax, e in row["fit_errors"].items():
            ok = abs(e["f_err_pct"]) < 1 and abs(e["zeta_err_pct"]) < 5 and abs(e["delay_err_us"]) < 10
            missed += not ok
            print("  %s: f %+.3f %%  zeta %+.2f %%  gain %+.4f  delay %+.2f us (planner's single mode %.1f us)"
                  "  validation %.4f um  %s" % (ax, e["f_err_pct"], e["zeta_err_pct"], e["gain_err"],
                                                e["delay_err_us"], row["delay_effective_us"][ax],
                                                e["validation_rms_um"], "ok" if ok else "MISSED"))
        print("  %-22s %9s %9s | %7s %7s %7s | %7s %7s | %s" % ("pattern", "prior ms", "ident ms", "p99", "cov",
                                                              "model", "judge99", "judgecov", "status"))
        bad = ["%s %s" % (n, c.get("status", c.get("error", {}).get("code"))) for n, c in row.get("prior", {}).items()
               if c.get("status") != "done"]
        if bad:
            print("  with the p545 prior, not done: " + ", ".join(bad))
        for name, c in row["identified"].items():
            pr = row.get("prior", {}).get(name, {})
            prior_ms = pr.get("duration_ms", float("nan")) if pr.get("status") == "done" else float("nan")
            if "error" in c:
                missed += 1
                print("  %-22s %s" % (name, c["error"]))
                continue
            j = c.get("judge", {})
            ok = (c["status"] == "done" and c["p99_um"] <= c["tolerance_um"] and c["coverage"] >= 0.995 and
                  j.get("p99_um", 1) <= c["tolerance_um"] and j.get("coverage", 0) >= 0.995)
            missed += not ok
            print("  %-22s %9.1f %9.1f | %7.3f %7.4f %7.4f | %7.3f %7.4f | %s%s" % (
                name, prior_ms, c["duration_ms"], c["p99_um"], c["coverage"],
                c["model_rms_um"] or float("nan"), j.get("p99_um", float("nan")), j.get("coverage", float("nan")),
                c["status"], "" if ok else "  MISSED " + c["reason"]))
    default = next((r for r in rows if r["stage"] == "default"), rows[0])
    model = default["identify"]["model"]
    fw, zw = (0.01, 0.02, 0.05, 0.10), (0.02, 0.05, 0.10, 0.20)
    table = {"f_hz": box_table(model, patterns, b, "f_hz", fw), "zeta": box_table(model, patterns, b, "zeta", zw)}
    print_box_table(table["f_hz"], "f, about %s's identified model (the rest as identified)" % default["stage"], fw)
    print_box_table(table["zeta"], "zeta, about %s's identified model (the rest as identified)" % default["stage"], zw)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"stages": rows, "box_table": table}, f, indent=1)
    print("\n%d target(s) missed" % missed)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
