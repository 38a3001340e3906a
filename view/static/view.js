/* view.js — the page of fesla-view: the live image, placing a cut, arming, firing, aborting.
 *
 * Everything goes through fesla-view's /api (which forwards to feslad's documented API):
 * frames by long poll (raw uint16 little-endian or uint8 pixels, metadata in a header), events by long
 * poll, commands by POST. Pixel <-> sample: the daemon's own calibration (config.get), with the
 * daemon's map (daemon/calibration.c) inverted exactly as fesla.draw.sample_to_pixel does; when
 * the daemon's plan reply carries `pixels`, those are drawn instead. Sensor pixel (u, v) of
 * image pixel (i, j): u = pixel0_u + i * step * binning (pixel centres at whole numbers; live
 * images say pixel0, the centre of their binned first pixel; previews start at the ROI's corner).
 */
"use strict";

const token = new URLSearchParams(location.hash.slice(1)).get("token") || sessionStorage.getItem("fesla-token") || "";
sessionStorage.setItem("fesla-token", token);
const COLORS = { pulses: "#d62728", anchor: "#ffffff", keep_out: "#ff7f0e", done: "#ffd166", track: "#4cc9f0",
  anterior: "#90e0ef", trigger: "#e040fb" };
const $ = (id) => document.getElementById(id);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

const S = {
  info: null, status: null, frame: null, pixels: null, gray: null,
  anchor: null,        // sensor pixel [u, v] the user clicked, or null
  plan: null,          // the last plan reply for the placement
  planned: null,       // [[u, v], ...] of its predicted pulses, in sensor pixels
  lastCut: null,       // {id, px} of the last fired cut's planned outline
  fileParts: null,     // a pattern from a file
  cuts: new Map(), cutFrames: new Map(), running: null,
  armedUntil: 0, fps: 0, frameTimes: [],
  track: null,         // the tracker's last `track` event, and when it came (performance.now())
  trackByFrame: new Map(), // frame index -> its `track` event (the last 64): rings on the image they were found in
  triggers: new Map(), // cut_id -> a phase-triggered cut still to fire (`trigger` events)
  fired: new Map(),    // cut_id -> {anchor, trigger, at}: triggered cuts that fired, shown a while
  drawn: { tracks: [], triggers: [] }, // what the overlay last drew, in canvas pixels (for tests)
};

async function api(path, opts = {}) {
  opts.headers = Object.assign({ "X-Fesla-Token": token }, opts.headers || {});
  return fetch(path, opts);
}

async function cmd(name, args = {}) {
  try {
    const r = await api("/api/cmd", { method: "POST", body: JSON.stringify({ cmd: name, args }) });
    return await r.json();
  } catch (e) {
    return { ok: false, error: { code: "connection", message: "fesla-view does not answer: " + e } };
  }
}

function banner(text, kind = "error") {
  const b = $("banner");
  b.textContent = text;
  b.className = kind;
  clearTimeout(banner.t);
  if (kind !== "error") banner.t = setTimeout(() => b.classList.add("hidden"), 5000);
}

function log(text) {
  const l = $("log");
  l.textContent = new Date().toLocaleTimeString() + "  " + text + "\n" + l.textContent.slice(0, 4000);
}

function refused(what, r) {
  const e = r.error || {};
  banner(what + " refused: " + (e.code || "?") + ": " + (e.message || ""));
  log(what + ": " + (e.code || "") + " " + (e.message || ""));
}

/* ---- pattern ---------------------------------------------------------------------------------- */

const PARAMS = {
  arc: [["radius", 4.5, "µm"], ["start_deg", -135, "°"], ["span_deg", 90, "°"], ["height", 6, "µm"], ["axis", "0,0,1", ""]],
  plane: [["normal", "1,0,0", ""], ["width", 8, "µm"], ["height", 6, "µm"], ["up", "0,0,1", ""], ["center", "4,0,0", "µm"]],
  cylinder: [["radius", 3.5, "µm"], ["length", 8, "µm"], ["axis", "0,1,0", ""]],
  cup: [["radius", 5, "µm"], ["opening", "0,1,0", ""], ["opening_half_angle_deg", 60, "°"]],
};

