#!/usr/bin/env python3
"""test_cli.py — fesla-twin as docs/twin.md says: modes, outputs, and how it refuses.

The numbers are checked against the closed forms recomputed here from the paper's text, and
the simulated trajectory against an independent integration of the same equations (scipy)
for the axisymmetric model near the centre, where the MT front never leaves the cortex.
Invalid input exits 2 with "fesla-twin: <param>: <problem> (got <value>)" and prints nothing.
"""
import csv
import io
import json
import math
import os
import re
import subprocess
import sys

import numpy as np
from scipy.integrate import solve_ivp

TWIN = os.environ.get("FESLA_TWIN", "fesla-twin")
ERR = re.compile(r"^fesla-twin: (?P<field>[^:]+): (?P<problem>.+) \(got (?P<value>.*)\)$")
failures = []

S1 = dict(W=15, Vg=0.5, **{"lambda": 0.025}, gamma=475, kappa=0.08, r=0.65, f0=10, eta=150)


def run(*args):
    return subprocess.run([TWIN, *args], capture_output=True, text=True, timeout=120)


def expect(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        failures.append(what)


def refused(args, field, value=None):
    r = run(*args)
    line = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else ""
    m = ERR.match(line)
    ok = (r.returncode == 2 and not r.stdout and m is not None and m.group("field") == field
          and (value is None or value in m.group("value")))
    expect(ok, "refuses %s -> field %r (exit %d, %r)" % (args, field, r.returncode, line))


def theory(p, M):
    chi = (1 - math.cos(math.atan(p["r"] / p["W"]))) / 2
    om = chi * p["gamma"] * math.exp(-p["W"] * p["lambda"] / p["Vg"])
    Os = om + p["kappa"]
    P = om / Os
    s = math.sqrt(1 + (p["r"] / p["W"]) ** 2)
    B = p["W"] * p["lambda"] / p["Vg"] + (1 + s) / s ** 2
    Mc = 3 * p["eta"] * Os ** 2 / (p["f0"] * om) * p["Vg"] * p["W"] / (p["kappa"] * p["W"] - 2 * p["Vg"])
    kc = 2 * Mc * p["f0"] / (3 * p["W"] * p["eta"]) * (om - p["kappa"] * P * B / 2)
    return dict(om=om, P=P, B=B, Mc=Mc, period=2 * math.pi / math.sqrt(kc), Os=Os)


# --- the linear theory and the onset --------------------------------------------------------
r = run()
d = json.loads(r.stdout)
t = theory(S1, d["params"]["M"])
a = d["analytic"]
expect(r.returncode == 0 and abs(a["omega_bar"] - t["om"]) < 1e-9 and abs(a["P_bar"] - t["P"]) < 1e-9,
       "linear theory: Omega %.5f, P %.4f" % (a["omega_bar"], a["P_bar"]))
expect(abs(a["M_c_paper"] - 550) < 5 and a["regime"] == "oscillating",
       "Table S1 onset about 550 (%.1f); default M oscillates" % a["M_c_paper"])

r = run("--onset")
d = json.loads(r.stdout)
expect(r.returncode == 0 and abs(d["M_c"] - t["Mc"]) < 0.01 * t["Mc"],
       "--onset: M_c %.2f within 1 %% of %.2f" % (d["M_c"], t["Mc"]))
expect(abs(d["period_s"] - t["period"]) < 0.02 * t["period"],
       "--onset: period %.3f s within 2 %% of %.3f" % (d["period_s"], t["period"]))
r = run("--onset", "--n", "256", "--dt", "0.05", "--param", "gamma=600", "--param", "kappa=0.1")
d = json.loads(r.stdout)
p2 = dict(S1, gamma=600, kappa=0.1)
t2 = theory(p2, 0)
expect(r.returncode == 0 and abs(d["M_c"] - t2["Mc"]) < 0.002 * t2["Mc"] and d["n"] == 256,
       "--onset with --param and --n/--dt: M_c %.2f vs %.2f" % (d["M_c"], t2["Mc"]))

# --- relax and spring -----------------------------------------------------------------------
r = run("--relax", "--y0", "0.1", "--param", "M=322")
d = json.loads(r.stdout)
t = theory(S1, 322)
tau = 2 / (t["Os"] * (1 - 322 / t["Mc"]))
expect(r.returncode == 0 and abs(d["tau_s"] - tau) < 0.02 * tau and d["period_s"] > 0,
       "--relax M=322: tau %.3f s (formula %.3f), oscillating return" % (d["tau_s"], tau))
r = run("--spring", "--param", "M=100")
d = json.loads(r.stdout)
ks = 2 * 100 * 10 * t["P"] / (3 * 15) * (1 - 0.08 * t["B"] / (2 * t["Os"]))
expect(r.returncode == 0 and abs(d["k_s"] - ks) < 0.01 * ks, "--spring: k_s %.4f vs %.4f" % (d["k_s"], ks))

# --- simulate: against an independent integration -------------------------------------------
M = 300
r = run("--simulate", "60", "--y0", "0.4", "--param", "M=%d" % M, "--every", "0.5", "--n", "128",
        "--dt", "0.05", "--format", "csv")
rows = list(csv.DictReader(io.StringIO(r.stdout)))
expect(r.returncode == 0 and list(rows[0].keys()) == ["t_s", "y_um", "v_um_s", "bound"] and len(rows) == 121,
       "--simulate csv: header t_s,y_um,v_um_s,bound and 121 rows")
# the same equations, continuum in phi by Gauss-Legendre, integrated by scipy
p = S1
u, w = np.polynomial.legendre.leggauss(96)


def geom(y):
    d = np.sqrt(p["W"] ** 2 - 2 * p["W"] * y * u + y * y)
    chi = (1 - np.cos(np.arctan(p["r"] / d))) / 2
    return d, (p["W"] * u - y) / d, p["Vg"] * (p["W"] - y * u) / d, chi * p["gamma"] / p["Vg"] * np.exp(-d * p["lambda"] / p["Vg"])


def rhs(_t, s):
    y, P = s[0], s[1:]
    d, xi, vn0, g = geom(y)
    v = M * p["f0"] / 2 * np.sum(w * xi * P) / p["eta"]
    om = np.maximum(v * u + vn0, 0) * g
    return np.concatenate([[v], om * (1 - P) - p["kappa"] * P])


d0, _, vn0, g0 = geom(0.4)
P0 = vn0 * g0 / (vn0 * g0 + p["kappa"])
sol = solve_ivp(rhs, (0, 60), np.concatenate([[0.4], P0]), t_eval=np.arange(0, 60.01, 0.5),
                rtol=1e-9, atol=1e-12)
ys = np.array([float(x["y_um"]) for x in rows])
err = np.max(np.abs(ys - sol.y[0]))
expect(err < 0.005 * 0.4, "--simulate matches an independent integration (max error %.2g um)" % err)
r = run("--simulate", "10", "--y0", "1", "--format", "json", "--stochastic", "--seed", "3")
d = json.loads(r.stdout)
expect(r.returncode == 0 and d["columns"][:2] == ["t_s", "y_um"] and d["stochastic"] is True and len(d["rows"]) > 10,
       "--simulate json, stochastic")
r2 = run("--simulate", "10", "--y0", "1", "--format", "json", "--stochastic", "--seed", "3")
expect(r2.stdout == r.stdout, "a seed gives the same embryo twice")

# --- refusals ---------------------------------------------------------------------------------
refused(["--param", "kappa=-1"], "kappa", "-1")
refused(["--param", "beta=1"], "beta")
refused(["--param", "W"], "--param")
refused(["--param", "M=abc"], "M", "abc")
refused(["--param", "r=20"], "r", "20")
refused(["--param", "W=inf"], "W")
refused(["--relax"], "--y0")
refused(["--simulate", "10", "--y0", "15"], "--y0", "15")
refused(["--simulate", "-1", "--y0", "1"], "--simulate", "-1")
refused(["--simulate", "10", "--y0", "1", "--format", "xml"], "--format", "xml")
refused(["--n", "1"], "--n", "1")
refused(["--azimuth", "0"], "--azimuth", "0")
refused(["--dt", "30"], "--dt", "30")
refused(["--onset", "--param", "kappa=0.05"], "kappa")
refused(["--relax", "--y0", "1"], "M")
refused(["--onset", "--relax", "--y0", "1"], "mode")
refused(["--bogus"], "--bogus")
refused(["--dt"], "--dt")
refused(["extra"], "extra")

print("%d failed" % len(failures))
sys.exit(1 if failures else 0)
