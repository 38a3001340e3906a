"""test_cut — cuts on a real feslad --sim, and the safety supervisor under attack.

What a cut reports is checked against what the sim's picker actually delivered; aborts,
disarming, expired arming and injected driver faults (following error, a lost device, a
device that stops answering, a stuck shutter) must each leave the beam closed, with the state
`fault` where DESIGN §6 says so, until fault.clear.
"""
import os
import tempfile
import time

import numpy as np

from harness import Daemon, events, pattern, run_tests
from pulselog import PulseLog

ANCHOR = {"stage": [100, 100, 100]}
SERVO = 1 / 20000.0
GATE_DELAY = 5e-6


def sim_config(stage="", shutter="", gate="", safety="", camera=""):
    return ("[stage]\ndriver = sim\nworld = t\n%s\n[shutter]\ndriver = sim\nworld = t\n%s\n"
            "[gate]\ndriver = sim\nworld = t\n%s\n[camera]\ndriver = sim\nworld = t\n%s\n"
            "[safety]\n%s\n" % (stage, shutter, gate, camera, safety))


def test_cut_reports_what_was_cut():
    with Daemon() as d:
        sub = d.subscriber(("cut",))
        d.ok("arm", seconds=10)
        arc = pattern("arc_front_Tm")
        plan = d.ok("plan", pattern=arc, anchor=ANCHOR)
        r = d.ok("cut", pattern=arc, anchor=ANCHOR)
        assert r["status"] == "done", r
        # the reconstruction from the stage's trace agrees with the picker's own count
        assert r["pulses"] == r["pulses_counted"] and abs(r["pulses"] - plan["pulses"]) <= 2, r
        assert r["err_p99_um"] <= 0.2 and r["err_max_um"] <= 0.2 and r["coverage"] >= 0.999, r
        assert r["keep_out_hits"] == 0
        assert abs(r["duration_s"] - plan["duration_s"]) < 1e-9, (r["duration_s"], plan["duration_s"])
        assert r["planned"]["cached"] is True, r["planned"]
        assert r["t_end"] - r["t_start"] >= r["duration_s"] * 0.99, r
        evs = events(sub, timeout=3, until=lambda t, e: e.get("status") == "done")
        st = [e["status"] for _, e in evs]
        assert st == ["running", "done"], st
        assert evs[-1][1]["pulses"] == r["pulses"] and evs[-1][1]["cut_id"] == r["cut_id"]
        s = d.ok("status")
        assert s["state"] == "idle" and s["shutter"] == "closed", s
        assert s["last_cut"]["cut_id"] == r["cut_id"], s
        assert abs(s["stage_target"]["x"] - 100) < 1e-9, s  # back where it started


def test_keep_out_and_pixel_anchor():
    with Daemon() as d:
        d.ok("arm", seconds=10)
        r = d.ok("cut", pattern=pattern("plane_keep_out"), anchor=ANCHOR)
        assert r["status"] == "done" and r["keep_out_hits"] == 0 and r["pulses"] > 500, r
        c = d.ok("config.get")["calibration"]
        u, v = c["focus_pixel"]
        r = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor={"pixel": [u + 20, v - 10]})
        k = c["um_per_pixel"]
        assert abs(r["anchor"][0] - (100 - 20 * k)) < 1e-6 and abs(r["anchor"][1] - (100 + 10 * k)) < 1e-6, r
        assert r["status"] == "done" and r["err_p99_um"] <= 0.2, r


def start_long_cut(d):
    """A long cut, already cutting: planning (and verifying over the box) takes its own time,
    under load more, so wait for the cut to run rather than a fixed delay."""
    sub = d.subscriber(("cut",))
    time.sleep(0.1)  # the subscription reaches the daemon
    d.ok("arm", seconds=30)
    d.sock.send_json({"id": 999, "cmd": "cut",
                      "args": {"pattern": pattern("cylinder_open_y"), "anchor": ANCHOR}})
    events(sub, timeout=20, until=lambda t, e: e.get("status") == "running")
    time.sleep(0.15)


def cut_reply(d):
    while True:
        r = d.recv(timeout=20)
        if r.get("id") == 999:
            return r


