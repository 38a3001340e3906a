"""fesla.draw — pictures of cuts that explain themselves: SVG plan drawings and annotated frames.

One colour scheme everywhere (feslactl plan --svg, scripts/draw_plan.py, the demo's pages and
fesla-view use the same, docs/view.md "Pictures"):

    surface to cut     pale green   COLORS["surface"]
    planned path       grey         COLORS["path"]      (the commanded focus path)
    modelled path      blue         COLORS["actual"]    (what the stage model says it does)
    pulses             red          COLORS["pulses"]    (predicted, or delivered from the trace)
    anchor             black cross  COLORS["anchor"]    (the sample origin, e.g. a centrosome)
    keep-out           orange       COLORS["keep_out"]

A plan is drawn three times at one scale: as the camera shows it (image u to the right, v
down, through the calibration: with the default one, sample +y is image-down), and in the
sample frame from the side (x-z) and the end (y-z). Each panel has a scale bar in µm.

Pure functions of their inputs (numpy only); no I/O except png() and the writers' callers.
"""
import base64
import math
import struct
import zlib

import numpy as np

COLORS = {"surface": "#a8d5a2", "path": "#9a9a9a", "actual": "#1f77b4", "pulses": "#d62728",
          "anchor": "#000000", "keep_out": "#ff7f0e", "outline": "#ff3b30", "text": "#222222"}

IDENTITY = {"R": [1, 0, 0, 0, 1, 0, 0, 0, 1], "image_to_stage": [1, 0, 0, 1], "um_per_pixel": 1.0}


# ---- geometry ---------------------------------------------------------------------------------

def _unit(v):
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


def _frame(axis):
    """e1 orthogonal to axis (x made orthogonal to it, y if axis is x), e2 = axis x e1."""
    a = _unit(axis)
    x = np.array([0.0, 1, 0]) if abs(a[0]) > 0.999 else np.array([1.0, 0, 0])
    e1 = _unit(x - x.dot(a) * a)
    return e1, np.cross(a, e1)


def surface_points(p):
    """Points on a pattern's surface (DESIGN §3), in the sample frame, µm: a wire frame."""
    t = p.get("type")
    if t == "multi":
        parts = [surface_points(q) for q in p.get("parts", [])]
        return np.vstack(parts) if parts else np.zeros((0, 3))
    c = np.asarray(p.get("center", [0, 0, 0]), float)
    out = []
    if t == "plane":
        n = _unit(p.get("normal", [1, 0, 0]))
        up = np.asarray(p.get("up", [0, 0, 1]), float)
        v = _unit(up - up.dot(n) * n)
        u = np.cross(v, n)
        w, h = p["width"], p["height"]
        for i in range(41):
            for j in range(41):
                if i % 10 == 0 or j % 10 == 0:
                    out.append(c + (i / 40 - 0.5) * w * u + (j / 40 - 0.5) * h * v)
    elif t == "cup":
        a = _unit(p.get("opening", [0, 1, 0]))
        e1, e2 = _frame(a)
        half = math.radians(p["opening_half_angle_deg"])
        R = p["radius"]
        for i in range(13):
            th = half + (math.pi - half) * i / 12
            for j in range(90):
                ph = 2 * math.pi * j / 90
                out.append(c + R * math.cos(th) * a + R * math.sin(th) * (math.cos(ph) * e1 + math.sin(ph) * e2))
    elif t in ("arc", "cylinder"):
        a = _unit(p.get("axis", [0, 0, 1] if t == "arc" else [0, 1, 0]))
        e1, e2 = _frame(a)
        R = p["radius"]
        start = math.radians(p.get("start_deg", 0)) if t == "arc" else 0
        span = math.radians(p.get("span_deg", 360)) if t == "arc" else 2 * math.pi
        length = p.get("height", 0) if t == "arc" else p.get("length", 0)
        for i in range(91):
            th = start + span * i / 90
            for j in range(5):
                out.append(c + R * (math.cos(th) * e1 + math.sin(th) * e2) + (j / 4 - 0.5) * length * a)
    return np.array(out) if out else np.zeros((0, 3))


def keep_outs(p):
    """(center, radius) of every keep-out sphere of a pattern and its parts."""
    out = [(np.asarray(k["center"], float), float(k["radius"])) for k in p.get("keep_out", [])]
    for q in p.get("parts", []):
        out += keep_outs(q)
    return out


