"""test_man — the manual pages exist, render without a warning, are installed, and say what
the programs do: every option a program's --help lists appears in its page, and every feslactl
command in feslactl(1). A page that falls behind its program fails here.
"""
import json
import os
import re
import subprocess
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "integration"))
from harness import run_tests  # noqa: E402

MAN = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "man")
BUILD = os.environ["FESLA_BUILD_ROOT"]
PROGRAMS = {"feslad.8": os.environ["FESLAD"], "fesla-plan.1": os.environ["FESLA_PLAN"],
            "feslactl.1": os.environ["FESLACTL"]}


def text(page):
    """The page as a reader sees it (groff's own output, hyphens and all made plain)."""
    r = subprocess.run(["groff", "-man", "-Tutf8", "-ww", os.path.join(MAN, page)],
                       capture_output=True, text=True, env=dict(os.environ, LC_ALL="C.UTF-8"))
    assert r.returncode == 0 and not r.stderr.strip(), (page, r.stderr)
    plain = re.sub(r".\x08", "", r.stdout)  # overstrike bold and underline
    return plain.replace("\u2010", "-").replace("\u2212", "-")


def test_pages_render_cleanly_and_name_each_other():
    for page in PROGRAMS:
        t = text(page)
        assert "NAME" in t and "SYNOPSIS" in t and "SEE ALSO" in t, page
        for other in PROGRAMS:
            if other != page:
                name, sec = other.rsplit(".", 1)
                assert "%s(%s)" % (name, sec) in t, (page, other)


def test_every_option_is_documented():
    for page, prog in PROGRAMS.items():
        t = text(page)
        r = subprocess.run([prog, "--help"], capture_output=True, text=True)
        opts = set(re.findall(r"(--[a-z][a-z-]+)", r.stdout + r.stderr))
        assert len(opts) >= 3, (prog, r)
        missing = sorted(o for o in opts if o not in t)
        assert not missing, (page, missing)


def test_every_feslactl_command_is_documented():
    r = subprocess.run([PROGRAMS["feslactl.1"], "--help"], capture_output=True, text=True)
    block = r.stdout.split("commands", 1)[1].split("\n\n")[0]
    cmds = set()
    for line in block.splitlines()[1:]:
        usage = re.split(r"\s{2,}", line.strip())[0]  # "hello | status | config", "move X,Y,Z"
        cmds |= {alt.split()[0] for alt in usage.split("|") if alt.strip() and alt.split()[0].islower()}
    assert {"status", "plan", "cut", "acquire", "protocol"} <= cmds, cmds
    t = text("feslactl.1")
    for c in cmds:
        assert re.search(r"^\s+%s\b" % re.escape(c), t, re.M) or (" %s" % c) in t, c


def test_meson_installs_every_page():
    r = subprocess.run(["meson", "introspect", BUILD, "--installed"], capture_output=True, text=True)
    installed = json.loads(r.stdout)
    where = {os.path.basename(src): dst for src, dst in installed.items()}
    for page in PROGRAMS:
        sec = page.rsplit(".", 1)[1]
        assert where.get(page, "").endswith("/man/man%s/%s" % (sec, page)), (page, where.get(page))


if __name__ == "__main__":
    run_tests([test_pages_render_cleanly_and_name_each_other, test_every_option_is_documented,
               test_every_feslactl_command_is_documented, test_meson_installs_every_page])
