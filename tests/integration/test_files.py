"""test_files — no surprises in what acquire.start writes.

The format follows the extension, or it is an error: `out.tiff` is an OME-TIFF named out.tiff
(never out.tiff.h5), `run.txt` is refused naming the path, a format that contradicts the
extension is refused naming the format; only a name without any extension gets the format's.
The acquisition defaults are the camera's own, as `feslad --describe sim` prints them (EM gain
300, not 1). Files are read back with tifffile and h5py.
"""
import json
import os
import re
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "client", "python"))
import fesla  # noqa: E402
from harness import FESLAD, Daemon, run_tests  # noqa: E402


def wait_done(d, path, timeout=120):
    """Until the acquisition of its frames has ended by itself and its file is closed."""
    end = time.time() + timeout
    while d.ok("status")["acquisition"] is not None:
        assert time.time() < end, "the acquisition did not end"
        time.sleep(0.1)
    assert os.path.exists(path), path


def test_the_format_follows_the_extension():
    import tifffile
    with Daemon() as d:
        r = d.ok("acquire.start", path="out.tiff", frames=3)
        assert r["path"].endswith("/out.tiff") and r["format"] == "ome-tiff", r
        wait_done(d, r["path"])
        assert not os.path.exists(r["path"] + ".h5")
        with tifffile.TiffFile(r["path"]) as t:
            assert t.is_ome and len(t.pages) == 3, (t.is_ome, len(t.pages))
        run = fesla.read_run(r["path"])  # with its sidecar, out.events.jsonl
        assert len(run["frames"]) == 3, run["frames"]
        r = d.ok("acquire.start", path="x.HDF5", frames=2)
        assert r["path"].endswith("/x.HDF5") and r["format"] == "hdf5", r
        wait_done(d, r["path"])
        for path, field in (("run.txt", "path"), ("out.zarr", "path")):
            e = d.error("acquire.start", "invalid_argument", path=path, frames=2)
            assert e["field"] == field and path in e["message"], e
        e = d.error("acquire.start", "invalid_argument", path="a.h5", format="ome-tiff", frames=2)
        assert e["field"] == "format" and "hdf5" in e["message"], e
        e = d.error("acquire.start", "invalid_argument", path="b.ome.tif", format="hdf5", frames=2)
        assert e["field"] == "format", e
        # no extension at all: the format's is added, and the reply says so
        r = d.ok("acquire.start", path="plain", format="ome-tiff", frames=2)
        assert r["path"].endswith("/plain.ome.tif"), r
        wait_done(d, r["path"])
        r = d.ok("acquire.start", path="run.7", frames=2)  # a dot before digits is no extension
        assert r["path"].endswith("/run.7.h5"), r
        wait_done(d, r["path"])


def describe_defaults():
    out = subprocess.run([FESLAD, "--describe", "sim"], capture_output=True, text=True).stdout
    camera = out[out.index("camera"):]
    got = {}
    for key in ("exposure_ms", "interval_ms", "em_gain"):
        m = re.search(r"^\s*%s\s+\S+\s+default (\S+)" % key, camera, re.M)
        assert m, (key, camera[:2000])
        got[key] = float(m.group(1))
    return got


def test_the_defaults_are_the_cameras():
    import h5py
    want = describe_defaults()
    assert want["em_gain"] == 300, want
    with Daemon() as d:
        r = d.ok("acquire.start", path="defaults.h5", frames=2)
        wait_done(d, r["path"])
        with h5py.File(r["path"], "r") as f:
            acq = json.loads(f.attrs["acquisition"])
        assert acq["em_gain"] == want["em_gain"], acq
        assert abs(acq["exposure_s"] - want["exposure_ms"] / 1e3) < 1e-9, acq
        assert abs(acq["interval_s"] - want["interval_ms"] / 1e3) < 1e-9, acq
        # and what is given wins
        r = d.ok("acquire.start", path="given.h5", frames=2, em_gain=1)
        wait_done(d, r["path"])
        with h5py.File(r["path"], "r") as f:
            assert json.loads(f.attrs["acquisition"])["em_gain"] == 1


if __name__ == "__main__":
    run_tests([test_the_format_follows_the_extension, test_the_defaults_are_the_cameras])