def image_offsets_um(cal, p):
    """Where sample points p (N x 3, relative to the anchor) appear in the image, relative to the
    anchor's pixel, in µm along the image axes (u right, v down).

    The daemon's map (daemon/calibration.c): a sample point p is under the focus at stage
    anchor - R p; the image shows stage offsets through image_to_stage M, so the image offset is
    M^T (R p)_xy (M is a rotation, possibly with a flip)."""
    R = np.asarray(cal.get("R", IDENTITY["R"]), float).reshape(3, 3)
    M = np.asarray(cal.get("image_to_stage", IDENTITY["image_to_stage"]), float).reshape(2, 2)
    q = np.atleast_2d(np.asarray(p, float)) @ R.T
    return q[:, :2] @ M


def sample_to_pixel(cal, anchor, stage, p):
    """Full-sensor pixels (u, v) where sample points p (relative to the stage anchor) appear in a
    frame taken with the stage at `stage`: u = f + M^T (stage - anchor + R p)_xy / k."""
    R = np.asarray(cal["R"], float).reshape(3, 3)
    M = np.asarray(cal["image_to_stage"], float).reshape(2, 2)
    d = np.asarray(stage, float) - np.asarray(anchor, float) + np.atleast_2d(np.asarray(p, float)) @ R.T
    return np.asarray(cal["focus_pixel"], float) + (d[:, :2] @ M) / cal["um_per_pixel"]


def delivered_pulses(trace, rep_rate_hz):
    """Delivered pulse positions (sample frame) from a cut's trace [t_s, x, y, z, gate, shutter]
    (the gate and shutter as they acted on the beam): a pulse at every t_k = k / rep rate where
    both were on, at the recorded position (linearly interpolated)."""
    tr = np.asarray(trace, float)
    if len(tr) < 2:
        return np.zeros((0, 3))
    t = tr[:, 0]
    tk = np.arange(math.ceil(t[0] * rep_rate_hz), math.floor(t[-1] * rep_rate_hz) + 1) / rep_rate_hz
    i = np.clip(np.searchsorted(t, tk, side="right") - 1, 0, len(t) - 1)
    on = (tr[i, 4] > 0.5) & (tr[i, 5] > 0.5)
    return np.stack([np.interp(tk[on], t, tr[:, k]) for k in (1, 2, 3)], axis=1)


def nice_length(span):
    """A round length near a fifth of span: 1, 2 or 5 times a power of ten."""
    if not span > 0:
        return 1.0
    target = span / 5
    e = 10 ** math.floor(math.log10(target))
    return min((m * e for m in (1, 2, 5, 10)), key=lambda v: abs(v - target))


# ---- SVG ----------------------------------------------------------------------------------------

def _esc(s):
    return str(s).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _scale_bar(x, y, um, px_per_um, color="#222"):
    w = um * px_per_um
    label = ("%g µm" % um)
    return ['<line x1="%.1f" y1="%.1f" x2="%.1f" y2="%.1f" stroke="%s" stroke-width="3"/>' % (x, y, x + w, y, color),
            '<text x="%.1f" y="%.1f" font-size="11" fill="%s" text-anchor="middle">%s</text>'
            % (x + w / 2, y - 5, color, label)]


def _arrow(x, y, dx, dy, label, color="#444"):
    n = math.hypot(dx, dy) or 1
    ux, uy = dx / n, dy / n
    hx, hy = x + dx, y + dy
    head = [(hx - 6 * ux + 3 * uy, hy - 6 * uy - 3 * ux), (hx - 6 * ux - 3 * uy, hy - 6 * uy + 3 * ux)]
    return ['<line x1="%.1f" y1="%.1f" x2="%.1f" y2="%.1f" stroke="%s" stroke-width="1.2"/>' % (x, y, hx, hy, color),
            '<polygon points="%.1f,%.1f %.1f,%.1f %.1f,%.1f" fill="%s"/>' % (hx, hy, *head[0], *head[1], color),
            '<text x="%.1f" y="%.1f" font-size="11" fill="%s" text-anchor="middle">%s</text>'
            % (hx + 10 * ux, hy + 10 * uy + 4, color, _esc(label))]


