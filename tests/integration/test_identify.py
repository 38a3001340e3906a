#!/usr/bin/env python3
"""stage.identify and the model check, through a real feslad on temporary endpoints.

The sim stage's truth is set in [stage] (the test knows it, the daemon only sees waves and
traces): identification must find it within issue 12's targets, write a model file that
parses, publish it, and from then on plans must use it; it is refused while armed, a stage
far off its prior is named and not used unless accepted, a restart takes the latest model of
the same stage (and not one of another), and a cut on a stage that has left its model's box
warns `model_drift` (or refuses the next cut) with the deviation in the cut, the event and
the run file.
"""
import json
import os
import shutil
import sys
import tempfile
import time

import h5py

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from harness import Daemon, events, pattern, run_tests  # noqa: E402

ANCHOR = {"stage": [100, 100, 100]}
DEFAULT_TRUTH = {"x": (96, 0.26, 50), "y": (98, 0.25, 50), "z": (144, 0.27, 50)}


def sim_config(stage="", planner="", data_dir=None):
    conf = "[stage]\ndriver = sim\nworld = feslad\n%s\n" % stage
    for s in ("shutter", "gate", "camera"):
        conf += "[%s]\ndriver = sim\nworld = feslad\n" % s
    if planner:
        conf += "[planner]\n%s\n" % planner
    if data_dir:
        conf += "[daemon]\ndata_dir = %s\n" % data_dir
    return conf


def check_fit(fit, truth):
    for axis, (f, zeta, delay) in truth.items():
        a = fit[axis]
        assert abs(a["f_hz"] / f - 1) < 0.01, (axis, a, f)
        assert abs(a["zeta"] / zeta - 1) < 0.05, (axis, a, zeta)
        assert abs(a["delay_us"] - delay) < 10, (axis, a, delay)
        assert a["validation_rms_um"] < 0.005, (axis, a)


def test_identify_the_default_stage_and_plan_for_it():
    with Daemon() as d:
        sub = d.subscriber(("model", "state"))
        before = d.ok("config.get")["model"]
        assert before["name"] == "p545" and before["identified"] is None, before
        r = d.ok("stage.identify", timeout=60)
        assert r["used"] is True and r["outside_prior"] is None, r
        check_fit(r["fit"], DEFAULT_TRUTH)
        assert r["duration_s"] <= 5, r  # issue 12: at most 5 s of excitation
        # the model file: in the data dir, the planner's format, with its box and its origin
        path = r["file"]
        assert path.startswith(os.path.join(d.dir, "data", "models")), path
        with open(path) as f:
            m = json.load(f)
        assert m["identified"]["stage"].startswith("sim"), m["identified"]
        for axis, (f_hz, _, _) in DEFAULT_TRUTH.items():
            lo, hi = m["axes"][axis]["box"]["f_hz"]
            assert lo < f_hz < hi and (hi - lo) / f_hz < 0.06, (axis, lo, hi)
        ev = events(sub, timeout=5, until=lambda t, e: t == "model")
        assert any(t == "model" and e["file"] == path for t, e in ev), ev
        st = d.ok("status")
        assert st["model"]["source"] == path and st["model"]["identified"]["age_s"] >= 0, st
        assert st["model"]["drift"] is None, st
        assert d.ok("config.get")["model"]["name"] == "identified"
        # new plans use it: the cut's check names the model it was planned with
        d.ok("arm", seconds=30)
        c = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR, timeout=30)
        assert c["status"] == "done" and c["err_p99_um"] <= 0.2 and c["coverage"] >= 0.995, c
        mc = c["model_check"]
        assert mc["model"] == "identified" and mc["outside_box"] is False, mc
        assert max(mc["rms_um"]) < 0.05, mc
        # refused while armed, and the beam was never involved
        e = d.error("stage.identify", "busy")
        assert "armed" in e["message"], e
        d.ok("disarm")
        e = d.error("stage.identify", "invalid_argument", axes="xq")
        assert e["field"] == "axes", e


def test_a_stage_far_from_its_prior_is_named_and_kept_aside():
    conf = sim_config("f_x_hz = 75\nzeta_x = 0.2")
    with Daemon(conf) as d:
        e = d.error("stage.identify", "outside_prior", timeout=60, axes="x")
        assert "x: f 75" in e["message"] and "outside the prior box" in e["message"], e
        assert e["field"] == "accept", e
        assert d.ok("config.get")["model"]["name"] == "p545"
        assert any(n.startswith("rejected-") for n in os.listdir(os.path.join(d.dir, "data", "models")))
        r = d.ok("stage.identify", timeout=60, axes="x", accept=True)
        assert r["used"] is True and "x: f 75" in r["outside_prior"], r
        assert abs(r["fit"]["x"]["f_hz"] / 75 - 1) < 0.01, r
        # y and z were not identified: they keep the prior's values and box
        ax = d.ok("config.get")["model"]["axes"]
        lo, hi = ax["y"]["box"]["f_hz"]
        assert ax["y"]["f_hz"] == 100 and abs(lo - 90) < 1e-9 and abs(hi - 110) < 1e-9, ax


