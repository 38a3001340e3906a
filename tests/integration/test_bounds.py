"""test_bounds — what fuzzing found, each checked on a real feslad --sim over its sockets.

Paths clients give never lead out of data_dir (a symlink inside it is not followed, and
nothing is created anywhere before every check has passed), never block the control thread (a
FIFO is refused, not opened) and never quote a file's contents back. Mistakes in a path are the
client's (invalid_argument naming `path`). Every reply stays bounded: a protocol that repeats
a large step, and a plan's samples, which come a page at a time.
"""
import json
import os
import time

from harness import Daemon, pattern, run_tests


def data_dir(d):
    p = os.path.join(d.dir, "data")
    os.makedirs(p, exist_ok=True)
    return p


def test_run_file_paths_stay_inside_data_dir():
    with Daemon() as d:
        root = data_dir(d)
        outside = os.path.join(d.dir, "outside")
        os.makedirs(outside)
        os.symlink(outside, os.path.join(root, "link"))
        os.symlink("/etc/passwd", os.path.join(root, "passwd.h5"))
        os.mkfifo(os.path.join(root, "fifo.h5"))
        os.makedirs(os.path.join(root, "adir.h5"))
        cases = [("link/deep/er/run", "symbolic link"), ("link/run", "symbolic link"),
                 ("passwd.h5", "symbolic link"), ("fifo.h5", "FIFO"), ("adir.h5", "directory"),
                 ("fifo.h5/x", "FIFO"), (outside + "/run", "inside data_dir"),
                 ("a/../../run", ". or .."), ("run\x01", "control characters"), ("dir/", "directory")]
        for path, why in cases:
            for dry in (False, True):
                if dry:  # a protocol's dry run checks the same path the same way
                    proto = {"protocol": 1, "name": "p", "steps": [
                        {"acquire": {"path": path, "frames": 1}}, {"wait": {"frames": 1}}]}
                    r = d.call("protocol.run", protocol=proto, dry_run=True)
                    e = r["error"]
                    assert e["code"] == "invalid_argument" and e["field"].endswith("path"), (path, r)
                else:
                    e = d.error("acquire.start", "invalid_argument", path=path, frames=1)
                    assert e["field"] == "path", (path, e)
                assert why in e["message"], (path, why, e)
        # the camera's own refusal names the argument, once
        e = d.error("acquire.start", "invalid_argument", path="b", frames=1, binning=3,
                    roi=[0, 0, 300, 300])
        assert e["field"] == "binning" and "camera: binning:" in e["message"], e
        assert "camera: camera:" not in e["message"], e
        # nothing was made outside, or through the link
        assert os.listdir(outside) == [], os.listdir(outside)
        assert d.ok("status")["state"] == "idle"
        # an ordinary nested path is made, and written
        r = d.ok("acquire.start", path="day1/embryo2/run", frames=2, interval_s=0.04, exposure_ms=5)
        assert r["path"] == os.path.join(os.path.realpath(root), "day1/embryo2/run.h5"), r
        end = time.time() + 30
        while d.ok("status")["state"] == "acquiring" and time.time() < end:
            time.sleep(0.05)
        assert os.path.isfile(r["path"])


def test_protocol_files_are_read_only_from_data_dir():
    with Daemon() as d:
        root = data_dir(d)
        os.symlink("/etc/passwd", os.path.join(root, "passwd.json"))
        os.mkfifo(os.path.join(root, "fifo.json"))
        with open(os.path.join(root, "secret.json"), "w") as f:
            f.write("topsecret-token and more\n")
        good = {"protocol": 1, "name": "mark", "steps": [{"mark": {"label": "x"}}]}
        with open(os.path.join(root, "good.json"), "w") as f:
            json.dump(good, f)
        for path, why in (("passwd.json", "symbolic link"), ("fifo.json", "FIFO"),
                          ("nothere.json", "no such file"), ("../x.json", ". or ..")):
            t0 = time.time()
            e = d.error("protocol.run", "invalid_argument", path=path, dry_run=True)
            assert e["field"] == "path" and why in e["message"], (path, e)
            assert "root" not in e["message"], e
        e = d.error("protocol.run", "invalid_argument", path="secret.json", dry_run=True)
        assert "topsecret" not in e["message"] and "line 1" in e["message"], e
        assert d.ok("protocol.run", path="good.json", dry_run=True)["timeline"]
        assert d.ok("status")["state"] == "idle"  # the FIFO was never opened: nothing waits