function showParams() {
  const t = $("pat-type").value, box = $("pat-params");
  box.innerHTML = "";
  $("pat-file-row").classList.toggle("hidden", t !== "file");
  for (const [name, def, unit] of PARAMS[t] || []) {
    const l = document.createElement("label");
    l.innerHTML = `${name} <input data-p="${name}" value="${def}" size="${typeof def === "string" ? 7 : 4}"> ${unit}`;
    box.appendChild(l);
  }
  box.querySelectorAll("input").forEach((i) => i.addEventListener("change", replan));
}

function rotZ(v, a) {
  const c = Math.cos(a), s = Math.sin(a);
  return [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]];
}

/* Rotate a pattern about the sample z axis through its origin (the anchor). Arcs about z turn
 * by their start angle; any other arc would not turn rigidly (its in-plane x is fixed by its
 * axis), so that is refused. */
function rotated(p, deg) {
  if (!deg) return p;
  const a = (deg * Math.PI) / 180, q = JSON.parse(JSON.stringify(p));
  for (const k of ["center", "normal", "up", "opening"]) if (q[k]) q[k] = rotZ(q[k], a);
  if (q.keep_out) q.keep_out = q.keep_out.map((k) => Object.assign(k, { center: rotZ(k.center, a) }));
  if (q.type === "arc") {
    const ax = q.axis || [0, 0, 1];
    if (Math.hypot(ax[0], ax[1]) > 1e-9) throw new Error("rotation: only arcs about z turn rigidly; rotate this one's axis in a file");
    q.start_deg = (q.start_deg || 0) + deg * Math.sign(ax[2]);
  } else if (q.axis) q.axis = rotZ(q.axis, a);
  if (q.parts) q.parts = q.parts.map((r) => rotated(r, deg));
  return q;
}

function pattern() {
  const t = $("pat-type").value;
  let p;
  if (t === "file") {
    if (!S.fileParts) throw new Error("pattern: choose a pattern file first");
    p = S.fileParts;
  } else {
    p = { type: t };
    for (const i of $("pat-params").querySelectorAll("input")) {
      const v = i.value.trim();
      p[i.dataset.p] = v.includes(",") ? v.split(",").map(Number) : Number(v);
    }
  }
  return rotated(p, Number($("pat-rot").value) || 0);
}

/* ---- geometry --------------------------------------------------------------------------------- */

/* Full-sensor pixels of sample points p (relative to the stage anchor) with the stage at s:
 * u = f + M^T (s - a + R p)_xy / k, the inverse of daemon/calibration.c's pixel -> stage map. */
function sampleToPixel(cal, anchor, stage, pts) {
  const R = cal.R, M = cal.image_to_stage, f = cal.focus_pixel, k = cal.um_per_pixel;
  return pts.map((p) => {
    const d = [0, 1].map((i) => stage[i] - anchor[i] + R[3 * i] * p[0] + R[3 * i + 1] * p[1] + R[3 * i + 2] * p[2]);
    return [f[0] + (M[0] * d[0] + M[2] * d[1]) / k, f[1] + (M[1] * d[0] + M[3] * d[1]) / k];
  });
}

/* The calibration a plan was made with: R = diag(signs) Rz(angle), so another embryo angle
 * (the cut's anchor.angle_deg) is the configured R turned by the difference about z. */
function calibrationFor(angle) {
  const cal = S.info.calibration, a0 = cal.embryo_angle_deg || 0;
  if (angle === undefined || angle === null || angle === a0) return cal;
  const t = ((angle - a0) * Math.PI) / 180, c = Math.cos(t), s = Math.sin(t), R = cal.R;
  const Rz = [c, -s, 0, s, c, 0, 0, 0, 1], out = [];
  for (let i = 0; i < 3; i++) for (let j = 0; j < 3; j++) out.push(R[3 * i] * Rz[j] + R[3 * i + 1] * Rz[3 + j] + R[3 * i + 2] * Rz[6 + j]);
  return Object.assign({}, cal, { R: out, embryo_angle_deg: angle });
}

/* The anchor a cut or plan sends: the click, with the embryo's angle if one is given. */
function anchorArg(withPixel) {
  const a = withPixel ? { pixel: S.anchor } : {}, v = $("pat-angle").value.trim();
  if (v !== "") a.angle_deg = Number(v);
  return a;
}

