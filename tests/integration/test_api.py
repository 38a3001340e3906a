"""test_api — the ZeroMQ API v1 of a real feslad --sim, driven over its real sockets.

Every command, every error code, hostile input (garbage, 400 KB, wrong framing, unknown
members), REQ and DEALER clients, the event stream's seq and t, a subscriber that never reads,
and 20 clients at once. Each test starts its own daemon on temporary ipc:// endpoints and
checks that it shuts down cleanly (exit 0) afterwards.
"""
import json
import os
import threading
import time

import zmq

from harness import Daemon, events, pattern, run_tests

ARC = pattern("arc_front_Tm")


def test_hello_status_config():
    with Daemon() as d:
        h = d.ok("hello")
        assert h["server"] == "feslad" and h["api"] == 1 and h["role"] == "operator", h
        assert h["auth"] == "none" and h["devices"]["stage"] == "sim", h
        s = d.ok("status")
        for key in ("state", "armed", "shutter", "stage", "acquisition", "fault"):
            assert key in s, (key, s)
        assert s["state"] == "idle" and s["armed"] is False and s["shutter"] == "closed", s
        assert s["acquisition"] is None and s["fault"] is None, s
        assert abs(s["stage"]["x"] - s["stage_target"]["x"]) < 0.05, s
        c = d.ok("config.get")
        assert c["config"]["stage"]["driver"] == "sim", c
        assert c["instrument"]["servo_rate_hz"] == 20000 and c["instrument"]["rep_rate_hz"] == 16000, c
        assert c["calibration"]["um_per_pixel"] > 0, c


def test_every_error_code():
    with Daemon() as d:
        d.sock.send(b"{not json")
        r = d.recv()
        assert r["ok"] is False and r["error"]["code"] == "bad_request", r
        assert "not JSON" in r["error"]["message"], r
        d.sock.send(b"[1, 2]")
        assert d.recv()["error"]["code"] == "bad_request"
        d.sock.send_json({"id": 7})
        r = d.recv()
        assert r["error"]["code"] == "bad_request" and r["error"]["field"] == "cmd" and r["id"] == 7, r
        d.sock.send_json({"id": 8, "cmd": "status", "argz": {}})
        r = d.recv()
        assert r["error"]["code"] == "bad_request" and r["error"]["field"] == "argz", r
        e = d.error("teleport", "unknown_command")
        assert "teleport" in e["message"] and "status" in e["message"], e
        e = d.error("arm", "invalid_argument", seconds="soon")
        assert e["field"] == "seconds" and '"soon"' in e["message"], e
        e = d.error("arm", "invalid_argument", seconds=-1)
        assert e["field"] == "seconds" and "-1" in e["message"], e
        e = d.error("arm", "invalid_argument", seconds=1, extra=1)
        assert e["field"] == "extra", e
        e = d.error("stage.move", "invalid_argument", x=1e6)
        assert e["field"] == "x" and "1000000" in e["message"], e
        e = d.error("cut", "not_armed", pattern=ARC, anchor={"stage": [100, 100, 100]})
        e = d.error("plan", "invalid_argument", pattern=dict(ARC, radius=-2))
        assert e["field"] == "pattern.radius" and "-2" in e["message"], e
        e = d.error("plan", "invalid_argument", pattern=ARC, anchor={"stage": [1, 2]})
        assert e["field"] == "anchor.stage", e
        e = d.error("plan", "invalid_argument", pattern=ARC, anchor={"pixel": [-5, 3]})
        assert e["field"] == "anchor.pixel", e
        # unplannable: half of this plane lies beyond the stage's z range; partial on request
        half_out = {"type": "plane", "center": [0, 0, -100], "normal": [1, 0, 0],
                    "width": 6, "height": 6, "up": [0, 1, 0]}
        at = {"stage": [100, 100, 100]}
        e = d.error("plan", "unplannable", pattern=half_out, anchor=at)
        assert e["field"] == "pattern" and "stage range" in e["message"], e
        e = d.error("plan", "invalid_argument", pattern=half_out, anchor=at, allow_partial=1)
        assert e["field"] == "allow_partial", e
        r = d.ok("plan", pattern=half_out, anchor=at, allow_partial=True)
        assert r["outcome"] == "partial" and r["box_coverage"] < 0.9, r
        assert r["box"]["worst"] == r["box_coverage"] and len(r["box"]["parts"]) == 1, r
        r = d.ok("plan", pattern=ARC, anchor=at)
        assert r["outcome"] == "complete" and r["box_coverage"] >= 0.995, r
        # busy: a second cut while the first one runs
        d.ok("arm", seconds=30)
        e = d.error("cut", "unplannable", pattern=half_out, anchor=at)
        assert e["field"] == "pattern", e
        d.sock.send_json({"id": 100, "cmd": "cut",
                          "args": {"pattern": pattern("cylinder_open_y"), "anchor": {"stage": [100, 100, 100]}}})
        time.sleep(0.1)
        e = d.error("cut", "busy", pattern=ARC, anchor={"stage": [100, 100, 100]})
        e = d.error("stage.move", "busy", x=101)
        r = d.recv(timeout=20)
        assert r["id"] == 100 and r["result"]["status"] == "done", r
        # fault: see test_cut.py (injected driver faults); internal and not_permitted: auth tests


