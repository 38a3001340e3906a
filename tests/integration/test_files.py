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
from harness import FESLAD, Daemon, events, run_tests  # noqa: E402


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


def test_ome_tiff_has_the_cuts_as_rois():
    """Each cut is an OME ROI: polylines where its delivered pulses appear in the image (checked
    against the arc's own geometry through the calibration) and a MapAnnotation with its record
    (checked against the sidecar), read back with tifffile. And the daemon says which frames each
cut spans (an `acquire` event), as the file has them."""
    import math
    import tifffile
    import xml.etree.ElementTree as ET
    arc = {"type": "arc", "radius": 4.5, "start_deg": 200, "span_deg": 140, "height": 1.0}
    with Daemon() as d:
        sub = d.subscriber(["acquire"])
        r = d.ok("acquire.start", path="cuts.ome.tif", frames=40, binning=2)
        d.ok("arm", seconds=60)
        aims = ([300, 240], [200, 290])
        ids = [d.ok("cut", pattern=arc, anchor={"pixel": a}, wait=True, timeout=120)["cut_id"] for a in aims]
        k = d.ok("config.get")["calibration"]["um_per_pixel"]
        wait_done(d, r["path"])
        # the daemon says which frames each cut spans, as the file has them (the view's list)
        got = events(sub, 10, lambda t, e: e.get("cut_id") == ids[-1])
        filed = {e["cut_id"]: (e["frame_first"], e["frame_last"]) for t, e in got if "cut_id" in e}
    run = fesla.read_run(r["path"])
    for c in run["cuts"]:
        assert filed.get(c["id"]) == (c["frame_first"], c["frame_last"]), (filed, c)
    with tifffile.TiffFile(r["path"]) as t:
        root = ET.fromstring(t.ome_metadata)
    ns = {"o": root.tag[1:root.tag.index("}")]}
    rois = root.findall("o:ROI", ns)
    assert [x.get("Name") for x in rois] == ["cut %d" % i for i in ids], [x.get("Name") for x in rois]
    refs = [x.get("ID") for x in root.findall("o:Image/o:ROIRef", ns)]
    assert refs == [x.get("ID") for x in rois], refs
    anns = {a.get("ID"): {m.get("K"): m.text for m in a.findall("o:Value/o:M", ns)}
            for a in root.findall("o:StructuredAnnotations/o:MapAnnotation", ns)}
    for roi, aim, cid in zip(rois, aims, ids):
        ann = anns[roi.find("o:AnnotationRef", ns).get("ID")]
        rec = next(c for c in run["cuts"] if c["id"] == cid)
        assert int(ann["cut_id"]) == cid and ann["status"] == rec["status"] == "done", (ann, rec)
        assert int(ann["pulses"]) == rec["pulses"] and int(ann["frame_first"]) == rec["frame_first"], (ann, rec)
        pts = [tuple(map(float, p.split(","))) for pl in roi.findall("o:Union/o:Polyline", ns)
               for p in pl.get("Points").split()]
        assert len(pts) > 20, len(pts)
        # binned by 2: the arc is about aim / 2, radius 4.5 um / (2 k), within the cut's tolerance
        cx, cy = aim[0] / 2, aim[1] / 2
        rr = [math.hypot(x - cx, y - cy) * 2 * k for x, y in pts]
        assert max(abs(v - 4.5) for v in rr) < 0.25, (min(rr), max(rr))
        # and on the arc's side: 200..340 deg is sample -y, which the camera shows above (image
        # rows grow downward), so the same angles about the aim, within the tolerance
        ang = [math.degrees(math.atan2(y - cy, x - cx)) % 360 for x, y in pts]
        assert all(195 <= a <= 345 for a in ang) and all(y < cy for x, y in pts), (min(ang), max(ang))
    print("  %d ROIs, %d points, radius within 0.25 um of the arc's" % (len(rois), sum(
        len(pl.get("Points").split()) for x in rois for pl in x.findall("o:Union/o:Polyline", ns))))


if __name__ == "__main__":
    run_tests([test_the_format_follows_the_extension, test_the_defaults_are_the_cameras,
               test_ome_tiff_has_the_cuts_as_rois])