function geometry() {
  const m = S.frame, c = $("image");
  if (!m) return null;
  const roi = m.roi || [0, 0, m.width * m.step, m.height * m.step], bin = m.binning || 1;
  const o = m.pixel0 || [roi[0], roi[1]];
  return { sx: c.width / m.width, sy: c.height / m.height, roi, o, per: m.step * bin, w: m.width, h: m.height };
}

function sensorToCanvas(g, uv) {
  return [((uv[0] - g.o[0]) / g.per + 0.5) * g.sx, ((uv[1] - g.o[1]) / g.per + 0.5) * g.sy];
}

function canvasToSensor(g, x, y) {
  return [g.o[0] + (x / g.sx - 0.5) * g.per, g.o[1] + (y / g.sy - 0.5) * g.per];
}

function stageNow() {
  const t = S.status && S.status.stage_target;
  return t ? [t.x, t.y, t.z] : null;
}

/* ---- frames ------------------------------------------------------------------------------------ */

async function frameLoop() {
  let after = 0;
  for (;;) {
    try {
      const r = await api("/api/frame?after=" + after + "&timeout=2");
      if (r.status === 200) {
        const meta = JSON.parse(r.headers.get("X-Frame"));
        const buf = await r.arrayBuffer();
        after = meta.seq_view;
        showFrame(meta, counts(meta, buf));
      } else if (r.status === 403) {
        banner("fesla-view refused this page: open the address fesla-view printed (it carries the token)");
        await sleep(2000);
      }
    } catch (e) {
      await sleep(500);
    }
  }
}

/* The pixels as camera counts: 16-bit images are; an 8-bit one maps 0..255 onto lo..hi. */
function counts(meta, buf) {
  if (meta.bits !== 8) return new Uint16Array(buf);
  const b = new Uint8Array(buf), out = new Uint16Array(b.length), k = (meta.hi - meta.lo) / 255;
  for (let i = 0; i < b.length; i++) out[i] = Math.round(meta.lo + b[i] * k);
  return out;
}

function percentile(hist, total, q) {
  let acc = 0;
  for (let i = 0; i < hist.length; i++) if ((acc += hist[i]) >= q * total) return i;
  return hist.length - 1;
}

function showFrame(meta, px) {
  const first = !S.frame || S.frame.width !== meta.width || S.frame.height !== meta.height;
  S.frame = meta;
  S.pixels = px;
  const now = performance.now();
  S.frameTimes.push(now);
  while (S.frameTimes.length > 20) S.frameTimes.shift();
  if (S.frameTimes.length > 1) S.fps = (1000 * (S.frameTimes.length - 1)) / (now - S.frameTimes[0]);
  if (S.running && meta.flags & 4) {
    const r = S.cutFrames.get(S.running) || [meta.index, meta.index];
    S.cutFrames.set(S.running, [Math.min(r[0], meta.index), Math.max(r[1], meta.index)]);
  }
  let lo = Number($("ct-min").value), hi = Number($("ct-max").value);
  if ($("ct-auto").checked) {
    const hist = S.hist || (S.hist = new Uint32Array(65536)); // kept: no 256 kB per frame
    hist.fill(0);
    for (let i = 0; i < px.length; i++) hist[px[i]]++;
    lo = percentile(hist, px.length, 0.005);
    hi = Math.max(lo + 1, percentile(hist, px.length, 0.998));
    $("ct-min").value = lo;
    $("ct-max").value = hi;
  }
  $("ct-range").textContent = `${lo}–${hi} counts`;
  const w = meta.width, h = meta.height;
  if (!S.gray || S.gray.width !== w || S.gray.height !== h) {
    S.gray = document.createElement("canvas");
    S.gray.width = w;
    S.gray.height = h;
  }
  const g = S.gray.getContext("2d");
  if (!S.img || S.img.width !== w || S.img.height !== h) S.img = g.createImageData(w, h);
  // counts -> grey through a table, one 32-bit store per pixel (opaque, r = g = b)
  const lut = S.lut || (S.lut = new Uint32Array(65536)), k = 255 / Math.max(1, hi - lo);
  if (S.lutLo !== lo || S.lutHi !== hi) {
    for (let v = 0; v < 65536; v++) lut[v] = 0xff000000 | (0x010101 * Math.max(0, Math.min(255, Math.round((v - lo) * k))));
    S.lutLo = lo, S.lutHi = hi;
  }
  const d32 = new Uint32Array(S.img.data.buffer);
  for (let i = 0; i < px.length; i++) d32[i] = lut[px[i]];
  g.putImageData(S.img, 0, 0);
  const c = $("image").getContext("2d");
  c.imageSmoothingEnabled = false;
  c.drawImage(S.gray, 0, 0, $("image").width, $("image").height);
  $("ro-frame").textContent = "#" + meta.index;
  const t = meta.t_frame || meta.t_host || meta.t;
  $("ro-time").textContent = `t ${meta.t_camera_s.toFixed(2)} s` + (t ? ` (${new Date(t * 1000).toLocaleTimeString()})` : "");
  const st = meta.stage || (S.status && [S.status.stage.x, S.status.stage.y, S.status.stage.z]);
  $("ro-stage").textContent = st ? st.map((v) => v.toFixed(2)).join(", ") + " µm" : "–";
  const how = meta.kind === "live" ? (meta.step > 1 ? `, binned ${meta.step}×${meta.step}` : "") + `, ${meta.bits} bit, ${meta.source === "acquisition" ? "from the acquisition" : "live"}`
    : (meta.step > 1 ? ` (every ${meta.step}th pixel)` : "") + ", acquisition preview";
  $("ro-fps").textContent = `${S.fps.toFixed(1)} fps, ${w}×${h}` + how;
  if (first) replan();
  drawOverlay();
}

