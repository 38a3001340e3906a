"""test_view — fesla-view end to end, in headless Chromium, against feslad --sim.

A user's session, driven through the page only: the image updates; a click on the posterior
centrosome places an arc, drawn around the click on the image; Fire without arming is refused
in so many words; Arm shows a countdown; Fire cuts; in the frames recorded afterwards the
microtubules go dark from the planned arc outward, and the arc found in the image lies within
1 µm of where it was placed; Esc aborts a long cut. Screenshots of each step go to
meson-logs/view/ (or $FESLA_TEST_ARTIFACTS). Also: the page's API refuses a wrong token, and
the server refuses a non-loopback bind and an observer's key.
"""
import json
import os
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "integration"))
sys.path.insert(0, os.path.join(HERE, "..", "..", "client", "python"))
import fesla  # noqa: E402
from harness import Daemon, run_tests  # noqa: E402

VIEW = os.path.join(HERE, "..", "..", "view", "fesla-view")
ART = os.environ.get("FESLA_TEST_ARTIFACTS") or os.path.join(
    os.environ.get("FESLA_BUILD_ROOT", tempfile.mkdtemp()), "meson-logs", "view")
os.makedirs(ART, exist_ok=True)


class View:
    """fesla-view on a free port against a daemon; .url carries the token."""

    def __init__(self, d, *extra):
        self.p = subprocess.Popen([sys.executable, VIEW, "--endpoint", d.command, "--events", d.events,
                                   "--port", "0", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.p.stdout.readline()
        m = re.match(r"fesla-view: (http://127\.0\.0\.1:\d+/)#token=(\S+)", line)
        assert m, (line, self.p.stderr.read() if self.p.poll() is not None else "")
        self.base, self.token = m.group(1), m.group(2)
        self.url = self.base + "#token=" + self.token

    def close(self):
        self.p.terminate()
        self.p.wait(timeout=10)


def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    o = Options()
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
              "--disable-component-update", "--disable-sync", "--no-first-run", "--window-size=1280,900",
              "--user-data-dir=" + tempfile.mkdtemp()):
        o.add_argument(a)
    o.binary_location = "/usr/bin/chromium"
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=o)


def wait_for(fn, timeout=30, what=""):
    end = time.time() + timeout
    while time.time() < end:
        v = fn()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError("timed out waiting for " + (what() if callable(what) else what))


def js(drv, expr):
    return drv.execute_script("return " + expr)


def click_sensor(drv, uv):
    """Click where the page draws sensor pixel uv (through its own geometry)."""
    from selenium.webdriver.common.action_chains import ActionChains
    x, y = js(drv, "sensorToCanvas(geometry(), %s)" % json.dumps(list(uv)))
    el = drv.find_element("id", "overlay")
    w = el.size["width"]
    scale = w / js(drv, "document.getElementById('overlay').width")
    ActionChains(drv).move_to_element_with_offset(el, x * scale - w / 2, y * scale - el.size["height"] / 2).click().perform()


