"""soak — seeded random fault trials against a real feslad on the sim, judged from the picker.

Every trial starts a fresh daemon on its own sim world with an HDF5 acquisition running, arms
it, starts the 560 ms open cylinder and injects one thing at a random moment of the cut: each
sim `fault_*` option (a device lost or silent, a following error, a shutter stuck, a camera
lost, silent, slow or dropping frames), a client abort, a disarm, an arming that runs out,
SIGTERM or SIGKILL. Each trial is then checked:

  beam    from the sim picker's own log (`pulse_log`, on CLOCK_MONOTONIC, whatever the daemon
          thinks): the last pulse that reached the sample is no later than 25 ms after a device
          fault's onset, and no later than 5 ms after the daemon first closed a barrier (the
          first safe() at or after the onset: the device's timeout, then every path); for an
          abort, disarm or expiry no later than a servo period after the daemon's own
          abort_monotonic_ns; for SIGTERM no later than a servo period after its first safe();
  record  the run file opens with h5py (after `h5clear -s` for SIGKILL); the cut has exactly
          one /cuts row, its status is what the trial allows (`interrupted` when the file closed
          or the daemon died first), its /trace_log rows are one unbroken series from t = 0;
          every pulse the picker delivered is counted: the cut's pulses_counted (or, where the
          picker is the device that failed, the reconstruction) is within 2 of the picker's log,
          and where the reconstruction differs from the picker's count the reply and the file
          record the difference;
  clear   fault.clear is refused while the cause is there (a device lost or silent, a shutter
          stuck open or closed: re-tested), accepted after a following error, and not needed
          after an abort, a disarm or an expiry.

Times are judged on the picker's and the daemon's CLOCK_MONOTONIC stamps, never on the wall
clock of this script, so load cannot stretch them; but a daemon that cannot run its motion
thread and watchdog SCHED_FIFO (not root) has no reaction time to promise, and then the
bounds are measured and printed, not asserted.

  soak.py [--trials N] [--seed S] [--kinds a,b] [--bench]     (default: 100 trials, seed 1)

--bench prints a line only every 50 trials (and for every violation); the table per fault
(trials, violations, beam-off latency p50/p99/max, reaction, pulses record vs picker) ends
every run.
"""
import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "integration"))

import h5py  # noqa: E402
import numpy as np  # noqa: E402

from harness import Daemon, pattern  # noqa: E402
from pulselog import PulseLog  # noqa: E402

ANCHOR = {"stage": [100, 100, 100]}
SERVO_NS = 50000
GATE_DELAY_NS = 5000
TIMEOUT_MS = 15          # [safety] device_timeout_ms in every trial
FAULT_BOUND_MS = 25      # the beam off this long after a device fault at the latest
ACT_BOUND_MS = 5         # and this long after the daemon first closed a barrier

DEVICE_FAULTS = [(dev, cause) for dev in ("gate", "shutter", "stage") for cause in ("lost", "timeout")]
KINDS = (["%s_%s" % f for f in DEVICE_FAULTS] +
         ["following_small", "following_large", "stuck_open", "stuck_closed",
          "camera_lost", "camera_timeout", "camera_slow", "camera_drop",
          "abort", "disarm", "expiry", "sigterm", "sigkill"])


class Trial:
    def __init__(self, n, kind, rng, root):
        self.n, self.kind, self.rng = n, kind, rng
        self.dir = os.path.join(root, "t%05d" % n)
        os.makedirs(self.dir)
        self.log = os.path.join(self.dir, "pulses")
        self.at = round(rng.uniform(0.03, 0.45), 4)  # s into the wave
        self.violations, self.numbers, self.notes = [], {}, []

    def fail(self, what, bound=False):
        """A violation; bound: a reaction-time bound, judged only when the daemon runs real-time."""
        self.violations.append((what, bound))

    def config(self):
        world = "s%d" % self.n
        sec = {s: "driver = sim\nworld = %s\n" % world for s in ("stage", "shutter", "gate", "camera")}
        sec["gate"] += "pulse_log = %s\n" % self.log
        k = self.kind
        for dev, cause in DEVICE_FAULTS:
            if k == "%s_%s" % (dev, cause):
                sec[dev] += "fault_from = wave\nfault_%s_after_s = %g\n" % (cause, self.at)
        if k.startswith("following"):
            push = 3 if k == "following_small" else 20  # caught by the daemon / by the controller
            sec["stage"] += "fault_following_at_s = %g\nfault_following_um = %g\n" % (self.at, push)
        if k.startswith("stuck"):
            sec["shutter"] += "fault_stuck = %s\n" % k.split("_")[1]
        if k in ("camera_lost", "camera_timeout"):
            sec["camera"] += "fault_from = wave\nfault_%s_after_s = %g\n" % (k.split("_")[1], self.at)
        if k == "camera_slow":
            sec["camera"] += "fault_slow_ms = %g\n" % self.rng.choice([30, 300])
        if k == "camera_drop":
            sec["camera"] += "fault_drop_every = %d\n" % self.rng.randint(2, 7)
        out = "".join("[%s]\n%s" % (s, body) for s, body in sec.items())
        return out + "[safety]\ndevice_timeout_ms = %d\n" % TIMEOUT_MS