function niceLength(span) {
  const target = span / 5, e = Math.pow(10, Math.floor(Math.log10(target)));
  return [1, 2, 5, 10].map((m) => m * e).reduce((a, b) => (Math.abs(b - target) < Math.abs(a - target) ? b : a));
}

function drawOverlay() {
  const o = $("overlay"), c = o.getContext("2d"), g = geometry();
  c.clearRect(0, 0, o.width, o.height);
  if (!g || !S.info) return;
  const cal = S.info.calibration;
  // scale bar, bottom left
  const umPerCanvas = (cal.um_per_pixel * g.per) / g.sx, bar = niceLength(o.width * umPerCanvas);
  c.fillStyle = "white";
  c.fillRect(14, o.height - 18, bar / umPerCanvas, 4);
  c.font = "13px sans-serif";
  c.fillText(bar + " µm", 14, o.height - 24);
  c.fillText(`#${S.frame.index}  t ${S.frame.t_camera_s.toFixed(2)} s`, 10, 18);
  // the last cut fired, dimmed, so nobody fires at it again by mistake
  if (S.lastCut && S.lastCut.px) dots(c, g, S.lastCut.px, COLORS.done, 0.35, 1.2);
  // the planned cut and its anchor
  if (S.planned) dots(c, g, S.planned, COLORS.pulses, 0.9, 1.3);
  if (S.anchor) {
    const [x, y] = sensorToCanvas(g, S.anchor);
    c.strokeStyle = COLORS.anchor;
    c.lineWidth = 1.5;
    c.beginPath();
    c.moveTo(x - 8, y); c.lineTo(x - 3, y); c.moveTo(x + 3, y); c.lineTo(x + 8, y);
    c.moveTo(x, y - 8); c.lineTo(x, y - 3); c.moveTo(x, y + 3); c.lineTo(x, y + 8);
    c.stroke();
  }
  drawTracks(c, g);
  drawTriggers(c, g);
}

/* The tracker's centrosomes in its last frame (not older than 2 s), with the posterior's
 * oscillation phase once the fit is valid. */
function drawTracks(c, g) {
  S.drawn.tracks = [];
  const latest = S.track && performance.now() - S.track.at < 2000 ? S.track.ev : null;
  const ev = (latest && S.frame && S.trackByFrame.get(S.frame.index)) || latest; // the shown frame's, if tracked
  S.drawn.trackFrame = ev ? ev.frame : null;
  if (!ev) return;
  const osc = ev.oscillation || {};
  for (const [name, color] of [["posterior", COLORS.track], ["anterior", COLORS.anterior]]) {
    const p = ev[name];
    if (!p || !p.found || !p.pixel || p.pixel[0] === null) continue;
    const [x, y] = sensorToCanvas(g, p.pixel);
    c.strokeStyle = color;
    c.lineWidth = 2;
    c.beginPath();
    c.arc(x, y, 9, 0, 2 * Math.PI);
    c.stroke();
    c.fillStyle = color;
    const phase = name === "posterior" && osc.valid && osc.phase_deg !== null ? ` φ ${osc.phase_deg.toFixed(0)}°` : "";
    c.fillText(name + phase, x + 11, y - 11);
    S.drawn.tracks.push({ name, x, y, pixel: p.pixel });
  }
}

