#!/usr/bin/env python3
"""test_cli.py — fesla-plan exactly as DESIGN §4: formats, overrides, and how it refuses.

Invalid input exits 2 with "fesla-plan: <field>: <problem> (got <value>)" on stderr and
prints nothing on stdout.
"""
import json
import os
import re
import subprocess
import sys
import tempfile

PLAN = os.environ.get("FESLA_PLAN", "fesla-plan")
SHARED = os.environ.get("FESLA_EXAMPLES", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "patterns", "examples"))
ARC = os.path.join(SHARED, "arc_front_Tm.json")
ERR = re.compile(r"^fesla-plan: (?P<field>[^:]+): (?P<problem>[^:]+) \(got (?P<value>.*)\)$")
failures = []


def run(*args, stdin=None):
    return subprocess.run([PLAN, *args], input=stdin, capture_output=True, text=True)


def expect(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        failures.append(what)


def refused(args, field, stdin=None, value=None):
    r = run(*args, stdin=stdin)
    line = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else ""
    m = ERR.match(line)
    ok = (r.returncode == 2 and not r.stdout and m is not None and m.group("field") == field
          and (value is None or value in m.group("value")))
    expect(ok, "refuses %s -> field %r (exit %d, %r)" % (args, field, r.returncode, line))


def tmp(text):
    f = tempfile.NamedTemporaryFile("w", suffix=".json", delete=False)
    f.write(text)
    f.close()
    return f.name


# --- json summary -------------------------------------------------------------------------
r = run(ARC)
expect(r.returncode == 0, "plans the arc (exit 0)")
d = json.loads(r.stdout)
for key, typ in [("duration_s", float), ("rate_hz", float), ("rep_rate_hz", float),
                 ("samples", int), ("pulses", int), ("cut_length_um", float),
                 ("max_speed_um_s", float), ("max_accel_um_s2", float),
                 ("max_jerk_um_s3", float), ("predicted", dict), ("warnings", list)]:
    expect(isinstance(d.get(key), typ), "json has %s (%s)" % (key, typ.__name__))
for key in ("err_rms_um", "err_p99_um", "err_max_um", "coverage"):
    expect(isinstance(d["predicted"].get(key), float), "json predicted.%s" % key)
expect(d["rate_hz"] == 20000 and d["rep_rate_hz"] == 16000, "default rates 20 kHz / 16 kHz")
expect(abs(d["duration_s"] - d["samples"] / d["rate_hz"]) < 1e-12, "duration = samples / rate")
expect(d["predicted"]["err_p99_um"] <= 0.2 and d["predicted"]["coverage"] >= 0.999,
       "predicted accuracy within the pattern's tolerance")
expect(d["max_speed_um_s"] <= 5000 and d["max_accel_um_s2"] <= 2e6 and d["max_jerk_um_s3"] <= 2e9,
       "limits respected")

# --- csv ----------------------------------------------------------------------------------
r = run("--format", "csv", ARC)
lines = r.stdout.splitlines()
expect(lines[0] == "t_s,x_um,y_um,z_um,gate,shutter", "csv header")
expect(len(lines) - 1 == d["samples"], "one csv row per sample")
row = lines[100].split(",")
expect(all(re.fullmatch(r"-?\d+\.\d{6}", v) for v in row[1:4]), "positions with 6 decimals")
expect(all(ln.split(",")[4] in "01" and ln.split(",")[5] in "01" for ln in lines[1:]),
       "gate and shutter are 0/1")
expect(all(abs(float(ln.split(",")[0]) - i / 20000) < 1e-12 for i, ln in enumerate(lines[1:])),
       "t_s = n / rate")
gates = sum(int(ln.split(",")[4]) for ln in lines[1:])
expect(gates > 0, "the gate opens")
rs = run("--format", "csv", "--simulate", ARC).stdout.splitlines()
expect(rs[0] == "t_s,x_um,y_um,z_um,gate,shutter,ax_um,ay_um,az_um", "--simulate header")
expect(len(rs) == len(lines) and rs[1].startswith(lines[1]), "--simulate adds columns only")

# --- overrides ----------------------------------------------------------------------------
d10 = json.loads(run("--rate", "10000", ARC).stdout)
expect(d10["rate_hz"] == 10000 and abs(d10["duration_s"] - d10["samples"] / 10000) < 1e-12,
       "--rate 10000")
d8 = json.loads(run("--rep-rate", "8000", ARC).stdout)
expect(d8["rep_rate_hz"] == 8000 and d8["pulses"] < d["pulses"], "--rep-rate 8000 fires fewer pulses")
dt = json.loads(run("--tolerance", "0.1", ARC).stdout)
expect(dt["predicted"]["err_p99_um"] <= 0.1 and dt["pattern"]["tolerance_um"] == 0.1,
       "--tolerance 0.1 tightens the plan")
model = tmp(json.dumps({"name": "stiff", "axes": {"x": {"f_hz": 200}, "y": {"f_hz": 200},
                                                  "z": {"f_hz": 300}}}))
dm = json.loads(run("--model", model, ARC).stdout)
expect(dm["model"] == "stiff" and dm["duration_s"] <= d["duration_s"], "--model FILE (a stiffer stage is no slower)")
expect(json.loads(run("--model", "p545", ARC).stdout)["samples"] == d["samples"], "--model p545")
P545_FILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "patterns",
                         "models", "p545.json")
