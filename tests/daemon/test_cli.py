"""test_cli — feslad's command line and configuration (DESIGN §6).

--check-config accepts a good file and refuses every kind of bad one with exit 2 and a message
naming the section and key (and the value); --version and --help; a second daemon on the same
endpoint is refused instead of silently taking it over, and a stale socket file is not.
"""
import json
import os
import re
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
        ("[daemon]\ncommand = ../../x\n", "[daemon] command: must be an endpoint"),
        ("[daemon]\nevents = ipc://relative/events\n", "[daemon] events: ipc:// needs an absolute path"),
        ("[daemon]\ncommand = tcp://127.0.0.1:99999\n", "[daemon] command: tcp://"),
        ("[daemon]\ndata_dir = data\n", "[daemon] data_dir: must be an absolute path (got data)"),
        ("[calibration]\naxis_signs = 1,,1,1\n", "[calibration] axis_signs: must be three of 1 or -1"),
        ("[calibration]\naxis_signs = 1, 1\n", "(got 1, 1)"),
        ("[calibration]\nfocus_pixel = 3,\n", "[calibration] focus_pixel"),
        ("[safety]\nmax arm = 3\n", "a key is letters, digits and _ (got max arm)"),
        ("[safety]\ndwell_ms = \xc3\xa9\xc3\xa9\n", "(got \xc3\xa9\xc3\xa9)"),
    ]
    base = "".join("[%s]\ndriver = sim\n" % s for s in ("stage", "shutter", "gate"))
    for extra, want in cases:
        text = extra + (base.replace("[stage]\ndriver = sim\n", "") if extra.startswith("[stage]") else base)
        rc, out = check(text)
        assert rc == 2, (extra, rc, out)
        assert want in out, (extra, want, out)
        assert documented(out), (extra, out)
    rc, out = check("[shutter]\ndriver = sim\n[gate]\ndriver = sim\n")
    assert rc == 2 and "[stage] driver: missing" in out and documented(out), out
    r = subprocess.run([FESLAD, "--check-config", "/nonexistent.conf"], capture_output=True, text=True)
    assert r.returncode == 2 and "cannot open" in r.stderr, r


# The documented form of every refusal: "FILE:LINE: [section] key: problem (got value)", the
# line left out for a value not from the file and the key for a problem of a whole section.
FORM = re.compile(r"^\S+?(:\d+)?: \[[^\]\n]+\]( [A-Za-z0-9_]+)?: .+ \(got .*\)$")


def documented(out):
    lines = [l for l in out.splitlines() if l.strip()]
    return len(lines) >= 1 and bool(FORM.match(lines[-1].split("feslad: ", 1)[-1]))


def test_a_model_fifo_or_device_is_refused_not_waited_on():
    d = tempfile.mkdtemp()
    fifo = os.path.join(d, "model.fifo")
    os.mkfifo(fifo)
    base = "".join("[%s]\ndriver = sim\n" % s for s in ("stage", "shutter", "gate"))
    for path in (fifo, "/dev/zero", d):
        rc, out = check("[planner]\nmodel = %s\n" % path + base)  # timeout=30 in check()
        assert rc == 2 and "[planner] model: not a regular file (got %s)" % path in out, out
        assert documented(out), out
    rc, out = subprocess.run([FESLAD, "--check-config", fifo], capture_output=True, text=True,
                             timeout=30).returncode, ""
    assert rc == 2


def test_every_request_gets_a_bounded_reply():
    """Over the real socket: a request past max_request_bytes (262144 by default), a NUL in a
    string and a value cut inside a UTF-8 character each get an error naming what is wrong,
    and the daemon goes on."""
    with Daemon() as d:
        big = b'{"id": 9, "cmd": "status", "args": {"x": "' + b"a" * 300000 + b'"}}'
        d.send_raw([big])
        r = d.recv(timeout=60)
        assert not r["ok"] and r["error"]["code"] == "bad_request", r
        assert "exceeds the limit" in r["error"]["message"] and len(json.dumps(r)) < 2000, r
        d.send_raw([b'{"id": 10, "cmd": "status", "args": {"path": "a\\u0000b"}}'])
        r = d.recv()
        assert r["id"] == 10 and r["error"]["code"] == "bad_request", r
        assert r["error"]["field"] == "args.path" and "NUL" in r["error"]["message"], r
        label = "\u00e9" * 100  # 200 bytes of UTF-8: any cut at 80 bytes is inside a character
        r = d.call("arm", seconds=label)
        assert r["error"]["field"] == "seconds" and "\u00e9" * 30 in r["error"]["message"], r
        assert "not printable" not in r["error"]["message"], r
        assert d.ok("status")["state"] == "idle"


def peak_rss_kib(pid):
    with open("/proc/%d/status" % pid) as f:
        return int(re.search(r"^VmHWM:\s+(\d+) kB", f.read(), re.M).group(1))


def test_a_huge_request_costs_no_memory():
    """A message past twice max_request_bytes is dropped by libzmq as its length arrives, before
    anything is allocated (the daemon runs under mlockall): its peak RSS does not grow by the
    message's size, and the daemon goes on answering, on another socket and on a new one."""
    with Daemon() as d:
        assert d.ok("status")["state"] == "idle"
        before = peak_rss_kib(d.proc.pid)
        huge = d.dealer()
        d.send_raw([b'{"id": 1, "cmd": "status", "args": {"x": "' + b"a" * (96 << 20) + b'"}}'], huge)
        replied = huge.poll(3000)
        assert d.ok("status")["state"] == "idle"
        fresh = d.dealer()
        r = d.request("hello", sock=fresh)
        assert r["ok"], r
        grew = peak_rss_kib(d.proc.pid) - before
        assert grew < 32 << 10, "peak RSS grew by %d KiB for a dropped 96 MiB message" % grew
        assert not replied, "a reply to a message libzmq should have dropped"
        huge.close()
        fresh.close()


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
    run_tests([test_good_config, test_bad_configs_name_the_key,
               test_a_model_fifo_or_device_is_refused_not_waited_on, test_version_help_and_usage,
               test_one_daemon_per_endpoint, test_every_request_gets_a_bounded_reply,
               test_a_huge_request_costs_no_memory])
