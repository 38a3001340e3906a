"""tests/bench/live — live images: the rate that arrives against the rate asked for, and the bytes.

    FESLAD=build-release/daemon/feslad python3 tests/bench/live.py [--seconds 10]

A feslad --sim on temporary ipc:// endpoints; one subscriber reads `live` events for
--seconds in each case and decodes every image (as fesla-view does). Cases: 16 bit at 512 x 512
and 8 bit at 256 x 256, asked for at 10, 15 and 20 fps, with nothing recording (the daemon runs
the camera) and beside a 20 fps HDF5 acquisition (the live images are the run's frames).
Reported per case: frames received per second, that as a ratio of the fps asked for, MB/s on
the socket, the gaps between frames (p50, max) and the daemon's own dropped count; beside an
acquisition also the run's frame drops, which live images must not cause.
"""
import argparse
import base64
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "integration"))
from harness import Daemon  # noqa: E402


def measure(d, sub, seconds):
    while sub.poll(50):  # what came before the settings took effect
        sub.recv_multipart()
    t, n, nbytes, last = [], 0, 0, None
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if not sub.poll(100):
            continue
        topic, body = sub.recv_multipart()
        if topic != b"live":
            continue
        ev = json.loads(body)
        px = base64.b64decode(ev["data"])
        assert len(px) == ev["width"] * ev["height"] * ev["bits"] // 8
        t.append(time.monotonic())
        nbytes += len(body)
        n += 1
        last = ev
    gaps = np.diff(t) * 1e3 if len(t) > 1 else np.array([np.nan])
    span = t[-1] - t[0] if len(t) > 1 else float("nan")
    return {"fps": (n - 1) / span if n > 1 else 0.0, "mb_s": nbytes / span / 1e6 if n > 1 else 0.0,
            "gap_p50_ms": float(np.median(gaps)), "gap_max_ms": float(np.max(gaps)),
            "dropped": last["dropped"] if last else None, "size": (last["width"], last["height"]) if last else None,
            "source": last["source"] if last else None}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10)
    a = ap.parse_args()
    print("%-12s %-9s %5s %8s %6s %7s %9s %9s %7s %s" % ("source", "image", "asked", "got fps", "ratio",
                                                          "MB/s", "gap p50", "gap max", "dropped", "run drops"))
    with Daemon() as d:
        sub = d.subscriber(("live",))
        for recording in (False, True):
            if recording:
                d.ok("acquire.start", path="bench.h5", duration_s=10000, interval_s=0.05, exposure_ms=30)
            for bits, size in ((16, 512), (8, 256)):
                for fps in (10, 15, 20):
                    args = dict(bits=bits, max_size=size, fps=fps, lease_s=120)
                    if not recording:
                        args["exposure_ms"] = 30
                    d.ok("live.start", **args)
                    m = measure(d, sub, a.seconds)
                    acq = d.ok("status")["acquisition"]
                    print("%-12s %-9s %5d %8.2f %6.3f %7.2f %9.1f %9.1f %7s %s" % (
                        m["source"], "%dx%d/%d" % (m["size"][0], m["size"][1], bits), fps, m["fps"],
                        m["fps"] / fps, m["mb_s"], m["gap_p50_ms"], m["gap_max_ms"], m["dropped"],
                        acq["drops"] if acq else "-"), flush=True)
        d.ok("acquire.stop", timeout=60)
        d.ok("live.stop")


if __name__ == "__main__":
    main()