/* Phase-triggered cuts: still to fire (a dashed ring where the centrosome will be, and when),
 * and fired (a cross where they were anchored, for 10 s). Anchors are stage setpoints: the
 * point they put under the focus is drawn with the stage where it is now. */
function drawTriggers(c, g) {
  S.drawn.triggers = [];
  const stage = stageNow(), now = performance.now();
  if (!stage) return;
  const mark = (id, anchor, label, fired) => {
    const [uv] = sampleToPixel(S.info.calibration, anchor, stage, [[0, 0, 0]]);
    const [x, y] = sensorToCanvas(g, uv);
    c.strokeStyle = c.fillStyle = COLORS.trigger;
    c.lineWidth = 2;
    c.beginPath();
    if (fired) {
      c.moveTo(x - 7, y - 7); c.lineTo(x + 7, y + 7); c.moveTo(x + 7, y - 7); c.lineTo(x - 7, y + 7);
    } else {
      c.setLineDash([4, 3]);
      c.arc(x, y, 14, 0, 2 * Math.PI);
    }
    c.stroke();
    c.setLineDash([]);
    c.fillText(label, x + 16, y + 18);
    S.drawn.triggers.push({ cut_id: id, x, y, fired, label });
  };
  for (const [id, t] of S.triggers) {
    const left = t.phase_in_s !== undefined ? t.phase_in_s - (now - t.at) / 1000 : null;
    mark(id, t.anchor, `cut ${id} at ${t.phase}` + (left !== null ? (left > 0 ? ` in ${left.toFixed(1)} s` : " now") : ", planning"), false);
  }
  for (const [id, f] of S.fired) {
    if (now - f.at > 10000) { S.fired.delete(id); continue; }
    const e = f.trigger.phase_error_deg;
    mark(id, f.anchor, `cut ${id} fired at ${f.trigger.phase}` + (e !== undefined ? ` (${e >= 0 ? "+" : ""}${e.toFixed(1)}°)` : ""), true);
  }
}

/* A `cut` event: a triggered one that ended is no longer pending; if it fired, it is marked. */
function triggerEnded(ev) {
  if (ev.status === "running") return;
  S.triggers.delete(ev.cut_id);
  if (ev.trigger && ev.pulses > 0) {
    S.fired.set(ev.cut_id, { anchor: ev.anchor, trigger: ev.trigger, at: performance.now() });
    log(`cut ${ev.cut_id} fired at ${ev.trigger.phase}: phase error ${(ev.trigger.phase_error_deg || 0).toFixed(1)}°, ${ev.pulses} pulses`);
  }
}

function dots(c, g, pts, color, alpha, r) {
  c.globalAlpha = alpha;
  c.fillStyle = color;
  const step = Math.max(1, Math.floor(pts.length / 4000));
  for (let i = 0; i < pts.length; i += step) {
    const [x, y] = sensorToCanvas(g, pts[i]);
    c.fillRect(x - r / 2, y - r / 2, r, r);
  }
  c.globalAlpha = 1;
}

/* ---- placing and planning ------------------------------------------------------------------------ */

let planSeq = 0;
async function replan() {
  if (!S.anchor) {
    S.planned = null;
    $("plan-info").textContent = "";
    drawOverlay();
    return;
  }
  let p;
  try {
    p = pattern();
  } catch (e) {
    $("plan-info").textContent = e.message;
    return;
  }
  const seq = ++planSeq, stage = stageNow();
  const r = await cmd("plan", { pattern: p, anchor: anchorArg(true), detail: true });
  if (seq !== planSeq) return; // a newer placement
  if (!r.ok) {
    S.planned = null;
    $("plan-info").textContent = "cannot plan: " + r.error.message;
    drawOverlay();
    return;
  }
  const res = r.result;
  S.plan = { pattern: p, result: res };
  S.planned = res.pixels ? res.pixels.pulses : sampleToPixel(calibrationFor(res.embryo_angle_deg), res.anchor, stage || res.anchor, res.pulse_positions || []);
  const pr = res.predicted || {};
  $("plan-info").textContent = `at pixel ${S.anchor.map((v) => v.toFixed(1)).join(", ")}: ${res.pulses} pulses predicted, ` +
    `${(1e3 * res.duration_s).toFixed(1)} ms, p99 ${(pr.err_p99_um || 0).toFixed(3)} µm, coverage ${(100 * (pr.coverage || 0)).toFixed(2)} %`;
  drawOverlay();
}

