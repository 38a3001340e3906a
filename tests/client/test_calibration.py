"""test_calibration — fesla.calibration's measurement, on inputs with a known answer.

image_shift against Fourier-shifted textures (sub-pixel shifts drawn at random), and fit against
random calibrations (any angle, flipped or not, any pixel size) with noise on the shifts: it
must recover them within 0.5 % in scale and 0.2 degrees, and say which way the image is flipped.
The map fit() returns must be the daemon's: a pixel anchor through it lands where the daemon's
own calibration would put it (the daemon's image_to_stage for the same keys).

The daemon's calibration.run against the sim camera's true view (its image_angle_deg,
image_flip and pixel_um options) drawn at random and different from what [calibration] says:
it must recover scale within 0.5 % and the image map within 0.2 degrees, use it at once
(config.get), save it with date and residuals and publish it; and refuse while armed, while
recording, and let neither an acquisition start under it nor survive an abort.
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


FLIPS = {"none": (1, 1), "x": (-1, 1), "y": (1, -1), "xy": (-1, -1)}


def true_map(angle, flip):
    """The sim camera's view as daemon/calibration.c writes M: Rz(angle) diag(fu, fv)."""
    b = math.radians(angle)
    fu, fv = FLIPS[flip]
    return np.array([[math.cos(b) * fu, -math.sin(b) * fv], [math.sin(b) * fu, math.cos(b) * fv]])


def sim_config(cal, camera):
    conf = cal + "".join("[%s]\ndriver = sim\nworld = c\n" % k for k in ("stage", "shutter", "gate"))
    return conf + "[camera]\ndriver = sim\nworld = c\nspecimen = embryo\n" + camera


def map_angle_error_deg(got, want):
    """The rotation between two maps of the same handedness, in degrees."""
    d = np.asarray(got) @ np.asarray(want).T
    return abs(math.degrees(math.atan2(d[1, 0] - d[0, 1], d[0, 0] + d[1, 1])))


def test_daemon_recovers_perturbed_truths():
    rng = np.random.default_rng(15)
    worst = [0.0, 0.0]
    for trial in range(3):
        angle, flip = float(rng.uniform(-180, 180)), ["none", "x", "y", "xy"][int(rng.integers(4))]
        pix = float(rng.uniform(0.15, 0.4))
        # what the config believes: another scale, another angle, no mirror
        cal = "[calibration]\num_per_pixel = %.4f\nimage_angle_deg = %.2f\n" % (pix * rng.uniform(0.8, 1.2), angle + rng.uniform(-20, 20))
        cam = "pixel_um = %.5f\nimage_angle_deg = %.4f\nimage_flip = %s\n" % (pix, angle, flip)
        with Daemon(sim_config(cal, cam)) as d, fesla.Client(d.command, d.events, timeout=120) as c:
            sub = d.subscriber(["calibration"])
            r = C.camera_stage(c)
            M = np.array(r["image_to_stage"]).reshape(2, 2)
            want = true_map(angle, flip)
            assert (np.linalg.det(M) < 0) == (np.linalg.det(want) < 0), (flip, r)
            scale_err, ang_err = abs(r["um_per_pixel"] / pix - 1), map_angle_error_deg(M, want)
            worst = [max(worst[0], scale_err), max(worst[1], ang_err)]
            assert scale_err < 0.005 and ang_err < 0.2, (angle, flip, pix, r)
            assert r["residual_px"] < 0.5 and len(r["points"]) == 8, r
            # the reported keys say the same as the matrix (a y mirror is an x mirror turned 180)
            assert np.allclose(true_map(r["image_angle_deg"], r["image_flip"]), M, atol=1e-9), r
            # in effect at once, with its source and date
            got = c.config()["calibration"]
            assert np.allclose(got["image_to_stage"], r["image_to_stage"]) and got["um_per_pixel"] == r["um_per_pixel"], got
            assert got["source"] == r["file"] and got["measured"]["date"] == r["date"], got
            with open(r["file"]) as f:
                saved = json.load(f)
            assert saved["residual_px"] == r["residual_px"] and saved["date"] == r["date"], saved
            evs = [e for t, e in harness_events(sub, 10, lambda t, e: t == "calibration")]
            assert evs and evs[-1]["file"] == r["file"], evs
            # the stage is back where it was
            st = c.status()["stage"]
            assert abs(st["x"] - r["stage_um"][0]) < 0.05 and abs(st["y"] - r["stage_um"][1]) < 0.05, (st, r)
            print("  truth %.2f deg %s %.4f um/px: scale error %.4f %%, map %.4f deg, residual %.4f px" % (
                angle, flip, pix, 100 * scale_err, ang_err, r["residual_px"]))
    print("  calibration.run: worst scale error %.4f %%, angle %.4f deg over 3 random truths" % (100 * worst[0], worst[1]))