def test_abort_closes_the_beam_within_a_servo_period():
    with Daemon() as d:
        start_long_cut(d)
        other = d.dealer()
        a = d.call("abort", sock=other)["result"]
        assert a["aborted"] is True, a
        r = cut_reply(d)["result"]
        assert r["status"] == "aborted" and "client" in r["reason"], r
        last, stop = r["last_pulse_monotonic_ns"], r["abort_monotonic_ns"]
        assert last <= stop + (SERVO + GATE_DELAY) * 1e9, (last - stop) * 1e-9
        # the record stops the picker at the abort's timestamp, the picker itself a few
        # microseconds later (when safe() reaches it): a pulse may fall in between, more if
        # the thread is preempted there, and then the record says how many
        gap = r["pulses_counted"] - r["pulses"]
        assert 100 < r["pulses"] < 8000 and gap >= 0 and r.get("pulses_difference", 0) == gap, r
        s = d.ok("status")
        assert s["shutter"] == "closed" and s["state"] == "idle" and s["fault"] is None, s


def test_disarm_mid_cut():
    with Daemon() as d:
        start_long_cut(d)
        d.call("disarm", sock=d.dealer())
        r = cut_reply(d)["result"]
        assert r["status"] == "aborted" and "disarm" in r["reason"], r
        assert r["last_pulse_monotonic_ns"] <= r["abort_monotonic_ns"] + (SERVO + GATE_DELAY) * 1e9
        assert d.ok("status")["shutter"] == "closed"


def test_arming_expires():
    with Daemon() as d:
        sub = d.subscriber(("state",))
        d.ok("arm", seconds=0.3)
        assert d.ok("status")["armed"] is True
        evs = events(sub, timeout=3, until=lambda t, e: e.get("reason") == "arming expired")
        assert evs and evs[-1][1]["armed"] is False, evs
        assert d.ok("status")["armed"] is False
        d.error("cut", "not_armed", pattern=pattern("arc_front_Tm"), anchor=ANCHOR)
        # arming that would end during the cut is refused before anything moves (a 2.7 s
        # plane; a loaded machine may take longer than the arming to plan it, which refuses
        # it as well, before anything moves)
        d.ok("arm", seconds=1.0)
        big = {"type": "plane", "normal": [0, 0, 1], "width": 40, "height": 40, "up": [0, 1, 0]}
        e = d.error("cut", "not_armed", pattern=big, anchor=ANCHOR)
        assert "arming ends" in e["message"] or "expired while the cut was being planned" in e["message"], e


def assert_fault_latched(d, word):
    end = time.time() + 2
    s = d.ok("status")
    while s["shutter"] == "open" and time.time() < end:  # the blade takes 1.5 ms to close
        time.sleep(0.01)
        s = d.ok("status")
    assert s["state"] == "fault" and s["fault"] and word in s["fault"]["message"], s
    assert s["shutter"] in ("closed", "unknown"), s
    assert s["armed"] is False, s
    for cmd, args in (("arm", {"seconds": 1}), ("stage.move", {"x": 101}),
                      ("cut", {"pattern": pattern("arc_front_Tm"), "anchor": ANCHOR})):
        d.error(cmd, "fault", **args)
    return s


def test_following_error_faults_and_latches():
    with Daemon(sim_config(stage="fault_following_at_s = 0.03\nfault_following_um = 3")) as d:
        sub = d.subscriber(("fault", "state"))
        d.ok("arm", seconds=10)
        r = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR)
        assert r["status"] in ("aborted", "failed"), r
        # the beam stopped at once: nothing reached the sample after the supervisor acted
        if "last_pulse_monotonic_ns" in r and "abort_monotonic_ns" in r:
            assert r["last_pulse_monotonic_ns"] <= r["abort_monotonic_ns"] + (SERVO + GATE_DELAY) * 1e9
        evs = events(sub, timeout=2, until=lambda t, e: t == "fault")
        assert any(t == "fault" and e["active"] for t, e in evs), evs
        assert_fault_latched(d, "cut 1")
        c = d.ok("fault.clear")
        assert c["cleared"] is True, c
        s = d.ok("status")
        assert s["state"] == "idle" and s["fault"] is None, s
        d.ok("arm", seconds=1)