function onClick(ev) {
  const g = geometry();
  if (!g) return banner("no image yet: the anchor is placed on the image");
  const rect = $("overlay").getBoundingClientRect();
  const x = ((ev.clientX - rect.left) * $("overlay").width) / rect.width, y = ((ev.clientY - rect.top) * $("overlay").height) / rect.height;
  S.anchor = canvasToSensor(g, x, y);
  replan();
}

/* ---- arming, firing, aborting --------------------------------------------------------------------- */

async function arm() {
  const r = await cmd("arm", { seconds: Number($("arm-s").value) });
  if (!r.ok) return refused("Arm", r);
  S.armedUntil = performance.now() + 1000 * r.result.expires_in_s;
  banner(`armed for ${r.result.expires_in_s} s`, "info");
}

async function fire() {
  const trig = $("pat-trigger").value;
  // a phase-triggered cut is anchored on the tracked posterior centrosome, where it will be
  if (!S.anchor && !trig) return banner("Fire refused: place the cut first (click the image)");
  let p;
  try {
    p = pattern();
  } catch (e) {
    return banner("Fire refused: " + e.message);
  }
  const args = { pattern: p, anchor: anchorArg(!trig), wait: true };
  if (trig) args.trigger = { phase: trig, target: "posterior", timeout_s: 20 };
  if (trig && args.anchor.angle_deg === undefined) delete args.anchor;
  $("btn-fire").disabled = true;
  const px = S.planned;
  const r = await cmd("cut", args);
  $("btn-fire").disabled = false;
  if (!r.ok) {
    if (r.error.code === "not_armed") return banner("NOT ARMED: the laser is not armed, nothing was fired. Press Arm first. (" + r.error.message + ")");
    return refused("Fire", r);
  }
  const c = r.result;
  S.lastCut = { id: c.cut_id, px };
  S.anchor = null; // a new cut needs a new click: never fire at the previous spot by accident
  S.planned = null;
  $("plan-info").textContent = "";
  addCut(c);
  banner(`cut ${c.cut_id} ${c.status}: ${c.pulses} pulses, p99 ${c.err_p99_um.toFixed(3)} µm, coverage ${(100 * c.coverage).toFixed(2)} %` +
    (c.reason ? ` (${c.reason})` : ""), c.status === "done" ? "info" : "error");
  drawOverlay();
}

async function abortAll() {
  const r = await cmd("abort");
  if (S.status && S.status.protocol) await cmd("protocol.abort");
  if (!r.ok) return refused("Abort", r);
  banner(r.result.aborted ? "ABORTED" + (r.result.cut_id ? ` cut ${r.result.cut_id}` : "") + ": beam off, stage stopped" : "nothing was running; the beam is off", "info");
}

/* The daemon's calibration changed (calibration.run, from here or elsewhere): every overlay and
 * click from now on goes through the new map, and a placed cut is planned again. */
function useCalibration(cal) {
  S.info.calibration = cal;
  if (S.anchor) replan();
  drawOverlay();
}

/* The daemon filed a cut in the run file: the frames it spans, as the file has them. */
function cutFiled(ev) {
  if (ev.frame_first < 0) return;
  S.cutFrames.set(ev.cut_id, [ev.frame_first, ev.frame_last]);
  const c = S.cuts.get(ev.cut_id);
  if (c) {
    c.frame_first = ev.frame_first;
    c.frame_last = ev.frame_last;
    addCut(c);
  }
}