def legend(x, y, items):
    """A row of (kind, text) swatches; kind in COLORS ("path"/"actual" lines, others dots)."""
    out, cx = [], x
    for kind, text in items:
        col = COLORS[kind]
        if kind in ("path", "actual", "outline"):
            out.append('<line x1="%g" y1="%g" x2="%g" y2="%g" stroke="%s" stroke-width="2"/>' % (cx, y - 4, cx + 16, y - 4, col))
        elif kind == "anchor":
            out.append('<path d="M%g %gl8 8m0 -8l-8 8" stroke="%s" stroke-width="1.5"/>' % (cx + 4, y - 8, col))
        elif kind == "keep_out":
            out.append('<circle cx="%g" cy="%g" r="5" fill="none" stroke="%s" stroke-dasharray="2 2"/>' % (cx + 8, y - 4, col))
        else:  # a square, so that every circle in a drawing is a point of the plan
            out.append('<rect x="%g" y="%g" width="8" height="8" fill="%s"/>' % (cx + 4, y - 8, col))
        out.append('<text x="%g" y="%g" font-size="12" fill="%s">%s</text>' % (cx + 21, y, COLORS["text"], _esc(text)))
        cx += 30 + 6.6 * len(text)
    return out


def plan_svg(pattern, path=None, actual=None, pulses=None, cal=None, title="", subtitle=""):
    """An SVG (text) of a plan: the surface, the planned path, the modelled path and the pulses,
    drawn as the camera shows them and from two sides of the sample frame, at one scale.

    path, actual, pulses: N x 3 in the sample frame (µm); cal: config.get's calibration (None:
    the default calibration, image axes = sample x, y)."""
    cal = cal or IDENTITY
    surf = surface_points(pattern)
    layers = [("surface", surf), ("path", path), ("actual", actual), ("pulses", pulses)]
    layers = [(k, np.asarray(v, float).reshape(-1, 3)) for k, v in layers if v is not None and len(v)]
    allp = np.vstack([v for _, v in layers] + [np.zeros((1, 3))])
    img = image_offsets_um(cal, allp)
    P, M, top = 300, 40, 64
    # one scale for all panels: the largest extent in any of them, with a margin
    ext = max(np.ptp(img, axis=0).max(), np.ptp(allp, axis=0).max(), 1e-3) * 1.15
    k = P / ext
    views = [("camera view (as imaged: u right, v down)", None),
             ("sample frame, side: x right, z up", (0, 2)), ("sample frame, end: y right, z up", (1, 2))]
    W = 3 * P + 4 * M
    H = top + P + 76
    svg = ['<svg xmlns="http://www.w3.org/2000/svg" width="%d" height="%d" viewBox="0 0 %d %d" '
           'font-family="sans-serif">' % (W, H, W, H), '<rect width="100%" height="100%" fill="white"/>',
           '<text x="%d" y="22" font-size="15" fill="%s">%s</text>' % (M, COLORS["text"], _esc(title)),
           '<text x="%d" y="42" font-size="12" fill="#555">%s</text>' % (M, _esc(subtitle))]
    for vi, (name, axes) in enumerate(views):
        ox, oy = M + vi * (P + M), top
        if axes is None:
            def proj(q):
                d = image_offsets_um(cal, q)
                return d[:, 0], d[:, 1]  # v grows downward, as in the image
            lo = img.min(0)
            hi = img.max(0)
        else:
            a, b = axes

            def proj(q, a=a, b=b):
                q = np.atleast_2d(q)
                return q[:, a], -q[:, b]  # z up
            lo = np.array([allp[:, a].min(), -allp[:, b].max()])
            hi = np.array([allp[:, a].max(), -allp[:, b].min()])
        mid = (lo + hi) / 2

        def xy(q):
            X, Y = proj(q)
            return ox + P / 2 + (X - mid[0]) * k, oy + P / 2 + (Y - mid[1]) * k
        svg.append('<rect x="%g" y="%g" width="%d" height="%d" fill="#fbfbfb" stroke="#ccc"/>' % (ox, oy, P, P))
        svg.append('<text x="%g" y="%g" font-size="12" fill="%s">%s</text>' % (ox, oy - 8, COLORS["text"], _esc(name)))
        for kind, pts in layers:
            X, Y = xy(pts)
            if kind in ("path", "actual"):
                step = max(1, len(pts) // 4000)
                svg.append('<polyline fill="none" stroke="%s" stroke-width="%s" points="%s"/>'
                           % (COLORS[kind], 0.8 if kind == "path" else 0.6,
                              " ".join("%.1f,%.1f" % q for q in zip(X[::step], Y[::step]))))
            else:
                r = 1.0 if kind == "surface" else 0.9
                svg += ['<circle cx="%.1f" cy="%.1f" r="%g" fill="%s"/>' % (x, y, r, COLORS[kind]) for x, y in zip(X, Y)]
        for c, r in keep_outs(pattern):
            X, Y = xy(c)
            svg.append('<circle cx="%.1f" cy="%.1f" r="%.1f" fill="none" stroke="%s" stroke-dasharray="3 2"/>'
                       % (X[0], Y[0], r * k, COLORS["keep_out"]))
        X, Y = xy(np.zeros((1, 3)))
        svg.append('<path d="M%.1f %.1fl8 8m0 -8l-8 8" stroke="%s" stroke-width="1.5"/>' % (X[0] - 4, Y[0] - 4, COLORS["anchor"]))
        svg += _scale_bar(ox + 12, oy + P - 12, nice_length(ext), k)
        if axes is None:  # where the sample's axes point in the image
            ex = image_offsets_um(cal, [[1, 0, 0]])[0]
            ey = image_offsets_um(cal, [[0, 1, 0]])[0]
            cx, cy = ox + P - 40, oy + P - 40
            svg += _arrow(cx, cy, 22 * ex[0], 22 * ex[1], "x")
            svg += _arrow(cx, cy, 22 * ey[0], 22 * ey[1], "y")
            if "focus_pixel" in cal:  # a real calibration, not the default orientation
                svg.append('<text x="%g" y="%g" font-size="10" fill="#666">1 px = %.3g µm</text>'
                           % (ox + P - 92, oy + 14, cal["um_per_pixel"]))
    items = [("surface", "surface to cut")]
    kinds = {kk for kk, _ in layers}
    if "path" in kinds:
        items.append(("path", "planned path"))
    if "actual" in kinds:
        items.append(("actual", "modelled stage path"))
    if "pulses" in kinds:
        items.append(("pulses", "pulses (%d)" % len(dict(layers)["pulses"])))
    items.append(("anchor", "anchor"))
    if keep_outs(pattern):
        items.append(("keep_out", "keep-out"))
    svg += legend(M, top + P + 36, items)
    svg.append('<text x="%d" y="%d" font-size="11" fill="#666">x: anterior to posterior, y: transverse, '
               'z: optical axis; all lengths in µm</text>' % (M, top + P + 62))
    svg.append("</svg>")
    return "\n".join(svg)


# ---- frames -------------------------------------------------------------------------------------

def png(img):
    """An 8-bit greyscale PNG (bytes) from a 2-D uint8 array, with zlib alone."""
    img = np.ascontiguousarray(img, np.uint8)
    h, w = img.shape
    raw = b"".join(b"\x00" + img[y].tobytes() for y in range(h))

    def chunk(t, data):
        return struct.pack(">I", len(data)) + t + data + struct.pack(">I", zlib.crc32(t + data) & 0xffffffff)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)) +
            chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def stretch(a, lo, hi):
    return (np.clip((np.asarray(a, float) - lo) / max(hi - lo, 1e-9), 0, 1) * 255).astype(np.uint8)