expect(json.loads(run("--model", P545_FILE, ARC).stdout)["samples"] == d["samples"],
       "patterns/models/p545.json is the built-in p545")
with open(ARC) as f:
    text = f.read()
expect(json.loads(run("-", stdin=text).stdout)["samples"] == d["samples"], "pattern on stdin (-)")

# --- refusals -----------------------------------------------------------------------------
refused(["-"], "(json)", stdin="{not json")
refused(["-"], "radius", stdin='{"type":"arc","radius":-4,"start_deg":0,"span_deg":90,"height":6}',
        value="-4")
refused(["-"], "span_deg", stdin='{"type":"arc","radius":4,"start_deg":0,"span_deg":400,"height":6}',
        value="400")
refused(["-"], "normal", stdin='{"type":"plane","normal":[0,0,1],"width":5,"height":5}')
refused(["-"], "parts[1].width",
        stdin='{"type":"multi","parts":[{"type":"plane","normal":[1,0,0],"width":2,"height":2},'
              '{"type":"plane","normal":[1,0,0],"width":0,"height":2}]}', value="0")
refused(["-"], "duration", stdin='{"type":"plane","normal":[1,0,0],"width":5000,"height":5000}')
refused(["/nonexistent/p.json"], "PATTERN", value="/nonexistent/p.json")
refused(["--rate", "abc", ARC], "--rate", value="abc")
refused(["--rate", "0", ARC], "rate_hz", value="0")
refused(["--format", "xml", ARC], "--format", value="xml")
refused(["--tolerance", "-1", ARC], "--tolerance", value="-1")
refused(["--simulate", ARC], "--simulate")
refused(["--model", "/nonexistent/m.json", ARC], "--model", value="/nonexistent/m.json")
bad = tmp('{"axes":{"x":{"f_hz":-5}}}')
refused(["--model", bad, ARC], "model.axes.x.f_hz", value="-5")
refused(["--bogus", ARC], "options", value="--bogus")
refused([], "PATTERN")

# --- complete, refused or partial over the model's box ------------------------------------
expect(d["outcome"] == "complete" and d["box_coverage"] >= 0.995 and d["box"]["stages"] >= 5,
       "a shared pattern is complete over the box (%s, %s)" % (d["outcome"], d["box_coverage"]))
HALF_OUT = ('{"type":"multi","parts":[{"type":"plane","normal":[1,0,0],"width":4,"height":4},'
            '{"type":"plane","center":[0,0,-100],"normal":[1,0,0],"width":6,"height":6,'
            '"up":[0,1,0]}]}')
r = run("--from", "0,0,-97", "-", stdin=HALF_OUT)
line = r.stderr.strip()
expect(r.returncode == 2 and not r.stdout and
       line.startswith("fesla-plan: pattern.parts[1]: lies partly outside the stage range"),
       "refuses what cannot be cut completely, naming the part: exit %d %r" % (r.returncode, line))
r = run("--allow-partial", "--from", "0,0,-97", "-", stdin=HALF_OUT)
dp = json.loads(r.stdout) if r.returncode == 0 else {}
expect(dp.get("outcome") == "partial" and dp["box_coverage"] < 0.95 and
       dp["box"]["parts"][0] > 0.99 and dp["box"]["parts"][1] < 0.9,
       "--allow-partial: outcome partial with the coverage per part (%r)" % dp.get("box"))
# a forced shaper too fast for the stage: the coverage, the part and the stage are named
CUP = '{"type":"cup","radius":2.5,"opening":[-1,0.5,0.3],"opening_half_angle_deg":60}'
r = run("--shaper", "zv", "--speed", "4", "-", stdin=CUP)
m = re.match(r"^fesla-plan: pattern: cannot be covered within tolerance: coverage (0\.\d+) on "
             r"model (\S+) \(got coverage 0\.\d+ < 0\.99\d\)$", r.stderr.strip())
expect(r.returncode == 2 and m is not None, "unplannable message: %r" % r.stderr.strip())
expect(all(": :" not in run("-", stdin=t).stderr for t in ("[1,2]", "{}", '{"type":"multi"}')),
       "no error has an empty field")

print("%d failure(s)" % len(failures))
sys.exit(1 if failures else 0)
