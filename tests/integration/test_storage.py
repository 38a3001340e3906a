"""test_storage — acquisitions on a real feslad --sim, read back with the real libraries.

Every frame and every cut must be in the file, aligned: frames in order with monotonic times,
the frames a cut overlapped flagged and named in its /cuts row, its trace beside it. Files are
read with libhdf5 and libtiff in C (read-run) and with h5py and tifffile. A SWMR reader follows
a file while it is written; a full disk and a SIGKILL lose nothing older than the last flush;
an overloaded writer drops frames, and says exactly how many.
"""
import json
import os
import resource
import signal
import subprocess
import tempfile
import time

import h5py
import numpy as np
import tifffile

from harness import Daemon, events, pattern, run_tests

READ_RUN = os.environ.get("FESLA_READ_RUN", "read-run")
ANCHOR = {"stage": [100, 100, 100]}


def read_run(path):
    r = subprocess.run([READ_RUN, path], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r
    return json.loads(r.stdout)


def wait_done(d, timeout=60):
    end = time.time() + timeout
    while time.time() < end:
        a = d.ok("status")["acquisition"]
        if a is None:
            return
        time.sleep(0.05)
    raise AssertionError("the acquisition did not end")


def acquire_with_cut(d, path, n=30, **extra):
    sub = d.subscriber(("acquire", "cut"))
    r = d.ok("acquire.start", path=path, frames=n, interval_s=0.04, exposure_ms=20, **extra)
    time.sleep(0.4)
    d.ok("arm", seconds=5)
    cut = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR)
    assert cut["status"] == "done", cut
    wait_done(d)
    evs = events(sub, timeout=1)
    done = [e for t, e in evs if t == "acquire" and e["state"] in ("done", "failed")]
    assert done and done[-1]["state"] == "done" and done[-1]["frames"] == n, done
    return r, cut, done[-1]


def test_hdf5_run_with_a_cut():
    with Daemon() as d:
        r, cut, done = acquire_with_cut(d, "embryo1/run")
        path = r["path"]
        assert path.endswith("/embryo1/run.h5") and done["drops"] == 0, (path, done)
    c = read_run(path)
    assert c["frames"] == 30 and c["rows"] == 30 and c["monotonic"] == 1, c
    assert c["cuts"] == 1 and c["traces"] == 1 and c["width"] == 512 and c["last_mean"] > 100, c
    with h5py.File(path, "r") as f:
        assert f["images"].shape == (30, 512, 512) and f["images"].dtype == np.uint16
        fr = f["frames"][:]
        assert list(fr["index"]) == list(range(30))
        assert np.all(np.diff(fr["t_camera_s"]) > 0) and np.all(np.diff(fr["t_host_ns"]) > 0)
        assert abs(np.median(np.diff(fr["t_camera_s"])) - 0.04) < 1e-6
        row = f["cuts"][0]
        assert row["id"] == cut["cut_id"] and row["status"] == b"done" and row["pulses"] == cut["pulses"], row
        assert abs(row["err_p99_um"] - cut["err_p99_um"]) < 1e-12
        assert json.loads(row["pattern"])["type"] == "arc"
        first, last = row["frame_first"], row["frame_last"]
        assert 0 <= first <= last < 30, (first, last)
        flags = fr["flags"]
        # the frames the cut overlapped are flagged: cut active (4), beam on (2), moving (1)
        assert all(flags[i] & 4 for i in range(first, last + 1)), flags
        assert any(flags[i] & 2 for i in range(first, last + 1)), flags
        assert not any(flags[i] & 4 for i in range(30) if i < first or i > last), flags
        # exposure windows agree with the cut's times
        t_exp = fr["t_host_ns"]
        assert t_exp[first] <= row["t_end_ns"] and t_exp[last] <= row["t_end_ns"], row
        tr = f["traces/%d" % cut["cut_id"]][:]
        assert tr.shape[1] == 6 and tr.shape[0] == round(cut["duration_s"] * 20000), tr.shape
        assert np.all(np.diff(tr[:, 0]) > 0) and tr[:, 4].sum() > 100 and tr[:, 5].max() == 1
        # the trace is in the sample frame, on the arc where the gate was on
        on = tr[tr[:, 4] > 0]
        rho = np.hypot(on[:, 1], on[:, 2])
        assert np.all(np.abs(rho - 4.5) < 0.2), (rho.min(), rho.max())
        topics = [t for t in f["events"]["topic"]]
        assert b"cut" in topics and b"state" in topics, topics
        cfg = json.loads(f.attrs["config"])
        assert cfg["stage"]["driver"] == "sim" and f.attrs["fesla_version"]
        assert "R" in json.loads(f.attrs["calibration"])