function addCut(c) {
  if (c.status === "running") {
    S.running = c.cut_id;
    return;
  }
  if (S.running === c.cut_id) S.running = null;
  S.cuts.set(c.cut_id, c);
  const body = $("cuts-body");
  body.innerHTML = "";
  for (const k of [...S.cuts.keys()].sort((a, b) => b - a)) {
    const x = S.cuts.get(k), fr = x.frame_first !== undefined && x.frame_first >= 0 ? [x.frame_first, x.frame_last] : S.cutFrames.get(k);
    const tr = document.createElement("tr");
    tr.innerHTML = `<td>${k}</td><td>${x.status}</td><td>${x.pulses}</td><td>${(x.err_p99_um || 0).toFixed(3)}</td>` +
      `<td>${(100 * (x.coverage || 0)).toFixed(1)} %</td><td>${fr ? fr[0] + "–" + fr[1] : "–"}</td>`;
    body.appendChild(tr);
  }
}

/* ---- status and events --------------------------------------------------------------------------- */

function pill(id, text, cls) {
  const e = $(id);
  e.textContent = text;
  e.className = "pill " + (cls || "");
}

async function statusLoop() {
  for (;;) {
    const r = await cmd("status");
    if (r.ok) {
      const s = r.result, before = stageNow();
      S.status = s;
      pill("st-state", s.state, s.state === "fault" ? "bad" : s.state === "idle" ? "ok" : "warn");
      S.armedUntil = s.armed ? performance.now() + 1000 * s.arm_remaining_s : 0;
      pill("st-shutter", "shutter " + s.shutter, s.shutter === "closed" ? "ok" : "bad");
      pill("st-stage", `stage ${s.stage.x.toFixed(2)}, ${s.stage.y.toFixed(2)}, ${s.stage.z.toFixed(2)} µm`);
      $("st-fault").classList.toggle("hidden", !s.fault);
      $("btn-clear-fault").classList.toggle("hidden", !s.fault);
      if (s.fault) pill("st-fault", `fault ${s.fault.code}: ${s.fault.message}`, "bad");
      const a = s.acquisition;
      $("acq-info").textContent = a ? `${a.path}: ${a.frames} frames, ${a.drops} dropped, ${a.mb_s.toFixed(1)} MB/s, ${a.elapsed_s.toFixed(1)} s` : "not recording";
      if (a && S.acqExpected) $("acq-progress").value = a.frames / S.acqExpected;
      const lv = s.live;
      if (s.triggers) S.triggers = new Map(s.triggers.map((t) => [t.cut_id, Object.assign({ at: performance.now() }, t)]));
      pill("st-live", lv ? `live ${lv.width}×${lv.height}, ≤ ${lv.fps} fps, ${lv.source}` : S.info && S.info.live && S.info.live.available === false ? "live: not in this feslad" : "live off", lv ? "ok" : "");
      const now = stageNow();
      if (S.anchor && before && now && before.some((v, i) => Math.abs(v - now[i]) > 1e-3)) replan();
    } else {
      pill("st-state", "no daemon: " + r.error.message, "bad");
    }
    await sleep(500);
  }
}

function tick() {
  const left = (S.armedUntil - performance.now()) / 1000, cd = $("countdown");
  if (left > 0) {
    cd.textContent = `ARMED ${left.toFixed(1)} s`;
    cd.className = "armed";
    pill("st-armed", `ARMED ${left.toFixed(0)} s`, "armed");
  } else {
    cd.textContent = "not armed";
    cd.className = "";
    pill("st-armed", "not armed");
  }
  requestAnimationFrame(tick);
}