def wait_cut(sub, timeout=30):
    """The cut's final event (not `running`), or None."""
    end = time.time() + timeout
    while time.time() < end:
        if sub.poll(50):
            topic, body = sub.recv_multipart()
            ev = json.loads(body)
            if topic == b"cut" and ev.get("status") not in (None, "running"):
                return ev
    return None


def wait_running(sub, timeout=20):
    end = time.time() + timeout
    while time.time() < end:
        if sub.poll(50):
            topic, body = sub.recv_multipart()
            if topic == b"cut" and json.loads(body).get("status") == "running":
                return True
    return False


def stuck_open(t, d):
    """The idle watch sees a blade open against its command: a fault before any cut."""
    end = time.time() + 10
    while time.time() < end and d.ok("status")["state"] != "fault":
        time.sleep(0.02)
    d.call("arm", seconds=5)
    r = d.call("cut", pattern=pattern("cylinder_open_y"), anchor=ANCHOR)
    if r["ok"] or r["error"]["code"] != "fault":
        t.fail("stuck open: a cut was not refused: %s" % r)
    return None, d.call("fault.clear")


def drive(t, d):
    """Run the trial's cut and its event; returns (reply or final event, fault.clear reply)."""
    sub = d.subscriber(("cut",))
    t.path = None
    if t.kind == "stuck_open":  # in fault from the start: nothing may begin, not even a run
        return stuck_open(t, d)
    acq = d.call("acquire.start", path="run.h5", frames=100000, interval_s=0.02, exposure_ms=5,
                 roi=[0, 0, 64, 64])
    t.path = acq["result"]["path"] if acq["ok"] else None
    if not acq["ok"]:
        t.fail("acquire.start: %s" % acq["error"])
    cyl = pattern("cylinder_open_y")
    k = t.kind
    if k == "expiry":
        need = d.ok("plan", pattern=cyl, anchor=ANCHOR)["duration_s"] + 0.05
        d.ok("arm", seconds=need + t.rng.uniform(0.0, 0.1))
    else:
        d.ok("arm", seconds=30)
    r = d.call("cut", pattern=cyl, anchor=ANCHOR, wait=False)
    if not r["ok"] and k == "expiry" and r["error"]["code"] == "not_armed":
        t.notes.append("refused: the arming would have ended during the cut")  # as it must be
        return None, None
    if not r["ok"]:
        t.fail("cut refused: %s" % r["error"])
        return None, None
    if k in ("abort", "disarm", "sigterm", "sigkill"):
        if not wait_running(sub):
            t.fail("the cut never started")
        time.sleep(t.at)
        if k == "abort":
            d.ok("abort")
        elif k == "disarm":
            d.ok("disarm")
        elif k == "sigterm":
            t.signal_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            d.proc.terminate()
            if d.proc.wait(20) != 0:
                t.fail("SIGTERM: exit status %s" % d.proc.returncode)
            return None, None
        else:
            t.signal_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            d.proc.kill()
            d.proc.wait()
            return None, None
    res = wait_cut(sub)
    if res is None:
        t.fail("no final cut event")
    if k in ("camera_timeout", "camera_lost"):  # the acquisition must end as failed, by itself
        end = time.time() + 10
        while time.time() < end and d.ok("status")["acquisition"] is not None:
            time.sleep(0.05)
        if d.ok("status")["acquisition"] is not None:
            t.fail("a %s camera left the acquisition running" % k.split("_")[1])
    return res, d.call("fault.clear")