def test_hostile_messages():
    with Daemon() as d:
        # past max_request_bytes (256 KiB) and within twice it, where libzmq drops the peer
        big = b'{"id": 1, "cmd": "status", "args": {"x": "' + b"a" * 400000 + b'"}}'
        d.sock.send(big)
        r = d.recv()
        assert r["error"]["code"] == "bad_request" and "exceeds" in r["error"]["message"], r
        d.sock.send(os.urandom(400000))
        assert d.recv()["error"]["code"] == "bad_request"
        for junk in (b"", b"\x00\xff\xfe", b'{"cmd": "status", "id": "\\ud800"}', b"{" * 100000,
                     b'"just a string"', b"null"):
            d.sock.send(junk)
            r = d.recv()
            assert r["ok"] is False and r["error"]["code"] == "bad_request", (junk[:20], r)
        d.sock.send_multipart([b'{"cmd": "status"}', b'{"cmd": "status"}'])
        r = d.recv()
        assert r["error"]["code"] == "bad_request" and "frames" in r["error"]["message"], r
        # the loop is still responsive
        t0 = time.time()
        d.ok("status")
        assert time.time() - t0 < 2


def test_req_and_dealer_clients():
    with Daemon() as d:
        req = d.ctx.socket(zmq.REQ)
        req.setsockopt(zmq.LINGER, 0)
        req.connect(d.command)
        for i in range(3):
            req.send_json({"id": "req-%d" % i, "cmd": "hello"})
            assert req.poll(5000)
            r = req.recv_json()
            assert r["id"] == "req-%d" % i and r["ok"], r
        # ids of any JSON type come back unchanged; no id means null
        for ident in ({"a": [1, 2]}, 3.5, None, "x"):
            d.sock.send_json({"id": ident, "cmd": "hello"})
            assert d.recv()["id"] == ident
        d.sock.send_json({"cmd": "hello"})
        assert d.recv()["id"] is None


def test_events_seq_and_t():
    with Daemon() as d:
        sub = d.subscriber()
        d.ok("arm", seconds=5)
        d.ok("disarm")
        evs = events(sub, timeout=3, until=lambda t, e: t == "state" and e.get("reason") == "disarmed")
        assert evs, "no events"
        seqs = [e["seq"] for _, e in evs]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs), seqs
        now = time.time()
        for topic, e in evs:
            assert topic in ("state", "cut", "acquire", "frame", "protocol", "fault", "log"), topic
            assert abs(e["t"] - now) < 30, e
        states = [e for t, e in evs if t == "state"]
        assert any(e["armed"] for e in states) and states[-1]["armed"] is False, states


def test_slow_subscriber_blocks_nothing():
    with Daemon() as d:
        lazy = d.subscriber()  # never reads
        lazy.setsockopt(zmq.RCVHWM, 10)
        t0 = time.time()
        for i in range(300):
            d.ok("arm", seconds=5)
            d.ok("disarm")
        dt = time.time() - t0
        assert dt < 30, dt
        lat = []
        for i in range(50):
            t = time.time()
            d.ok("status")
            lat.append(time.time() - t)
        lat.sort()
        assert lat[-1] < 1.0, lat[-5:]


def test_twenty_clients_at_once():
    with Daemon() as d:
        errors = []

        def client(k):
            try:
                s = d.dealer()
                for i in range(40):
                    s.send_json({"id": [k, i], "cmd": "status"})
                    if not s.poll(10000):
                        errors.append((k, i, "timeout"))
                        return
                    r = json.loads(s.recv())
                    if r["id"] != [k, i] or not r["ok"]:
                        errors.append((k, i, r))
                s.close()
            except Exception as e:  # noqa
                errors.append((k, repr(e)))

        th = [threading.Thread(target=client, args=(k,)) for k in range(20)]
        for t in th:
            t.start()
        for t in th:
            t.join()
        assert not errors, errors[:5]


