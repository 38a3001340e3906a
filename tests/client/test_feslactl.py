"""test_feslactl — every feslactl subcommand against a live feslad --sim, and its refusals.

Output is checked for what a user reads (the numbers, the daemon's message), exit codes for
what scripts rely on (0 ok, 1 refused, 2 usage, 3 no daemon), files for what they must hold:
the SVG parses and draws the pulses, the CSV matches fesla-plan's, the keys open a CURVE daemon.
"""
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "integration"))
from harness import Daemon, pattern, run_tests  # noqa: E402

FESLACTL = os.path.abspath(os.environ.get("FESLACTL", "feslactl"))
PROTOCOLS = os.path.join(os.path.dirname(__file__), "..", "..", "client", "protocols")
ARC = os.path.join(os.environ.get("FESLA_EXAMPLES", ""), "arc_front_Tm.json")
# what fesla-plan predicts for it: the daemon plans the same plan
PULSES = json.loads(subprocess.run([os.environ.get("FESLA_PLAN", "fesla-plan"), ARC],
                                   capture_output=True, text=True, check=True).stdout)["pulses"]


def ctl(d, *args, timeout=60):
    env = dict(os.environ, FESLA_ENDPOINT=d.command, FESLA_EVENTS=d.events)
    return subprocess.run([FESLACTL, *args], capture_output=True, text=True, timeout=timeout, env=env)


def test_status_hello_config():
    with Daemon() as d:
        r = ctl(d, "status")
        assert r.returncode == 0 and "state     idle" in r.stdout and "shutter   closed" in r.stdout, r
        r = ctl(d, "--json", "status")
        assert json.loads(r.stdout)["state"] == "idle"
        assert json.loads(ctl(d, "--json", "hello").stdout)["server"] == "feslad"
        r = ctl(d, "hello")
        assert r.stdout.startswith("feslad ") and "you are operator (auth none)" in r.stdout, r
        assert "camera sim" in r.stdout, r
        conf = json.loads(ctl(d, "--json", "config").stdout)
        assert conf["instrument"]["servo_rate_hz"] == 20000
        r = ctl(d, "config")  # the same facts, as text
        assert "servo        20000 Hz" in r.stdout, r
        assert "%g um/pixel" % conf["calibration"]["um_per_pixel"] in r.stdout, r
        assert "[camera]\ndriver = sim\n" in r.stdout, r


def test_move_arm_cut_abort():
    with Daemon() as d:
        r = ctl(d, "move", "101,100,99")
        assert r.returncode == 0 and r.stdout == "stage at 101.000, 100.000, 99.000 um\n", r
        r = ctl(d, "--json", "move", "--x", "100", "--z", "100")
        assert json.loads(r.stdout)["target"] == [100.0, 100.0, 100.0], r
        assert json.loads(r.stdout)["settled"] is True, r
        r = ctl(d, "cut", "--pattern", ARC, "--at-stage", "100,100,100")
        assert r.returncode == 1 and "not_armed" in r.stderr, r
        r = ctl(d, "arm", "10")
        assert r.stdout.startswith("armed for 10.0 s"), r
        assert json.loads(ctl(d, "--json", "arm", "20").stdout)["armed"] is True
        r = ctl(d, "cut", "--pattern", ARC, "--at-stage", "100,100,100")
        assert r.returncode == 0 and "done: %d pulses" % PULSES in r.stdout and "coverage 100.00 %" in r.stdout, r
        inline = json.dumps(pattern("arc_front_Tm"))
        r = ctl(d, "--json", "cut", "--pattern", inline, "--at-pixel", "256,256")
        assert r.returncode == 0 and json.loads(r.stdout)["status"] == "done", r
        # a 2.7 s plane: long enough for a second command to reach it while it runs, under load
        big = json.dumps({"type": "plane", "normal": [0, 0, 1], "width": 40, "height": 40, "up": [0, 1, 0]})
        r = ctl(d, "--json", "cut", "--pattern", big, "--at-stage", "100,100,100", "--no-wait")
        assert json.loads(r.stdout)["status"] == "running", r
        r = ctl(d, "abort")
        assert r.stdout.startswith("aborted cut "), r
        cut_id = int(r.stdout.split()[2].rstrip(":"))
        for _ in range(100):
            last = json.loads(ctl(d, "--json", "status").stdout)["last_cut"]
            if last and last["cut_id"] == cut_id:
                break
            time.sleep(0.1)
        assert last["status"] == "aborted", last
        r = ctl(d, "abort")
        assert r.stdout == "nothing was running; the beam is off\n", r
        assert ctl(d, "disarm").stdout == "disarmed\n"
        assert json.loads(ctl(d, "--json", "disarm").stdout)["armed"] is False
        assert ctl(d, "disarm").stdout == "was not armed\n"


