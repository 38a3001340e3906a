"""show_run.py — what a run file says happened: the cuts, and a frame before and after each.

    show_run.py RUN.h5 OUTDIR      prints a summary and writes OUTDIR/frame_before.png,
                                   OUTDIR/frame_after.png (and their difference)
Reads the file with h5py through the Python client's read_run (client/python/fesla).
"""
import os
import struct
import sys
import zlib

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "client", "python"))
import fesla  # noqa: E402


def png(path, img):
    """An 8-bit greyscale PNG, written with zlib alone."""
    h, w = img.shape
    raw = b"".join(b"\x00" + img[y].tobytes() for y in range(h))
    def chunk(t, data):
        return struct.pack(">I", len(data)) + t + data + struct.pack(">I", zlib.crc32(t + data) & 0xffffffff)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)) +
                chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def stretch(a, lo, hi):
    return (np.clip((a - lo) / max(hi - lo, 1e-9), 0, 1) * 255).astype(np.uint8)


run = fesla.read_run(sys.argv[1])
out = sys.argv[2]
fr, cuts = run["frames"], run["cuts"]
flags = np.array([f for f in fr["flags"]])
print("\nrun file %s: %d frames, %d cut(s), %d events" % (sys.argv[1], len(fr), len(cuts), len(run["events"])))
for c in cuts:
    tr = run["traces"].get(c["id"])
    print("  cut %d %s: %d pulses, p99 %.3f um, coverage %.2f %%, frames %d-%d (flagged: %s), trace %s" % (
        c["id"], c["status"], c["pulses"], c["err_p99_um"], 100 * c["coverage"], c["frame_first"],
        c["frame_last"], ", ".join(str(i) for i in np.flatnonzero(flags & 4)), tr.shape if tr is not None else "-"))
    if c["frame_first"] > 0 and c["frame_last"] + 3 < len(fr):
        # up to ten frames either side, averaged: a single EM-CCD frame is mostly noise
        b0, b1 = max(0, c["frame_first"] - 10), c["frame_first"]
        a0 = min(len(fr) - 1, c["frame_last"] + 3)
        a1 = min(len(fr), a0 + 10)
        before = np.mean([run["images"][i].astype(float) for i in range(b0, b1)], axis=0)
        after = np.mean([run["images"][i].astype(float) for i in range(a0, a1)], axis=0)
        lo, hi = np.percentile(before, 1), np.percentile(before, 99.8)
        png(os.path.join(out, "frame_before.png"), stretch(before, lo, hi))
        png(os.path.join(out, "frame_after.png"), stretch(after, lo, hi))
        diff = before - after
        png(os.path.join(out, "frame_difference.png"), stretch(diff, 0, np.percentile(diff, 99.9)))
        print("  frames %d-%d (before) and %d-%d (after), averaged, and what went dark:" % (b0, b1 - 1, a0, a1 - 1))
        print("  %s/frame_before.png, frame_after.png, frame_difference.png" % out)
