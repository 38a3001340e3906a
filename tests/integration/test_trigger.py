"""test_trigger — phase-triggered cuts on a real feslad --sim filming a fast twin embryo.

The twin's rates are doubled and its drag halved: the same limit cycle (amplitude 3.9 um),
twice as fast in time (period 7.4 s), so a fit is valid after a few seconds. Patterns are
placed 25 um above the centrosome, where no MT is, so that cutting does not change the
oscillation the next cut is timed on. Checked: the refusals (no track, too short a record, too
weak an oscillation, bad arguments, a phase beyond the timeout) fire nothing; a cut at T_m, at
T_p and at 200 degrees is anchored where the centrosome will be and reports the phase its
delivery had; a held cut ends without firing when the track is lost or it is aborted; a
protocol runs a triggered cut; feslactl cut --at-phase. No timing is asserted: a motion thread
too slow to start on time must fail the cut without firing, which is also accepted.
"""
import glob
import json
import os
import subprocess
import time

from harness import Daemon, run_tests

FAST = ("twin_Vg = 2\ntwin_lambda = 0.1\ntwin_kappa = 0.32\ntwin_gamma = 1900\ntwin_eta = 37.5\n")
FAR = {"type": "arc", "center": [0, 0, 25], "radius": 4.5, "start_deg": -135, "span_deg": 90,
       "height": 2}
FESLACTL = os.path.abspath(os.environ.get("FESLACTL", "feslactl"))


def config(camera=FAST):
    return "".join("[%s]\ndriver = sim\nworld = trig\n%s" % (s, camera if s == "camera" else "")
                   for s in ("stage", "shutter", "gate", "camera"))


def wait_valid(d, timeout=40):
    end = time.time() + timeout
    while time.time() < end:
        lat = d.ok("status")["track"]["latest"]
        if lat and lat["oscillation"]["valid"]:
            return lat["oscillation"]
        time.sleep(0.2)
    raise AssertionError("no valid fit: %s" % d.ok("status")["track"])


def no_pulses(d):
    s = d.ok("status")
    assert s["last_cut"] is None or s["last_cut"].get("pulses", 0) == 0, s["last_cut"]
    assert s["shutter"] == "closed", s


def test_refusals():
    with Daemon(config=config()) as d:
        d.ok("arm", seconds=60)
        e = d.error("cut", "not_tracked", pattern=FAR, trigger={"phase": "T_m"})
        assert e["field"] == "trigger" and "acquisition" in e["message"], e
        for trig, field in [({"phase": "T_x"}, "trigger.phase"), ({"phase": True}, "trigger.phase"),
                            ({}, "trigger.phase"), ("T_m", "trigger"),
                            ({"phase": "T_m", "target": "anterior"}, "trigger.target"),
                            ({"phase": "T_m", "timeout_s": -1}, "trigger.timeout_s"),
                            ({"phase": "T_m", "when": 1}, "trigger.when")]:
            e = d.error("cut", "invalid_argument", pattern=FAR, trigger=trig)
            assert e["field"] == field, (trig, e)
        e = d.error("cut", "invalid_argument", pattern=FAR, trigger={"phase": 90},
                    anchor={"stage": [100, 100, 100]})
        assert e["field"] == "anchor", e
        d.ok("acquire.start", path="r.h5", duration_s=30)
        time.sleep(1.5)  # a second of record: no period yet
        e = d.error("cut", "not_tracked", pattern=FAR, trigger={"phase": "T_p"})
        assert "period" in e["message"], e
        wait_valid(d)
        e = d.error("cut", "trigger_timeout", pattern=FAR, trigger={"phase": "T_m", "timeout_s": 0.2})
        assert "timeout_s" in e["message"], e
        no_pulses(d)
        d.ok("acquire.stop")


def test_weak_oscillation_is_refused():
    # below the onset, started near the centre: a spindle that stays put
    cam = FAST + "twin_M = 300\ntwin_M_anterior = 300\ntwin_y0_um = 0.1\n"
    with Daemon(config=config(cam)) as d:
        d.ok("arm", seconds=60)
        d.ok("acquire.start", path="r.h5", duration_s=30)
        time.sleep(9)
        e = d.error("cut", "weak_oscillation", pattern=FAR, trigger={"phase": "T_m"})
        assert "amplitude" in e["message"] or "steady" in e["message"], e
        no_pulses(d)
        d.ok("acquire.stop")


def check_result(r, phase_deg, osc):
    t = r["trigger"]
    if r["status"] == "failed":  # a loaded machine: the motion thread was late, nothing fired
        assert "trigger missed" in r["reason"] and r["pulses"] == 0, r
        return None
    assert r["status"] == "done" and r["pulses"] > 0, r
    assert abs(t["phase_deg"] - phase_deg) < 1e-9 and t["target"] == "posterior", t
    assert abs(t["period_s"] - osc["period_s"]) < 0.05 * osc["period_s"], (t, osc)
    assert abs(t["phase_error_period"]) < 0.02, t
    y, c, a = t["position_um"][1], osc["center_um"], osc["amplitude_um"]
    if phase_deg == 90:  # the midpoint on the way down
        assert abs(y - c) < 0.25 * a, (t, osc)
    if phase_deg == 0:  # the peak
        assert y - c > 0.85 * a, (t, osc)
    # the anchor planned with is the predicted place: stage = anchor - sample (R = 1 here)
    assert abs(r["anchor"][1] - (100 - y)) < 0.3, (r["anchor"], t)
    return t["phase_error_deg"]