def test_daemon_calibration_refusals():
    with Daemon(sim_config("", "")) as d:
        err = d.error("calibration.run", "invalid_argument", step_um=-1)
        assert err["field"] == "step_um", err
        d.error("calibration.run", "invalid_argument", bogus=1)
        d.ok("arm", seconds=30)
        assert "armed" in d.error("calibration.run", "busy")["message"]
        d.ok("disarm")
        d.ok("acquire.start", path="a.h5", frames=100000)
        assert "acquire.stop" in d.error("calibration.run", "busy")["message"]
        d.ok("acquire.stop", timeout=30)
        # requests on one socket are served in order: the acquisition is asked for while the
        # calibration holds the camera, and an abort ends the calibration
        d.next_id += 1
        d.sock.send_json({"id": "cal", "cmd": "calibration.run", "args": {}})
        err = d.error("acquire.start", "busy", path="b.h5", frames=10)
        assert "calibration" in err["message"], err
        d.ok("abort")
        while True:
            rep = d.recv(timeout=60)
            if rep.get("id") == "cal":
                break
        assert not rep["ok"] and rep["error"]["code"] == "aborted", rep
        # and the camera is free again
        d.ok("acquire.start", path="c.h5", frames=2)
    with Daemon("".join("[%s]\ndriver = sim\nworld = c\n" % k for k in ("stage", "shutter", "gate"))) as d:
        assert "camera" in d.error("calibration.run", "device_error")["message"]
        import subprocess
        ctl = [os.environ.get("FESLACTL", "feslactl"), "--endpoint", d.command, "--events", d.events, "calibrate"]
        p = subprocess.run(ctl, capture_output=True, text=True, timeout=60)
        assert p.returncode == 1 and "camera" in p.stderr, (p.returncode, p.stdout, p.stderr)
        p = subprocess.run(ctl + ["--step", "two"], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and "--step" in p.stderr, (p.returncode, p.stderr)


def test_daemon_focus_burn_finds_the_focus():
    """A test burn on a fluorescent slide (the sim's flat field bleaches): the focus pixel the
    daemon finds must be the camera's true one within 0.3 px, whatever the config said."""
    rng = np.random.default_rng(22)
    worst = 0.0
    for trial in range(3):
        angle, flip, pix = float(rng.uniform(-180, 180)), ["none", "x"][trial % 2], float(rng.uniform(0.2, 0.35))
        fu, fv = 256 + rng.uniform(-15, 15), 256 + rng.uniform(-15, 15)
        aim = [float(rng.uniform(180, 330)), float(rng.uniform(180, 330))]
        # the map is right (camera calibration needs texture, a slide has none); the focus is not
        cal = "[calibration]\num_per_pixel = %.6f\nimage_angle_deg = %.4f\nimage_flip = %s\n" % (pix, angle, flip)
        cam = ("pixel_um = %.6f\nimage_angle_deg = %.4f\nimage_flip = %s\nfocus_u = %.3f\nfocus_v = %.3f\n"
               "flat_rate = 30000\n" % (pix, angle, flip, fu, fv))
        with Daemon(sim_config(cal, cam).replace("specimen = embryo", "specimen = flat")) as d, \
                fesla.Client(d.command, d.events, timeout=120) as c:
            try:
                c.call("calibration.run", focus_at=aim)
                raise AssertionError("a burn without arming")
            except fesla.Error as e:
                assert e.code == "not_armed", e
            c.arm(60)
            r = c.calibrate(focus_at=aim)
            err = math.hypot(r["focus_pixel"][0] - fu, r["focus_pixel"][1] - fv)
            worst = max(worst, err)
            assert err <= 0.3, (fu, fv, r)
            assert r["cut"]["status"] == "done" and r["cut"]["pulses"] > 0, r["cut"]
            got = c.config()["calibration"]
            assert np.allclose(got["focus_pixel"], r["focus_pixel"]) and got["source"] == r["file"], got
            # a pixel anchor now brings what is seen at the pixel under the true focus
            print("  focus truth (%.2f, %.2f): found (%.2f, %.2f), error %.3f px, snr %.0f, burn off by %s px" % (
                fu, fv, r["focus_pixel"][0], r["focus_pixel"][1], err, r["snr"], np.round(r["burn_offset_px"], 3)))
    print("  focus burn: worst error %.3f px over 3 random truths" % worst)
    # on the embryo a burn also severs fibres whose far parts go dark: refused, nothing changes
    with Daemon(sim_config("", "focus_u = 250\n")) as d, fesla.Client(d.command, d.events, timeout=120) as c:
        c.arm(60)
        try:
            c.calibrate(focus_at=[300, 220])
            raise AssertionError("a burn on the embryo was taken for a spot")
        except fesla.Error as e:
            assert e.code == "incomplete", e
        assert c.config()["calibration"]["focus_pixel"] == [256, 256]
        try:
            c.calibrate(focus_at=[-3, 10])
            raise AssertionError("a pixel off the sensor")
        except fesla.Error as e:
            assert e.code == "invalid_argument" and e.field == "focus_at", e


def harness_events(sub, timeout, until):
    from harness import events
    return events(sub, timeout, until)


if __name__ == "__main__":
    run_tests([test_image_shift_is_sub_pixel, test_fit_recovers_random_calibrations, test_fit_speaks_the_daemons_keys,
               test_daemon_recovers_perturbed_truths, test_daemon_calibration_refusals,
               test_daemon_focus_burn_finds_the_focus])
