"""test_protocol — protocols run by a real feslad (DESIGN §9): validated and planned before the
first step (an error names the step), dry-run timelines, repeats, waits on time, frames and
events, marks in the run file, and an abort that stops the cut and closes the file."""
import time

import h5py

from harness import Daemon, events, pattern, run_tests

A = {"stage": [100, 100, 100]}


def doc(*steps, name="t"):
    return {"protocol": 1, "name": name, "steps": list(steps)}


def test_validation_names_the_step():
    with Daemon() as d:
        bad_cut = {"cut": {"pattern": dict(pattern("arc_front_Tm"), span_deg=400), "anchor": A}}
        e = d.error("protocol.run", "invalid_argument",
                    protocol=doc({"wait": {"seconds": 0.1}}, {"repeat": {"count": 2, "steps": [bad_cut]}}))
        assert e["field"] == "steps[1].repeat.steps[0].cut.pattern.span_deg", e
        e = d.error("protocol.run", "invalid_argument", protocol=doc({"wait": {"frames": 3}}))
        assert "nothing acquires" in e["message"] and e["field"] == "steps[0]", e
        e = d.error("protocol.run", "invalid_argument", protocol=doc({"wait": {"seconds": -1}}))
        assert e["field"] == "steps[0].wait", e
        e = d.error("protocol.run", "invalid_argument", protocol={"protocol": 2, "name": "x", "steps": []})
        assert e["field"] == "protocol.protocol", e
        e = d.error("protocol.run", "invalid_argument",
                    protocol=doc({"move": {"x": 5000}}))
        assert e["field"] == "steps[0].move.x", e
        assert d.ok("status")["state"] == "idle"  # nothing ran
        e = d.error("protocol.run", "device_error", timeout=30, wait=True,
                    protocol=doc({"wait": {"event": "cut", "timeout_s": 0.3}}))
        assert "did not come in time" in e["message"], e


def test_repeat_waits_and_marks():
    with Daemon() as d:
        sub = d.subscriber(("protocol",))
        p = doc({"acquire": {"path": "rep", "interval_s": 0.04, "exposure_ms": 5, "roi": [0, 0, 128, 128]}},
                {"repeat": {"count": 2, "steps": [
                    {"wait": {"frames": 5}},
                    {"mark": {"label": "before"}},
                    {"cut": {"pattern": pattern("arc_front_Tm"), "anchor": A}},
                    {"wait": {"event": "acquire", "match": {"state": "running"}, "timeout_s": 10}},
                    {"wait": {"seconds": 0.1}}]}},
                {"stop": {}})
        dry = d.ok("protocol.run", protocol=p, dry_run=True)
        kinds = [s["kind"] for s in dry["timeline"]]
        assert kinds.count("cut") == 2 and kinds[0] == "acquire" and kinds[-1] == "stop", kinds
        assert d.ok("status")["acquisition"] is None  # a dry run starts nothing
        t0 = time.time()
        r = d.ok("protocol.run", protocol=p, wait=True, timeout=120)
        assert r["state"] == "done" and [c["status"] for c in r["cuts"]] == ["done", "done"], r
        evs = [e for t, e in events(sub, timeout=1)]
        marks = [e for e in evs if e["state"] == "mark"]
        assert len(marks) == 2 and marks[0]["label"] == "before", marks
        assert evs[0]["state"] == "started" and evs[-1]["state"] == "done", evs[-1]
        path = r["acquisitions"][0]
        with h5py.File(path, "r") as f:
            assert f["cuts"].shape[0] == 2
            labels = [e for e in f["events"]["json"] if b'"label":"before"' in e]
            assert len(labels) == 2, labels
        assert time.time() - t0 < 60


def test_abort_stops_cut_and_run():
    with Daemon() as d:
        p = doc({"acquire": {"path": "ab", "interval_s": 0.04, "exposure_ms": 5, "roi": [0, 0, 128, 128]}},
                {"wait": {"frames": 3}},
                {"cut": {"pattern": pattern("cylinder_open_y"), "anchor": A}},
                {"wait": {"seconds": 30}})
        sub = d.subscriber(("protocol", "cut"))
        r = d.ok("protocol.run", protocol=p)
        assert r["state"] == "running"
        events(sub, timeout=10, until=lambda t, e: t == "cut" and e.get("status") == "running")
        a = d.ok("protocol.abort")
        assert a["aborted"] is True
        evs = events(sub, timeout=5, until=lambda t, e: t == "cut" and e.get("status") == "aborted")
        assert evs and evs[-1][1]["status"] == "aborted", evs[-3:]
        end = time.time() + 10
        while d.ok("status")["acquisition"] is not None and time.time() < end:
            time.sleep(0.05)
        s = d.ok("status")
        assert s["protocol"] is None and s["acquisition"] is None and not s["armed"], s
        assert s["shutter"] == "closed"
        assert d.ok("protocol.abort")["aborted"] is False


if __name__ == "__main__":
    run_tests([test_validation_names_the_step, test_repeat_waits_and_marks, test_abort_stops_cut_and_run])
