"""test_install — what `meson install` puts on a machine that will run the real instrument.

Installs the build into a scratch DESTDIR and checks it there: the unit passes
`systemd-analyze verify` without a single warning (and a broken copy does not, so the check
can fail), it is a notify service with a watchdog, restarts on failure, makes the beam safe
after it stops and keeps the device nodes it needs; systemd-sysusers and systemd-tmpfiles
create the user and directories from the installed files in a scratch root; the installed
feslad accepts the installed example config with the installed drivers; the udev rules are
well formed, hand devices only to group fesla and jump to a label that exists.
"""
import os
import re
import shutil
import subprocess
import sys
import tempfile

BUILD = os.environ["FESLA_BUILD_ROOT"]
PREFIX = os.environ.get("FESLA_PREFIX", "/usr/local")


def run(*cmd, **kw):
    return subprocess.run(list(cmd), capture_output=True, text=True, timeout=120, **kw)


def find(root, name):
    for d, _, files in os.walk(root):
        if name in files:
            return os.path.join(d, name)
    raise AssertionError("%s not installed under %s" % (name, root))


def unit_keys(text):
    keys = {}
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(("#", "[")) and "=" in line:
            k, v = line.split("=", 1)
            keys.setdefault(k, []).append(v)
    return keys


def check_unit(dest, unit):
    text = open(unit).read()
    k = unit_keys(text)
    assert k["Type"] == ["notify"], k.get("Type")
    assert k["Restart"] == ["on-failure"]
    assert re.fullmatch(r"\d+s?", k["WatchdogSec"][0]), k["WatchdogSec"]
    assert any("--make-safe" in v for v in k["ExecStopPost"]), k["ExecStopPost"]
    assert k["DevicePolicy"] == ["closed"]
    allowed = {v.split()[0] for v in k["DeviceAllow"]}
    assert {"char-ttyUSB", "char-ttyACM", "char-usb_device"} <= allowed, allowed
    assert k["LimitMEMLOCK"] == ["infinity"] and int(k["LimitRTPRIO"][0]) >= 40
    for breaks in ("PrivateDevices", "RestrictRealtime"):  # would take the devices or SCHED_FIFO
        assert breaks not in k or k[breaks] == ["no"], breaks
    assert not any("~@resources" in v for v in k.get("SystemCallFilter", []))
    # verify a copy whose commands point into DESTDIR: systemd checks they exist and run
    feslad = os.path.join(dest, PREFIX.lstrip("/"), "sbin", "feslad")
    assert os.access(feslad, os.X_OK), feslad
    work = tempfile.mkdtemp()
    copy = os.path.join(work, "feslad.service")
    with open(copy, "w") as f:
        f.write(text.replace(os.path.join(PREFIX, "sbin", "feslad"), feslad))
    r = run("systemd-analyze", "verify", "--man=no", copy)
    assert r.returncode == 0 and not (r.stdout + r.stderr).strip(), r.stdout + r.stderr
    broken = os.path.join(work, "x", "feslad.service")
    os.makedirs(os.path.dirname(broken))
    with open(broken, "w") as f:
        f.write(open(copy).read().replace("WatchdogSec=", "WatchdogSecs="))
    r = run("systemd-analyze", "verify", "--man=no", broken)
    assert "WatchdogSecs" in r.stdout + r.stderr, "systemd-analyze did not notice a bad key"
    shutil.rmtree(work)


def check_users_and_dirs(dest):
    root = tempfile.mkdtemp()
    os.makedirs(os.path.join(root, "etc"))
    sysusers = find(os.path.join(dest, PREFIX.lstrip("/"), "lib", "sysusers.d"), "fesla.conf")
    tmpfiles = find(os.path.join(dest, PREFIX.lstrip("/"), "lib", "tmpfiles.d"), "fesla.conf")
    r = run("systemd-sysusers", "--root=" + root, sysusers)
    assert r.returncode == 0, r.stderr
    passwd = open(os.path.join(root, "etc", "passwd")).read()
    m = re.search(r"^fesla:x:(\d+):(\d+):", passwd, re.M)
    assert m, passwd
    groups = open(os.path.join(root, "etc", "group")).read()
    assert re.search(r"^dialout:x:\d+:.*\bfesla\b", groups, re.M), groups
    r = run("systemd-tmpfiles", "--root=" + root, "--create", tmpfiles)
    assert r.returncode == 0, r.stderr
    for d in ("run/fesla", "var/lib/fesla"):
        st = os.stat(os.path.join(root, d))
        assert (st.st_uid, st.st_mode & 0o777) == (int(m.group(1)), 0o750), (d, st)
    shutil.rmtree(root)


def check_config(dest):
    feslad = os.path.join(dest, PREFIX.lstrip("/"), "sbin", "feslad")
    example = find(dest, "feslad.conf.example")
    drivers = os.path.dirname(find(dest, "fesla-pi-gcs.so"))
    r = run(feslad, "--check-config", example, "--plugin-dir", drivers)
    assert r.returncode == 0, r.stdout + r.stderr


RULE = re.compile(r'^[A-Za-z_]+(\{[^}]+\})?(==|!=|=|\+=|-=|:=)"[^"]*"$')


def check_udev(dest):
    rules = find(dest, "70-fesla.rules")
    text = open(rules).read().replace("\\\n", " ")
    labels, gotos, rules_seen = set(), set(), 0
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = [p.strip() for p in line.split(",")]
        for p in parts:
            assert RULE.match(p), "bad udev key in %r: %r" % (line, p)
        kv = dict(re.match(r'^([A-Za-z_]+(?:\{[^}]+\})?)\s*(?:==|!=|=|\+=|-=|:=)"(.*)"$', p).groups()
                  for p in parts)
        labels.update([kv["LABEL"]] if "LABEL" in kv else [])
        gotos.update([kv["GOTO"]] if "GOTO" in kv else [])
        if "GROUP" in kv:
            rules_seen += 1
            assert kv["GROUP"] == "fesla" and kv.get("MODE") == "0660", line
            assert "ATTRS{idVendor}" in kv, "a rule that gives away devices by no vendor: " + line
            assert kv.get("SYMLINK", "").startswith("fesla/"), line
    assert gotos and gotos <= labels, (gotos, labels)
    assert rules_seen >= 2
    if shutil.which("udevadm") and run("udevadm", "verify", "--help").returncode == 0:
        r = run("udevadm", "verify", rules)
        assert r.returncode == 0, r.stdout + r.stderr


def main():
    if not shutil.which("systemd-analyze"):
        print("skipped: systemd-analyze is not installed (Debian package systemd)")
        sys.exit(77)
    dest = tempfile.mkdtemp(prefix="fesla-destdir-")
    try:
        r = run("meson", "install", "--no-rebuild", "--quiet", "-C", BUILD, "--destdir", dest)
        assert r.returncode == 0, r.stdout + r.stderr
        unit = find(os.path.join(dest, PREFIX.lstrip("/"), "lib", "systemd", "system"), "feslad.service")
        for name, check in (("unit", lambda: check_unit(dest, unit)),
                            ("users and directories", lambda: check_users_and_dirs(dest)),
                            ("example config", lambda: check_config(dest)),
                            ("udev rules", lambda: check_udev(dest))):
            check()
            print("ok   %s" % name)
    finally:
        shutil.rmtree(dest)


if __name__ == "__main__":
    main()
