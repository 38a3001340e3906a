"""test_hw_cut — feslad on the real drivers: pi-gcs against the E-727 emulator (pseudo-terminal
and loopback TCP), sc10 and uniblitz against the shutter emulator, the sim camera.

A cut through the real wire protocols must match the same cut on `feslad --sim` within the
tolerance, and the emulators' own records (the pulses the picker behind OUT1 passed, the shutter
commands in order) must agree with what the daemon reports. A controller that garbles, stops
answering, reports a GCS error or vanishes mid-cut must become a fault with the beam safe: the
shutter emulator's record ends closed.
"""
import os
import signal
import re
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "integration"))
from harness import Daemon, events, pattern, run_tests  # noqa: E402

GCS_EMU = os.environ.get("GCS_EMU", "gcs-emu")
ARV_FAKE = os.environ.get("ARV_FAKE", "")  # set when the aravis module is built
SHUTTER_EMU = os.environ.get("SHUTTER_EMU", "shutter-emu")
ANCHOR = {"stage": [100, 100, 100]}


def realtime():
    """A device answers in its own time, whatever else the host does: the emulators run
    SCHED_FIFO when permitted (below feslad's motion thread), so a busy machine does not make
    a controller look silent to the daemon's 20 ms watch during a cut."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
    except (PermissionError, OSError):
        pass


class Emu:
    """An emulator process: its device (a pty path or a TCP port) and its log."""

    def __init__(self, exe, *args):
        fd, self.log = tempfile.mkstemp(prefix="emu-", suffix=".log")
        os.close(fd)
        self.proc = subprocess.Popen([exe, "--log", self.log] + list(args), stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, preexec_fn=realtime)
        line = self.proc.stdout.readline().split()
        assert len(line) == 2 and line[0] in ("PTY", "TCP"), (exe, args, line)
        self.kind, self.where = line

    def lines(self):
        with open(self.log) as f:
            return f.read().split("\n")

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        self.proc.stdout.close()
        os.unlink(self.log)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def pi_link(gcs):
    if gcs.kind == "PTY":
        return "transport = serial\ndevice = %s\ntimeout_ms = 300\n" % gcs.where
    return "transport = tcp\nhost = 127.0.0.1\nport = %s\ntimeout_ms = 300\n" % gcs.where


def hw_config(gcs, shutter, shutter_driver="sc10", extra=""):
    return ("[stage]\ndriver = pi-gcs\n%s\n[gate]\ndriver = pi-gcs\n%s\n"
            "[shutter]\ndriver = %s\ndevice = %s\n%s\n[camera]\ndriver = sim\n"
            % (pi_link(gcs), pi_link(gcs), shutter_driver, shutter.where, extra))


def waves(gcs):
    """The emulator's record of finished waves: dicts of samples, gated, pulses, stopped."""
    out = []
    for line in gcs.lines():
        if line.startswith("wave "):
            out.append({k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", line)})
    return out


def shutter_events(sh, settle=0.1):
    """What the shutter did (enables, blade opens and closes), commands left out; the blade
    gets `settle` seconds to finish a move before the record is read."""
    time.sleep(settle)
    ev = [line.split(" ", 1)[1] for line in sh.lines() if " " in line]
    return [e for e in ev if not e.startswith("command")]


def blade_closed(ev):
    """The blade's last move was a close (or it never opened), and so was the last command."""
    blade = [e for e in ev if e.split()[0] in ("open", "close")]
    enables = [e for e in ev if e.startswith("enable")]
    return (not blade or blade[-1].startswith("close")) and (not enables or enables[-1] == "enable 0")


def sim_reference(arc):
    with Daemon() as d:
        d.ok("arm", seconds=10)
        return d.ok("cut", pattern=arc, anchor=ANCHOR, timeout=60)


def check_cut_matches(gcs, sh, shutter_driver, opened, closed):
    arc = pattern("arc_front_Tm")
    ref = sim_reference(arc)
    with Daemon(hw_config(gcs, sh, shutter_driver)) as d:
        st = d.ok("status")
        assert st["state"] == "idle", st
        d.ok("arm", seconds=10)
        r = d.ok("cut", pattern=arc, anchor=ANCHOR, timeout=60)
        assert r["status"] == "done", r
        # the same plan on both: the same gated pulses, within what servo jitter can move
        assert abs(r["pulses"] - ref["pulses"]) <= max(2, ref["pulses"] // 100), (r, ref)
        assert r["err_p99_um"] <= 0.2, r
        assert r["coverage"] >= 0.999, r
        # what the emulated picker behind OUT1 passed, counted by the emulator itself
        w = waves(gcs)
        assert len(w) == 1 and w[0]["stopped"] == 0 and w[0]["samples"] == w[0]["of"], w
        assert abs(w[0]["pulses"] - r["pulses"]) <= 1, (w, r)
        ev = shutter_events(sh)
        assert opened in ev and ev[-1] == closed, ev
        assert ev.index(opened) < len(ev) - 1, ev
        d.ok("disarm")
        assert d.stop() == 0, d.text()
    return r


def test_cut_over_serial_with_sc10():
    with Emu(GCS_EMU, "--pty") as gcs, Emu(SHUTTER_EMU, "--sc10") as sh:
        check_cut_matches(gcs, sh, "sc10", "open 1", "close 1")


def test_cut_over_tcp_with_uniblitz():
    with Emu(GCS_EMU, "--tcp", "0") as gcs, Emu(SHUTTER_EMU, "--uniblitz") as sh:
        check_cut_matches(gcs, sh, "uniblitz", "open 1", "close 1")


def test_sc10_in_gate_mode_on_a_pi_output():
    """The SC10 in external gate mode, its trigger input on the E-727's OUT2: the wave's shutter
    samples go out on OUT2, the SC10 is enabled (armed) only for the cut, and the picker's
    line carries the gate samples as before."""
    with Emu(GCS_EMU, "--pty") as gcs, Emu(SHUTTER_EMU, "--sc10") as sh:
        conf = hw_config(gcs, sh, extra="external = true\n").replace(
            "[stage]\ndriver = pi-gcs\n", "[stage]\ndriver = pi-gcs\nshutter_line = 2\n")
        with Daemon(conf) as d:
            d.ok("arm", seconds=10)
            r = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR, timeout=60)
            assert r["status"] == "done" and r["pulses"] > 900, r
            line = [ln for ln in gcs.lines() if ln.startswith("wave ")]
            w = {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", line[-1])}
            assert w["out2"] > w["gated"] > 0, w  # the blade opens before and closes after
            assert abs(w["pulses"] - r["pulses"]) <= 1, (w, r)
            ev = shutter_events(sh)
            assert "mode 5" in ev and ev.count("enable 1") == 1 and ev[-1] == "enable 0", ev
            assert d.stop() == 0, d.text()


def check_fault_mid_cut(gcs_args, want):
    """A controller failing from the wave's start on: the cut ends in a fault, the beam safe."""
    arc = pattern("cylinder_open_y")
    with Emu(GCS_EMU, "--pty", "--after", "WGO", *gcs_args) as gcs, \
            Emu(SHUTTER_EMU, "--sc10") as sh:
        with Daemon(hw_config(gcs, sh)) as d:
            sub = d.subscriber(("fault", "state"))
            d.ok("arm", seconds=20)
            t0 = time.time()
            r = d.call("cut", pattern=arc, anchor=ANCHOR, timeout=30)
            took = time.time() - t0
            res = r.get("result", r)
            assert not r.get("ok") or res.get("status") != "done", r
            st = d.ok("status")
            assert st["state"] == "fault", st
            text = str(st.get("fault")) + str(r)
            assert re.search(want, text), (want, text)
            ev = shutter_events(sh)
            assert "enable 1" in ev and blade_closed(ev), ev
            assert took < 10, took
            # the fault stays until its cause is gone: the controller still fails
            d.call("fault.clear")
            assert d.ok("status")["state"] == "fault"
            faults = events(sub, timeout=1)
            assert any(t == "fault" for t, _ in faults) or faults == [], faults
            assert d.stop() == 0, d.text()


def test_timeout_mid_cut_is_a_fault():
    check_fault_mid_cut(["--hang-after", "1"], r"(?i)timeout|no reply")


def test_garbled_reply_mid_cut_is_a_fault():
    check_fault_mid_cut(["--garble-after", "2"], r"(?i)protocol|garbl|reply")


def test_controller_gone_mid_cut_is_a_fault():
    check_fault_mid_cut(["--close-after", "0.05"], r"(?i)lost|gone")


def test_gcs_error_is_a_typed_fault():
    arc = pattern("arc_front_Tm")
    # error 10: "Controller was stopped by command" (set when the wave is started)
    with Emu(GCS_EMU, "--pty", "--error-on", "WGO=10") as gcs, Emu(SHUTTER_EMU, "--sc10") as sh:
        with Daemon(hw_config(gcs, sh)) as d:
            d.ok("arm", seconds=10)
            r = d.call("cut", pattern=arc, anchor=ANCHOR, timeout=30)
            res = r.get("result", r)
            assert not r.get("ok") or res.get("status") != "done", r
            text = str(r) + str(d.ok("status").get("fault"))
            assert re.search(r"GCS error 10\b|error 10\b", text), text
            assert waves(gcs) == [], gcs.lines()
            ev = shutter_events(sh)
            assert blade_closed(ev), ev
            assert d.stop() == 0, d.text()


def test_cut_while_filming_with_a_genicam_camera():
    """The whole instrument on real drivers: pi-gcs, sc10 and aravis on the fake GigE camera;
    a cut in the middle of a run lands in the HDF5 file beside the frames that saw it."""
    if not ARV_FAKE:
        print("skip test_cut_while_filming_with_a_genicam_camera: aravis is not built")
        return
    import h5py
    import numpy as np
    fake = subprocess.Popen([ARV_FAKE, "-i", "127.0.0.1"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.5)
        with Emu(GCS_EMU, "--pty") as gcs, Emu(SHUTTER_EMU, "--sc10") as sh:
            conf = hw_config(gcs, sh).replace("[camera]\ndriver = sim\n",
                                              "[camera]\ndriver = aravis\ndevice = 127.0.0.1\n"
                                              "pixel_um = 0.2\n")
            with Daemon(conf) as d:
                sub = d.subscriber(("acquire",))
                r = d.ok("acquire.start", path="genicam", frames=40, interval_s=0.025,
                         exposure_ms=5, roi=[0, 0, 256, 256], em_gain=1)
                time.sleep(0.3)
                d.ok("arm", seconds=10)
                cut = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR, timeout=60)
                assert cut["status"] == "done", cut
                evs = events(sub, timeout=30, until=lambda t, e: e.get("state") in ("done", "failed"))
                end = [e for _, e in evs if e.get("state") in ("done", "failed")]
                assert end and end[-1]["state"] == "done", evs[-3:]
                assert d.stop() == 0, d.text()
        with h5py.File(r["path"], "r") as f:
            assert f["images"].shape == (40, 256, 256), f["images"].shape
            assert f["images"][5].std() > 0  # the fake sensor's ramp, not zeros
            cuts = f["cuts"]
            assert len(cuts) == 1
            first, last = int(cuts["frame_first"][0]), int(cuts["frame_last"][0])
            assert 0 <= first <= last < 40, (first, last)
            t = f["frames"]["t_camera_s"][:]
            assert (t[1:] > t[:-1]).all()
            # the camera cannot know the stage: the daemon's trail of measured positions fills in
            for axis in ("stage_x_um", "stage_y_um", "stage_z_um"):
                p = f["frames"][axis][:]
                assert np.isfinite(p).all() and (abs(p - 100) < 10).all(), (axis, p)
            moved = f["frames"]["stage_x_um"][first:last + 1]
            print("# frames %d-%d saw the cut; stage x there: %s" % (first, last, moved))
            assert (abs(moved - 100) > 0.01).any() or first == last, moved  # the cut shows
    finally:
        fake.kill()
        fake.wait()


def test_shutter_port_gone_while_idle_is_a_fault():
    """An unplugged shutter controller while nothing runs: a fault naming it, within the
    supervisor's idle poll, and it stays until the port is back."""
    for kind in ("--sc10", "--uniblitz"):
        with Emu(GCS_EMU, "--pty") as gcs, Emu(SHUTTER_EMU, kind) as sh:
            driver = kind[2:]
            with Daemon(hw_config(gcs, sh, driver)) as d:
                assert d.ok("status")["state"] == "idle"
                sh.proc.send_signal(signal.SIGUSR1)  # it hangs up: the port is gone
                sh.proc.wait(timeout=60)
                t0 = time.time()  # a deadline only, so that a missed fault fails (load-proof)
                st = d.ok("status")
                while st["state"] != "fault" and time.time() - t0 < 60:
                    time.sleep(0.01)
                    st = d.ok("status")
                assert st["state"] == "fault", st
                assert "shutter" in st["fault"]["message"] and st["fault"]["code"] == "lost", st
                d.call("fault.clear")
                assert d.ok("status")["state"] == "fault"
                assert d.stop() == 0, d.text()


def test_controller_back_after_a_drop():
    """The E-727's TCP connection drops (a reboot, a cable): a lost-device fault, the beam safe;
    once it answers again, fault.clear connects again and the next cut runs."""
    with Emu(GCS_EMU, "--tcp", "0") as gcs, Emu(SHUTTER_EMU, "--sc10") as sh:
        with Daemon(hw_config(gcs, sh)) as d:
            assert d.ok("status")["state"] == "idle"
            gcs.proc.send_signal(signal.SIGUSR1)  # the connection drops, once
            t0 = time.time()  # a deadline only, so that a missed fault fails (load-proof)
            st = d.ok("status")
            while st["state"] != "fault" and time.time() - t0 < 60:
                time.sleep(0.02)
                st = d.ok("status")
            assert st["state"] == "fault" and st["fault"]["code"] == "lost", st
            assert "stage" in st["fault"]["message"], st
            d.ok("fault.clear")  # the emulator takes the next connection: the controller is back
            assert d.ok("status")["state"] == "idle"
            d.ok("arm", seconds=10)
            r = d.ok("cut", pattern=pattern("arc_front_Tm"), anchor=ANCHOR, timeout=60)
            assert r["status"] == "done" and r["pulses"] > 900, r
            assert "connected again" in d.text()
            assert d.stop() == 0, d.text()


def test_make_safe_after_a_crash():
    """feslad killed mid-cut cannot close anything, and its software lease dies with it: the
    shutter stays open. `feslad --make-safe` (systemd's ExecStopPost) must close it and stop
    the wave."""
    # a cut of about 7 s, so that the wave still runs when --make-safe reaches the controller,
    # however long a busy machine takes to start it
    arc = {"type": "cylinder", "radius": 6, "length": 85, "axis": [0, 1, 0]}
    with Emu(GCS_EMU, "--pty") as gcs, Emu(SHUTTER_EMU, "--sc10") as sh:
        conf = hw_config(gcs, sh)
        d = Daemon(conf)
        try:
            d.ok("arm", seconds=60)
            d.sock.send_json({"id": 1, "cmd": "cut", "args": {"pattern": arc, "anchor": ANCHOR}})
            end = time.time() + 120  # planning a 7 s cut takes its time on a busy machine
            while time.time() < end and "open 1" not in shutter_events(sh, settle=0.01):
                pass
            d.proc.kill()
            d.proc.wait()
        finally:
            d.stop()
        ev = shutter_events(sh)
        assert ev[-1] == "open 1", ev  # what a crash leaves behind
        path = os.path.join(d.dir, "feslad.conf")
        p = subprocess.run([os.environ.get("FESLAD", "feslad"), "--make-safe", "--config", path],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr
        assert "[shutter] sc10: made safe" in p.stderr and "[stage] pi-gcs: made safe" in p.stderr, p.stderr
        ev = shutter_events(sh)
        assert blade_closed(ev), ev
        assert [w["stopped"] for w in waves(gcs)] == [1], gcs.lines()  # #24 ended the wave
        # and a device that is not there is named, the others still made safe
        bad = conf.replace(gcs.where, "/nonexistent/tty")
        with open(path, "w") as f:
            f.write(bad)
        p = subprocess.run([os.environ.get("FESLAD", "feslad"), "--make-safe", "--config", path],
                           capture_output=True, text=True, timeout=30)
        assert p.returncode == 1 and "/nonexistent/tty" in p.stderr, p.stderr
        assert "[shutter] sc10: made safe" in p.stderr, p.stderr


def test_startup_refuses_a_silent_controller():
    with Emu(GCS_EMU, "--pty", "--hang-after", "0") as gcs, Emu(SHUTTER_EMU, "--sc10") as sh:
        d = Daemon(hw_config(gcs, sh), wait=False)
        rc = d.proc.wait(timeout=30)
        d.log.close()
        text = open(d.log_path).read()
        assert rc != 0, text
        assert re.search(r"\*IDN\?", text) and re.search(r"(?i)no reply|timeout", text), text


if __name__ == "__main__":
    run_tests([test_cut_over_serial_with_sc10, test_cut_over_tcp_with_uniblitz,
               test_gcs_error_is_a_typed_fault, test_timeout_mid_cut_is_a_fault,
               test_garbled_reply_mid_cut_is_a_fault, test_sc10_in_gate_mode_on_a_pi_output, test_controller_gone_mid_cut_is_a_fault,
               test_cut_while_filming_with_a_genicam_camera, test_shutter_port_gone_while_idle_is_a_fault,
               test_controller_back_after_a_drop, test_make_safe_after_a_crash,
               test_startup_refuses_a_silent_controller])