def test_abort_and_a_failing_stage_stop_an_identification():
    with Daemon() as d:
        d.sock.send_json({"id": 77, "cmd": "stage.identify", "args": {}})
        time.sleep(0.8)
        assert d.ok("status")["state"] == "identifying"
        assert d.ok("abort")["aborted"] is True
        while True:
            r = d.recv(timeout=30)
            if r.get("id") == 77:
                break
        assert not r["ok"] and r["error"]["code"] == "aborted", r
        st = d.ok("status")
        assert st["state"] == "idle" and st["model"]["name"] == "p545" and st["shutter"] == "closed", st
    # a stage that fails its wave (an injected following error): a fault, named, beam safe
    with Daemon(sim_config("fault_following_at_s = 0.3")) as d:
        e = d.error("stage.identify", "device_error", timeout=60)
        assert "following error" in e["message"], e
        st = d.ok("status")
        assert st["state"] == "fault" and st["shutter"] == "closed", st


def test_a_restart_takes_the_latest_model_of_the_same_stage():
    data = tempfile.mkdtemp(prefix="fesla-models-")
    with Daemon(args=("--data-dir", data)) as d:
        path = d.ok("stage.identify", timeout=60, axes="z")["file"]
    with Daemon(args=("--data-dir", data)) as d:
        m = d.ok("config.get")["model"]
        assert m["source"] == path and m["name"] == "identified", m
        assert abs(m["axes"]["z"]["f_hz"] / 144 - 1) < 0.01, m
    with Daemon(sim_config("f_z_hz = 140"), args=("--data-dir", data)) as d:
        # another stage (its [stage] section differs): the model is not its own
        assert d.ok("config.get")["model"]["name"] == "p545"
    shutil.rmtree(data)


def test_a_cut_outside_its_box_warns_or_refuses():
    # a model that claims x is at 100 Hz within 2 %, on a stage whose x is at 90 Hz
    model = {"name": "claims-100", "axes": {"x": {"f_hz": 100, "zeta": 0.3}, "y": {"f_hz": 100, "zeta": 0.3},
                                           "z": {"f_hz": 150, "zeta": 0.3}},
             "delay_us": 50, "uncertainty": {"f_rel": [-0.02, 0.02], "zeta_rel": [-0.1, 0.1],
                                             "gain_rel": [-0.005, 0.005], "delay_us": [-10, 10]}}
    tmp = tempfile.mkdtemp(prefix="fesla-model-")
    path = os.path.join(tmp, "claims-100.json")
    with open(path, "w") as f:
        json.dump(model, f)
    for mode in ("warn", "refuse"):
        with Daemon(sim_config("preset = p545\nf_x_hz = 90", "model = %s\non_drift = %s" % (path, mode))) as d:
            sub = d.subscriber(("model_drift",))
            d.ok("acquire.start", path="drift", frames=2000, interval_s=0.05, exposure_ms=5)
            d.ok("arm", seconds=30)
            c = d.ok("cut", pattern=pattern("plane_xz_below"), anchor=ANCHOR, timeout=30)
            mc = c["model_check"]
            assert mc["outside_box"] is True and mc["message"].startswith("x: f"), mc
            assert -0.12 < mc["deviation"]["x"]["f_rel"] < -0.08, mc
            ev = events(sub, timeout=5, until=lambda t, e: t == "model_drift")
            assert ev and ev[-1][1]["cut_id"] == c["cut_id"] and ev[-1][1]["on_drift"] == mode, ev
            st = d.ok("status")
            assert st["model"]["drift"]["cut_id"] == c["cut_id"], st
            nxt = d.call("cut", pattern=pattern("plane_xz_below"), anchor=ANCHOR, timeout=30)
            if mode == "warn":
                assert nxt["ok"] and nxt["result"]["status"] == "done", nxt
            else:
                assert not nxt["ok"] and nxt["error"]["code"] == "model_drift", nxt
                assert "stage.identify" in nxt["error"]["message"], nxt
            d.ok("acquire.stop", timeout=30)
            with h5py.File(os.path.join(d.dir, "data", "drift.h5"), "r") as f:
                cuts = f["cuts"][:]
                assert cuts["model_drift"][0] == 1 and cuts["model_rms_um"][0] > 0.01, cuts
                chk = json.loads(cuts["model_check"][0].decode())
                assert chk["outside_box"] is True, chk
    shutil.rmtree(tmp)


if __name__ == "__main__":
    run_tests([
        test_identify_the_default_stage_and_plan_for_it,
        test_a_stage_far_from_its_prior_is_named_and_kept_aside,
        test_abort_and_a_failing_stage_stop_an_identification,
        test_a_restart_takes_the_latest_model_of_the_same_stage,
        test_a_cut_outside_its_box_warns_or_refuses,
    ])
