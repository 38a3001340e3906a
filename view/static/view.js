/* view.js — the page of fesla-view: the live image, placing a cut, arming, firing, aborting.
 *
 * Everything goes through fesla-view's /api (which forwards to feslad's documented API):
 * frames by long poll (raw uint16 little-endian pixels, metadata in a header), events by long
 * poll, commands by POST. Pixel <-> sample: the daemon's own calibration (config.get), with the
 * daemon's map (daemon/calibration.c) inverted exactly as fesla.draw.sample_to_pixel does; when
 * the daemon's plan reply carries `pixels`, those are drawn instead. Sensor pixel (u, v) of
 * image pixel (i, j): u = roi_x + i * step * binning (pixel centres at whole numbers).
 */
"use strict";

const token = new URLSearchParams(location.hash.slice(1)).get("token") || sessionStorage.getItem("fesla-token") || "";
sessionStorage.setItem("fesla-token", token);
const COLORS = { pulses: "#d62728", anchor: "#ffffff", keep_out: "#ff7f0e", done: "#ffd166", track: "#4cc9f0" };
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
  armedUntil: 0, fps: 0, frameTimes: [], tracks: new Map(),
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

function geometry() {
  const m = S.frame, c = $("image");
  if (!m) return null;
  const roi = m.roi || [0, 0, m.width * m.step, m.height * m.step], bin = m.binning || 1;
  return { sx: c.width / m.width, sy: c.height / m.height, roi, per: m.step * bin, w: m.width, h: m.height };
}

function sensorToCanvas(g, uv) {
  return [((uv[0] - g.roi[0]) / g.per + 0.5) * g.sx, ((uv[1] - g.roi[1]) / g.per + 0.5) * g.sy];
}

function canvasToSensor(g, x, y) {
  return [g.roi[0] + (x / g.sx - 0.5) * g.per, g.roi[1] + (y / g.sy - 0.5) * g.per];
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
        showFrame(meta, new Uint16Array(buf));
      } else if (r.status === 403) {
        banner("fesla-view refused this page: open the address fesla-view printed (it carries the token)");
        await sleep(2000);
      }
    } catch (e) {
      await sleep(500);
    }
  }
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
    const hist = new Uint32Array(65536);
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
  const g = S.gray.getContext("2d"), img = g.createImageData(w, h), d = img.data, k = 255 / Math.max(1, hi - lo);
  for (let i = 0; i < px.length; i++) {
    const v = Math.max(0, Math.min(255, (px[i] - lo) * k)), j = 4 * i;
    d[j] = d[j + 1] = d[j + 2] = v;
    d[j + 3] = 255;
  }
  g.putImageData(img, 0, 0);
  const c = $("image").getContext("2d");
  c.imageSmoothingEnabled = false;
  c.drawImage(S.gray, 0, 0, $("image").width, $("image").height);
  $("ro-frame").textContent = "#" + meta.index;
  const t = meta.t_host || meta.t;
  $("ro-time").textContent = `t ${meta.t_camera_s.toFixed(2)} s` + (t ? ` (${new Date(t * 1000).toLocaleTimeString()})` : "");
  const st = meta.stage || (S.status && [S.status.stage.x, S.status.stage.y, S.status.stage.z]);
  $("ro-stage").textContent = st ? st.map((v) => v.toFixed(2)).join(", ") + " µm" : "–";
  $("ro-fps").textContent = `${S.fps.toFixed(1)} fps, ${w}×${h}` + (meta.step > 1 ? ` (every ${meta.step}th pixel)` : "");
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
  for (const [name, tr] of S.tracks) {
    if (!tr.pixel) continue;
    const [x, y] = sensorToCanvas(g, tr.pixel);
    c.strokeStyle = COLORS.track;
    c.beginPath();
    c.arc(x, y, 7, 0, 2 * Math.PI);
    c.stroke();
    c.fillStyle = COLORS.track;
    c.fillText(name + (tr.phase_deg !== undefined ? ` φ ${tr.phase_deg.toFixed(0)}°` : ""), x + 9, y - 9);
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
  const r = await cmd("plan", { pattern: p, anchor: { pixel: S.anchor }, detail: true });
  if (seq !== planSeq) return; // a newer placement
  if (!r.ok) {
    S.planned = null;
    $("plan-info").textContent = "cannot plan: " + r.error.message;
    drawOverlay();
    return;
  }
  const res = r.result;
  S.plan = { pattern: p, result: res };
  S.planned = res.pixels ? res.pixels.pulses : sampleToPixel(S.info.calibration, res.anchor, stage || res.anchor, res.pulse_positions || []);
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
  if (!S.anchor) return banner("Fire refused: place the cut first (click the image)");
  let p;
  try {
    p = pattern();
  } catch (e) {
    return banner("Fire refused: " + e.message);
  }
  const args = { pattern: p, anchor: { pixel: S.anchor }, wait: true };
  const trig = $("pat-trigger").value;
  if (trig) args.trigger = { phase: trig, target: "posterior", timeout_s: 20 };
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
      pill("st-live", lv ? `live ${lv.fps} fps` : S.info && S.info.live && S.info.live.available === false ? "live: not in this feslad" : "live off", lv ? "ok" : "");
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
        if (e.topic === "cut") addCut(ev);
        else if (e.topic === "acquire" && ev.cut_id !== undefined) cutFiled(ev);
        else if (e.topic === "acquire" && ev.state !== "running") log(`acquisition ${ev.state}: ${ev.path || ""} ${ev.reason || ""}`);
        else if (e.topic === "fault" && ev.active) banner(`FAULT ${ev.code}: ${ev.message}`);
        else if (e.topic === "calibration" && ev.calibration) useCalibration(ev.calibration);
        else if (e.topic === "track") S.tracks.set(ev.target || ev.name || "centrosome", ev);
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
