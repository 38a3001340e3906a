"""demo_cut.py — start feslad --sim, cut the Figure 1E arc, and say what happened.

A stand-in for the feslactl-driven demo of the clients issue: it talks to the daemon's real
ZeroMQ API (DESIGN §7), previews the cut with `plan`, arms, cuts, and prints the daemon's
account of the cut, measured from the stage's recorded trace.
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import zmq

feslad, pattern_path = sys.argv[1], sys.argv[2]
tmp = tempfile.mkdtemp(prefix="fesla-demo-")
cmd_ep, ev_ep = "ipc://%s/command" % tmp, "ipc://%s/events" % tmp
log = open(os.path.join(tmp, "feslad.log"), "w")
proc = subprocess.Popen([feslad, "--sim", "--command", cmd_ep, "--events", ev_ep,
                         "--data-dir", os.path.join(tmp, "data")], stdout=log, stderr=log)
ctx = zmq.Context()
sock = ctx.socket(zmq.DEALER)
sock.setsockopt(zmq.LINGER, 0)
sock.connect(cmd_ep)
n = 0


def call(cmd, **args):
    global n
    n += 1
    sock.send_json({"id": n, "cmd": cmd, "args": args})
    while True:
        if not sock.poll(30000):
            raise SystemExit("feslad did not answer; see " + log.name)
        r = sock.recv_json()
        if r["id"] == n:
            if not r["ok"]:
                raise SystemExit("%s: %s" % (cmd, r["error"]["message"]))
            return r["result"]


try:
    for _ in range(200):
        try:
            n += 1
            sock.send_json({"id": n, "cmd": "hello"})
            if sock.poll(200):
                sock.recv_json()
                break
        except zmq.ZMQError:
            time.sleep(0.05)
    pattern = json.load(open(pattern_path))
    anchor = {"stage": [100, 100, 100]}
    print("\nfeslad --sim: cutting %s around the posterior centrosome" % os.path.basename(pattern_path))
    p = call("plan", pattern=pattern, anchor=anchor)
    print("  planned : %.1f ms, %d pulses, predicted p99 %.3f um, coverage %.2f %% (%s/%s)" % (
        p["duration_s"] * 1e3, p["pulses"], p["predicted"]["err_p99_um"],
        100 * p["predicted"]["coverage"], p["raster"], p["shaper"]))
    call("arm", seconds=5)
    r = call("cut", pattern=pattern, anchor=anchor)
    print("  cut %d   : %s in %.1f ms, %d pulses delivered (the picker counted %d)" % (
        r["cut_id"], r["status"], r["duration_s"] * 1e3, r["pulses"], r.get("pulses_counted", -1)))
    print("  measured: p99 %.3f um, max %.3f um from the surface, coverage %.2f %%, "
          "trigger latency %.2f ms" % (r["err_p99_um"], r["err_max_um"], 100 * r["coverage"],
                                       r["latency_ms"]))
    s = call("status")
    print("  after   : state %s, armed %s, shutter %s, stage at (%.3f, %.3f, %.3f) um" % (
        s["state"], s["armed"], s["shutter"], s["stage"]["x"], s["stage"]["y"], s["stage"]["z"]))
    call("disarm")
finally:
    proc.send_signal(signal.SIGTERM)
    proc.wait(20)
    ctx.destroy(linger=0)
    print("  feslad stopped (exit %d); its log: %s" % (proc.returncode, log.name))
