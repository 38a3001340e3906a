"""test_cli — feslad's command line and configuration (DESIGN §6).

--check-config accepts a good file and refuses every kind of bad one with exit 2 and a message
naming the section and key (and the value); --version and --help; a second daemon on the same
endpoint is refused instead of silently taking it over, and a stale socket file is not.
"""
import os
import socket
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "integration"))
from harness import FESLAD, Daemon, run_tests  # noqa: E402

GOOD = """# a complete configuration
[daemon]
command = ipc:///tmp/x/command
events = ipc:///tmp/x/events
data_dir = /tmp/x/data
auth = none

[stage]
driver = sim
world = lab
noise_um = 0.002

[shutter]
driver = sim
world = lab
lease_ms = 400

[gate]
driver = sim
world = lab

[camera]
driver = sim
world = lab

[calibration]
um_per_pixel = 0.267
focus_pixel = 256, 256
embryo_angle_deg = 30
axis_signs = 1, -1, 1
image_flip = y

[safety]
max_arm_s = 120
dwell_ms = 2

[planner]
shaper = zv
speed = 0.9
"""


def check(text):
    d = tempfile.mkdtemp()
    path = os.path.join(d, "feslad.conf")
    with open(path, "w") as f:
        f.write(text)
    r = subprocess.run([FESLAD, "--check-config", path], capture_output=True, text=True, timeout=30)
    return r.returncode, r.stdout + r.stderr


def test_good_config():
    rc, out = check(GOOD)
    assert rc == 0 and "ok" in out, out


def test_bad_configs_name_the_key():
    cases = [
        ("[bogus]\n", "[bogus]: unknown section"),
        ("[safety]\nmax_arm_s = 5000\n", "[safety] max_arm_s: must be in"),
        ("[safety]\nmax_arm_s = soon\n", "(got soon)"),
        ("[safety]\ndwell = 1\n", "[safety] dwell: unknown option"),
        ("[stage]\nworld = x\n", "[stage] driver: missing"),
        ("[stage]\ndriver = nosuch\n", "no such driver module"),
        ("[stage]\ndriver = sim\nfrobnicate = 3\n", "[stage] frobnicate: unknown option"),
        ("[stage]\ndriver = sim\nnoise_um = -1\n", "[stage] noise_um: must be in"),
        ("[planner]\nshaper = magic\n", "[planner] shaper: must be one of"),
        ("[planner]\nmodel = /nonexistent/model.json\n", "[planner] model: cannot open"),
        ("[calibration]\naxis_signs = 1, 2, 1\n", "[calibration] axis_signs"),
        ("[calibration]\nfocus_pixel = 12\n", "[calibration] focus_pixel"),
        ("[daemon]\nauth = curve\n", "curve needs server_key and clients"),
        ("[safety]\ndwell_ms = 1\ndwell_ms = 2\n", "given twice"),
        ("key = value\n", "outside any [section]"),
        ("[safety\n", "bad section header"),
        ("[safety]\njust words\n", "expected key = value"),
    ]
    base = "".join("[%s]\ndriver = sim\n" % s for s in ("stage", "shutter", "gate"))
    for extra, want in cases:
        text = extra + (base.replace("[stage]\ndriver = sim\n", "") if extra.startswith("[stage]") else base)
        rc, out = check(text)
        assert rc == 2, (extra, rc, out)
        assert want in out, (extra, want, out)
    rc, out = check("[shutter]\ndriver = sim\n[gate]\ndriver = sim\n")
    assert rc == 2 and "[stage]: missing" in out, out
    r = subprocess.run([FESLAD, "--check-config", "/nonexistent.conf"], capture_output=True, text=True)
    assert r.returncode == 2 and "cannot open" in r.stderr, r


def test_version_help_and_usage():
    r = subprocess.run([FESLAD, "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("feslad ") and "API 1" in r.stdout, r
    r = subprocess.run([FESLAD, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "--check-config" in r.stdout and "--sim" in r.stdout, r
    r = subprocess.run([FESLAD, "--sim", "--config", "x"], capture_output=True, text=True)
    assert r.returncode == 2, r
    r = subprocess.run([FESLAD, "--frobnicate"], capture_output=True, text=True)
    assert r.returncode == 2, r


def test_one_daemon_per_endpoint():
    with Daemon() as d:
        r = subprocess.run([FESLAD, "--sim", "--command", d.command, "--events", d.events + "2"],
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 1 and "another process is serving" in r.stderr, r
        assert d.ok("hello")["server"] == "feslad"
    # a stale socket file (a daemon that was killed) does not block a new one
    tmp = tempfile.mkdtemp()
    path = os.path.join(tmp, "command")
    s = socket.socket(socket.AF_UNIX)
    s.bind(path)
    s.close()
    assert os.path.exists(path)
    p = subprocess.Popen([FESLAD, "--sim", "--command", "ipc://" + path, "--events",
                          "ipc://%s/events" % tmp], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True)
    import zmq
    ctx = zmq.Context()
    c = ctx.socket(zmq.DEALER)
    c.setsockopt(zmq.LINGER, 0)
    c.connect("ipc://" + path)
    c.send_json({"id": 1, "cmd": "hello"})
    answered = c.poll(20000)
    p.terminate()
    err = p.communicate(timeout=20)[1]
    ctx.destroy(linger=0)
    assert answered and p.returncode == 0, (answered, p.returncode, err)


if __name__ == "__main__":
    run_tests([test_good_config, test_bad_configs_name_the_key, test_version_help_and_usage,
               test_one_daemon_per_endpoint])