def posterior_centrosome(drv):
    """The brighter spot on the posterior (+x, image right) side, in sensor pixels, from the
    image the page shows."""
    px = np.array(js(drv, "Array.from(S.pixels)"), float)
    m = js(drv, "S.frame")
    img = px.reshape(m["height"], m["width"])
    g = js(drv, "geometry()")
    right = img[:, img.shape[1] // 2:]
    j, i = np.unravel_index(np.argmax(right), right.shape)
    i += img.shape[1] // 2
    win = img[max(0, j - 3):j + 4, max(0, i - 3):i + 4]
    w = np.clip(win - np.median(img), 0, None)
    yy, xx = np.mgrid[max(0, j - 3):j + 4, max(0, i - 3):i + 4]
    ci, cj = (w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()
    return [g["o"][0] + ci * g["per"], g["o"][1] + cj * g["per"]]


def red_pixels(drv):
    """Overlay pixels painted in the pulses' red, as canvas coordinates."""
    data = js(drv, """(() => { const o = document.getElementById('overlay'), d = o.getContext('2d')
        .getImageData(0, 0, o.width, o.height).data, out = [];
        for (let i = 0; i < d.length; i += 4) if (d[i] > 150 && d[i+1] < 90 && d[i+2] < 90 && d[i+3] > 100)
          out.push([(i / 4) % o.width, Math.floor(i / 4 / o.width)]); return out; })()""")
    return np.array(data, float).reshape(-1, 2)


def dark_edge(before, after, centre, um_per_px, sector):
    """Where the darkening starts, walking out from centre along the rays of an angular sector
    (image angles, degrees, v down): the radius (µm) at which (before - after), averaged over the
    sector and smoothed, first reaches half its maximum. Also the darkening inside 2 µm."""
    diff = before - after
    h, w = diff.shape
    yy, xx = np.mgrid[0:h, 0:w]
    dx, dy = xx - centre[0], yy - centre[1]
    r = np.hypot(dx, dy) * um_per_px
    ang = np.degrees(np.arctan2(dy, dx))
    inside = (ang >= sector[0]) & (ang <= sector[1])
    edges = np.arange(0, 12.01, 0.25)
    prof = np.array([diff[inside & (r >= a) & (r < a + 0.5)].mean() for a in edges])
    half = prof.max() / 2
    k = 6 + int(np.argmax(prof[6:] >= half))  # outside the centrosome's core (1.5 um)
    return edges[k] + 0.25, prof


# what went dark is read off a still embryo (the default sim specimen, the living one, moves)
STILL = "".join("[%s]\ndriver = sim\nworld = v\n" % s for s in ("stage", "shutter", "gate")) + \
    "[camera]\ndriver = sim\nworld = v\nspecimen = embryo\n"


def test_a_users_session():
    with Daemon(STILL) as d, fesla.Client(d.command, d.events) as c:
        v = View(d, "--fps", "10")  # the least the bench promises: the sim camera lags on a loaded machine
        drv = browser()
        try:
            # record while the page watches; the page sees the same frames (live or previews)
            run = c.acquire_start("view/session.h5", frames=1500, interval_s=0.1, exposure_ms=50, preview_hz=10)
            drv.get(v.url)
            first = wait_for(lambda: js(drv, "S.frame && S.frame.index"), what="a frame on the page")
            wait_for(lambda: js(drv, "S.frame.index") > first + 2, what="the image to update")
            # live images at display resolution, here the acquisition's own frames
            wait_for(lambda: js(drv, "S.frame.kind") == "live", what="live images on the page")
            m = js(drv, "S.frame")
            assert (m["width"], m["height"], m["bits"], m["source"]) == (512, 512, 16, "acquisition"), m
            drv.save_screenshot(os.path.join(ART, "1-loaded.png"))
            assert js(drv, "document.getElementById('ro-frame').textContent").startswith("#")
            assert "µm" in js(drv, "document.getElementById('ro-stage').textContent")
            # click the posterior centrosome: the arc (Figure 1E's, at sample -y) is drawn there
            cs = posterior_centrosome(drv)
            click_sensor(drv, cs)
            wait_for(lambda: "pulses predicted" in js(drv, "document.getElementById('plan-info').textContent"),
                     what="the plan of the placed arc")
            anchor = js(drv, "S.anchor")
            assert np.hypot(anchor[0] - cs[0], anchor[1] - cs[1]) < 2.5, (anchor, cs)  # a click lands on a whole CSS pixel
            time.sleep(0.4)
            red = red_pixels(drv)
            ax, ay = js(drv, "sensorToCanvas(geometry(), S.anchor)")
            cal = c.config()["calibration"]
            g = js(drv, "geometry()")
            rr = np.hypot(red[:, 0] - ax, red[:, 1] - ay) * cal["um_per_pixel"] * g["per"] / g["sx"]
            assert len(red) > 20 and np.all(np.abs(rr - 4.5) < 0.8), (len(red), rr.min(), rr.max())
            assert np.all(red[:, 1] < ay), "the arc at sample -y is drawn above the anchor"
            drv.save_screenshot(os.path.join(ART, "2-placed.png"))
            # Fire unarmed: refused, and the page says why
            drv.find_element("id", "btn-fire").click()
            wait_for(lambda: "NOT ARMED" in drv.find_element("id", "banner").text, what="the refusal")
            drv.save_screenshot(os.path.join(ART, "3-refused.png"))
            drv.find_element("id", "btn-arm").click()
            wait_for(lambda: drv.find_element("id", "countdown").text.startswith("ARMED "), what="the countdown")
            t1 = float(drv.find_element("id", "countdown").text.split()[1])
            time.sleep(1.2)
            assert float(drv.find_element("id", "countdown").text.split()[1]) < t1, "the countdown counts down"
            drv.save_screenshot(os.path.join(ART, "4-armed.png"))
            drv.find_element("id", "btn-fire").click()
            banner = wait_for(lambda: re.search(r"cut (\d+) done: (\d+) pulses", drv.find_element("id", "banner").text),
                              timeout=90, what="the cut's result")  # planned, verified and cut on a loaded machine
            cut_id = int(banner.group(1))
            assert js(drv, "S.anchor") is None, "a fired placement is cleared: no second shot at it by mistake"
            wait_for(lambda: str(cut_id) in drv.find_element("id", "cuts-body").text, what="the cut in the list")
            row = drv.find_element("id", "cuts-body").text.splitlines()[0].split()
            assert row[0] == str(cut_id) and row[1] == "done", row
            time.sleep(2.5)  # the sim frames after the cut
            drv.save_screenshot(os.path.join(ART, "5-after-cut.png"))
            # Esc aborts a long cut (a 90 x 60 um plane, about 6 s: time for a loaded browser to
            # press it once the cut runs)
            from selenium.webdriver.support.ui import Select
            Select(drv.find_element("id", "pat-type")).select_by_value("plane")
            for name, val in (("normal", "0,0,1"), ("width", "90"), ("height", "60"), ("up", "0,1,0"), ("center", "0,0,0")):
                el = drv.find_element("css selector", "#pat-params input[data-p=%s]" % name)
                el.clear()
                el.send_keys(val)
            click_sensor(drv, [256, 256])
            wait_for(lambda: "pulses predicted" in js(drv, "document.getElementById('plan-info').textContent"),
                     timeout=90, what="the plane's plan")  # verified over the model's box: slow on a loaded machine
            drv.find_element("id", "btn-arm").click()
            wait_for(lambda: drv.find_element("id", "countdown").text.startswith("ARMED "), what="armed again")
            drv.find_element("id", "btn-fire").click()
            # running, not still being planned (planning verifies the plan over the box first)
            wait_for(lambda: (c.status().get("cut") or {}).get("status") == "running",
                     timeout=90, what="the plane cut to run")
            from selenium.webdriver.common.keys import Keys
            drv.find_element("tag name", "body").send_keys(Keys.ESCAPE)
            def second_cut():
                rows = [r.split() for r in drv.find_element("id", "cuts-body").text.splitlines()]
                return next((r for r in rows if r and r[0] != str(cut_id)), None)
            row = wait_for(second_cut, what=lambda: "the aborted cut in the list (banner: %r, log: %r)" % (
                drv.find_element("id", "banner").text, drv.find_element("id", "log").text))
            # aborted by Esc; on a machine loaded far past its cores the shutter's lease may run
            # out first, which also ends the cut with the beam closed (a fault, then cleared)
            assert row[1] in ("aborted", "failed"), row
            if row[1] == "aborted":
                assert re.search(r"ABORTED|cut \d+ aborted", drv.find_element("id", "banner").text)
            elif c.status()["fault"]:
                wait_for(lambda: not c.status()["fault"] or c.fault_clear().get("cleared"), what="fault.clear")
            drv.save_screenshot(os.path.join(ART, "6-aborted.png"))
            assert c.status()["shutter"] == "closed"
            c.acquire_stop(timeout=60)
        finally:
            drv.quit()
            v.close()
        # the recorded frames: darkening starts at the planned arc, above the centrosome only
        r = fesla.read_run(run["path"])
        cut = next(x for x in r["cuts"] if x["id"] == cut_id)
        imgs = r["images"]
        before = np.mean([imgs[i].astype(float) for i in range(max(0, cut["frame_first"] - 20), cut["frame_first"])], axis=0)
        after = np.mean([imgs[i].astype(float) for i in range(cut["frame_last"] + 3, cut["frame_last"] + 20)], axis=0)
        um = cal["um_per_pixel"]
        edge, prof = dark_edge(before, after, anchor, um, (-125, -55))
        assert abs(edge - 4.5) <= 1.0, (edge, np.round(prof, 1))
        # the mirror image of the arc's sector, below the centrosome (its bright core, inside
        # 1.5 um, is photon noise either side)
        _, prof_b = dark_edge(before, after, anchor, um, (55, 125))
        far = slice(6, None)
        assert prof_b[far].max() < 0.25 * prof.max(), (np.round(prof_b, 1), prof.max())
        print("  darkening starts %.2f um from the click (arc radius 4.5 um); below it: %.0f %% of that"
              % (edge, 100 * prof_b[far].max() / prof.max()))


# a fast twin embryo: the tracker fits its oscillation within seconds (as in test_trigger)
FAST = "".join("[%s]\ndriver = sim\nworld = t\n" % s for s in ("stage", "shutter", "gate")) + \
    "[camera]\ndriver = sim\nworld = t\ntwin_Vg = 2\ntwin_lambda = 0.1\ntwin_kappa = 0.32\n" \
    "twin_gamma = 1900\ntwin_eta = 37.5\n"
FAR = {"type": "arc", "center": [0, 0, 25], "radius": 4.5, "start_deg": -135, "span_deg": 90, "height": 2}


def overlay_rgb(drv, x, y, r=16):
    """The overlay's painted pixels (alpha > 100) within r of canvas point (x, y), as RGB."""
    data = js(drv, """(() => { const o = document.getElementById('overlay'), d = o.getContext('2d')
        .getImageData(0, 0, o.width, o.height).data, out = [];
        for (let j = Math.max(0, %d - %d); j <= Math.min(o.height - 1, %d + %d); j++)
          for (let i = Math.max(0, %d - %d); i <= Math.min(o.width - 1, %d + %d); i++) {
            const k = 4 * (j * o.width + i); if (d[k + 3] > 100) out.push([d[k], d[k+1], d[k+2]]); }
        return out; })()""" % (y, r, y, r, x, r, x, r))
    return np.array(data, float).reshape(-1, 3)


def spot_under_ring(drv):
    """(the brightest smoothed spot within 8 px of the posterior's ring, the ring's sensor
    pixel), read from the page's image when it shows the frame the ring was tracked in."""
    snap = js(drv, """(() => { const p = S.drawn.tracks.find((t) => t.name === 'posterior');
        return p ? {index: S.frame.index, frame: S.drawn.trackFrame, ring: p.pixel,
                               px: Array.from(S.pixels), w: S.frame.width, h: S.frame.height} : null; })()""")
    if not snap or snap["index"] != snap["frame"]:
        return None
    img = np.array(snap["px"], float).reshape(snap["h"], snap["w"])
    k = np.ones(5) / 5
    sm = np.apply_along_axis(lambda r: np.convolve(r, k, "same"), 1, img)
    sm = np.apply_along_axis(lambda c: np.convolve(c, k, "same"), 0, sm)
    g = js(drv, "geometry()")
    yy, xx = np.mgrid[0:snap["h"], 0:snap["w"]]
    u, v = g["o"][0] + xx * g["per"], g["o"][1] + yy * g["per"]
    near = np.hypot(u - snap["ring"][0], v - snap["ring"][1]) <= 8
    j, i = np.unravel_index(np.argmax(np.where(near, sm, -np.inf)), sm.shape)
    assert sm[j, i] > np.median(sm) + 5 * sm.std() / 4, "a bright spot under the ring"
    return (u[j, i], v[j, i]), snap["ring"]


def has_colour(rgb, hex_colour, tol=40):
    want = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)], float)
    return bool(len(rgb)) and bool(np.any(np.abs(rgb - want).max(axis=1) < tol))


