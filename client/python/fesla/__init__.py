"""fesla — drive feslad, the fesla laser ablation microscope daemon, from Python (API v1).

    import fesla
    c = fesla.Client()                       # the default local endpoints
    c.arm(30)
    r = c.cut(pattern, anchor={"stage": [100, 100, 100]})
    for topic, event in c.events(["cut"], timeout=5):
        ...
    run = fesla.read_run("/var/lib/fesla/run.h5")   # frames, cuts, traces

Each command is a method returning the reply's result as a dict; a refusal raises
fesla.Error(code, message, field). Needs python3-zmq; read_run needs python3-h5py (HDF5) or
python3-tifffile (OME-TIFF). A Client is not thread-safe: use one per thread.
"""
import json
import os
import time

import zmq

__all__ = ["Client", "Error", "read_run", "DEFAULT_COMMAND", "DEFAULT_EVENTS", "draw"]

DEFAULT_COMMAND = "ipc:///run/fesla/command"
DEFAULT_EVENTS = "ipc:///run/fesla/events"


class Error(Exception):
    """A command the daemon refused; or code "connection" (no daemon, or it refused this
    client) or "timeout" (no reply in time)."""

    def __init__(self, code, message, field=None):
        super().__init__("%s: %s" % (code, message))
        self.code, self.message, self.field = code, message, field


class Client:
    """A connection to feslad: commands on a DEALER socket, events on a SUB socket.

    curve: (client_public, client_secret, server_public) Z85 keys for [daemon] auth = curve.
    timeout: how long a call waits for its reply; connect_timeout: how long it waits for a
    connection first (no daemon, or one that refuses this client: Error "connection").
    """

    def __init__(self, command=None, events=None, curve=None, timeout=30.0, connect_timeout=1.0):
        self.command = command or os.environ.get("FESLA_ENDPOINT", DEFAULT_COMMAND)
        self.events_endpoint = events or os.environ.get("FESLA_EVENTS", DEFAULT_EVENTS)
        self.timeout = timeout
        self.connect_timeout = connect_timeout
        self._ctx = zmq.Context()
        self._curve = curve
        self._sock = self._socket(zmq.DEALER)
        # a request is queued only on a completed (and admitted) connection, so a missing
        # daemon shows as a socket that never becomes writable
        self._sock.setsockopt(zmq.IMMEDIATE, 1)
        self._monitor = self._sock.get_monitor_socket(
            zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL |
            zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL)
        self._refused = None
        self._sock.connect(self.command)
        self._sub = None
        self._id = 0

    def _socket(self, kind):
        s = self._ctx.socket(kind)
        s.setsockopt(zmq.LINGER, 0)
        if self._curve:
            pub, sec, server = (k.encode() if isinstance(k, str) else k for k in self._curve)
            s.curve_publickey, s.curve_secretkey, s.curve_serverkey = pub, sec, server
        return s

    def close(self):
        self._ctx.destroy(linger=0)

    def _wait_connected(self, cmd):
        end = time.monotonic() + self.connect_timeout
        poller = zmq.Poller()
        poller.register(self._sock, zmq.POLLOUT)
        poller.register(self._monitor, zmq.POLLIN)
        while True:
            left = end - time.monotonic()
            ready = dict(poller.poll(max(0, int(left * 1000))))
            if self._sock in ready:
                return
            while self._monitor.poll(0):
                self._refused = int.from_bytes(self._monitor.recv_multipart()[0][:2], "little")
            if left <= 0:
                break
        if self._refused == zmq.EVENT_HANDSHAKE_FAILED_AUTH:
            why = "refused this client's CURVE key (not in its clients file)"
        elif self._refused:
            why = "refused the handshake (CURVE on one side only, or the wrong server key?)"
        else:
            why = ("did not answer: nothing accepted the connection within %.1f s; is feslad "
                   "running, with these endpoints?" % self.connect_timeout)
        raise Error("connection", "%s: feslad at %s %s" % (cmd, self.command, why))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- commands ---------------------------------------------------------------------------

    def call(self, cmd, timeout=None, **args):
        """Any command: the result dict, or fesla.Error."""
        self._wait_connected(cmd)
        self._id += 1
        rid = self._id
        self._sock.send_json({"id": rid, "cmd": cmd, "args": args})
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            left = end - time.monotonic()
            if left <= 0 or not self._sock.poll(int(left * 1000)):
                raise Error("timeout", "%s: no reply from feslad at %s" % (cmd, self.command))
            reply = self._sock.recv_json()
            if reply.get("id") != rid:  # a late reply to a call that timed out
                continue
            if reply.get("ok"):
                return reply.get("result", {})
            e = reply.get("error", {})
            raise Error(e.get("code", "internal"), e.get("message", ""), e.get("field"))

    def hello(self):
        return self.call("hello")

    def status(self):
        return self.call("status")

    def config(self):
        return self.call("config.get")

    def move(self, x=None, y=None, z=None, wait=True):
        args = {k: v for k, v in (("x", x), ("y", y), ("z", z)) if v is not None}
        return self.call("stage.move", wait=wait, **args)

    def plan(self, pattern, anchor=None, detail=False):
        args = {"pattern": pattern, "detail": detail}
        if anchor is not None:
            args["anchor"] = anchor
        return self.call("plan", **args)

    def arm(self, seconds):
        return self.call("arm", seconds=seconds)

    def disarm(self):
        return self.call("disarm")

    def cut(self, pattern, anchor, wait=True, timeout=None):
        return self.call("cut", timeout=timeout, pattern=pattern, anchor=anchor, wait=wait)

    def abort(self):
        return self.call("abort")

    def fault_clear(self):
        return self.call("fault.clear")

    def acquire_start(self, path, **settings):
        return self.call("acquire.start", path=path, **settings)

    def acquire_stop(self, timeout=None):
        return self.call("acquire.stop", timeout=timeout)

    def protocol_run(self, protocol, dry_run=False, wait=False, timeout=None):
        if isinstance(protocol, str):
            with open(protocol) as f:
                protocol = json.load(f)
        return self.call("protocol.run", timeout=timeout, protocol=protocol, dry_run=dry_run,
                         wait=wait)

    def protocol_abort(self):
        return self.call("protocol.abort")

    # ---- events -----------------------------------------------------------------------------

    def subscribe(self, topics=("",)):
        if self._sub is None:
            self._sub = self._socket(zmq.SUB)
            self._sub.connect(self.events_endpoint)
        for t in topics:
            self._sub.setsockopt_string(zmq.SUBSCRIBE, t)

    def events(self, topics=None, timeout=None):
        """Yield (topic, event) as they come; stops after `timeout` seconds (None: never)."""
        if topics is not None or self._sub is None:
            self.subscribe(topics or ("",))
        end = None if timeout is None else time.monotonic() + timeout
        while end is None or time.monotonic() < end:
            wait = 100 if end is None else max(0, min(100, int((end - time.monotonic()) * 1000)))
            if self._sub.poll(wait):
                topic, body = self._sub.recv_multipart()
                yield topic.decode(), json.loads(body)


