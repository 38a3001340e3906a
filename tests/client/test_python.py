"""test_python — the Python package `fesla` against a live feslad --sim, and every shipped
protocol: each dry-runs, and one runs to completion into a file that reads back."""
import glob
import json
import os
import re
import subprocess
import time
import tempfile
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "integration"))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "client", "python"))
import fesla  # noqa: E402
from harness import Daemon, pattern, run_tests  # noqa: E402

PROTOCOLS = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "..", "..", "client", "protocols", "*.json")))


def test_client_methods_and_errors():
    with Daemon() as d:
        with fesla.Client(d.command, d.events) as c:
            assert c.hello()["server"] == "feslad"
            assert c.status()["state"] == "idle"
            assert c.config()["devices"]["camera"] == "sim"
            assert c.move(x=101)["target"][0] == 101
            p = c.plan(pattern("arc_front_Tm"), anchor={"stage": [100, 100, 100]})
            # what fesla-plan predicts for the same pattern
            want = json.loads(subprocess.run([os.environ.get("FESLA_PLAN", "fesla-plan"),
                                              os.path.join(os.environ["FESLA_EXAMPLES"], "arc_front_Tm.json")],
                                             capture_output=True, text=True, check=True).stdout)["pulses"]
            # (the daemon plans from where the stage is, 1 um off: nearly the same plan)
            assert abs(p["pulses"] - want) <= 0.02 * want, (p["pulses"], want)
            try:
                c.cut(pattern("arc_front_Tm"), anchor={"stage": [100, 100, 100]})
                raise AssertionError("cut without arming")
            except fesla.Error as e:
                assert e.code == "not_armed"
            try:
                c.plan(dict(pattern("arc_front_Tm"), radius=-1))
                raise AssertionError("bad radius accepted")
            except fesla.Error as e:
                assert e.code == "invalid_argument" and e.field == "pattern.radius", e
            c.arm(10)
            evs = c.events(["cut"], timeout=0.3)
            list(evs)
            r = c.cut(pattern("arc_front_Tm"), anchor={"stage": [100, 100, 100]})
            assert r["status"] == "done" and r["pulses"] == r["pulses_counted"]
            got = [e for t, e in c.events(timeout=1) if t == "cut" and e.get("status") == "done"]
            assert got and got[-1]["cut_id"] == r["cut_id"], got
            assert c.abort()["aborted"] is False
            assert c.disarm()["armed"] is False
        dead = fesla.Client("ipc://%s/nobody-at-all" % tempfile.mkdtemp())  # the 30 s reply timeout
        t0 = time.monotonic()
        try:
            dead.status()
            raise AssertionError("no daemon, no error")
        except fesla.Error as e:
            assert e.code == "connection" and "did not answer" in e.message, e
        assert time.monotonic() - t0 < 20  # about the 1 s connect timeout, far from 30 s
        dead.close()


def test_draw_maps_pixels_as_the_daemon_does():
    """fesla.draw inverts the daemon's pixel -> stage map: the anchor the daemon makes of a
    clicked pixel maps back to that pixel, and a sample offset lands where the calibration puts
    it, under a calibration with every term non-trivial."""
    import numpy as np
    from fesla import draw
    conf = ("[calibration]\num_per_pixel = 0.31\nfocus_pixel = 250.5, 261.25\nembryo_angle_deg = 23\n"
            "image_angle_deg = -37\nimage_flip = x\naxis_signs = 1, -1, 1\n" +
            "".join("[%s]\ndriver = sim\nworld = m\n" % k for k in ("stage", "shutter", "gate", "camera")))
    with Daemon(conf) as d, fesla.Client(d.command, d.events) as c:
        c.move(x=97, y=104, z=100)
        cal = c.config()["calibration"]
        stage = [c.status()["stage_target"][k] for k in "xyz"]
        rng = np.random.default_rng(5)
        for u, v in rng.uniform(40, 470, size=(6, 2)):
            p = c.plan(pattern("arc_front_Tm"), anchor={"pixel": [u, v]})
            back = draw.sample_to_pixel(cal, p["anchor"], stage, [[0, 0, 0]])[0]
            assert abs(back[0] - u) < 1e-6 and abs(back[1] - v) < 1e-6, (u, v, back)
        # a point 1 um along sample x, seen from the anchor's pixel: the image offset is M^T R x
        off = draw.image_offsets_um(cal, [[1, 0, 0]])[0]
        R = np.array(cal["R"]).reshape(3, 3)
        M = np.array(cal["image_to_stage"]).reshape(2, 2)
        assert np.allclose(M @ off, (R @ [1, 0, 0])[:2]), off
        svg = draw.plan_svg(pattern("arc_front_Tm"), pulses=np.zeros((3, 3)), cal=cal, title="t")
        assert svg.count('fill="#d62728"') == 3 * 3 + 1  # 3 pulses x 3 views, and the legend's swatch