def test_cuts_at_phases():
    with Daemon(config=config()) as d:
        d.ok("acquire.start", path="r.h5", duration_s=60)
        osc = wait_valid(d)
        for phase, deg, angle in [("T_m", 90, None), ("T_p", 0, None), (200, 200, 25.0)]:
            d.ok("arm", seconds=30)
            extra = {"anchor": {"angle_deg": angle}} if angle is not None else {}
            r = d.ok("cut", pattern=FAR, trigger={"phase": phase, "timeout_s": 20}, timeout=30, **extra)
            assert r["planned"]["embryo_angle_deg"] == (angle or 0.0), r["planned"]
            err = check_result(r, deg, osc)
            print("# %s: phase error %s deg, lead %.2f s" % (phase, err, r["trigger"]["lead_s"]))
        d.ok("acquire.stop")


def test_held_cut_ends_without_firing():
    with Daemon(config=config()) as d:
        d.ok("acquire.start", path="r.h5", duration_s=60)
        wait_valid(d)
        d.ok("arm", seconds=30)
        # a phase 3/4 of a period away at least: it is held, then the track goes
        lat = d.ok("status")["track"]["latest"]["oscillation"]
        target = (lat["phase_deg"] + 270) % 360
        side = d.dealer()
        side.send_json({"id": 1, "cmd": "cut", "args": {"pattern": FAR, "trigger": {"phase": target, "timeout_s": 20}}})
        time.sleep(0.5)
        assert d.ok("status")["state"] == "cutting"
        d.ok("acquire.stop")
        rep = d.recv(sock=side, timeout=10)
        assert not rep["ok"] and rep["error"]["code"] == "not_tracked", rep
        no_pulses(d)
        # and an abort while held
        d.ok("acquire.start", path="r2.h5", duration_s=60)
        lat = wait_valid(d)
        lat = d.ok("status")["track"]["latest"]["oscillation"]
        side.send_json({"id": 2, "cmd": "cut", "args": {"pattern": FAR, "trigger": {"phase": (lat["phase_deg"] + 270) % 360}}})
        time.sleep(0.5)
        assert d.ok("abort")["aborted"]
        rep = d.recv(sock=side, timeout=10)
        assert rep["ok"] and rep["result"]["status"] == "aborted", rep
        no_pulses(d)
        d.ok("acquire.stop")


def test_protocol_and_feslactl():
    with Daemon(config=config()) as d:
        env = dict(os.environ, FESLA_ENDPOINT=d.command, FESLA_EVENTS=d.events)
        ctl = lambda *a: subprocess.run([FESLACTL, *a], capture_output=True, text=True, timeout=60, env=env)
        d.ok("arm", seconds=60)
        r = ctl("cut", "--pattern", json.dumps(FAR), "--at-phase", "T_m")
        assert r.returncode != 0 and "not_tracked" in r.stdout + r.stderr, r
        r = ctl("cut", "--pattern", json.dumps(FAR), "--at-phase", "soon")
        assert r.returncode == 2 and "--at-phase" in r.stderr, r
        r = ctl("cut", "--pattern", json.dumps(FAR), "--at-stage", "100,100,100", "--at-phase", "T_m")
        assert r.returncode == 2, r
        proto = {"protocol": 1, "name": "tm", "steps": [
            {"acquire": {"path": "p.h5", "duration_s": 40}},
            {"wait": {"seconds": 10}},
            {"cut": {"pattern": FAR, "trigger": {"phase": "T_m", "timeout_s": 15}}},
            {"wait": {"seconds": 1}},
            {"stop": {}}]}
        d.ok("protocol.run", protocol=proto, dry_run=True)
        d.ok("disarm")
        s = d.ok("protocol.run", protocol=proto, wait=True, timeout=90)
        assert s["state"] == "done", s
        d.ok("acquire.start", path="c.h5", duration_s=40)
        wait_valid(d)
        d.ok("arm", seconds=30)
        r = ctl("--json", "cut", "--pattern", json.dumps(FAR), "--at-phase", "T_p", "--timeout", "20")
        assert r.returncode == 0, r
        res = json.loads(r.stdout)
        assert res["status"] in ("done", "failed") and res["trigger"]["phase"] == "T_p", res
        d.ok("acquire.stop")


def test_figure1_protocols_validate():
    here = os.path.dirname(os.path.abspath(__file__))
    paths = sorted(glob.glob(os.path.join(here, "..", "..", "client", "protocols", "figure1", "*.json")))
    assert len(paths) == 5, paths
    with Daemon() as d:
        for path in paths:
            with open(path) as f:
                proto = json.load(f)
            text = json.dumps(proto).replace("{path}", "fig1/x.h5")
            r = d.ok("protocol.run", protocol=json.loads(text), dry_run=True)
            cuts = [s for s in r["timeline"] if s["kind"] == "cut"]
            if "uncut" in path:
                assert not cuts, path
                continue
            assert len(cuts) == 1 and cuts[0]["args"]["trigger"]["phase"] in ("T_m", "T_p"), (path, cuts)
            assert 0 < cuts[0]["duration_s"] < 5, cuts


if __name__ == "__main__":
    run_tests([test_refusals, test_weak_oscillation_is_refused, test_cuts_at_phases,
               test_held_cut_ends_without_firing, test_protocol_and_feslactl,
               test_figure1_protocols_validate])
