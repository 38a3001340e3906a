#!/usr/bin/env python3
"""scripts/figure1.py — the paper's Figure 1E-I on simulated embryos, through feslad --sim.

    PYTHONPATH=client/python python3 scripts/figure1.py [--embryos N] [--parallel K]
        [--feslad build-release/daemon/feslad] [--keep DIR]

Each simulated embryo is a feslad whose sim camera films the living embryo (the twin,
docs/twin.md) with its own noise seed, its own number of posterior force generators M (640 to
760, past the Hopf onset at 550) and its own starting displacement, so each oscillates with
its own amplitude, period and phase. For every embryo, five fresh daemons run the protocols of
client/protocols/figure1/: an arc in front of (below) the posterior centrosome at T_m, behind
it (above) at T_m, below it at T_p, above it at T_p (phase-triggered cuts, docs/tracking.md),
and an uncut control. fesla.analysis then computes v_y before and after each cut from the run
file's /tracks the paper's way (line fits over 2.7 s before the cut's start and after its
end); the uncut controls are taken at every T_m and T_p of the control run, with a window as
long as the cuts took. Printed: delta v_y = v_after - v_before, mean +- SEM per condition, next
to the paper's (Figure 1E-I, S2D). The runs are in real time: about 3 minutes per embryo
divided by --parallel.
"""
import argparse
import concurrent.futures
import glob
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "client", "python"))
import fesla  # noqa: E402
from fesla import analysis  # noqa: E402

PROTOCOLS = os.path.join(HERE, "..", "client", "protocols", "figure1")
CONDITIONS = [  # name, protocol, the paper's delta v_y (um/s): mean, SEM, embryos
    ("front (below) at T_m", "fig1e_front_Tm", (0.86, 0.06, 18)),
    ("behind (above) at T_m", "fig1f_behind_Tm", (-0.06, 0.04, 11)),
    ("uncut at T_m", None, (0.05, 0.05, 11)),
    ("below at T_p", "fig1h_below_Tp", (0.18, 0.05, 21)),
    ("above at T_p", "fig1i_above_Tp", (-0.61, 0.04, 16)),
    ("uncut at T_p", None, (-0.55, 0.04, 11)),
]


def embryo(i):
    """The i-th embryo's camera options: seed, M, starting displacement."""
    r = random.Random(1000 + i)
    return {"seed": i + 1, "twin_M": round(r.uniform(640, 760)), "twin_y0_um": round(r.uniform(1, 4), 2)}


def start_daemon(feslad, opts, root):
    d = tempfile.mkdtemp(prefix="fig1-", dir=root)
    cam = "".join("%s = %s\n" % kv for kv in opts.items())
    conf = "".join("[%s]\ndriver = sim\nworld = fig1\n%s" % (s, cam if s == "camera" else "")
                   for s in ("stage", "shutter", "gate", "camera"))
    with open(os.path.join(d, "feslad.conf"), "w") as f:
        f.write(conf)
    cmd, ev = "ipc://%s/command" % d, "ipc://%s/events" % d
    log = open(os.path.join(d, "log"), "w")
    p = subprocess.Popen([feslad, "--config", os.path.join(d, "feslad.conf"), "--command", cmd,
                          "--events", ev, "--data-dir", os.path.join(d, "data")],
                         stdout=log, stderr=subprocess.STDOUT)
    c = fesla.Client(cmd, ev, timeout=300)
    end = time.time() + 30
    while True:
        try:
            c.call("hello")
            break
        except fesla.Error:
            if time.time() > end or p.poll() is not None:
                raise RuntimeError("feslad did not start: see %s/log" % d)
            time.sleep(0.2)
    return p, c, d


def run_one(feslad, root, i, protocol):
    """One protocol on a fresh daemon filming embryo i: the run file's analysis."""
    opts = embryo(i)
    p, c, d = start_daemon(feslad, opts, root)
    try:
        s = c.protocol_run(os.path.join(PROTOCOLS, protocol + ".json"), wait=True, timeout=400,
                           params={"embryo": i + 1})
        files = glob.glob(os.path.join(d, "data", "figure1", "*.h5"))
        run = analysis.load(files[0])
        out = {"embryo": i + 1, "opts": opts, "protocol": protocol, "state": s["state"], "run": run}
        for cut in s.get("cuts", []):
            out["trigger"] = cut.get("trigger")
            out["cut_status"] = cut.get("status")
            out["cut_reason"] = cut.get("reason")
        return out
    finally:
        c.close()
        p.terminate()
        p.wait(timeout=30)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--embryos", type=int, default=4)
    ap.add_argument("--parallel", type=int, default=5)
    ap.add_argument("--feslad", default=shutil.which("feslad") or "build-release/daemon/feslad")
    ap.add_argument("--keep", help="keep the daemons' directories (run files, logs) here")
    a = ap.parse_args()
    root = a.keep or tempfile.mkdtemp(prefix="figure1-")
    os.makedirs(root, exist_ok=True)
    jobs = [(i, proto) for i in range(a.embryos)
            for _, proto, _ in CONDITIONS if proto] + [(i, "fig1_uncut") for i in range(a.embryos)]
    results = []
    with concurrent.futures.ThreadPoolExecutor(a.parallel) as ex:
        futs = {ex.submit(run_one, a.feslad, root, i, proto): (i, proto) for i, proto in jobs}
        for f in concurrent.futures.as_completed(futs):
            i, proto = futs[f]
            try:
                r = f.result()
            except Exception as e:  # one embryo's failure is reported, the others still count
                print("embryo %d %s: %s" % (i + 1, proto, e), file=sys.stderr)
                continue
            results.append(r)
            t = r.get("trigger") or {}
            print("embryo %d (M %d) %-16s %s%s" % (
                r["embryo"], r["opts"]["twin_M"], proto, r["state"],
                ", cut %s at phase error %+.2f deg" % (r.get("cut_status"), t["phase_error_deg"])
                if "phase_error_deg" in t else ""), file=sys.stderr, flush=True)
    report(results)
    if not a.keep:
        shutil.rmtree(root, ignore_errors=True)


def report(results):
    durations, dv = [], {}
    for r in results:
        if r["protocol"] == "fig1_uncut":
            continue
        cuts = [c for c in analysis.delta_vy(r["run"])]
        for c in cuts:
            durations.append(c["t_end"] - c["t_start"])
            dv.setdefault(r["protocol"], []).append(c["delta_vy"])
    tau = sum(durations) / len(durations) if durations else 0.3
    for r in results:
        if r["protocol"] != "fig1_uncut":
            continue
        for phase, key in ((90, "uncut_Tm"), (0, "uncut_Tp")):
            dv.setdefault(key, []).extend(c["delta_vy"] for c in analysis.controls(r["run"], phase, tau))
    print("delta v_y = v_y(after) - v_y(before), um/s, mean +- SEM (n); windows of %.1f s, "
          "cuts of %.2f s on average" % (analysis.WINDOW_S, tau))
    print("%-24s %-24s %s" % ("condition", "twin (fesla --sim)", "paper (Figure 1E-I)"))
    for name, proto, (pm, ps, pn) in CONDITIONS:
        key = proto or ("uncut_Tm" if "T_m" in name else "uncut_Tp")
        m, s = analysis.mean_sem(dv.get(key, []))
        print("%-24s %+.2f +- %.2f (%2d)        %+.2f +- %.2f (%d)" % (name, m, s, len(dv.get(key, [])),
                                                                    pm, ps, pn))


if __name__ == "__main__":
    main()