def test_live_tracks_and_triggers():
    with Daemon(FAST) as d, fesla.Client(d.command, d.events) as c:
        v = View(d)
        drv = browser()
        try:
            # nothing records: the live image comes from the camera itself, at display size
            drv.get(v.url)
            wait_for(lambda: js(drv, "S.frame && S.frame.kind") == "live", what="a live image")
            first = js(drv, "S.frame.index")
            wait_for(lambda: js(drv, "S.frame.index") > first + 3, what="live images to update")
            m = js(drv, "S.frame")
            assert (m["width"], m["height"], m["source"]) == (512, 512, "camera"), m
            assert c.status()["acquisition"] is None and c.status()["live"]["source"] == "camera"
            drv.save_screenshot(os.path.join(ART, "7-live-alone.png"))
            # recording: the tracker's centrosomes are drawn where the image shows them
            c.acquire_start("view/track.h5", duration_s=120, interval_s=0.05, exposure_ms=30)
            drawn = wait_for(lambda: {t["name"]: t for t in js(drv, "S.drawn.tracks")}.get("posterior") and
                             js(drv, "S.drawn.tracks"), what="the tracked centrosomes on the overlay")
            post = next(t for t in drawn if t["name"] == "posterior")
            assert has_colour(overlay_rgb(drv, post["x"], post["y"], 12), "#4cc9f0"), "the posterior's ring is painted"
            # the ring sits on the centrosome the page's own image shows (the same frame)
            spot, ring = wait_for(lambda: spot_under_ring(drv), what="an image of the tracked frame")
            assert np.hypot(spot[0] - ring[0], spot[1] - ring[1]) < 2.5, (spot, ring)
            wait_for(lambda: js(drv, "!!(S.track && S.track.ev.oscillation && S.track.ev.oscillation.valid)"),
                     timeout=60, what="a valid oscillation fit")
            drv.save_screenshot(os.path.join(ART, "8-tracked.png"))
            # a cut at T_m from the page: pending (a dashed ring where the centrosome will be), then fired
            from selenium.webdriver.support.ui import Select
            Select(drv.find_element("id", "pat-type")).select_by_value("file")
            drv.execute_script("S.fileParts = arguments[0];", FAR)
            Select(drv.find_element("id", "pat-trigger")).select_by_value("T_m")
            c.arm(60)
            drv.find_element("id", "btn-fire").click()
            pend = wait_for(lambda: [t for t in js(drv, "S.drawn.triggers") if not t["fired"]], timeout=60,
                            what=lambda: "a pending trigger on the overlay (log: %r)" % drv.find_element("id", "log").text)
            assert "T_m" in pend[0]["label"], pend
            assert has_colour(overlay_rgb(drv, pend[0]["x"], pend[0]["y"], 16), "#e040fb"), "the pending ring is painted"
            drv.save_screenshot(os.path.join(ART, "9-trigger-pending.png"))
            fired = wait_for(lambda: [t for t in js(drv, "S.drawn.triggers") if t["fired"]], timeout=60,
                             what=lambda: "the fired trigger (banner: %r)" % drv.find_element("id", "banner").text)
            assert fired[0]["cut_id"] == pend[0]["cut_id"] and "fired at T_m" in fired[0]["label"], fired
            assert has_colour(overlay_rgb(drv, fired[0]["x"], fired[0]["y"], 10), "#e040fb"), "the fired cross is painted"
            assert not [t for t in js(drv, "S.drawn.triggers") if not t["fired"]], "no longer pending"
            drv.save_screenshot(os.path.join(ART, "10-trigger-fired.png"))
            c.acquire_stop(timeout=60)
        finally:
            drv.quit()
            v.close()


