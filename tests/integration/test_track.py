"""test_track — the live tracker in a real feslad --sim, its events, status and /tracks.

The sim camera films the living embryo (the twin); the tracker must find both centrosomes in
every frame it takes, where the specimen has them (posterior at x = 0, anterior at x = -12 in
the sample frame), follow the posterior's transverse motion smoothly, keep its positions in
the sample frame when the stage moves the embryo under the camera, and file every result in
the run file (/tracks in HDF5, `track` records in the OME-TIFF sidecar), aligned with /frames.
No timing is asserted.
"""
import json
import os
import time

import h5py
import numpy as np

from harness import Daemon, events, run_tests


def wait_done(d, timeout=60):
    end = time.time() + timeout
    while time.time() < end:
        if d.ok("status")["acquisition"] is None:
            return
        time.sleep(0.05)
    raise AssertionError("the acquisition did not end")


def check_point(p, x, tol):
    assert p["found"], p
    assert abs(p["position"][0] - x) < tol, p
    assert abs(p["position"][2]) < 1e-6, p


def test_hdf5_tracks_and_events():
    with Daemon() as d:
        sub = d.subscriber(("track",))
        time.sleep(0.3)
        r = d.ok("acquire.start", path="track.h5", duration_s=4, interval_s=0.05, exposure_ms=30)
        time.sleep(1.5)
        s = d.ok("status")["track"]
        assert s["active"] and s["frames"] > 3 and s["latest"], s
        # the stage carries the embryo 2 um along x: the sample frame does not move with it
        d.ok("stage.move", x=102)
        time.sleep(1.0)
        d.ok("stage.move", x=100)
        evs = [e for t, e in events(sub, timeout=4) if t == "track"]
        wait_done(d)
        assert len(evs) > 20, len(evs)
        still = [e for e in evs if not e["posterior"].get("moving")]
        assert len(still) > 15, len(still)
        for e in still:  # a frame exposed while the stage jumped may show a double spot
            check_point(e["posterior"], 0, 0.15)
            check_point(e["anterior"], -12, 0.2)
        us = [e["posterior"]["pixel"][0] for e in still]
        assert max(us) - min(us) > 6, (min(us), max(us))  # it did move in the picture
        with h5py.File(r["path"], "r") as f:
            tr, fr = f["tracks"][:], f["frames"][:]
            exposure = json.loads(f.attrs["acquisition"])["exposure_s"]
        post, ant = tr[tr["target"] == 0], tr[tr["target"] == 1]
        assert len(post) == len(ant) and len(post) >= 0.9 * len(fr), (len(post), len(fr))
        assert post["moving"].any() and not post["moving"].all()
        st = post["moving"] == 0
        assert post["found"][st].all() and ant["found"][ant["moving"] == 0].all()
        idx = {int(i): k for k, i in enumerate(fr["index"])}
        for row in post:  # aligned with /frames: mid-exposure of the same frame
            k = idx[int(row["frame"])]
            assert abs(row["t_s"] - (fr["t_camera_s"][k] + exposure / 2)) < 1e-9
            assert abs(row["t_ns"] - (fr["t_host_ns"][k] + exposure / 2 * 1e9)) < 2e6
        # smooth: a quadratic through 1 s windows leaves little (the twin moves smoothly)
        post = post[st]
        t, y = post["t_s"], post["y_um"]
        res = []
        for a in range(0, len(t) - 20, 10):
            c = np.polyfit(t[a:a + 20], y[a:a + 20], 2)
            res.extend(y[a:a + 20] - np.polyval(c, t[a:a + 20]))
        assert np.sqrt(np.mean(np.square(res))) < 0.05, np.sqrt(np.mean(np.square(res)))
        assert np.ptp(y) > 0.3, np.ptp(y)
        # velocities: the slope of a line through the last second of positions
        tm = post["t_ns"] * 1e-9
        for k in range(len(post)):
            w = (tm > tm[k] - 1.0 - 1e-3) & (tm <= tm[k])
            if w.sum() >= 5:
                assert abs(post["vy_um_s"][k] - np.polyfit(tm[w], y[w], 1)[0]) < 0.02, k


def test_ome_tiff_sidecar_has_tracks():
    with Daemon() as d:
        r = d.ok("acquire.start", path="track.ome.tif", duration_s=1.5)
        wait_done(d)
        side = r["path"].replace(".ome.tif", ".events.jsonl")
        rows = [json.loads(line) for line in open(side)]
        tr = [x for x in rows if x.get("type") == "track"]
        frames = [x for x in rows if x.get("type") == "frame"]
        assert len(tr) >= len(frames) and frames, (len(tr), len(frames))
        post = [x for x in tr if x["target"] == "posterior"]
        assert all(x["found"] and abs(x["x_um"]) < 0.15 for x in post), post[:3]
        assert all(x["phase_deg"] is None for x in post)  # 1.5 s: no period yet


def test_status_without_acquisition():
    with Daemon() as d:
        s = d.ok("status")["track"]
        assert not s["active"] and s["latest"] is None and s["frames"] == 0, s


if __name__ == "__main__":
    run_tests([test_hdf5_tracks_and_events, test_ome_tiff_sidecar_has_tracks,
               test_status_without_acquisition])