def test_every_protocol_dry_runs():
    assert len(PROTOCOLS) >= 6, PROTOCOLS
    with Daemon() as d:
        c = fesla.Client(d.command, d.events)
        for path in PROTOCOLS:
            r = c.protocol_run(path, dry_run=True)
            kinds = [s["kind"] for s in r["timeline"]]
            assert "cut" in kinds and "acquire" in kinds, (path, kinds)
            cut = [s for s in r["timeline"] if s["kind"] == "cut"][0]
            assert 0 < cut["duration_s"] < 1, (path, cut)
            assert r["estimated_s"] > 1
        c.close()


def test_a_protocol_runs_into_a_valid_file():
    path = [p for p in PROTOCOLS if "fig1e" in p][0]
    with Daemon() as d:
        c = fesla.Client(d.command, d.events)
        r = c.protocol_run(path, wait=True, timeout=120)
        assert r["state"] == "done" and len(r["cuts"]) == 1 and r["cuts"][0]["status"] == "done", r
        run = fesla.read_run(r["acquisitions"][0])
        assert run["format"] == "hdf5" and len(run["frames"]) >= 50
        assert run["images"].shape[0] == len(run["frames"])
        cut = run["cuts"][0]
        assert cut["id"] == r["cuts"][0]["cut_id"] and cut["pulses"] == r["cuts"][0]["pulses"]
        assert cut["pattern"]["type"] == "arc"
        assert run["traces"][cut["id"]].shape[1] == 6
        marks = [json.loads(e["json"]) for e in run["events"] if e["topic"] == "protocol"]
        assert any(m.get("label") == "cut" for m in marks), marks
        c.close()


def test_per_embryo_protocols():
    """Parameters with defaults, --set-style overrides, and a counter that never collides."""
    path = [p for p in PROTOCOLS if "fig1e" in p][0]
    today = time.strftime("%Y-%m-%d")
    with Daemon() as d, fesla.Client(d.command, d.events) as c:
        files = []
        for _ in range(2):
            r = c.protocol_run(path, wait=True, timeout=120, params={"anchor": "pixel:300,240", "embryo": 7})
            assert r["state"] == "done", r
            files += r["acquisitions"]
        assert [os.path.basename(f) for f in files] == ["%s-embryo7-%d.h5" % (today, n) for n in (1, 2)], files
        want = c.plan(pattern("arc_front_Tm"), anchor={"pixel": [300, 240]})["anchor"]
        assert max(abs(a - b) for a, b in zip(r["cuts"][0]["anchor"], want)) < 1e-6, (r["cuts"][0], want)
        doc = c.expand_protocol(json.load(open(path)), {"embryo": 3, "path": "e{embryo}/{date}_{time}.ome.tif"})
        acq = doc["steps"][0]["acquire"]["path"]
        assert acq.startswith("e3/%s_" % today) and acq.endswith(".ome.tif") and not re.search(r"\{[a-z]+\}", json.dumps(doc)), acq
        assert doc["steps"][3]["cut"]["anchor"] == {"stage": [100.0, 100.0, 100.0]}
        for bad, field in (({"anchor": "pixel:1"}, "anchor"), ({"embryo": "seven"}, "embryo"), ({"nope": 1}, "nope")):
            try:
                c.expand_protocol(json.load(open(path)), bad)
                raise AssertionError("accepted %s" % bad)
            except fesla.Error as e:
                assert e.code == "invalid_argument" and e.field == field, (bad, e)


if __name__ == "__main__":
    run_tests([test_draw_maps_pixels_as_the_daemon_does, test_client_methods_and_errors, test_every_protocol_dry_runs, test_a_protocol_runs_into_a_valid_file,
               test_per_embryo_protocols])