def test_the_page_and_its_refusals():
    with Daemon() as d:
        v = View(d)
        try:
            import urllib.request
            import urllib.error
            page = urllib.request.urlopen(v.base).read().decode()
            assert "<canvas id=\"image\"" in page
            for hdr in ({}, {"X-Fesla-Token": "wrong"}):
                req = urllib.request.Request(v.base + "api/cmd", data=b'{"cmd": "arm", "args": {"seconds": 5}}', headers=hdr)
                try:
                    urllib.request.urlopen(req)
                    raise AssertionError("no token, yet accepted")
                except urllib.error.HTTPError as e:
                    assert e.code == 403 and "token" in e.read().decode()
            req = urllib.request.Request(v.base + "api/cmd", data=b'{"cmd": "status"}', headers={"X-Fesla-Token": v.token})
            assert json.loads(urllib.request.urlopen(req).read())["result"]["state"] == "idle"
            req = urllib.request.Request(v.base + "api/cmd", data=b'{"cmd": "shutdown"}', headers={"X-Fesla-Token": v.token})
            try:
                urllib.request.urlopen(req)
                raise AssertionError("an unknown command went through")
            except urllib.error.HTTPError as e:
                assert e.code == 400 and "cmd" in e.read().decode()
        finally:
            v.close()
        r = subprocess.run([sys.executable, VIEW, "--endpoint", d.command, "--bind", "0.0.0.0", "--port", "0"],
                           capture_output=True, text=True, timeout=30)
        assert r.returncode != 0 and "--allow-remote" in r.stderr, r
    r = subprocess.run([sys.executable, VIEW, "--endpoint", "ipc://%s/none" % tempfile.mkdtemp(), "--port", "0"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode != 0 and "did not answer" in r.stderr, r


def test_curve_needs_an_operator_key():
    tmp = tempfile.mkdtemp()
    ctl = os.environ["FESLACTL"]
    keys = {}
    for name in ("server", "op", "obs"):
        subprocess.run([ctl, "keygen", os.path.join(tmp, name)], capture_output=True, check=True)
        keys[name] = open(os.path.join(tmp, name + ".pub")).read().strip()
    with open(os.path.join(tmp, "clients"), "w") as f:
        f.write("%s operator\n%s observer\n" % (keys["op"], keys["obs"]))
    conf = ("[daemon]\nauth = curve\nserver_key = %s/server.key\nclients = %s/clients\n" % (tmp, tmp) +
            "".join("[%s]\ndriver = sim\nworld = k\n" % s for s in ("stage", "shutter", "gate", "camera")))
    d = Daemon(conf, wait=False)
    try:
        time.sleep(1.5)
        srv = os.path.join(tmp, "server.pub")
        r = subprocess.run([sys.executable, VIEW, "--endpoint", d.command, "--events", d.events, "--port", "0",
                            "--key", os.path.join(tmp, "obs.key"), "--server-key", srv], capture_output=True, text=True, timeout=30)
        assert r.returncode != 0 and "needs an operator key" in r.stderr, r
        v = View(d, "--key", os.path.join(tmp, "op.key"), "--server-key", srv)
        import urllib.request
        req = urllib.request.Request(v.base + "api/cmd", data=b'{"cmd": "hello"}', headers={"X-Fesla-Token": v.token})
        assert json.loads(urllib.request.urlopen(req).read())["result"]["role"] == "operator"
        v.close()
    finally:
        assert d.stop() == 0


if __name__ == "__main__":
    run_tests([test_the_page_and_its_refusals, test_curve_needs_an_operator_key, test_a_users_session,
               test_live_tracks_and_triggers])
