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

    def identify(self, axes="xyz", excitation=None, accept=False, timeout=None):
        """stage.identify: measure the stage from its own trace and plan for it from now on."""
        args = {"axes": axes, "accept": accept}
        if excitation:
            args["excitation"] = excitation
        return self.call("stage.identify", timeout=timeout, **args)

    def calibrate(self, timeout=None, **args):
        """calibration.run: the daemon moves the stage in a small circle, registers the images
        and uses the measured camera <-> stage map at once (args: step_um, frames, exposure_ms,
        em_gain, max_residual_px). Takes a few seconds."""
        return self.call("calibration.run", timeout=max(self.timeout, 120) if timeout is None else timeout, **args)

    def arm(self, seconds):
        return self.call("arm", seconds=seconds)

    def disarm(self):
        return self.call("disarm")

    def cut(self, pattern, anchor=None, wait=True, timeout=None, trigger=None):
        """A cut at anchor ({"stage": [x, y, z]} or {"pixel": [u, v]}), or with trigger
        ({"phase": "T_m"|"T_p"|degrees, "target": "posterior", "timeout_s": s}) on the tracked
        posterior centrosome at that phase of its oscillation (docs/tracking.md)."""
        args = {"pattern": pattern, "wait": wait}
        if anchor is not None:
            args["anchor"] = anchor
        if trigger is not None:
            args["trigger"] = trigger
        return self.call("cut", timeout=timeout, **args)

    def cut_at_phase(self, pattern, phase="T_m", timeout_s=60, wait=True, timeout=None):
        """A phase-triggered cut on the posterior centrosome (see cut)."""
        return self.cut(pattern, wait=wait, timeout=timeout,
                        trigger={"phase": phase, "target": "posterior", "timeout_s": timeout_s})

    def abort(self):
        return self.call("abort")

    def fault_clear(self):
        return self.call("fault.clear")

    def acquire_start(self, path, **settings):
        return self.call("acquire.start", path=path, **settings)

    def acquire_stop(self, timeout=None):
        return self.call("acquire.stop", timeout=timeout)

    def protocol_run(self, protocol, dry_run=False, wait=False, timeout=None, params=None):
        """Run a protocol (a dict or a file). Its declared parameters take their defaults,
        overridden by params ({"anchor": "pixel:255,256", "embryo": 7}); file names may use
        {date}, {time} and {n}, the first number whose file does not exist yet (see
        docs/clients.md, "Per-embryo protocols")."""
        if isinstance(protocol, str):
            with open(protocol) as f:
                protocol = json.load(f)
        protocol = self.expand_protocol(protocol, params)
        return self.call("protocol.run", timeout=timeout, protocol=protocol, dry_run=dry_run,
                         wait=wait)

    def expand_protocol(self, protocol, params=None):
        """The protocol with its parameters and templates expanded (as feslactl does)."""
        values = protocol_values(protocol, params or {})
        now = time.localtime()
        builtin = {"date": time.strftime("%Y-%m-%d", now), "time": time.strftime("%H%M%S", now), "n": 1}
        counter = _uses_counter(protocol.get("steps")) or _uses_counter(values)
        while True:
            doc = dict(protocol)
            doc.pop("parameters", None)
            doc["steps"] = _expand(protocol.get("steps", []), values, builtin, "steps")
            if not counter:
                return doc
            try:
                self.call("protocol.run", protocol=doc, dry_run=True)
                return doc
            except Error as e:
                if not (e.code == "invalid_argument" and "exists" in e.message and "path" in (e.field or "")):
                    raise
            builtin["n"] += 1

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


def _anchor(text):
    """pixel:U,V or stage:X,Y,Z -> the anchor object, or None."""
    for kind, n in (("pixel", 2), ("stage", 3)):
        if isinstance(text, str) and text.startswith(kind + ":"):
            try:
                v = [float(x) for x in text[len(kind) + 1:].split(",")]
            except ValueError:
                return None
            return {kind: v} if len(v) == n and all(x == x and abs(x) != float("inf") for x in v) else None
    return None


def protocol_values(protocol, params):
    """The declared parameters' defaults, overridden by params (typed like each default)."""
    decl = protocol.get("parameters", {})
    vals = {}
    for k, d in decl.items():
        if not isinstance(d, dict) or "default" not in d:
            raise Error("invalid_argument", "parameters.%s: needs a \"default\"" % k, "parameters." + k)
        vals[k] = _anchor(d["default"]) if k == "anchor" and isinstance(d["default"], str) else d["default"]
    for k, v in params.items():
        if k not in decl:
            raise Error("invalid_argument", "%s: not a parameter of this protocol (parameters: %s)"
                        % (k, ", ".join(decl) or "none"), k)
        d = decl[k]["default"]
        if k == "anchor" or isinstance(d, dict):
            a = v if isinstance(v, dict) else _anchor(v)
            if not a:
                raise Error("invalid_argument", "%s: must be pixel:U,V or stage:X,Y,Z (got %s)" % (k, v), k)
            v = a
        elif isinstance(d, (int, float)) and not isinstance(d, bool):
            try:
                v = float(v) if not isinstance(v, (int, float)) else v
            except ValueError:
                raise Error("invalid_argument", "%s: must be a number (got %s)" % (k, v), k)
            v = int(v) if isinstance(d, int) and float(v).is_integer() else v
        vals[k] = v
    return vals


def _text(v):
    if isinstance(v, dict):
        return ",".join("%g" % x for x in next(iter(v.values())))
    return "%g" % v if isinstance(v, float) else str(v)


def _expand(v, vals, builtin, where, depth=0):
    import re
    if isinstance(v, list):
        return [_expand(x, vals, builtin, "%s[%d]" % (where, i), depth) for i, x in enumerate(v)]
    if isinstance(v, dict):
        return {k: _expand(x, vals, builtin, where + "." + k, depth) for k, x in v.items()}
    if not isinstance(v, str) or "{" not in v:
        return v
    if depth > 4:
        raise Error("invalid_argument", "%s: parameters refer to each other too deeply" % where, where)

    def value(name):
        if name in builtin:
            return builtin[name]
        if name not in vals:
            raise Error("invalid_argument", "%s: {%s} is not a parameter of this protocol" % (where, name), where)
        x = vals[name]
        return _expand(x, vals, builtin, where, depth + 1) if isinstance(x, str) else x
    whole = re.fullmatch(r"\{([^{}]+)\}", v)
    if whole:
        return value(whole.group(1))
    parts = re.split(r"(\{\{|\{[^{}]*\})", v)
    return "".join("{" if p == "{{" else _text(value(p[1:-1])) if p.startswith("{") and p.endswith("}") else p
                   for p in parts)


def _uses_counter(v):
    if isinstance(v, str):
        return "{n}" in v
    if isinstance(v, list):
        return any(_uses_counter(x) for x in v)
    if isinstance(v, dict):
        return any(_uses_counter(x) for x in v.values())
    return False


def read_run(path):
    """A run file as a dict: images (an array or a lazy dataset), frames, cuts, traces, events.

    HDF5 (.h5, .hdf5, .hdf) is read with h5py; OME-TIFF (.ome.tif, .tif, .tiff) with tifffile
    and its .events.jsonl.
    """
    if path.lower().endswith((".h5", ".hdf5", ".hdf")):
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
    i = path.find(".ome.tif")  # as the daemon names it (store_tiff.c): run.ome.tif, out.tiff -> .events.jsonl
    side = (path[:i] if i >= 0 else os.path.splitext(path)[0]) + ".events.jsonl"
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