def camera_side(root):
    """How many predicted pulses the camera panel (the first, x 40-340) draws above and below
    the anchor's cross."""
    cross = next(e for e in root.iter() if e.tag.endswith("path") and e.get("d", "").startswith("M"))
    x0, y0 = (float(v) for v in cross.get("d")[1:].split("l")[0].split())
    assert 40 <= x0 <= 340, x0
    ys = [float(c.get("cy")) for c in root.iter() if c.tag.endswith("circle")
          and c.get("fill") == "#d62728" and 40 <= float(c.get("cx")) <= 340]
    return sum(y < y0 + 4 for y in ys), sum(y > y0 + 4 for y in ys)


def test_plan_svg_and_csv():
    with Daemon() as d:
        out = tempfile.mkdtemp()
        svg = os.path.join(out, "arc.svg")
        r = ctl(d, "plan", "--pattern", ARC, "--at-stage", "100,100,100", "--svg", svg)
        assert r.returncode == 0 and "%d pulses" % PULSES in r.stdout, r
        root = ET.parse(svg).getroot()
        circles = [e for e in root.iter() if e.tag.endswith("circle")]
        red = [c for c in circles if c.get("fill") == "#d62728"]
        assert len(red) == 3 * PULSES, len(red)  # every predicted pulse, in each of three views
        assert any(e.tag.endswith("polyline") for e in root.iter())
        texts = [e.text or "" for e in root.iter() if e.tag.endswith("text")]
        for label in ("surface to cut", "planned path", "predicted pulses (%d)" % PULSES, "anchor"):
            assert label in texts, (label, texts)
        assert sum(bool(re.fullmatch(r"[0-9.]+ µm", t)) for t in texts) == 3, texts  # a scale bar per panel
        assert any(t.startswith("camera view") for t in texts), texts
        above, below = camera_side(root)
        # arc_front_Tm lies at sample -y; with the default calibration +y is image-down, so the
        # camera view shows the arc above the anchor, as the camera does
        assert above == PULSES and below == 0, (above, below)
    # the same plan through a calibration whose image is flipped in v: now it is below
    conf = ("[calibration]\nimage_flip = y\n" +
            "".join("[%s]\ndriver = sim\nworld = v\n" % k for k in ("stage", "shutter", "gate", "camera")))
    with Daemon(conf) as d:
        r = ctl(d, "plan", "--pattern", ARC, "--at-stage", "100,100,100", "--svg", svg)
        assert r.returncode == 0, r
        assert camera_side(ET.parse(svg).getroot()) == (0, PULSES)
    with Daemon() as d:
        r = ctl(d, "plan", "--pattern", ARC, "--at-stage", "100,100,100", "--csv", "-")
        rows = r.stdout.splitlines()
        assert rows[0] == "t_s,x_um,y_um,z_um,gate,shutter", rows[:2]
        ref = subprocess.run([os.environ["FESLA_PLAN"], "--format", "csv", ARC], capture_output=True,
                             text=True).stdout.splitlines()
        assert len(rows) == len(ref), (len(rows), len(ref))
        for a, b in zip(rows[1::97], ref[1::97]):  # the same samples as fesla-plan's
            va, vb = [float(x) for x in a.split(",")], [float(x) for x in b.split(",")]
            assert all(abs(x - y) < 2e-6 for x, y in zip(va, vb)), (a, b)
        r = ctl(d, "plan", "--pattern", '{"type": "plane", "normal": [0, 0, 1]}', "--at-stage", "1,2")
        assert r.returncode == 2 and "--at-stage needs X,Y,Z" in r.stderr, r
        r = ctl(d, "plan", "--pattern", '{"type": "plane", "normal": [0, 0, 0], "width": 1, "height": 1}')
        assert r.returncode == 1 and "pattern.normal" in r.stderr, r


