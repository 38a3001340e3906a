"""test_auth — CURVE authentication with roles (DESIGN §7), on a real feslad.

An unlisted key gets no connection at all (the ZAP handler refuses it before any command is
read), an observer may look but not move or fire, an operator may do everything; events need
a listed key too. Without auth, a non-local endpoint is refused at start-up.
"""
import os
import subprocess
import time

import zmq

from harness import FESLAD, Daemon, events, run_tests

SIM = "".join("[%s]\ndriver = sim\nworld = a\n" % s for s in ("stage", "shutter", "gate", "camera"))


def keys(tmp):
    server_pub, server_sec = zmq.curve_keypair()
    obs = zmq.curve_keypair()
    op = zmq.curve_keypair()
    stranger = zmq.curve_keypair()
    with open(os.path.join(tmp, "server.key"), "wb") as f:
        f.write(server_sec + b"\n")
    with open(os.path.join(tmp, "clients"), "wb") as f:
        f.write(b"# who may connect\n" + obs[0] + b" observer\n" + op[0] + b" operator\n")
    return server_pub, obs, op, stranger


def curve(pair, server_pub):
    pub, sec = pair
    return (sec, pub, server_pub)


def test_roles_and_refusal():
    import tempfile
    tmp = tempfile.mkdtemp(prefix="fesla-keys-")
    server_pub, obs, op, stranger = keys(tmp)
    conf = "[daemon]\nauth = curve\nserver_key = %s/server.key\nclients = %s/clients\n" % (tmp, tmp) + SIM
    d = Daemon(conf, wait=False)
    try:
        d.sock = d.dealer(curve(op, server_pub))
        d.wait_ready()
        assert d.ok("hello")["role"] == "operator" and d.ok("hello")["auth"] == "curve"
        d.ok("arm", seconds=1)
        d.ok("disarm")
        o = d.dealer(curve(obs, server_pub))
        h = d.call("hello", sock=o)
        assert h["ok"] and h["result"]["role"] == "observer", h
        assert d.call("status", sock=o)["ok"]
        assert d.call("config.get", sock=o)["ok"]
        for cmd, args in (("arm", {"seconds": 1}), ("stage.move", {"x": 101}), ("abort", {}),
                          ("cut", {"pattern": {"type": "plane", "normal": [1, 0, 0], "width": 2,
                                               "height": 2}, "anchor": {"stage": [100, 100, 100]}}),
                          ("fault.clear", {}), ("disarm", {})):
            r = d.call(cmd, sock=o, **args)
            assert not r["ok"] and r["error"]["code"] == "not_permitted", (cmd, r)
        p = d.call("plan", sock=o, pattern={"type": "plane", "normal": [1, 0, 0], "width": 2, "height": 2})
        assert p["ok"], p
        # a key that is not listed: the handshake is refused, no reply ever comes
        s = d.dealer(curve(stranger, server_pub))
        s.send_json({"id": 1, "cmd": "hello"})
        assert not s.poll(1500), "an unlisted key got an answer"
        # no CURVE at all
        plain = d.dealer()
        plain.send_json({"id": 1, "cmd": "hello"})
        assert not plain.poll(1000), "a plain client got an answer"
        # events: listed keys only
        sub = d.subscriber(("state",), curve(obs, server_pub))
        bad = d.subscriber(("state",), curve(stranger, server_pub))
        d.ok("arm", seconds=1)
        got = events(sub, timeout=2, until=lambda t, e: t == "state")
        assert got, "the observer got no events"
        assert not events(bad, timeout=0.5), "an unlisted subscriber got events"
        log = d.text()
        assert "refused" in log and "admitted as observer" in log, log
    finally:
        assert d.stop() == 0, d.text()


def test_remote_endpoint_needs_auth():
    r = subprocess.run([FESLAD, "--sim", "--command", "tcp://0.0.0.0:57123", "--events",
                        "ipc:///tmp/fesla-auth-test-events"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 1, r
    assert "not a local endpoint" in r.stderr and "auth = curve" in r.stderr, r.stderr


def test_bad_key_files_name_the_key():
    import tempfile
    tmp = tempfile.mkdtemp(prefix="fesla-keys-")
    with open(os.path.join(tmp, "server.key"), "w") as f:
        f.write("not a key\n")
    with open(os.path.join(tmp, "clients"), "w") as f:
        f.write("")
    conf = "[daemon]\nauth = curve\nserver_key = %s/server.key\nclients = %s/clients\n" % (tmp, tmp) + SIM
    path = os.path.join(tmp, "feslad.conf")
    with open(path, "w") as f:
        f.write(conf)
    r = subprocess.run([FESLAD, "--config", path, "--command", "ipc://%s/c" % tmp, "--events",
                        "ipc://%s/e" % tmp], capture_output=True, text=True, timeout=30)
    assert r.returncode == 1 and "server_key" in r.stderr and "Z85" in r.stderr, r


if __name__ == "__main__":
    run_tests([test_roles_and_refusal, test_remote_endpoint_needs_auth, test_bad_key_files_name_the_key])