async function eventLoop() {
  let after = 0;
  for (;;) {
    try {
      const r = await api("/api/events?after=" + after + "&timeout=10");
      if (r.status !== 200) {
        await sleep(1000);
        continue;
      }
      for (const e of await r.json()) {
        after = e.seq;
        const ev = e.event;
        if (e.topic === "cut") { addCut(ev); triggerEnded(ev); drawOverlay(); }
        else if (e.topic === "acquire" && ev.cut_id !== undefined) cutFiled(ev);
        else if (e.topic === "acquire" && ev.state !== "running") log(`acquisition ${ev.state}: ${ev.path || ""} ${ev.reason || ""}`);
        else if (e.topic === "fault" && ev.active) banner(`FAULT ${ev.code}: ${ev.message}`);
        else if (e.topic === "calibration" && ev.calibration) useCalibration(ev.calibration);
        else if (e.topic === "track") {
          S.track = { ev, at: performance.now() };
          S.trackByFrame.set(ev.frame, ev);
          if (S.trackByFrame.size > 64) S.trackByFrame.delete(S.trackByFrame.keys().next().value);
        }
        else if (e.topic === "trigger") { S.triggers.set(ev.cut_id, Object.assign({ at: performance.now() }, ev)); log(`cut ${ev.cut_id}: ${ev.state} for ${ev.phase}`); drawOverlay(); }
        else if (e.topic === "live.state") log(`live images ${ev.state}${ev.reason ? ": " + ev.reason : ""}`);
        else if (e.topic === "protocol") log(`protocol ${ev.state} ${ev.step || ""} ${ev.kind || ""}`);
        else if (e.topic === "log" && ev.level !== "debug") log(ev.message);
      }
    } catch (err) {
      await sleep(1000);
    }
  }
}

/* ---- start ------------------------------------------------------------------------------------- */

async function start() {
  const r = await api("/api/info");
  if (r.status !== 200) return banner("fesla-view refused this page: open the address fesla-view printed (it carries the token)");
  S.info = await r.json();
  const cal = S.info.calibration;
  $("calib-info").textContent = `${cal.um_per_pixel} µm/pixel, laser focus at pixel ${cal.focus_pixel.join(", ")}` + (cal.date ? `, measured ${cal.date}` : ", from the configuration");
  showParams();
  $("pat-type").addEventListener("change", () => { showParams(); replan(); });
  $("pat-rot").addEventListener("change", replan);
  $("pat-angle").addEventListener("change", replan);
  $("pat-file").addEventListener("change", async (ev) => {
    try {
      S.fileParts = JSON.parse(await ev.target.files[0].text());
      $("pat-file-name").textContent = S.fileParts.type;
      replan();
    } catch (e) {
      banner("pattern file: " + e.message);
    }
  });
  $("overlay").addEventListener("click", onClick);
  $("btn-arm").addEventListener("click", arm);
  $("btn-disarm").addEventListener("click", async () => { const r = await cmd("disarm"); if (!r.ok) refused("Disarm", r); });
  $("btn-fire").addEventListener("click", fire);
  $("btn-abort").addEventListener("click", abortAll);
  document.addEventListener("keydown", (e) => { if (e.key === "Escape") { e.preventDefault(); abortAll(); } });
  $("btn-clear-fault").addEventListener("click", async () => { const r = await cmd("fault.clear"); if (!r.ok) refused("Clear fault", r); });
  $("btn-acq-start").addEventListener("click", async () => {
    const frames = Number($("acq-frames").value);
    const r = await cmd("acquire.start", { path: $("acq-path").value, frames, interval_s: Number($("acq-interval").value) });
    if (!r.ok) return refused("Start", r);
    S.acqExpected = r.result.frames_expected || frames;
    banner("recording to " + r.result.path, "info");
  });
  $("btn-acq-stop").addEventListener("click", async () => {
    const r = await cmd("acquire.stop");
    if (!r.ok) return refused("Stop", r);
    banner(r.result.stopped === false ? r.result.message : `stopped: ${r.result.frames} frames in ${r.result.path}`, "info");
  });
  $("btn-calibrate").addEventListener("click", async () => {
    banner("calibrating: the stage moves by a few µm in a small circle and back…", "info");
    $("btn-calibrate").disabled = true;
    let r;
    try {
      r = await cmd("calibration.run");
    } finally {
      $("btn-calibrate").disabled = false;
    }
    if (!r.ok) return refused("Calibration", r);
    const c = r.result, was = S.info.calibration.um_per_pixel;
    useCalibration(c.calibration);
    $("calib-info").textContent = `measured ${c.date}: ${c.um_per_pixel.toFixed(4)} µm/pixel (was ${was.toFixed(4)}), ` +
      `image turned ${c.image_angle_deg.toFixed(2)}°${c.image_flip === "none" ? "" : ", mirrored"}, residual ${c.residual_px.toFixed(3)} px over ${c.points.length} positions; in use now, saved as ${c.file}`;
    banner("calibration measured and in use", "info");
  });
  tick();
  statusLoop();
  eventLoop();
  frameLoop();
}

start();
