"""test_protocol_params — protocol.run {params}: one protocol for every embryo, expanded by the
daemon (docs/clients.md "Per-embryo protocols").

A real feslad --sim on temporary ipc:// endpoints. The same protocol runs for embryo 7 twice
and embryo 8 once: the file names follow the template and never collide ({n} is the first free
number); the anchor parameter (pixel, with the embryo's angle) is where the cut is anchored, as
the same pixel anchor is for a plan; typed values; "{{" is a literal; random parameter values
come back in the dry run's timeline as the daemon expanded them; a missing or unknown
parameter, a wrong type or a template naming nothing is an error naming the field and value.
"""
import random
import time

import numpy as np

from harness import Daemon, pattern, run_tests

PROTO = {
    "protocol": 1, "name": "per-embryo",
    "parameters": {
        "anchor": {"default": "stage:100,100,100", "help": "pixel:U,V or stage:X,Y,Z"},
        "embryo": {"default": 1},
        "frames": {"default": 12},
        "path": {"default": "emb/{date}-embryo{embryo}-{n}.h5"},
    },
    "steps": [
        {"acquire": {"path": "{path}", "frames": "{frames}", "interval_s": 0.05, "exposure_ms": 20}},
        {"wait": {"frames": 4}},
        {"mark": {"label": "cut {{embryo} of embryo {embryo} at {anchor}"}},
        {"cut": {"pattern": pattern("arc_front_Tm"), "anchor": "{anchor}"}},
        {"stop": {}},
    ],
}


def run(d, **params):
    r = d.ok("protocol.run", protocol=PROTO, params=params, wait=True, timeout=120)
    assert r["state"] == "done" and len(r["cuts"]) == 1 and r["cuts"][0]["status"] == "done", r
    return r


def test_one_protocol_every_embryo():
    with Daemon() as d:
        today = time.strftime("%Y-%m-%d")
        a = run(d, anchor="pixel:260,250@30", embryo=7)
        b = run(d, anchor="pixel:260,250@30", embryo="7")  # typed like the default
        c = run(d, embryo=8)
        paths = [x["acquisitions"][0] for x in (a, b, c)]
        assert paths[0].endswith("/emb/%s-embryo7-1.h5" % today), paths
        assert paths[1].endswith("/emb/%s-embryo7-2.h5" % today), paths
        assert paths[2].endswith("/emb/%s-embryo8-1.h5" % today), paths
        # the pixel anchor is where the same pixel anchors a plan; the angle is the embryo's
        cut = a["cuts"][0]
        p = d.ok("plan", pattern=pattern("arc_front_Tm"), anchor={"pixel": [260, 250], "angle_deg": 30}, timeout=60)
        assert np.allclose(cut["anchor"], p["anchor"], atol=1e-6), (cut["anchor"], p["anchor"])
        assert abs(cut["planned"]["embryo_angle_deg"] - 30) < 1e-9, cut["planned"]
        assert np.allclose(c["cuts"][0]["anchor"], [100, 100, 100]), c["cuts"][0]["anchor"]  # the default


def test_random_values_expand_as_given():
    rng = random.Random(15)
    with Daemon() as d:
        for _ in range(5):
            u, v, ang = rng.uniform(100, 400), rng.uniform(100, 400), rng.uniform(-180, 180)
            emb, frames = rng.randint(1, 999), rng.randint(5, 50)
            r = d.ok("protocol.run", protocol=PROTO, dry_run=True, timeout=60,
                     params={"anchor": "pixel:%r,%r@%r" % (u, v, ang), "embryo": emb, "frames": frames})
            steps = {s["kind"]: s for s in r["timeline"]}
            acq = steps["acquire"]["args"]
            assert acq["path"] == "emb/%s-embryo%d-1.h5" % (time.strftime("%Y-%m-%d"), emb), acq
            assert acq["frames"] == frames and isinstance(acq["frames"], int), acq
            anchor = steps["cut"]["args"]["anchor"]
            assert anchor["pixel"] == [u, v] and anchor["angle_deg"] == ang, anchor
            label = steps["mark"]["args"]["label"]
            assert label == "cut {embryo} of embryo %d at %g,%g" % (emb, u, v), label


def test_errors_name_the_field_and_value():
    with Daemon() as d:
        for params, field, words in [
                ({"embro": 7}, "params.embro", ["not a parameter", "anchor, embryo, frames, path", "7"]),
                ({"embryo": "seven"}, "params.embryo", ["number", "seven"]),
                ({"anchor": "pixel:1"}, "params.anchor", ["pixel:U,V", "pixel:1"]),
                ({"anchor": "stage:1,2,x"}, "params.anchor", ["stage:X,Y,Z"]),
                ({"path": 5}, "params.path", ["string"])]:
            e = d.error("protocol.run", "invalid_argument", protocol=PROTO, params=params, dry_run=True)
            assert e["field"] == field and all(w in e["message"] for w in words), (params, e)
        e = d.error("protocol.run", "invalid_argument", protocol=PROTO, params=[1], dry_run=True)
        assert e["field"] == "params", e
        bad = dict(PROTO, steps=[{"mark": {"label": "x"}}, {"acquire": {"path": "{paht}", "frames": 3}}])
        e = d.error("protocol.run", "invalid_argument", protocol=bad, dry_run=True)
        assert e["field"] == "steps[1].acquire.path" and "{paht}" in e["message"] and "path" in e["message"], e
        nodef = dict(PROTO, parameters={"embryo": {"help": "no default"}})
        e = d.error("protocol.run", "invalid_argument", protocol=nodef, dry_run=True)
        assert e["field"] == "protocol.parameters.embryo" and "default" in e["message"], e
        loop = dict(PROTO, parameters={"a": {"default": "{b}"}, "b": {"default": "{a}"}},
                    steps=[{"mark": {"label": "{a}"}}])
        e = d.error("protocol.run", "invalid_argument", protocol=loop, dry_run=True)
        assert e["field"] == "steps[0].mark.label" and "too deeply" in e["message"], e
        assert d.ok("status")["state"] == "idle" and d.ok("status")["acquisition"] is None


if __name__ == "__main__":
    run_tests([test_one_protocol_every_embryo, test_random_values_expand_as_given,
               test_errors_name_the_field_and_value])
