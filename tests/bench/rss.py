#!/usr/bin/env python3
"""tests/bench/rss — does feslad's memory stay level under a steady load for minutes?

Starts a real feslad --sim on temporary ipc:// endpoints and keeps it busy for --minutes
(10): --clients (8) DEALER clients ask `status` every 20 ms, one more asks `plan` for the
paper's patterns in turn, one operator arms and cuts them back to back (each cut waited for,
anchors varied so plans are made, not only cached; a cut that fails, as one may when the
loaded machine leaves a device unanswered, is followed by fault.clear), a subscriber reads
every event, and the
camera films a 64 x 64 ROI at 10 Hz to an HDF5 file. The daemon's RSS (VmRSS) is sampled
every --every (10) s. Prints each sample, then the growth: last - first, and the slope over
the second half in MB per minute (a level daemon: about 0). Nothing is judged; a benchmark
reports. Run it niced, alone:

    nice -n 19 python3 tests/bench/rss.py [--feslad build-release/daemon/feslad] [--minutes 10]
"""
import argparse
import os
import sys
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "integration"))
import json  # noqa: E402

_ids = iter(range(1, 1 << 62))
_ids_lock = threading.Lock()


def req(sock, cmd, args=None, timeout=10):
    """One request on this thread's own socket (harness.Daemon.request is not thread-safe)."""
    with _ids_lock:
        i = next(_ids)
    sock.send_json({"id": i, "cmd": cmd, "args": args or {}})
    end = time.time() + timeout
    while True:
        left = end - time.time()
        if left <= 0 or not sock.poll(int(left * 1000) + 1):
            raise TimeoutError(cmd)
        r = json.loads(sock.recv_multipart()[-1])
        if r.get("id") == i:
            return r

PATTERNS = ["arc_front_Tm", "arc_above_Tp", "plane_xz_below", "cup_open_posterior",
            "semicircle_anterior", "plane_keep_out"]


def rss_kib(pid):
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1


def statuses(d, stop, counts, i):
    s = d.dealer()
    while not stop.is_set():
        try:
            req(s, "status")
            counts[i] += 1
        except TimeoutError:
            counts["lost"] += 1
        time.sleep(0.02)
    s.close()


def planner(d, stop, counts, pattern):
    s = d.dealer()
    k = 0
    while not stop.is_set():
        p = pattern(PATTERNS[k % len(PATTERNS)])
        r = req(s, "plan", {"pattern": p, "anchor": {"stage": [100 + k % 7, 100, 100]}}, 60)
        counts["plans" if r.get("ok") else "plan_errors"] += 1
        k += 1
        time.sleep(0.2)
    s.close()


def cutter(d, stop, counts, pattern):
    s = d.dealer()
    k = 0
    while not stop.is_set():
        req(s, "arm", {"seconds": 60}, 30)
        p = pattern(PATTERNS[k % len(PATTERNS)])
        r = req(s, "cut", {"pattern": p, "anchor": {"stage": [100 + (k % 11) * 0.5, 100, 100]}}, 120)
        ok = r.get("ok") and r["result"].get("status") == "done"
        counts["cuts" if ok else "cut_errors"] += 1
        if not ok:  # a device the loaded machine left unanswered is a fault: cleared, go on
            time.sleep(0.5)
            counts["faults_cleared"] += req(s, "fault.clear", {}, 30).get("ok", False)
        k += 1
    req(s, "disarm", {}, 30)
    s.close()


def subscriber(d, stop, counts):
    sub = d.subscriber()
    while not stop.is_set():
        if sub.poll(200):
            sub.recv_multipart()
            counts["events"] += 1
    sub.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--feslad", default="build-release/daemon/feslad")
    ap.add_argument("--minutes", type=float, default=10)
    ap.add_argument("--every", type=float, default=10)
    ap.add_argument("--clients", type=int, default=8)
    a = ap.parse_args()
    os.environ["FESLAD"] = os.path.abspath(a.feslad)
    import harness  # after FESLAD is set
    d = harness.Daemon()
    counts = {"lost": 0, "plans": 0, "plan_errors": 0, "cuts": 0, "cut_errors": 0, "events": 0,
              "faults_cleared": 0}
    for i in range(a.clients):
        counts[i] = 0
    try:
        main_sock = d.dealer()
        r = req(main_sock, "acquire.start", {"path": "rss", "interval_s": 0.1, "exposure_ms": 5,
                                             "roi": [0, 0, 64, 64]}, 30)
        if not r["ok"]:
            print("acquire.start:", r["error"], file=sys.stderr)
        stop = threading.Event()
        threads = [threading.Thread(target=statuses, args=(d, stop, counts, i)) for i in range(a.clients)]
        threads += [threading.Thread(target=planner, args=(d, stop, counts, harness.pattern)),
                    threading.Thread(target=cutter, args=(d, stop, counts, harness.pattern)),
                    threading.Thread(target=subscriber, args=(d, stop, counts))]
        for t in threads:
            t.start()
        print("feslad %s, pid %d: %d status clients, a planner, a cutter, a subscriber, the camera"
              % (a.feslad, d.proc.pid, a.clients))
        print("%8s %10s %8s %8s %8s" % ("t s", "RSS MB", "status", "cuts", "plans"), flush=True)
        samples = []
        t0 = time.time()
        while True:
            t = time.time() - t0
            samples.append((t, rss_kib(d.proc.pid) / 1024))
            nstat = sum(v for k, v in counts.items() if isinstance(k, int))
            print("%8.0f %10.1f %8d %8d %8d" % (t, samples[-1][1], nstat, counts["cuts"], counts["plans"]),
                  flush=True)
            if t >= a.minutes * 60 or d.proc.poll() is not None:
                break
            time.sleep(max(0, a.every * len(samples) - (time.time() - t0)))
        stop.set()
        for t in threads:
            t.join()
        req(main_sock, "acquire.stop", {}, 60)
        main_sock.close()
    finally:
        code = d.stop()
    half = [s for s in samples if s[0] >= samples[-1][0] / 2]
    n = len(half)
    mt, mr = sum(s[0] for s in half) / n, sum(s[1] for s in half) / n
    var = sum((s[0] - mt) ** 2 for s in half)
    slope = sum((s[0] - mt) * (s[1] - mr) for s in half) / var * 60 if var else 0
    print("RSS %.1f -> %.1f MB over %.0f s (growth %+.1f MB, max %.1f MB); second half slope "
          "%+.2f MB/min" % (samples[0][1], samples[-1][1], samples[-1][0],
                            samples[-1][1] - samples[0][1], max(s[1] for s in samples), slope))
    print("requests: status %d (lost %d), cuts %d done (%d not, %d faults cleared), plans %d (%d "
          "errors), events %d; feslad exit %s" % (
              sum(v for k, v in counts.items() if isinstance(k, int)), counts["lost"], counts["cuts"],
              counts["cut_errors"], counts["faults_cleared"], counts["plans"], counts["plan_errors"],
              counts["events"], code))


if __name__ == "__main__":
    main()