def test_lost_stage_during_a_cut():
    # lost 1 s into the wave (counted from its start, so planning under load cannot move it)
    with Daemon(sim_config(stage="fault_from = wave\nfault_lost_after_s = 1")) as d:
        d.ok("arm", seconds=30)
        big = {"type": "plane", "normal": [1, 0, 0], "width": 60, "height": 40}  # about 2.5 s
        r = d.call("cut", pattern=big, anchor=ANCHOR, timeout=30)
        assert r["ok"], r
        r = r["result"]
        assert r["status"] == "failed" and "lost" in r["reason"], r
        s = assert_fault_latched(d, "lost")
        e = d.error("fault.clear", "fault")
        assert "still" in e["message"], e


def test_device_that_stops_answering():
    """A shutter that goes silent while the daemon is idle (2 s after a short cut's wave began,
    long after it ended) becomes a fault from the idle snapshots."""
    conf = sim_config(shutter="fault_from = wave\nfault_timeout_after_s = 2\ntimeout_ms = 100")
    with Daemon(conf) as d:
        d.ok("arm", seconds=30)
        assert d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR)["status"] == "done"
        end = time.time() + 30
        while time.time() < end and d.ok("status")["state"] != "fault":
            time.sleep(0.05)
        assert_fault_latched(d, "shutter")


def test_stuck_shutters():
    with Daemon(sim_config(shutter="fault_stuck = open")) as d:
        end = time.time() + 5
        while time.time() < end and d.ok("status")["state"] != "fault":
            time.sleep(0.05)
        s = d.ok("status")
        assert s["state"] == "fault" and "open although" in s["fault"]["message"], s
    with Daemon(sim_config(shutter="fault_stuck = closed")) as d:
        d.ok("arm", seconds=10)
        r = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR)
        assert r["status"] == "failed" and "did not open" in r["reason"], r
        assert r["pulses"] == 0 and r["pulses_counted"] == 0, r
        assert_fault_latched(d, "did not open")


def test_line_driven_shutter_is_armed_for_every_cut():
    """A shutter on the stage's shutter line (external = true) follows the line only while a
    cut has armed it: every cut delivers what it reports, and between cuts it stays shut."""
    with Daemon(sim_config(shutter="external = true")) as d:
        arc = pattern("arc_front_Tm")
        for _ in range(3):
            d.ok("arm", seconds=10)
            r = d.ok("cut", pattern=arc, anchor=ANCHOR)
            assert r["status"] == "done", r
            assert r["pulses"] == r["pulses_counted"] > 900, r  # the picker saw them through
            st = d.ok("status")
            assert st["shutter_state"] == "closed" and st["armed"] and st["fault"] is None, st
        d.ok("disarm")
        assert d.stop() == 0, d.text()


def test_dwell_guard_refuses_plans():
    with Daemon(sim_config(safety="dwell_speed_um_s = 20000\ndwell_ms = 2")) as d:
        d.ok("arm", seconds=10)
        e = d.error("cut", "invalid_argument", pattern=pattern("arc_front_Tm"), anchor=ANCHOR)
        assert "dwell" in e["message"] and e["field"] == "pattern", e
        assert d.ok("status")["state"] == "idle"


def test_sensor_noise_is_not_a_dwell():
    """The slowest legal motion (a cup's smallest rings, ~27 um/s near its pole) seen through a
    noisy position sensor (20 nm rms per axis and sample, where two single samples faked a
    dwell) is not a dwell: the guard judges the window's mean motion."""
    with Daemon(sim_config(stage="noise_um = 0.02\nfollowing_limit_um = 10")) as d:
        d.ok("arm", seconds=60)
        for _ in range(2):
            r = d.ok("cut", pattern=pattern("cup_open_posterior"), anchor=ANCHOR, timeout=60)
            assert r["status"] == "done", r