def test_fault_clear_and_errors():
    conf = ("[stage]\ndriver = sim\nworld = f\nfault_following_at_s = 0.03\nfault_following_um = 3\n"
            "[shutter]\ndriver = sim\nworld = f\n[gate]\ndriver = sim\nworld = f\n")
    with Daemon(conf) as d:
        ctl(d, "arm", "5")
        r = ctl(d, "--json", "cut", "--pattern", ARC, "--at-stage", "100,100,100")
        assert json.loads(r.stdout)["status"] in ("aborted", "failed"), r
        assert r.returncode == 4, r  # a cut that did not end done is not a success
        r = ctl(d, "arm", "5")
        assert r.returncode == 1 and r.stderr.startswith("feslactl: fault:"), r
        r = ctl(d, "fault", "clear")
        assert r.returncode == 0 and r.stdout == "fault cleared\n", r
        assert ctl(d, "fault", "clear").stdout == "no fault\n"
        assert ctl(d, "fault").returncode == 2
        r = ctl(d, "acquire", "start", "--path", "x", "--frames", "2")
        assert r.returncode == 1 and "no [camera]" in r.stderr, r


def test_acquire_watch_and_protocols():
    with Daemon() as d:
        w = subprocess.Popen([FESLACTL, "--events", d.events, "--endpoint", d.command, "watch", "--json",
                              "--timeout", "12", "acquire", "protocol"], stdout=subprocess.PIPE, text=True)
        time.sleep(0.5)
        r = ctl(d, "acquire", "start", "--path", "a.h5", "--frames", "500", "--interval", "0.04",
                "--exposure", "5", "--roi", "0,0,128,128")
        assert r.returncode == 0 and r.stdout.startswith("acquiring 128x128 frames every 0.04 s (5 ms exposure) to "), r
        assert "/a.h5 (hdf5), 500 frames" in r.stdout, r
        time.sleep(1)
        r = ctl(d, "--json", "acquire", "stop")
        assert json.loads(r.stdout)["state"] == "done", r
        r = ctl(d, "acquire", "stop")
        assert r.stdout == "no acquisition is running\n", r
        r = ctl(d, "--json", "acquire", "start", "--path", "b.h5", "--interval", "0.05",
                "--exposure", "5", "--roi", "0,0,64,64")
        assert json.loads(r.stdout)["path"].endswith("/b.h5"), r
        time.sleep(0.5)
        r = ctl(d, "acquire", "stop")
        assert re.match(r"^done: \d+ frames, \d+ dropped, [0-9.]+ MB in [0-9.]+ s: /.*/b.h5\n$", r.stdout), r
        proto = os.path.join(PROTOCOLS, "fig4a_metaphase_plane.json")
        r = ctl(d, "protocol", "run", proto, "--dry-run")
        assert r.returncode == 0 and "steps[3]" in r.stdout and "cut" in r.stdout, r
        r = ctl(d, "protocol", "run", proto)
        assert r.returncode == 0 and "done" in r.stdout and "pulses" in r.stdout, r
        lines = [json.loads(l) for l in w.communicate(timeout=30)[0].splitlines()]
        topics = {l["topic"] for l in lines}
        assert topics == {"acquire", "protocol"}, topics
        assert any(l["event"].get("state") == "done" for l in lines if l["topic"] == "protocol")
        bad = os.path.join(tempfile.mkdtemp(), "bad.json")
        with open(bad, "w") as f:
            json.dump({"protocol": 1, "name": "bad", "steps": [{"jump": {}}]}, f)
        r = ctl(d, "protocol", "run", bad)
        assert r.returncode == 1 and "steps[0]" in r.stderr, r


def test_keygen_opens_a_curve_daemon():
    tmp = tempfile.mkdtemp()
    os.chdir(tmp)
    r = subprocess.run([FESLACTL, "keygen", "server"], capture_output=True, text=True)
    assert r.returncode == 0
    r = subprocess.run([FESLACTL, "keygen", "me"], capture_output=True, text=True)
    line = r.stdout.strip()
    assert line.endswith(" operator") and len(line.split()[0]) == 40, line
    assert subprocess.run([FESLACTL, "keygen", "me"], capture_output=True).returncode == 1  # never overwrites
    assert oct(os.stat("me.key").st_mode & 0o777) == "0o600"
    with open("clients", "w") as f:
        f.write(line + "\n")
    conf = ("[daemon]\nauth = curve\nserver_key = %s/server.key\nclients = %s/clients\n" % (tmp, tmp) +
            "".join("[%s]\ndriver = sim\nworld = k\n" % s for s in ("stage", "shutter", "gate")))
    d = Daemon(conf, wait=False)
    try:
        time.sleep(1.5)
        r = ctl(d, "--key", "me.key", "--server-key", "server.pub", "--json", "hello")
        assert r.returncode == 0 and json.loads(r.stdout)["role"] == "operator", (r, d.text())
        r = ctl(d, "hello")  # no key: the handshake is refused, and feslactl says so
        assert r.returncode == 3 and "refused the handshake" in r.stderr, r
        subprocess.run([FESLACTL, "keygen", "stranger"], capture_output=True)
        r = ctl(d, "--key", "stranger.key", "--server-key", "server.pub", "hello")
        assert r.returncode == 3 and "refused this client's CURVE key" in r.stderr, r
    finally:
        assert d.stop() == 0


