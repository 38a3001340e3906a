"""test_anchor_angle — the embryo's angle per cut: anchor {stage|pixel, angle_deg}.

The angle turns the sample frame on the stage (R = diag(axis_signs) Rz(angle)) for this cut
only, instead of [calibration] embryo_angle_deg; checked through what the plan reports (the
starting point in the sample frame) against R computed here, for random angles, either way
round, and with a real cut that must end done.
"""
import math
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
from harness import Daemon, run_tests  # noqa: E402

ARC = {"type": "arc", "radius": 3, "start_deg": 0, "span_deg": 90, "height": 1}


def expected_from(angle_deg, d):
    """R^T d with R = Rz(angle), d = anchor - stage now: where the plan starts, sample frame."""
    a = math.radians(angle_deg)
    R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    return R.T @ np.asarray(d)


def test_angle_per_cut():
    rng = np.random.default_rng(5)
    for conf_angle in (0.0, float(rng.uniform(-180, 180))):
        conf = "[calibration]\nembryo_angle_deg = %.6f\n" % conf_angle
        conf += "".join("[%s]\ndriver = sim\nworld = a\n" % k for k in ("stage", "shutter", "gate", "camera"))
        with Daemon(conf) as d:
            st = d.ok("status")["stage_target"]
            s0 = np.array([st["x"], st["y"], st["z"]])
            off = np.array([4.0, -2.0, 0.0])
            for angle in (None, float(rng.uniform(-180, 180)), 0.0):
                anchor = {"stage": list(s0 + off)}
                if angle is not None:
                    anchor["angle_deg"] = angle
                p = d.ok("plan", pattern=ARC, anchor=anchor, timeout=60)
                want = expected_from(conf_angle if angle is None else angle, off)
                assert np.allclose(p["from"], want, atol=1e-6), (conf_angle, angle, p["from"], want)
                used = conf_angle if angle is None else angle
                assert abs(p["embryo_angle_deg"] - used) < 1e-5, (p["embryo_angle_deg"], used)
            for bad in ("x", 1000, None):
                e = d.error("plan", "invalid_argument", pattern=ARC, anchor={"pixel": [256, 256], "angle_deg": bad})
                assert e["field"] == "anchor.angle_deg", e
            e = d.error("plan", "invalid_argument", pattern=ARC, anchor={"angle_deg": 3})
            assert e["field"] == "anchor", e
            d.ok("arm", seconds=30)
            c = d.ok("cut", pattern=ARC, anchor={"pixel": [260, 250], "angle_deg": conf_angle + 90}, timeout=120)
            assert c["status"] == "done" and c["pulses"] > 0, c
            assert abs(c["planned"]["embryo_angle_deg"] - (conf_angle + 90)) < 1e-5, c["planned"]
            # a trigger takes the anchor's place; the embryo's angle may go with it, nothing else
            e = d.error("cut", "not_tracked", pattern=ARC, anchor={"angle_deg": 20}, trigger={"phase": "T_m"})
            assert e["field"] == "trigger", e
            for bad, field in [({"pixel": [256, 256], "angle_deg": 20}, "anchor"), ({"angle_deg": "x"}, "anchor.angle_deg"),
                               ({"angle_deg": 400}, "anchor.angle_deg"), (7, "anchor")]:
                e = d.error("cut", "invalid_argument", pattern=ARC, anchor=bad, trigger={"phase": "T_m"})
                assert e["field"] == field, (bad, e)


if __name__ == "__main__":
    run_tests([test_angle_per_cut])