def test_a_link_too_slow_for_the_watchdog_is_refused():
    """A shutter whose every call takes 12 ms (an SC10 at 9600 baud takes about 13) would trip
    the 15 ms watchdog mid-cut, beam on: the cut is refused before anything moves, naming the
    device and the setting. A 2 ms link cuts."""
    with Daemon(sim_config(shutter="latency_ms = 12")) as d:
        d.ok("arm", seconds=30)
        r = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR, timeout=30)
        assert r["status"] == "failed" and r["pulses"] == 0, r
        assert "shutter" in r["reason"] and "device_timeout_ms = 15" in r["reason"], r
        s = d.ok("status")
        assert s["state"] != "fault" and s["armed"], s
    with Daemon(sim_config(shutter="latency_ms = 2")) as d:
        d.ok("arm", seconds=30)
        r = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR, timeout=30)
        assert r["status"] == "done", r


def realtime(d):
    """Both the executor and its watchdog run SCHED_FIFO: only then is a reaction time a
    promise that load cannot break (as root, in CI)."""
    return "motion thread: SCHED_FIFO priority" in d.text() and "watchdog thread: SCHED_FIFO" not in d.text()


def test_every_device_is_watched_during_a_cut():
    """Each device lost or silent 0.12 s into a cut: the beam goes off by the other paths, the
    cut fails with the fault, status names the device, and every pulse the picker delivered is
    in the cut's record (the picker's count, or the reconstruction where the picker is the one
    that failed). Judged from the picker's own log."""
    for dev in ("gate", "shutter", "stage"):
        for cause in ("lost", "timeout"):
            log = os.path.join(tempfile.mkdtemp(prefix="fesla-pulses-"), "pulses")
            opt = {dev: "fault_from = wave\nfault_%s_after_s = 0.12" % cause}
            opt["gate"] = opt.get("gate", "") + "\npulse_log = " + log
            with Daemon(sim_config(**opt)) as d:
                d.ok("arm", seconds=30)
                r = d.ok("cut", pattern=pattern("cylinder_open_y"), anchor=ANCHOR, timeout=30)
                what = (dev, cause, r)
                assert r["status"] == "failed" and dev in r["reason"], what
                assert cause in r["reason"] or (cause == "lost" and "lost" in r["reason"]), what
                s = d.ok("status")
                assert s["state"] == "fault" and dev in s["fault"]["message"], (what, s)
                h = s["health"]
                assert set(h) >= {"stage", "shutter", "picker"}, h
                assert h["picker" if dev == "gate" else dev]["ok"] is False, h
                e = d.error("fault.clear", "fault")  # a device that is gone stays a fault
                assert "still" in e["message"], e
                rt = realtime(d)
            p = PulseLog(log)
            onset = p.onset()
            assert onset and p.delivered and p.delivered[0] < onset, (what, p.faults)
            late = (p.last_delivered() - onset) * 1e-6
            print("%s %s: beam off %.2f ms after the fault" % (dev, cause, late))
            if rt:  # 15 ms device timeout, then 5 ms
                assert late <= (0 if cause == "lost" else 15) + 5 + 2, what
            counted = r.get("pulses_counted", r["pulses"])
            assert abs(counted - len(p.delivered)) <= 1, (what, len(p.delivered))
            if counted != r["pulses"]:
                assert r["pulses_difference"] == counted - r["pulses"] and "pulses_note" in r, r


def test_fault_clear_retests_the_shutter():
    """A blade stuck closed fails the cut; fault.clear moves the blade and keeps the fault."""
    with Daemon(sim_config(shutter="fault_stuck = closed")) as d:
        d.ok("arm", seconds=10)
        r = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR)
        assert r["status"] == "failed" and "did not open" in r["reason"], r
        e = d.error("fault.clear", "fault")
        assert "does not open" in e["message"], e
        assert d.ok("status")["state"] == "fault"


def cut_rows(path, crashed=False):
    import subprocess
    import h5py
    if crashed:  # a SWMR file left open by a killed writer
        subprocess.run(["h5clear", "-s", path], capture_output=True)
    with h5py.File(path, "r") as f:
        cuts = [(int(r["id"]), r["status"].decode(), int(r["pulses"]), r["reason"].decode())
                for r in f["cuts"][:]]
        log = f["trace_log"][:]
        traces = {k: f["traces"][k][:] for k in f["traces"]}
    return cuts, log, traces