def test_ome_tiff_run_with_a_cut():
    with Daemon() as d:
        r, cut, done = acquire_with_cut(d, "run.ome.tif", n=24, roi=[64, 64, 256, 256], binning=2)
        path = r["path"]
    c = read_run(path)
    assert c["pages"] == 24 and c["size_t"] == 24 and c["width"] == 128 and c["height"] == 128, c
    with tifffile.TiffFile(path) as t:
        assert t.is_ome and len(t.pages) == 24
        s = t.series[0]
        assert s.shape == (24, 128, 128) and s.dtype == np.uint16, s.shape
        assert 'SizeT="24"' in t.ome_metadata and t.ome_metadata.count("<Plane ") == 24
        img = s.asarray()
        assert img.mean() > 100
    lines = [json.loads(l) for l in open(path.replace(".ome.tif", ".events.jsonl"))]
    kinds = [l["type"] for l in lines]
    assert kinds[0] == "run" and kinds.count("frame") == 24, kinds
    frames = [l for l in lines if l["type"] == "frame"]
    assert [f["index"] for f in frames] == list(range(24))
    cuts = [l for l in lines if l["type"] == "cut"]
    assert len(cuts) == 1 and cuts[0]["pulses"] == cut["pulses"] and cuts[0]["status"] == "done"
    assert cuts[0]["pattern"]["type"] == "arc"
    trace = [l for l in lines if l["type"] == "trace"][0]
    assert len(trace["data"]) == round(cut["duration_s"] * 20000)
    flagged = [f["index"] for f in frames if f["flags"] & 4]
    assert flagged == list(range(cuts[0]["frame_first"], cuts[0]["frame_last"] + 1)), flagged
    assert any(l["type"] == "event" and l["topic"] == "cut" for l in lines)


def test_swmr_reader_follows_the_file():
    with Daemon() as d:
        r = d.ok("acquire.start", path="live", frames=50, interval_s=0.05, exposure_ms=10,
                 roi=[0, 0, 256, 256])
        time.sleep(1.3)  # at least one flush
        seen = []
        with h5py.File(r["path"], "r", libver="latest", swmr=True) as f:
            im, fr = f["images"], f["frames"]
            end = time.time() + 6
            while time.time() < end:
                im.refresh()
                fr.refresh()
                seen.append(im.shape[0])
                if im.shape[0] >= 50:
                    break
                time.sleep(0.2)
            n = im.shape[0]
            assert n > 0 and im[n - 1].mean() > 100
            assert fr.shape[0] <= n
        assert seen == sorted(seen) and seen[-1] > seen[0], seen
        wait_done(d)
    assert read_run(r["path"])["frames"] == 50


def limited(fsize):
    def pre():
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
    return pre


def tmpfs(size):
    """A small tmpfs (root only): a disk that really fills up. None if it cannot be mounted."""
    if os.geteuid() != 0:
        return None
    d = tempfile.mkdtemp(prefix="fesla-tmpfs-")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=%d" % size, "tmpfs", d], capture_output=True)
    return d if r.returncode == 0 else None


def full_run(fmt, name, preexec=None, data_dir=None):
    args = ["--data-dir", data_dir] if data_dir else []
    d = Daemon(wait=False, preexec=preexec, args=args)
    try:
        d.wait_ready()
        sub = d.subscriber(("acquire",))
        r = d.ok("acquire.start", path=name, format=fmt, frames=400, interval_s=0.04, exposure_ms=10)
        evs = events(sub, timeout=60, until=lambda t, e: e.get("state") in ("done", "failed"))
        end = [e for _, e in evs if e.get("state") in ("done", "failed")]
        assert end and end[-1]["state"] == "failed", evs[-3:]
        assert "limit" in end[-1]["reason"] or "full" in end[-1]["reason"], end[-1]
        s = d.ok("status")  # the daemon carries on: a full disk is not a beam fault
        assert s["acquisition"] is None and s["state"] == "idle" and s["fault"] is None, s
        written = end[-1]["frames"]
        assert 3 <= written < 400, end[-1]
    finally:
        assert d.stop() == 0, d.text()
    path = r["path"]
    if fmt == "hdf5":  # closed cleanly: readable as it is
        assert read_run(path)["frames"] == written
        with h5py.File(path, "r") as f:
            assert f["images"].shape[0] == written and f["images"][written - 1].mean() > 100
    else:
        assert read_run(path)["pages"] == written
        with tifffile.TiffFile(path) as t:
            assert len(t.pages) == written and t.pages[written - 1].asarray().mean() > 100


def test_full_disk_stops_cleanly():
    for fmt, name in (("hdf5", "full.h5"), ("ome-tiff", "full.ome.tif")):
        full_run(fmt, name, preexec=limited(12 << 20))  # a size-limited file
        mnt = tmpfs(12 << 20)  # and, as root, a disk that fills up
        if mnt:
            try:
                full_run(fmt, name, data_dir=mnt)
            finally:
                subprocess.run(["umount", mnt])
        else:
            print("  (tmpfs variant skipped: needs root to mount)")


