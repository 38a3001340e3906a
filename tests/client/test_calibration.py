"""test_calibration — fesla.calibration's measurement, on inputs with a known answer.

image_shift against Fourier-shifted textures (sub-pixel shifts drawn at random), and fit against
random calibrations (any angle, flipped or not, any pixel size) with noise on the shifts: it
must recover them within 0.5 % in scale and 0.2 degrees, and say which way the image is flipped.
The map fit() returns must be the daemon's: a pixel anchor through it lands where the daemon's
own calibration would put it (the daemon's image_to_stage for the same keys).
"""
import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "integration"))
sys.path.insert(0, os.path.join(HERE, "..", "..", "client", "python"))
import fesla  # noqa: E402
from fesla import calibration as C  # noqa: E402
from harness import Daemon, run_tests  # noqa: E402


def texture(rng, n=512, blur=300):
    f = np.fft.fftfreq(n)
    g = np.exp(-(f[:, None] ** 2 + f[None, :] ** 2) * blur)
    return np.real(np.fft.ifft2(np.fft.fft2(rng.normal(0, 1, (n, n))) * g))


def test_image_shift_is_sub_pixel():
    rng = np.random.default_rng(11)
    big = texture(rng)
    errs = []
    for _ in range(25):
        d = rng.uniform(-30, 30, 2)
        moved = C._fourier_shift(big, d)
        a, b = big[128:384, 128:384], moved[128:384, 128:384]  # not circular: a crop
        errs.append(np.abs(C.image_shift(a, b) - d).max())
    assert max(errs) < 0.02, max(errs)
    print("  image_shift: max error %.4f px over 25 random shifts" % max(errs))


def test_fit_recovers_random_calibrations():
    rng = np.random.default_rng(7)
    ds = np.array([(8 * math.cos(a), 8 * math.sin(a)) for a in np.radians(np.arange(0, 360, 45))])
    worst = [0, 0]
    for _ in range(300):
        b, flip, k = rng.uniform(-180, 180), rng.random() < 0.5, rng.uniform(0.05, 2)
        cb, sb, fu = math.cos(math.radians(b)), math.sin(math.radians(b)), -1 if flip else 1
        M = np.array([[cb * fu, -sb], [sb * fu, cb]])  # daemon/calibration.c
        steps = ds * (30 * k / 8)  # as camera_stage moves: about 30 pixels
        duv = steps @ M / k + rng.normal(0, 0.02, ds.shape)
        r = C.fit(steps, duv)
        da = (r["image_angle_deg"] - b + 180) % 360 - 180
        worst = [max(worst[0], abs(r["um_per_pixel"] / k - 1)), max(worst[1], abs(da))]
        assert (r["image_flip"] == "x") == flip, (b, flip, r)
        assert np.allclose(np.array(r["image_to_stage"]).reshape(2, 2), M, atol=5e-3), (M, r)
        assert r["residual_px"] < 0.06, r
    assert worst[0] < 0.005 and worst[1] < 0.2, worst
    print("  fit: worst scale error %.3f %%, angle %.3f deg over 300 random calibrations" % (100 * worst[0], worst[1]))
    # a shear is no rotation: the residuals say so
    bad = C.fit(ds, ds @ np.array([[1.0, 0.4], [0.0, 1.0]]) / 0.3)
    assert bad["residual_px"] > 1 and bad["skew"] > 0.2, bad


def test_fit_speaks_the_daemons_keys():
    """The keys fit() reports, given to feslad, make the daemon's own image_to_stage."""
    rng = np.random.default_rng(2)
    ds = np.array([(8 * math.cos(a), 8 * math.sin(a)) for a in np.radians(np.arange(0, 360, 45))])
    for b, flip in ((37.0, False), (-121.5, True)):
        cb, sb, fu = math.cos(math.radians(b)), math.sin(math.radians(b)), -1 if flip else 1
        M = np.array([[cb * fu, -sb], [sb * fu, cb]])
        r = C.fit(ds, ds @ M / 0.31 + rng.normal(0, 0.01, ds.shape))
        conf = r["config"] if "config" in r else ("[calibration]\num_per_pixel = %.6g\nimage_angle_deg = %.4f\n"
                                                  "image_flip = %s\n" % (r["um_per_pixel"], r["image_angle_deg"], r["image_flip"]))
        conf += "".join("[%s]\ndriver = sim\nworld = c\n" % k for k in ("stage", "shutter", "gate", "camera"))
        with Daemon(conf) as d, fesla.Client(d.command, d.events) as c:
            got = np.array(c.config()["calibration"]["image_to_stage"]).reshape(2, 2)
        assert np.allclose(got, M, atol=1e-3), (b, flip, got, M)


if __name__ == "__main__":
    run_tests([test_image_shift_is_sub_pixel, test_fit_recovers_random_calibrations, test_fit_speaks_the_daemons_keys])