def test_a_running_cut_is_in_the_file():
    """The cut's row is in the run file from its start: a cut running when the file closes
    (acquire.stop, the camera lost) or when the daemon is killed is there, `interrupted`, with
    its trace so far; a cut that ends has one row, updated, and its whole trace once."""
    arc = pattern("cylinder_open_y")
    for how in ("done", "stop", "camera", "kill"):
        cam = "fault_from = wave\nfault_lost_after_s = 0.3" if how == "camera" else ""
        d = Daemon(sim_config(camera=cam))
        try:
            a = d.ok("acquire.start", path=how + ".h5", frames=2000, interval_s=0.02,
                     exposure_ms=5, roi=[0, 0, 64, 64])
            d.ok("arm", seconds=30)
            if how == "done":
                r = d.ok("cut", pattern=arc, anchor=ANCHOR, timeout=30)
                d.ok("acquire.stop")
            else:
                d.ok("cut", pattern=arc, anchor=ANCHOR, wait=False)
                end = time.time() + 10  # until the wave has run a while (not a wall-time bound)
                while time.time() < end and not d.ok("status")["health"]["picker"]["delivered"]:
                    time.sleep(0.01)
                time.sleep(0.25)
                if how == "stop":
                    d.ok("acquire.stop", timeout=20)
                elif how == "camera":
                    while time.time() < end and d.ok("status")["acquisition"] is not None:
                        time.sleep(0.02)
                else:
                    d.proc.kill()
                    d.proc.wait()
        finally:
            d.stop()
        cuts, log, traces = cut_rows(a["path"], crashed=how == "kill")
        assert len(cuts) == 1 and cuts[0][0] == 1, (how, cuts)
        mine = log[log[:, 0] == 1]
        if how == "done":
            assert cuts[0][1] == "done" and cuts[0][2] == r["pulses"], (cuts, r)
            n = r["planned"]["samples"]
            assert len(mine) == len(traces["1"]) == n, (len(mine), len(traces["1"]), n)
            assert (traces["1"] == mine[:, 1:]).all()
        else:
            assert cuts[0][1] == "interrupted" and "record ends here" in cuts[0][3], (how, cuts)
            assert 0 < len(mine) and cuts[0][2] > 0, (how, len(mine), cuts)
            t = mine[:, 1]
            assert (abs(t - t[0] - np.arange(len(t)) / 20000.0) < 1e-9).all(), how  # no gap


def test_a_cut_short_of_its_coverage_is_incomplete():
    """A stage pushed 1.5 um off its path 0.1 s into the cut (inside max_deviation_um, and a
    tolerance opened to 5 um so nothing aborts it) runs to its end, but the coverage measured
    from its trace falls short: the cut is incomplete, not done, in the reply and the file."""
    conf = sim_config(stage="fault_following_at_s = 0.1\nfault_following_um = 1.5",
                      safety="following_tolerance_um = 5")
    with Daemon(conf) as d:
        a = d.ok("acquire.start", path="short.h5", frames=2000, interval_s=0.02, exposure_ms=5,
                 roi=[0, 0, 64, 64])
        d.ok("arm", seconds=10)
        r = d.ok("cut", pattern=pattern("cylinder_open_y"), anchor=ANCHOR, timeout=30)
        assert r["status"] == "incomplete" and r["coverage"] < 0.999, r
        assert "coverage" in r["reason"] and r["duration_s"] == r["planned"]["duration_s"], r
        assert d.ok("status")["last_cut"]["status"] == "incomplete"
        d.ok("acquire.stop")
    cuts, _, _ = cut_rows(a["path"])
    assert cuts[0][1] == "incomplete", cuts


if __name__ == "__main__":
    run_tests([test_cut_reports_what_was_cut, test_keep_out_and_pixel_anchor,
               test_abort_closes_the_beam_within_a_servo_period, test_disarm_mid_cut,
               test_arming_expires, test_following_error_faults_and_latches,
               test_lost_stage_during_a_cut, test_device_that_stops_answering, test_stuck_shutters,
               test_line_driven_shutter_is_armed_for_every_cut, test_dwell_guard_refuses_plans, test_sensor_noise_is_not_a_dwell,
               test_a_link_too_slow_for_the_watchdog_is_refused,
               test_every_device_is_watched_during_a_cut, test_fault_clear_retests_the_shutter,
               test_a_running_cut_is_in_the_file, test_a_cut_short_of_its_coverage_is_incomplete])