def test_sigkill_keeps_what_was_flushed():
    for name in ("killed.h5", "killed.ome.tif"):
        d = Daemon()
        r = d.ok("acquire.start", path=name, frames=5000, interval_s=0.02, exposure_ms=5,
                 roi=[0, 0, 128, 128])
        time.sleep(2)
        before = d.ok("status")["acquisition"]["frames"]
        time.sleep(1.5)  # every frame counted above has been flushed since
        d.proc.kill()
        d.proc.wait()
        d.stop()
        path = r["path"]
        if name.endswith(".h5"):
            subprocess.run(["h5clear", "-s", path], capture_output=True)
            with h5py.File(path, "r") as f:
                n = f["images"].shape[0]
                assert n >= before and f["frames"].shape[0] >= before, (n, before)
                assert f["images"][before - 1].mean() > 100
        else:
            with tifffile.TiffFile(path) as t:
                n = len(t.pages)
                assert n >= before and t.pages[before - 1].asarray().mean() > 100, (n, before)
            side = [json.loads(l) for l in open(path.replace(".ome.tif", ".events.jsonl"))
                    if l.endswith("\n")]
            assert sum(1 for l in side if l["type"] == "frame") >= before


def test_overloaded_writer_reports_drops():
    conf = "".join("[%s]\ndriver = sim\nworld = o\n" % s for s in ("stage", "shutter", "gate"))
    conf += "[camera]\ndriver = sim\nworld = o\nreadout_s = 0.001\n"
    with Daemon(conf) as d:
        sub = d.subscriber(("acquire",))
        d.ok("acquire.start", path="slow", frames=150, interval_s=0.004, exposure_ms=2,
             compression="gzip", compression_level=9, ring_frames=3)
        evs = events(sub, timeout=60, until=lambda t, e: e.get("state") in ("done", "failed"))
        end = evs[-1][1]
        assert end["state"] == "done", end
        assert end["drops_writer"] > 0 and end["frames"] + end["drops"] == 150, end
        path = end["path"]
    with h5py.File(path, "r") as f:
        idx = list(f["frames"]["index"])
        assert len(idx) == end["frames"] == f["images"].shape[0]
        assert 150 - len(idx) == end["drops"], (len(idx), end)  # every missing index accounted for
        assert f["images"][len(idx) - 1].mean() > 100  # compressed chunks read back


def test_paths_and_arguments():
    with Daemon() as d:
        for bad, why in (("../escape", ". or .."), ("/etc/fesla-test", "inside data_dir"), ("", "1 to 3000")):
            e = d.error("acquire.start", "invalid_argument", path=bad, frames=1)
            assert e["field"] == "path" and why in e["message"], e
        d.error("acquire.start", "invalid_argument", path="x", format="png")
        e = d.error("acquire.start", "invalid_argument", path="x", roi=[0, 0, 4000, 10])
        assert e["field"] == "roi", e
        e = d.error("acquire.start", "invalid_argument", path="x", frames=2.5)
        assert e["field"] == "frames", e
        d.ok("acquire.start", path="once", frames=3, interval_s=0.04, exposure_ms=5)
        e = d.error("acquire.start", "busy", path="twice", frames=3)
        wait_done(d)
        e = d.error("acquire.start", "invalid_argument", path="once", frames=3)
        assert "exists" in e["message"], e
        r = d.ok("acquire.start", path="once", frames=2, interval_s=0.04, exposure_ms=5, overwrite=True)
        wait_done(d)
        assert read_run(r["path"])["frames"] == 2
        assert d.ok("acquire.stop")["stopped"] is False


def test_stop_an_endless_run():
    with Daemon() as d:
        d.ok("acquire.start", path="endless.ome.tif", interval_s=0.03, exposure_ms=5,
             roi=[0, 0, 128, 128], preview_hz=5)
        sub = d.subscriber(("frame",))
        time.sleep(1.0)
        s = d.ok("status")
        assert s["state"] == "acquiring" and s["acquisition"]["frames"] > 5, s
        r = d.ok("acquire.stop")
        assert r["state"] == "done" and r["frames"] > 10 and r["file_bytes"] > 0, r
        prev = events(sub, timeout=0.5)
        assert prev, "no preview frames"
        p = prev[-1][1]
        import base64
        px = np.frombuffer(base64.b64decode(p["data"]), dtype="<u2")
        # a real image: the EM-CCD's bias (about 100 counts) and its noise, not zeros
        assert px.size == p["width"] * p["height"] and px.mean() > 50 and px.std() > 0, \
            (p["index"], px.mean(), px.std())
        c = read_run(r["path"])
        assert c["pages"] == r["frames"] == c["size_t"], (c, r)


if __name__ == "__main__":
    run_tests([test_hdf5_run_with_a_cut, test_ome_tiff_run_with_a_cut, test_swmr_reader_follows_the_file,
               test_full_disk_stops_cleanly, test_sigkill_keeps_what_was_flushed,
               test_overloaded_writer_reports_drops, test_paths_and_arguments, test_stop_an_endless_run])