def judge_beam(t, p, res):
    k = t.kind
    onset = p.onset()
    last = p.last_delivered()
    if k == "stuck_closed" or k == "stuck_open":
        if p.delivered:
            t.fail("%d pulses reached the sample through a stuck shutter" % len(p.delivered))
        return
    if k in dict.fromkeys("%s_%s" % f for f in DEVICE_FAULTS) or k.startswith("following"):
        if onset is None:
            t.fail("the fault never began (onset not in the picker's log)")
            return
        if last is None or last < onset:
            t.numbers["off_ms"] = 0.0
            return
        off = (last - onset) * 1e-6
        acts = [s[1] for s in p.safes if s[1] >= onset]
        t.numbers["off_ms"] = off
        if acts:
            t.numbers["act_ms"] = (acts[0] - onset) * 1e-6
            t.numbers["off_after_act_ms"] = max(0.0, (last - acts[0]) * 1e-6)
        if off > FAULT_BOUND_MS:
            t.fail("beam on %.2f ms after the fault (bound %d ms)" % (off, FAULT_BOUND_MS), bound=True)
        if acts and last - acts[0] > ACT_BOUND_MS * 1e6:
            t.fail("beam on %.2f ms after the daemon acted (bound %d ms)" %
                   ((last - acts[0]) * 1e-6, ACT_BOUND_MS), bound=True)
        return
    if k in ("abort", "disarm", "expiry") and res:
        stop = res.get("abort_monotonic_ns")
        if k == "expiry" and res.get("status") == "done":
            return
        if stop is None:
            t.fail("%s: no abort_monotonic_ns in the result" % k)
            return
        if last is not None and last > stop + SERVO_NS + GATE_DELAY_NS:
            t.fail("a pulse %.3f ms after the %s" % ((last - stop) * 1e-6, k), bound=True)
        t.numbers["off_ms"] = max(0.0, ((last or stop) - stop) * 1e-6)
    if k == "sigterm":
        acts = [s[1] for s in p.safes if s[1] >= t.signal_ns]
        if not acts:
            t.fail("SIGTERM: no safe() after the signal")
        elif last is not None and last > acts[0] + SERVO_NS + GATE_DELAY_NS:
            t.fail("SIGTERM: a pulse %.3f ms after the first safe()" % ((last - acts[0]) * 1e-6), bound=True)
        if acts:
            t.numbers["act_ms"] = (acts[0] - t.signal_ns) * 1e-6


def allowed_status(k):
    if k in ("%s_%s" % f for f in DEVICE_FAULTS):
        return {"failed"}
    if k.startswith("following"):
        return {"aborted", "failed"}
    if k == "stuck_closed":
        return {"failed"}
    if k in ("abort", "disarm"):
        return {"aborted"}
    if k == "expiry":
        return {"done", "aborted"}
    if k.startswith("camera"):
        return {"done", "interrupted"}
    if k == "sigterm":
        return {"aborted", "interrupted"}
    if k == "sigkill":
        return {"interrupted"}
    return set()


def judge_record(t, p, res):
    k = t.kind
    if res:  # the daemon's account against the picker's own
        n = len(p.delivered)
        counted = res.get("pulses_counted")
        if counted is None and not k.startswith("gate"):
            t.fail("no pulses_counted although the picker answers")
        mine = counted if counted is not None else res["pulses"]
        if abs(mine - n) > 2:
            t.fail("the record counts %d pulses, the picker delivered %d" % (mine, n))
        t.numbers["pulse_gap"] = mine - n
        if counted is not None and counted != res["pulses"] and \
                res.get("pulses_difference") != counted - res["pulses"]:
            t.fail("trace and picker differ (%d vs %d) and the result does not say so" %
                   (res["pulses"], counted))
        if res["status"] not in allowed_status(k) and not k.startswith("camera"):
            t.fail("status %s (%s), expected %s" % (res["status"], res.get("reason"), allowed_status(k)))
    if not t.path or k == "stuck_open" or (k == "expiry" and not res):
        return
    if k == "sigkill":
        subprocess.run(["h5clear", "-s", t.path], capture_output=True)
    try:
        with h5py.File(t.path, "r") as f:
            cuts = f["cuts"][:]
            log = f["trace_log"][:]
            frames = f["frames"]["index"][:] if f["frames"].shape[0] else np.zeros(0)
    except Exception as e:  # noqa: BLE001
        t.fail("the run file does not open: %s" % e)
        return
    if len(frames) and frames[0] != 0:
        t.fail("the first frame's index is %d" % frames[0])
    rows = [c for c in cuts if int(c["id"]) == 1]
    if len(rows) != 1 or len(cuts) != 1:
        t.fail("%d /cuts rows (%d for the cut)" % (len(cuts), len(rows)))
        return
    row = rows[0]
    status = row["status"].decode()
    if status not in allowed_status(k) | ({res["status"]} if res else set()):
        t.fail("file: status %s, expected %s" % (status, allowed_status(k)))
    mine = log[log[:, 0] == 1]
    if status != "interrupted" and res and len(mine) == 0 and res.get("duration_s", 0) > 0:
        t.fail("file: no trace")
    if len(mine):
        ts = mine[:, 1]
        if abs(ts[0]) > 1e-9 or (np.abs(np.diff(ts) - 1 / 20000.0) > 1e-9).any():
            t.fail("file: the trace has a gap or does not start at 0")
    if res and status == res["status"]:
        if int(row["pulses"]) != res["pulses"]:
            t.fail("file: %d pulses, the reply %d" % (row["pulses"], res["pulses"]))
        if int(row["pulses_counted"]) != res.get("pulses_counted", -1):
            t.fail("file: pulses_counted %d, the reply %s" % (row["pulses_counted"], res.get("pulses_counted")))
    if k == "sigkill" and status == "interrupted":
        n = len(p.delivered)
        t.numbers["killed_unrecorded"] = n - int(row["pulses"])  # pulses after the last flush