def read_run(path):
    """A run file as a dict: images (an array or a lazy dataset), frames, cuts, traces, events.

    HDF5 (.h5) is read with h5py; OME-TIFF (.ome.tif) with tifffile and its .events.jsonl.
    """
    if path.endswith(".h5"):
        import h5py
        f = h5py.File(path, "r")
        frames = f["frames"][:]
        cuts = []
        for row in f["cuts"][:]:
            c = {k: (row[k].decode() if isinstance(row[k], bytes) else row[k].item())
                 for k in row.dtype.names}
            c["pattern"] = json.loads(c["pattern"]) if c["pattern"] and not c["pattern"].endswith("...") else c["pattern"]
            cuts.append(c)
        traces = {}
        if "traces" in f and len(f["traces"]):
            traces = {int(k): f["traces"][k][:] for k in f["traces"]}
        elif "trace_log" in f:  # a file whose writer never closed it
            log = f["trace_log"][:]
            for cid in set(int(x) for x in log[:, 0]):
                traces[cid] = log[log[:, 0] == cid][:, 1:]
        events = [{"t_ns": int(e["t_ns"]), "topic": e["topic"].decode(), "json": e["json"].decode()}
                  for e in f["events"][:]]
        return {"format": "hdf5", "file": f, "images": f["images"], "frames": frames, "cuts": cuts,
                "traces": traces, "events": events,
                "config": json.loads(f.attrs["config"]), "calibration": json.loads(f.attrs["calibration"]),
                "acquisition": json.loads(f.attrs["acquisition"]) if "acquisition" in f.attrs else None}
    import numpy as np
    import tifffile
    side = path[:-len(".ome.tif")] + ".events.jsonl" if path.endswith(".ome.tif") else path + ".events.jsonl"
    records = []
    with open(side) as f:
        for line in f:
            if line.endswith("\n"):
                records.append(json.loads(line))
    run = next((r for r in records if r["type"] == "run"), {})
    frames = [r for r in records if r["type"] == "frame"]
    traces = {r["cut_id"]: np.array(r["data"]) for r in records if r["type"] == "trace"}
    return {"format": "ome-tiff", "images": tifffile.imread(path), "frames": frames,
            "cuts": [r for r in records if r["type"] == "cut"], "traces": traces,
            "events": [r for r in records if r["type"] == "event"],
            "config": run.get("config"), "calibration": run.get("calibration"),
            "acquisition": {k: run[k] for k in ("pixel_um", "exposure_s", "interval_s", "em_gain",
                                                 "binning", "roi") if k in run}}
