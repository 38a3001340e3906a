"""harness.py — start a real feslad on temporary ipc:// endpoints and talk to it over ZeroMQ.

Used by the daemon, integration and client suites. Every daemon gets its own directory (its
endpoints, its config, its log); stop() sends SIGTERM and returns the exit status, so a test
can assert that the daemon shut down cleanly. The log is printed when a test fails.
"""
import json
import os
import signal
import subprocess
import tempfile
import time

import zmq

FESLAD = os.path.abspath(os.environ.get("FESLAD", "feslad"))
PATTERNS = os.environ.get("FESLA_EXAMPLES", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "patterns", "examples"))


def pattern(name):
    with open(os.path.join(PATTERNS, name + ".json")) as f:
        return json.load(f)


class Daemon:
    def __init__(self, config=None, args=(), env=None, wait=True, preexec=None):
        self.dir = tempfile.mkdtemp(prefix="feslad-test-")
        self.command = "ipc://%s/command" % self.dir
        self.events = "ipc://%s/events" % self.dir
        cmd = [FESLAD, "--command", self.command, "--events", self.events,
               "--data-dir", os.path.join(self.dir, "data")]
        if config is None:
            cmd.append("--sim")
        else:
            path = os.path.join(self.dir, "feslad.conf")
            with open(path, "w") as f:
                f.write(config)
            cmd += ["--config", path]
        cmd += list(args)
        self.log_path = os.path.join(self.dir, "log")
        self.log = open(self.log_path, "w")
        e = dict(os.environ)
        e.update(env or {})
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=e,
                                     preexec_fn=preexec)
        self.ctx = zmq.Context()
        self.sock = self.dealer()
        self.next_id = 0
        if wait:
            self.wait_ready()

    def dealer(self, curve=None):
        s = self.ctx.socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        if curve:
            s.curve_secretkey, s.curve_publickey, s.curve_serverkey = curve
        s.connect(self.command)
        return s

    def subscriber(self, topics=("",), curve=None):
        s = self.ctx.socket(zmq.SUB)
        s.setsockopt(zmq.LINGER, 0)
        if curve:
            s.curve_secretkey, s.curve_publickey, s.curve_serverkey = curve
        for t in topics:
            s.setsockopt_string(zmq.SUBSCRIBE, t)
        s.connect(self.events)
        time.sleep(0.2)  # let the subscription reach the publisher
        return s

    def wait_ready(self, timeout=20):
        end = time.time() + timeout
        while time.time() < end:
            if self.proc.poll() is not None:
                raise RuntimeError("feslad exited with %s:\n%s" % (self.proc.returncode, self.text()))
            try:
                if self.call("status", timeout=0.5)["ok"]:
                    return
            except TimeoutError:
                pass
        raise RuntimeError("feslad did not answer in %s s:\n%s" % (timeout, self.text()))

    def send_raw(self, frames, sock=None):
        (sock or self.sock).send_multipart(frames)

    def recv(self, sock=None, timeout=10):
        s = sock or self.sock
        if not s.poll(int(timeout * 1000)):
            raise TimeoutError("no reply in %s s" % timeout)
        return json.loads(s.recv_multipart()[-1])

    def request(self, cmd, args=None, sock=None, timeout=10, **kw):
        self.next_id += 1
        msg = {"id": self.next_id, "cmd": cmd}
        if args is not None:
            msg["args"] = args
        elif kw:
            msg["args"] = kw
        s = sock or self.sock
        s.send_json(msg)
        end = time.time() + timeout
        while True:  # replies to requests that timed out earlier are skipped
            r = self.recv(s, max(0.001, end - time.time()))
            if r.get("id") == self.next_id:
                return r

    def call(self, cmd, timeout=10, sock=None, **args):
        return self.request(cmd, args, sock=sock, timeout=timeout)

    def ok(self, cmd, timeout=10, **args):
        r = self.call(cmd, timeout=timeout, **args)
        assert r["ok"], (cmd, r)
        return r["result"]

    def error(self, cmd, code, timeout=10, **args):
        r = self.call(cmd, timeout=timeout, **args)
        assert not r["ok"], (cmd, r)
        assert r["error"]["code"] == code, (cmd, code, r)
        return r["error"]

    def text(self):
        if not self.log.closed:
            self.log.flush()
        with open(self.log_path) as f:
            return f.read()

    def __enter__(self):
        return self

    def __exit__(self, etype, value, tb):
        rc = self.stop()
        if etype is not None:
            print("---- feslad log (%s) ----\n%s" % (self.dir, self.text()))
        elif rc != 0:
            raise AssertionError("feslad exited with %s:\n%s" % (rc, self.text()))
        return False

    def stop(self, sig=signal.SIGTERM, timeout=20):
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                raise
        self.ctx.destroy(linger=0)
        self.log.close()
        return self.proc.returncode


def events(sub, timeout=5, until=None):
    """Events (topic, dict) until `until(topic, ev)` is true or the time is up."""
    out = []
    end = time.time() + timeout
    while time.time() < end:
        if sub.poll(50):
            topic, body = sub.recv_multipart()
            ev = (topic.decode(), json.loads(body))
            out.append(ev)
            if until and until(*ev):
                break
    return out


def run_tests(tests):
    """A tiny runner: each test gets a fresh daemon from its own body; failures print the log."""
    import sys
    import traceback
    failed = 0
    only = sys.argv[1:]
    for t in tests:
        if only and t.__name__ not in only:
            continue
        t0 = time.time()
        try:
            t()
            print("ok   %-40s %.2f s" % (t.__name__, time.time() - t0), flush=True)
        except Exception:
            failed += 1
            print("FAIL %s" % t.__name__, flush=True)
            traceback.print_exc()
    sys.exit(1 if failed else 0)
