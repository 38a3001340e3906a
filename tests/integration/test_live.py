"""test_live — live images (live.start, live.stop, `live` events) from a real feslad --sim.

Over the daemon's real sockets on temporary ipc:// endpoints: frames arrive on their own
(nothing records), at the size asked for (binned, 8 or 16 bit, the payload exactly that many
pixels), carrying frame number, times and stage; alongside an acquisition they are the run's
own frames binned (checked pixel for pixel against the HDF5 file); after it they come from the
camera again; the lease ends them; bad arguments name the field. No rate is asserted here
(tests/bench/live.py measures it): a loaded machine may deliver fewer frames, never wrong ones.
"""
import base64
import json
import time

import h5py
import numpy as np

from harness import Daemon, run_tests


def frames(sub, n, timeout=30, topic=b"live"):
    """The next n live events (decoded pixels in ev['px']), and every state event meanwhile."""
    out, states, end = [], [], time.time() + timeout
    while len(out) < n and time.time() < end:
        if not sub.poll(200):
            continue
        t, body = sub.recv_multipart()
        ev = json.loads(body)
        if t == b"live.state":
            states.append(ev)
            continue
        if t != topic:
            continue
        raw = base64.b64decode(ev.pop("data"))
        dt = np.uint8 if ev["bits"] == 8 else np.dtype("<u2")
        ev["px"] = np.frombuffer(raw, dt).reshape(ev["height"], ev["width"])
        out.append(ev)
    assert len(out) == n, (len(out), n, states)
    return out, states


def drain(sub):
    while sub.poll(50):
        sub.recv_multipart()


def binned(img, b):
    h, w = img.shape[0] // b * b, img.shape[1] // b * b
    m = img[:h, :w].astype(np.float64).reshape(h // b, b, w // b, b).mean(axis=(1, 3))
    return np.floor(m + 0.5).astype(np.uint16)


def test_live_alone():
    with Daemon() as d:
        sub = d.subscriber(("live",))
        r = d.ok("live.start", fps=12)
        assert r["on"] and r["source"] == "camera" and (r["width"], r["height"]) == (512, 512), r
        evs, _ = frames(sub, 5)
        idx = [e["index"] for e in evs]
        assert idx == sorted(idx) and len(set(idx)) == 5, idx
        for e in evs:
            assert e["px"].shape == (512, 512) and e["bits"] == 16 and e["step"] == 1, e
            assert e["source"] == "camera" and e["stage"] and abs(e["stage"][0] - 100) < 1, e
            assert e["px"].mean() > 100 and e["t_frame"] > 1e9, e["px"].mean()
        st = d.ok("status")["live"]
        assert st["on"] and st["sent"] >= 5 and st["fps"] == 12, st
        # a smaller display: binned by 4, 8 bit in a fixed window; then each frame's own window
        r = d.ok("live.start", max_size=128, bits=8, range=[100, 2000], fps=10)
        assert (r["width"], r["height"], r["bits"]) == (128, 128, 8), r
        drain(sub)
        evs, _ = frames(sub, 2)
        e = evs[-1]
        assert e["px"].shape == (128, 128) and e["px"].dtype == np.uint8 and e["step"] == 4, e
        assert (e["lo"], e["hi"]) == (100, 2000) and e["pixel0"] == [1.5, 1.5], e
        d.ok("live.start", max_size=200, bits=8)
        drain(sub)
        e = frames(sub, 2)[0][-1]
        assert e["px"].shape == (170, 170) and e["step"] == 3 and 0 <= e["lo"] < e["hi"], e
        assert e["px"].min() == 0 and e["px"].max() == 255, (e["px"].min(), e["px"].max())
        r = d.ok("live.stop")
        assert not r["on"] and r["was_on"], r
        drain(sub)
        assert d.ok("status")["live"] is None
        time.sleep(0.5)
        left = []
        while sub.poll(100):
            left.append(sub.recv_multipart()[0])
        assert b"live" not in left, left


def test_alongside_an_acquisition():
    with Daemon() as d:
        sub = d.subscriber(("live",))
        d.ok("live.start", max_size=256, fps=20, exposure_ms=20)
        frames(sub, 2)
        run = d.ok("acquire.start", path="run.h5", frames=40, interval_s=0.05, exposure_ms=20)
        evs, _ = frames(sub, 6, timeout=60)
        ours = [e for e in evs if e["source"] == "acquisition"]
        assert ours, [e["source"] for e in evs]
        for e in ours:
            assert e["px"].shape == (256, 256) and e["step"] == 2 and e["roi"] == [0, 0, 512, 512], e
        assert d.ok("status")["live"]["source"] == "acquisition"
        end = time.time() + 60
        while d.ok("status")["acquisition"] is not None and time.time() < end:
            time.sleep(0.1)
        assert d.ok("status")["acquisition"] is None
        # on its own again; the run's file has its frames, and no live events in it
        drain(sub)
        evs, _ = frames(sub, 2)
        assert evs[-1]["source"] == "camera", evs[-1]["source"]
        with h5py.File(run["path"], "r") as f:
            index = list(f["frames"]["index"])
            assert len(index) == 40, len(index)
            for e in ours[:3]:
                img = f["images"][index.index(e["index"])]
                assert np.array_equal(binned(img, 2), e["px"]), e["index"]
            assert b"live" not in set(f["events"]["topic"])


def test_lease_and_arguments():
    with Daemon() as d:
        sub = d.subscriber(("live",))
        for args, field in [({"bits": 12}, "bits"), ({"bits": 16, "range": [0, 10]}, "range"),
                            ({"bits": 8, "range": [10, 5]}, "range"), ({"fps": 50}, "fps"),
                            ({"fps": 0}, "fps"), ({"max_size": 2}, "max_size"), ({"lease_s": 0}, "lease_s"),
                            ({"exposure_ms": -1}, "exposure_ms"), ({"size": 3}, "size")]:
            e = d.error("live.start", "invalid_argument", **args)
            assert e.get("field") == field, (args, e)
        assert d.ok("status")["live"] is None
        d.ok("live.start", lease_s=1, fps=5)
        end, states = time.time() + 30, []
        while time.time() < end and not any(s["state"] == "stopped" for s in states):
            if sub.poll(200):
                t, body = sub.recv_multipart()
                if t == b"live.state":
                    states.append(json.loads(body))
        assert [s["state"] for s in states][-1:] == ["stopped"] and "lease" in states[-1]["reason"], states
        assert d.ok("status")["live"] is None
        assert d.stop() == 0
    # no camera: live images are refused plainly, and nothing else changes
    with Daemon("".join("[%s]\ndriver = sim\nworld = n\n" % k for k in ("stage", "shutter", "gate"))) as d:
        e = d.error("live.start", "device_error")
        assert "camera" in e["message"], e
        assert d.ok("live.stop")["on"] is False and d.ok("status")["live"] is None
        time.sleep(0.3)
        assert d.ok("status")["state"] == "idle"


if __name__ == "__main__":
    run_tests([test_live_alone, test_alongside_an_acquisition, test_lease_and_arguments])
