"""fesla.calibration — measure how the camera sees the stage, through the daemon's API only.

    import fesla
    from fesla import calibration
    with fesla.Client() as c:
        r = calibration.camera_stage(c)      # moves the stage by a few µm and back
        print(r["um_per_pixel"], r["image_angle_deg"], r["image_flip"], r["residual_px"])

The measurement runs in the daemon (calibration.run, daemon/calibrate.c): the stage is moved in
a small known pattern (a circle of eight points, `step_um` from where it is) and each position
is filmed; the image shift at each position is found by cross-correlation against the first,
refined to about a hundredth of a pixel; and the 2x2 map from stage offsets to image shifts is
fitted by least squares. image_shift and fit here are the same method in numpy, an independent
evaluation for tests and for images a user took themselves. The daemon's model
(daemon/calibration.c) is a pixel shift du = M^T ds / k with M a rotation, perhaps with a flip,
and k the µm per pixel: so k = 1 / sqrt|det A|, M is the orthogonal matrix nearest to k A^T,
its angle is image_angle_deg and the sign of its determinant says whether the image is flipped.
The residuals are what the model leaves, in pixels; the skew (how far A is from a rotation)
is reported too, and a fit whose residuals exceed `max_residual_px` is an error, not a result.

The result has the [calibration] keys for feslad.conf (um_per_pixel, image_angle_deg,
image_flip) and the date.
"""
import math

import numpy as np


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


def camera_stage(client, step_um=None, frames=4, max_residual_px=0.5, **args):
    """Camera <-> stage, measured by the daemon (calibration.run): it moves the stage in a small
    circle about where it is (step_um, default about 30 pixels), registers the images the way
    image_shift does and fits the map the way fit() does, uses it at once and saves it with its
    date and residuals. A fit whose residuals exceed max_residual_px is refused ("incomplete").
    Needs an operator connection, a camera, no acquisition and the laser disarmed."""
    if step_um is not None:
        args["step_um"] = float(step_um)
    return client.calibrate(frames=frames, max_residual_px=max_residual_px, **args)