def test_a_protocol_reply_stays_bounded():
    with Daemon() as d:
        label = "L" * 10000
        proto = {"protocol": 1, "name": "big", "steps": [
            {"repeat": {"count": 10000, "steps": [{"mark": {"label": label}}]}}]}
        r = d.request("protocol.run", {"protocol": proto, "dry_run": True}, timeout=60)
        assert r["ok"], r
        tl = r["result"]["timeline"]
        assert len(json.dumps(r)) < 4 << 20, len(json.dumps(r))
        assert tl[-1]["kind"] == "truncated" and tl[-1]["steps_left"] == 10000 - (len(tl) - 1), tl[-1]
        assert "args" not in tl[0] and tl[0]["args_bytes"] > 10000, tl[0]
        deep = {"repeat": {"count": 10000, "steps": [{"repeat": {"count": 10000, "steps": [
            {"mark": {"label": "x"}}]}}]}}
        e = d.error("protocol.run", "invalid_argument", protocol={"protocol": 1, "name": "deep",
                                                                  "steps": [deep]}, dry_run=True)
        assert e["field"] == "protocol.steps" and "expand to more than" in e["message"], e
        assert d.ok("status")["state"] == "idle"


def test_plan_samples_come_a_page_at_a_time():
    with Daemon() as d:
        p = pattern("arc_front_Tm")
        whole = d.ok("plan", pattern=p, timeout=120)
        total = whole["samples"]
        pages, first = [], 0
        while first is not None:
            r = d.request("plan", {"pattern": p, "detail": "samples", "first": first,
                                   "count": 20000}, timeout=120)
            assert r["ok"] and len(json.dumps(r)) < 4 << 20, (first, len(json.dumps(r)))
            s = r["result"]["samples"]
            assert s["first"] == first and s["total"] == total, s
            assert len(s["cmd"]) == s["count"] == len(s["gate"]) == len(s["shutter"]), s["count"]
            pages.append(s)
            first = s["next"]
        assert sum(s["count"] for s in pages) == total
        assert "1" in "".join(s["gate"] for s in pages)  # the cut's gate-on samples are there
        e = d.error("plan", "invalid_argument", pattern=p, first=3)
        assert e["field"] == "first" and "detail" in e["message"], e
        e = d.error("plan", "invalid_argument", pattern=p, detail="samples", count=10 ** 6)
        assert e["field"] == "count", e


def test_the_plan_cache_is_bounded():
    with Daemon() as d:
        p = pattern("arc_front_Tm")
        for i in range(12):  # distinct plans, each cached for the cut that may follow
            p["radius"] = 4 + 0.25 * i
            p["tolerance_um"] = 0.2 + 0.01 * i
            d.ok("plan", pattern=p, timeout=120)
            pc = d.ok("status")["plan_cache"]
            assert 1 <= pc["plans"] <= pc["max_plans"], pc
            assert pc["samples"] <= pc["max_samples"] or pc["plans"] == 1, pc
        assert pc["plans"] == pc["max_plans"] or pc["samples"] > pc["max_samples"] / 2, pc


if __name__ == "__main__":
    run_tests([test_run_file_paths_stay_inside_data_dir, test_protocol_files_are_read_only_from_data_dir,
               test_a_protocol_reply_stays_bounded, test_plan_samples_come_a_page_at_a_time,
               test_the_plan_cache_is_bounded])