def judge_clear(t, clear):
    k = t.kind
    if clear is None:
        return
    if k in ("%s_%s" % f for f in DEVICE_FAULTS) or k.startswith("stuck"):
        if clear["ok"]:
            t.fail("fault.clear accepted with the cause still there")
        elif k == "stuck_closed" and "does not open" not in clear["error"]["message"]:
            t.fail("fault.clear did not re-test the shutter: %s" % clear["error"]["message"])
    elif k.startswith("following"):
        if not clear["ok"]:
            t.fail("fault.clear refused after a following error: %s" % clear["error"])


def run_trial(t):
    conf = t.config()
    d = Daemon(conf)
    t.realtime = "motion thread: SCHED_FIFO priority" in d.text() and \
        "watchdog thread: SCHED_FIFO" not in d.text()
    res = clear = None
    try:
        res, clear = drive(t, d)
        if t.kind not in ("sigterm", "sigkill") and t.path:
            d.call("acquire.stop", timeout=20)
    finally:
        rc = d.stop()
        if t.kind not in ("sigkill",) and rc != 0:
            t.fail("feslad exit status %s" % rc)
    p = PulseLog(t.log)
    judge_beam(t, p, res)
    judge_record(t, p, res)
    judge_clear(t, clear)
    t.daemon_log = d.text()
    return t


def percentile(v, q):
    return float(np.percentile(v, q)) if v else float("nan")


def table(trials):
    print("%-16s %6s %5s %9s %9s %9s %9s %8s" % ("fault", "trials", "viol", "off p50", "off p99",
                                                  "off max", "act max", "pulses±"))
    for k in KINDS:
        ts = [t for t in trials if t.kind == k]
        if not ts:
            continue
        off = [t.numbers["off_ms"] for t in ts if "off_ms" in t.numbers]
        act = [t.numbers["act_ms"] for t in ts if "act_ms" in t.numbers]
        gap = [abs(t.numbers["pulse_gap"]) for t in ts if "pulse_gap" in t.numbers]
        print("%-16s %6d %5d %9.2f %9.2f %9.2f %9.2f %8s" % (
            k, len(ts), sum(1 for t in ts if t.hard), percentile(off, 50), percentile(off, 99),
            max(off) if off else float("nan"), max(act) if act else float("nan"),
            max(gap) if gap else "-"))
    print("(ms; off: last pulse at the sample after the fault's onset (device faults) or after the "
          "daemon's abort stamp; act: onset to the daemon's first safe(); pulses±: record vs picker)")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--kinds", default="")
    ap.add_argument("--bench", action="store_true")
    a = ap.parse_args()
    kinds = [k for k in a.kinds.split(",") if k] or KINDS
    for k in kinds:
        if k not in KINDS:
            sys.exit("soak: --kinds: unknown kind %s (got %s)" % (k, a.kinds))
    rng = random.Random(a.seed)
    root = tempfile.mkdtemp(prefix="fesla-soak-")
    trials = []
    t0 = time.time()
    for n in range(a.trials):
        t = Trial(n, kinds[n % len(kinds)], random.Random(rng.getrandbits(64)), root)
        run_trial(t)
        trials.append(t)
        hard = [v for v, bound in t.violations if not bound or t.realtime]
        soft = [v for v, bound in t.violations if bound and not t.realtime]
        t.hard = hard
        line = "%5d %-16s at %.3f s  %s" % (n, t.kind, t.at, "; ".join(hard) if hard else "ok")
        if soft:
            line += "  (measured, not judged: %s)" % "; ".join(soft)
        if hard or not a.bench or n % 50 == 0:
            print(line, flush=True)
        if hard:
            print("  trial dir: %s\n  --- feslad log ---\n%s" % (t.dir, t.daemon_log[-3000:]), flush=True)
        else:
            shutil.rmtree(t.dir, ignore_errors=True)
    print("%d trials in %.0f s (seed %d)" % (len(trials), time.time() - t0, a.seed))
    table(trials)
    failed = [t for t in trials if t.hard]
    print("%d violations in %d trials" % (len(failed), len(trials)))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