def test_protocol_parameters():
    proto = os.path.join(PROTOCOLS, "fig1e_arc_oscillation.json")
    with Daemon() as d:
        for _ in range(2):  # a second embryo never collides with the first
            r = ctl(d, "protocol", "run", proto, "--set", "anchor=pixel:255,256", "--set", "embryo=7")
            assert r.returncode == 0 and "done" in r.stdout, r
        got = sorted(os.listdir(os.path.join(d.dir, "data", "fig1e")))
        today = time.strftime("%Y-%m-%d")
        assert got == ["%s-embryo7-%d.h5" % (today, n) for n in (1, 2)], got
        r = ctl(d, "--json", "protocol", "run", proto, "--set", "path=x/{embryo}-{n}.ome.tif", "--dry-run")
        assert r.returncode == 0 and json.loads(r.stdout)["timeline"], r
        for args, msg in ((["--set", "nope=1"], "--set nope: not a parameter of this protocol (parameters: anchor, embryo, path)"),
                          (["--set", "anchor=pixel:1"], "--set anchor: must be pixel:U,V or stage:X,Y,Z (got pixel:1)"),
                          (["--set", "embryo=seven"], "--set embryo: must be a number (got seven)"),
                          (["--set", "embryo"], "--set: needs NAME=VALUE (got embryo)")):
            r = ctl(d, "protocol", "run", proto, *args)
            assert r.returncode == 2 and msg in r.stderr, (args, r)


def test_watch_prints_text():
    with Daemon() as d:
        w = subprocess.Popen([FESLACTL, "--events", d.events, "--endpoint", d.command, "watch",
                              "--timeout", "8", "state", "acquire", "frame"], stdout=subprocess.PIPE, text=True)
        time.sleep(0.5)
        ctl(d, "acquire", "start", "--path", "w.h5", "--frames", "12", "--interval", "0.05",
            "--exposure", "5", "--roi", "0,0,64,64", "--preview-hz", "10")
        out = w.communicate(timeout=30)[0].splitlines()
        stamp = r"^\d\d:\d\d:\d\d\.\d\d\d "
        assert out and all(re.match(stamp + r"(state|acquire|frame) ", l) for l in out), out
        assert any(re.match(stamp + r"frame +#\d+ at [0-9.]+ s, 64x64 \(decimated by 1\)$", l) for l in out), out
        assert any(re.match(stamp + r"acquire +done /.*/w.h5: 12 frames, 0 dropped", l) for l in out), out
        assert any(re.match(stamp + r"state +acquiring", l) for l in out), out


def test_usage_help_and_no_daemon():
    for sub in ("plan", "cut", "move", "arm", "acquire", "watch", "protocol", "keygen"):
        r = subprocess.run([FESLACTL, sub, "--help"], capture_output=True, text=True)
        assert r.returncode == 0 and r.stdout.startswith("usage: feslactl " + sub), (sub, r)
    r = subprocess.run([FESLACTL, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "protocol run FILE" in r.stdout
    assert subprocess.run([FESLACTL, "teleport"], capture_output=True).returncode == 2
    assert subprocess.run([FESLACTL, "arm"], capture_output=True).returncode == 2
    # no daemon: every command says so within about a second, not after the 30 s reply timeout
    nobody = "ipc://%s/nobody-here" % tempfile.mkdtemp()
    for cmd in (["status"], ["hello"], ["arm", "5"], ["watch"], ["plan", "--pattern", ARC]):
        t0 = time.monotonic()
        r = subprocess.run([FESLACTL, "--endpoint", nobody, "--events", nobody + "-events", *cmd],
                           capture_output=True, text=True, timeout=60)
        took = time.monotonic() - t0
        assert r.returncode == 3 and "no feslad at " + nobody in r.stderr, (cmd, r)
        assert took < 20, (cmd, took)  # far below the reply timeout; never a tight bound under load


if __name__ == "__main__":
    run_tests([test_status_hello_config, test_move_arm_cut_abort, test_plan_svg_and_csv,
               test_fault_clear_and_errors, test_acquire_watch_and_protocols,
               test_keygen_opens_a_curve_daemon, test_protocol_parameters, test_watch_prints_text, test_usage_help_and_no_daemon])
