#!/usr/bin/env python3
"""feslad --list-drivers / --describe: one line per module, options documented, refusals."""
import os
import re
import subprocess
import sys

FESLAD = os.environ["FESLAD"]
fails = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        fails.append(what)


r = subprocess.run([FESLAD, "--list-drivers"], capture_output=True, text=True)
lines = r.stdout.splitlines()
check(r.returncode == 0, "--list-drivers exits 0")
check(any(re.fullmatch(r"sim stage shutter gate camera \u2014 .+", ln) for ln in lines),
      "sim listed as NAME KINDS... \u2014 description")
r = subprocess.run([FESLAD, "--describe", "sim"], capture_output=True, text=True)
check(r.returncode == 0 and "[camera] driver = sim" in r.stdout and "fault_drop_every" in r.stdout,
      "--describe sim documents every device's options")
r = subprocess.run([FESLAD, "--describe", "nope"], capture_output=True, text=True)
check(r.returncode == 2 and "no driver module named nope" in r.stderr, "--describe nope refused")
# a directory holding a stale module: reported, the others still listed
r = subprocess.run([FESLAD, "--list-drivers", "--plugin-dir", os.environ["FESLA_TEST_MODULES"]],
                   capture_output=True, text=True)
check(r.returncode == 0 and "fesla-bad-abi.so: built for driver ABI 99" in r.stderr
      and "fesla-no-entry.so: not a fesla driver" in r.stderr, "every bad module is reported by name")
r = subprocess.run([FESLAD, "--list-drivers", "--plugin-dir", "/nonexistent"], capture_output=True,
                   text=True)
check(r.returncode == 1 and "/nonexistent" in r.stderr, "a missing plugin directory is an error")
sys.exit(1 if fails else 0)