def frame_svg(img8, um_per_px, label, outline_px=None, zoom=1.0, note=""):
    """A frame (uint8 image) as SVG: the image, a scale bar in µm, a label (time, frame) and
    the cut's outline (delivered pulses, in this image's pixel coordinates)."""
    h, w = img8.shape
    W, H = int(w * zoom), int(h * zoom)
    data = base64.b64encode(png(img8)).decode()
    svg = ['<svg xmlns="http://www.w3.org/2000/svg" width="%d" height="%d" viewBox="0 0 %d %d" '
           'font-family="sans-serif">' % (W, H + 22, W, H + 22),
           '<image x="0" y="0" width="%d" height="%d" image-rendering="pixelated" '
           'href="data:image/png;base64,%s"/>' % (W, H, data)]
    if outline_px is not None and len(outline_px):
        q = np.asarray(outline_px, float) * zoom
        svg += ['<circle cx="%.1f" cy="%.1f" r="%.2f" fill="%s" fill-opacity="0.5"/>'
                % (x, y, max(0.6, 0.5 * zoom), COLORS["outline"]) for x, y in q[:: max(1, len(q) // 3000)]]
    bar = nice_length(w * um_per_px / 2)
    svg += _scale_bar(12, H - 12, bar, zoom / um_per_px, color="#ffffff")
    svg.append('<text x="8" y="18" font-size="14" fill="#ffffff">%s</text>' % _esc(label))
    svg.append('<text x="4" y="%d" font-size="12" fill="#333">%s</text>' % (H + 16, _esc(note)))
    svg.append("</svg>")
    return "\n".join(svg)