def test_status_in_a_burst_says_what_is_true():
    """Requests sent together are served in one turn of the loop, where a status may be sent
    again as it was: never across a command that changed something (arm, disarm), and each
    reply has its own id."""
    with Daemon() as d:
        for rnd in range(20):
            ids = []
            for k, (cmd, args) in enumerate([("status", {}), ("status", {}), ("arm", {"seconds": 30}),
                                             ("status", {}), ("status", {}), ("disarm", {}),
                                             ("status", {}), ("arm", {"seconds": 30}), ("status", {})]):
                ids.append(1000 * rnd + k)
                d.sock.send_json({"id": ids[-1], "cmd": cmd, "args": args})
            got = {}
            while len(got) < len(ids):
                r = d.recv(timeout=20)
                got[r["id"]] = r
            assert all(got[i]["ok"] for i in ids), got
            armed = [got[ids[k]]["result"]["armed"] for k in (0, 1, 3, 4, 6, 8)]
            assert armed == [rnd > 0, rnd > 0, True, True, False, True], (rnd, armed)
        d.ok("disarm")


def test_plan_dry_run():
    with Daemon() as d:
        r = d.ok("plan", pattern=ARC, anchor={"stage": [100, 100, 100]}, detail=True)
        for key in ("duration_s", "pulses", "predicted", "samples", "raster", "shaper", "path",
                    "pulse_positions"):
            assert key in r, key
        assert r["predicted"]["err_p99_um"] <= 0.2 and r["predicted"]["coverage"] >= 0.999, r["predicted"]
        assert r["duration_s"] < 0.2 and r["cached"] is False, r
        # the daemon's reconstruction from the predicted motion agrees with the planner's own
        assert abs(len(r["pulse_positions"]) - r["pulses"]) <= 2, (len(r["pulse_positions"]), r["pulses"])
        assert len(r["path"]) > 100 and all(len(p) == 4 for p in r["path"])
        again = d.ok("plan", pattern=ARC, anchor={"stage": [100, 100, 100]})
        assert again["cached"] is True and again["samples"] == r["samples"], again
        # the default anchor is the stage's setpoint now
        here = d.ok("plan", pattern=ARC)
        assert here["anchor"] == [100.0, 100.0, 100.0], here["anchor"]
        # a pixel anchor goes through the calibration: the sensor's centre is the focus
        c = d.ok("config.get")["calibration"]
        u, v = c["focus_pixel"]
        px = d.ok("plan", pattern=ARC, anchor={"pixel": [u + 10, v]})
        assert abs(px["anchor"][0] - (100 - 10 * c["um_per_pixel"])) < 1e-9, px["anchor"]


def test_stage_move():
    with Daemon() as d:
        r = d.ok("stage.move", x=103.5, z=98)
        assert r["settled"] is True and r["target"] == [103.5, 100.0, 98.0], r
        for _ in range(4):  # settled means it stays there, not that it passed through
            s = d.ok("status")
            assert abs(s["stage"]["x"] - 103.5) < 0.05 and abs(s["stage"]["z"] - 98) < 0.05, s
            time.sleep(0.025)
        e = d.error("stage.move", "invalid_argument")
        assert "at least one" in e["message"], e


def test_sigterm_exits_zero_and_safe():
    d = Daemon()
    sub = d.subscriber(("cut",))
    time.sleep(0.1)  # the subscription reaches the daemon
    d.ok("arm", seconds=30)
    d.sock.send_json({"id": 1, "cmd": "cut", "args": {"pattern": pattern("cylinder_open_y"),
                                                     "anchor": {"stage": [100, 100, 100]}}})
    # stopped mid-cut: once it runs (planning, verified over the box, takes its own time)
    events(sub, timeout=20, until=lambda t, e: e.get("status") == "running")
    time.sleep(0.1)
    rc = d.stop()
    log = d.text()
    assert rc == 0, (rc, log)
    assert "cut 1 aborted" in log and "the daemon is stopping" in log and "stopped" in log, log


if __name__ == "__main__":
    run_tests([test_hello_status_config, test_every_error_code, test_hostile_messages,
               test_req_and_dealer_clients, test_events_seq_and_t, test_slow_subscriber_blocks_nothing,
               test_twenty_clients_at_once, test_status_in_a_burst_says_what_is_true, test_plan_dry_run, test_stage_move,
               test_sigterm_exits_zero_and_safe])
