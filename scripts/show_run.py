#!/usr/bin/env python3
"""show_run.py — what a run file says happened: the cuts, and frames before and after each.

    show_run.py RUN.h5 OUTDIR      prints a summary and writes OUTDIR/frame_before.svg,
                                   frame_after.svg and frame_difference.svg

Each frame is an average of up to ten frames (one EM-CCD frame is mostly noise), drawn with a
scale bar in µm, its time and frame numbers, and the cut's outline: where the stage's recorded
trace had the beam on, mapped into the image through the run's own calibration and the frames' stage
positions (fesla.draw.sample_to_pixel, the daemon's map). Reads the file with the Python
client's read_run (client/python/fesla).
"""
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "client", "python"))
import fesla  # noqa: E402
from fesla import draw  # noqa: E402


def cut_anchor(run, cut_id):
    """The cut's stage anchor, from its `cut` event in the run's /events."""
    for e in run["events"]:
        if e["topic"] == "cut":
            ev = json.loads(e["json"])
            if ev.get("cut_id") == cut_id and "anchor" in ev:
                return ev["anchor"]
    return None


def outline(run, cut, frames_used):
    """The delivered pulses in the averaged frames' pixel coordinates (or None)."""
    tr = run["traces"].get(cut["id"])
    anchor = cut_anchor(run, cut["id"])
    cal = run["calibration"]
    if tr is None or anchor is None or not cal:
        return None
    tr = np.asarray(tr, float)
    pulses = tr[(tr[:, 4] > 0.5) & (tr[:, 5] > 0.5)][:, 1:4]  # where the beam was on
    fr = run["frames"]
    stage = np.nanmean([[fr["stage_x_um"][i], fr["stage_y_um"][i], fr["stage_z_um"][i]] for i in frames_used], axis=0)
    acq = run.get("acquisition") or {}
    roi, binning = acq.get("roi", [0, 0, 0, 0]), acq.get("binning", 1)
    uv = draw.sample_to_pixel(cal, anchor, stage, pulses)
    return (uv - np.array(roi[:2], float)) / binning


def main():
    run = fesla.read_run(sys.argv[1])
    out = sys.argv[2]
    fr, cuts = run["frames"], run["cuts"]
    flags = np.array([f for f in fr["flags"]])
    t = np.asarray(fr["t_camera_s"], float)
    print("\nrun file %s: %d frames, %d cut(s), %d events" % (sys.argv[1], len(fr), len(cuts), len(run["events"])))
    um_per_px = (run.get("acquisition") or {}).get("pixel_um", run["calibration"].get("um_per_pixel", 1))
    for c in cuts:
        tr = run["traces"].get(c["id"])
        print("  cut %d %s: %d pulses, p99 %.3f um, coverage %.2f %%, frames %d-%d (flagged: %s), trace %s" % (
            c["id"], c["status"], c["pulses"], c["err_p99_um"], 100 * c["coverage"], c["frame_first"],
            c["frame_last"], ", ".join(str(i) for i in np.flatnonzero(flags & 4)), tr.shape if tr is not None else "-"))
        if not (c["frame_first"] > 0 and c["frame_last"] + 3 < len(fr)):
            continue
        b0, b1 = max(0, c["frame_first"] - 10), c["frame_first"]
        a0 = min(len(fr) - 1, c["frame_last"] + 3)
        a1 = min(len(fr), a0 + 10)
        before = np.mean([run["images"][i].astype(float) for i in range(b0, b1)], axis=0)
        after = np.mean([run["images"][i].astype(float) for i in range(a0, a1)], axis=0)
        lo, hi = np.percentile(before, 1), np.percentile(before, 99.8)
        diff = before - after
        line = outline(run, c, range(a0, a1))
        t_cut = t[c["frame_first"]]
        # a window of 40 um around the cut, enlarged: a cut is a few um across a 137 um frame
        x0 = y0 = 0
        if line is not None and len(line):
            half = int(round(20 / um_per_px))
            cx, cy = (int(round(v)) for v in np.mean(line, axis=0))
            x0 = max(0, min(before.shape[1] - 2 * half, cx - half))
            y0 = max(0, min(before.shape[0] - 2 * half, cy - half))
            before, after, diff = (a[y0:y0 + 2 * half, x0:x0 + 2 * half] for a in (before, after, diff))
            line = line - [x0, y0]
        zoom = max(1.0, 480.0 / before.shape[1])
        pics = (("frame_before", draw.stretch(before, lo, hi), "before: frames %d-%d, t %.2f-%.2f s" % (b0, b1 - 1, t[b0], t[b1 - 1]), None),
                ("frame_after", draw.stretch(after, lo, hi), "after: frames %d-%d, t %.2f-%.2f s" % (a0, a1 - 1, t[a0], t[a1 - 1]), line),
                ("frame_difference", draw.stretch(diff, 0, np.percentile(diff, 99.9)), "went dark (before - after)", line))
        for name, img, label, ol in pics:
            note = "cut %d at t %.2f s, %d pulses; from pixel %d,%d" % (c["id"], t_cut, c["pulses"], x0, y0)
            if ol is not None:
                note += "; red: the beam (stage trace)"
            with open(os.path.join(out, name + ".svg"), "w") as f:
                f.write(draw.frame_svg(img, um_per_px, label, ol, zoom, note))
        print("  frames %d-%d (before) and %d-%d (after), averaged, and what went dark:" % (b0, b1 - 1, a0, a1 - 1))
        print("  %s/frame_before.svg, frame_after.svg, frame_difference.svg" % out)


if __name__ == "__main__":
    main()
