"""fesla.calibration — measure how the camera sees the stage, through the daemon's API only.

    import fesla
    from fesla import calibration
    with fesla.Client() as c:
        r = calibration.camera_stage(c)      # moves the stage by a few µm and back
        print(r["um_per_pixel"], r["image_angle_deg"], r["image_flip"], r["residual_px"])

The stage is moved in a small known pattern (a square and its diagonals, `step_um` from where it
is) and each position is imaged from the daemon's live frames (live.start); the image shift at
each position is found by cross-correlation against the first, refined to a thousandth of a
pixel (image_shift); and
the 2x2 map from stage offsets to image shifts is fitted by least squares. The daemon's model
(daemon/calibration.c) is a pixel shift du = M^T ds / k with M a rotation, perhaps with a flip,
and k the µm per pixel: so k = 1 / sqrt|det A|, M is the orthogonal matrix nearest to k A^T,
its angle is image_angle_deg and the sign of its determinant says whether the image is flipped.
The residuals are what the model leaves, in pixels; the skew (how far A is from a rotation)
is reported too, and a fit whose residuals exceed `max_residual_px` is an error, not a result.

The result has the [calibration] keys for feslad.conf (um_per_pixel, image_angle_deg,
image_flip) and the date. Pure numpy; the client does the moving and the imaging.
"""
import base64
import math
import time

import numpy as np

from . import Error


def _frames(client, n, after_t, timeout=20):
    """n full frames (uint16 arrays) published after Unix time after_t, averaged, and their meta."""
    got, meta = [], None
    end = time.monotonic() + timeout
    for topic, ev in client.events(["frame"], timeout=timeout):
        if ev.get("t_host", ev.get("t", 0)) <= after_t or ev.get("step", 1) != 1:
            continue
        px = np.frombuffer(base64.b64decode(ev["data"]), "<u2").reshape(ev["height"], ev["width"])
        got.append(px.astype(float))
        meta = ev
        if len(got) >= n or time.monotonic() > end:
            break
    if len(got) < n:
        raise Error("timeout", "calibration: no full-resolution frames from the camera (is live.start available?)")
    return np.mean(got, axis=0), meta


def _xcorr_peak(a, b):
    """The integer-plus-parabola peak of the windowed cross-correlation of a and b."""
    h, w = a.shape
    win = np.outer(np.hanning(h), np.hanning(w))
    c = np.real(np.fft.ifft2(np.fft.fft2((b - b.mean()) * win) * np.conj(np.fft.fft2((a - a.mean()) * win))))
    j, i = np.unravel_index(np.argmax(c), c.shape)

    def sub(cm, c0, cp):
        d = cm - 2 * c0 + cp
        return 0.0 if d == 0 else 0.5 * (cm - cp) / d
    di = sub(c[j, (i - 1) % w], c[j, i], c[j, (i + 1) % w])
    dj = sub(c[(j - 1) % h, i], c[j, i], c[(j + 1) % h, i])
    return np.array([i + di if i < w // 2 else i + di - w, j + dj if j < h // 2 else j + dj - h])


def _fourier_shift(img, d):
    h, w = img.shape
    gy, gx = np.meshgrid(np.fft.fftfreq(h), np.fft.fftfreq(w), indexing="ij")
    return np.real(np.fft.ifft2(np.fft.fft2(img) * np.exp(-2j * np.pi * (gx * d[0] + gy * d[1]))))


def image_shift(a, b, rounds=3):
    """The shift (du, dv) that moves image a onto image b (b(x) = a(x - d)), to about a
    thousandth of a pixel on a textured image: the windowed cross-correlation's peak, refined by
    shifting b back by the estimate and measuring what is left (a window biases a large shift
    toward zero; a small one it does not). Phase correlation's sharp peak fits a parabola worse."""
    d = np.zeros(2)
    for _ in range(rounds):
        d = d + _xcorr_peak(a, _fourier_shift(b, -d))
    return d


def fit(ds, duv):
    """From stage offsets ds (N x 2, µm) and image shifts duv (N x 2, px): the calibration."""
    ds, duv = np.asarray(ds, float), np.asarray(duv, float)
    A = np.linalg.lstsq(ds, duv, rcond=None)[0].T  # duv = A ds
    k = 1 / math.sqrt(abs(np.linalg.det(A)))
    U, S, Vt = np.linalg.svd(k * A.T)
    M = U @ Vt  # the orthogonal matrix nearest to k A^T (= M in du = M^T ds / k)
    flip = np.linalg.det(M) < 0
    # daemon/calibration.c: M = [[cb fu, -sb fv], [sb fu, cb fv]], fu = -1 with image_flip x
    # with fu = -1: M[0,0] = -cb, M[1,0] = -sb
    ang = math.degrees(math.atan2(-M[1, 0], -M[0, 0]) if flip else math.atan2(M[1, 0], M[0, 0]))
    pred = ds @ (M / k)  # du = M^T ds / k, as rows
    res = duv - pred
    return {"um_per_pixel": k, "image_angle_deg": ang, "image_flip": "x" if flip else "none",
            "image_to_stage": M.reshape(-1).tolist(), "residual_px": float(np.sqrt((res ** 2).sum(1).mean())),
            "residual_max_px": float(np.sqrt((res ** 2).sum(1)).max()), "skew": float(S.max() / S.min() - 1),
            "points": len(ds)}


def camera_stage(client, step_um=None, frames=4, max_residual_px=0.5, settle_s=0.3):
    """Move the stage in a small pattern about where it is, image each position, fit the map.
    step_um (default: about 30 pixels at the configured pixel size, 2 to 20 µm) sets how far.
    The stage returns where it was. Needs an operator connection and a camera."""
    if step_um is None:
        k = client.config()["calibration"]["um_per_pixel"]
        step_um = min(20.0, max(2.0, 30 * k))
    st = client.status()["stage_target"]
    s0 = np.array([st["x"], st["y"], st["z"]])
    client.call("live.start", fps=10, max_size=8192, lease_s=60)
    offsets = [(0, 0)] + [(step_um * math.cos(a), step_um * math.sin(a))
                          for a in np.radians(np.arange(0, 360, 45))]
    images = []
    try:
        for dx, dy in offsets:
            client.move(x=s0[0] + dx, y=s0[1] + dy, z=s0[2])
            time.sleep(settle_s)
            img, meta = _frames(client, frames, time.time())
            images.append(img)
    finally:
        client.move(x=s0[0], y=s0[1], z=s0[2])
    ref = images[0]
    duv = np.array([image_shift(ref, im) for im in images[1:]])
    ds = np.array(offsets[1:])
    out = fit(ds, duv)
    out.update({"date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "step_um": step_um,
                "config": "[calibration]\num_per_pixel = %.6g\nimage_angle_deg = %.4f\nimage_flip = %s\n"
                          % (out["um_per_pixel"], out["image_angle_deg"], out["image_flip"])})
    if out["residual_px"] > max_residual_px:
        raise Error("incomplete", "calibration: the image shifts do not fit a rotation and a scale "
                    "(residual %.2f px > %.2f px): is the sample moving, or out of focus?"
                    % (out["residual_px"], max_residual_px))
    return out
