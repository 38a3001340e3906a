"""hw_cut — what a cut costs on the real drivers, against the emulators, beside feslad --sim.

    python3 tests/bench/hw_cut.py [BUILD_DIR] [--repeats N] [PATTERN ...]

For each pattern and instrument (sim; pi-gcs over a pty with sc10; pi-gcs over loopback TCP
with uniblitz) it cuts N times and prints the median request-to-reply time, its ratio to the
sim's, the wave upload (size and time, from feslad's debug log), pulses, p99 and coverage.
A pty has no baud rate: the "at 115200" column is what the same bytes take on a real RS-232
line. A benchmark, not a test: run it by hand on a quiet machine (release build preferred).
"""
import os
import re
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def main():
    args = sys.argv[1:]
    build = os.path.join(ROOT, "build-release")
    if args and not args[0].startswith("-") and os.path.isdir(args[0]):
        build = os.path.abspath(args.pop(0))
    repeats = 5
    if "--repeats" in args:
        i = args.index("--repeats")
        repeats = int(args[i + 1])
        del args[i:i + 2]
    names = args or ["arc_front_Tm", "plane_keep_out", "cylinder_open_y", "cup_open_posterior"]
    os.environ.update({
        "FESLAD": os.path.join(build, "daemon", "feslad"),
        "FESLA_PLUGIN_DIR": os.path.join(build, "drivers"),
        "GCS_EMU": os.path.join(build, "tests", "emulators", "gcs-emu"),
        "SHUTTER_EMU": os.path.join(build, "tests", "emulators", "shutter-emu"),
    })
    os.environ.setdefault("FESLA_EXAMPLES", os.path.join(ROOT, "patterns", "examples"))
    sys.path[:0] = [os.path.join(ROOT, "tests", "hardware"), os.path.join(ROOT, "tests", "integration")]
    import test_hw_cut as hw
    from harness import Daemon, pattern

    def run(d, name):
        out = []
        for _ in range(repeats):
            d.ok("arm", seconds=60)
            t0 = time.perf_counter()
            r = d.ok("cut", pattern=pattern(name), anchor=hw.ANCHOR, timeout=120)
            out.append((time.perf_counter() - t0, r))
            d.ok("disarm")
        return out

    def uploads(d):
        return [(float(kb), float(ms)) for kb, ms in
                re.findall(r"uploaded: ([\d.]+) kB in ([\d.]+) ms", d.text())]

    rows = []
    with Daemon(args=["--verbose"]) as d:
        sim = {n: run(d, n) for n in names}
    for label, gargs, sargs, driver in (("pty+sc10", ["--pty"], ["--sc10"], "sc10"),
                                        ("tcp+uniblitz", ["--tcp", "0"], ["--uniblitz"], "uniblitz")):
        with hw.Emu(hw.GCS_EMU, *gargs) as gcs, hw.Emu(hw.SHUTTER_EMU, *sargs) as sh:
            with Daemon(hw.hw_config(gcs, sh, driver), args=["--verbose"]) as d:
                res = {n: run(d, n) for n in names}
                up = uploads(d)
        for k, n in enumerate(names):
            u = up[k * repeats:(k + 1) * repeats]
            rows.append((n, label, res[n], sim[n], u))
    print("%-20s %-13s %9s %6s %9s %9s %12s %6s %7s %8s" % (
        "pattern", "instrument", "cut ms", "/sim", "upload", "up ms", "at 115200", "pulses",
        "p99 um", "coverage"))
    for n in names:
        t = statistics.median(x for x, _ in sim[n]) * 1e3
        r = sim[n][0][1]
        print("%-20s %-13s %9.1f %6s %9s %9s %12s %6d %7.3f %8.4f" % (
            n, "sim", t, "1.00", "", "", "", r["pulses"], r["err_p99_um"], r["coverage"]))
        for name, label, res, ref, u in rows:
            if name != n:
                continue
            th = statistics.median(x for x, _ in res) * 1e3
            r = res[0][1]
            kb = statistics.median(a for a, _ in u) if u else float("nan")
            ms = statistics.median(b for _, b in u) if u else float("nan")
            print("%-20s %-13s %9.1f %6.2f %7.1fkB %9.1f %10.1f s %6d %7.3f %8.4f" % (
                "", label, th, th / t, kb, ms, kb * 1e4 / 115200, r["pulses"], r["err_p99_um"],
                r["coverage"]))


if __name__ == "__main__":
    main()
