"""test_identify — `feslactl stage identify` and `fesla.Client.identify` against a live feslad
--sim: both identify, print or return the fit, and are refused (exit 1, fesla.Error) while the
laser is armed."""
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "integration"))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "client", "python"))
import fesla  # noqa: E402
from harness import Daemon, run_tests  # noqa: E402

FESLACTL = os.environ.get("FESLACTL", "feslactl")


def ctl(d, *args):
    return subprocess.run([FESLACTL, "--endpoint", d.command, "--events", d.events, "--timeout", "60"]
                          + list(args), capture_output=True, text=True, timeout=90)


def test_feslactl_stage_identify():
    with Daemon() as d:
        r = ctl(d, "stage", "identify", "--axes", "y")
        assert r.returncode == 0, r
        assert r.stdout.startswith("y: f 98.0") and "in use" in r.stdout, r.stdout
        r = ctl(d, "--json", "stage", "identify", "--axes", "z", "--excitation", "multisine")
        assert r.returncode == 0, r
        res = json.loads(r.stdout)
        assert list(res["fit"]) == ["z"] and abs(res["fit"]["z"]["f_hz"] / 144 - 1) < 0.01, res
        assert "multisine" in res["model"]["identified"]["method"], res
        assert ctl(d, "stage", "identify", "--axes").returncode == 2
        assert ctl(d, "arm", "10").returncode == 0
        r = ctl(d, "stage", "identify")
        assert r.returncode == 1 and "armed" in r.stderr, r


def test_python_identify():
    with Daemon() as d:
        with fesla.Client(d.command, d.events, timeout=60) as c:
            r = c.identify(axes="x")
            assert r["used"] and abs(r["fit"]["x"]["zeta"] / 0.26 - 1) < 0.05, r
            assert c.config()["model"]["source"] == r["file"]
            c.arm(10)
            try:
                c.identify()
                raise AssertionError("identified while armed")
            except fesla.Error as e:
                assert e.code == "busy" and "armed" in str(e), e


if __name__ == "__main__":
    run_tests([test_feslactl_stage_identify, test_python_identify])
