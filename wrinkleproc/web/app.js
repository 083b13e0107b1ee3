// wrinkleproc annotate: the operator's page for one customer folder.
// Plain JavaScript, no build step, no network beyond the local server.
// Image coordinates follow landmarks.json: the centre of the top-left pixel is (0, 0).
"use strict";

const $ = (id) => document.getElementById(id);

// ----------------------------------------------------------------------------- shape functions
// method.md §2 with Erratum 1 (third denominator L - 2 xi); the same as wrinkleproc/shape.py.

function erf(x) {
  // Maclaurin series below 0.5, Abramowitz & Stegun 7.1.26 above: |error| < 1.5e-7
  const s = Math.sign(x), a = Math.abs(x);
  if (a < 0.5) {  // Maclaurin series, exact to ~1e-12 here
    let sum = 0, term = a, n = 0;
    while (Math.abs(term) > 1e-16 && n < 60) { sum += term / (2 * n + 1); n += 1; term *= -a * a / n; }
    return s * 2 / Math.sqrt(Math.PI) * sum;
  }
  const t = 1 / (1 + 0.3275911 * a);
  const y = 1 - (((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t + 0.254829592) * t * Math.exp(-a * a);
  return s * y;
}

function depthAttenuation(lp, L, d0, A, B) {
  if (!(L > 0)) return 0;
  const eta = -L / 2 + A / 100 * L, xi = -L / 2 + B / 100 * L;
  const x = Math.min(Math.max(lp, -L / 2), L / 2);
  let out = d0;
  const d1 = L + 2 * eta;
  if (d1 > 0 && x < eta) out = d0 * Math.cos(Math.PI * (x - eta) / d1);
  const d3 = L - 2 * xi;
  if (d3 > 0 && x > xi) out = d0 * Math.cos(Math.PI * (x - xi) / d3);
  return Math.max(out, 0);
}

function _G(x, alpha) {
  const sa = Math.sqrt(alpha);
  const c = Math.sqrt(Math.PI) * (1 / (4 * alpha * sa) - 1 / (2 * sa));
  if (!isFinite(x)) return c;
  return c * erf(sa * x) - x * Math.exp(-alpha * x * x) / (2 * alpha);
}

function balanceFactor(alpha, bulge) {
  const g1 = _G(1, alpha), ginf = _G(Infinity, alpha);
  const furrow = 2 * g1, lobe = ginf - g1;
  return -furrow / ((bulge === "both" ? 2 : 1) * lobe);
}

// S(l): l > 0 is the viewer's left of the stroke's walking direction (unless side is given).
function crossSection(l, W, D, alpha, bulge = "both", profile = "paper", side = null) {
  if (!(W > 0)) return 0;
  if (side === null) side = l >= 0 ? 1 : -1;
  const u2 = (2 * l / W) ** 2;
  let s = (u2 - 1) * Math.exp(-alpha * u2);
  if (u2 > 1) {
    let wgt = 1;
    if (bulge === "left") wgt = Math.min(Math.max((1 + side) / 2, 0), 1);
    else if (bulge === "right") wgt = Math.min(Math.max((1 - side) / 2, 0), 1);
    const scale = profile === "balanced" ? balanceFactor(alpha, bulge) : 1;
    s = s * wgt * scale;
  }
  return D * s;
}

function influenceRadius(W, w0, alpha) { return W / 2 * Math.sqrt(-Math.log(1e-3) / alpha) + w0 / 2; }

// ----------------------------------------------------------------------------- state

const S = {
  info: null, mode: "landmarks", tool: "polyline",
  lm: { photo: {}, scan: {} },
  strokes: [], suggested: [],
  selStroke: -1, selPoint: -1, drawing: null, hoverSuggested: -1,
  targetPhoto: null, targetScan: null, selLm: null,
  dirty: false, busy: 0, preview: null, lastPreset: "",
  views: { front: null, turned: null },       // the server's render of each view: {params, camera, orbit}
  want: { front: null, turned: null },        // the view each scan canvas shows (yaw, pitch), also mid-drag
  pending: {},                                // scan picks sent, not answered: name -> job
  auto: { photo: {}, scan: {} },              // landmarks placed automatically and not touched since: confidence
  check: null,                                // the live alignment check (POST /api/check)
  print: null,                                // the print preview of the strokes (POST /api/print-preview)
  savedDoc: "",                               // landmarks + strokes as last saved (dirty = differs)
  scheduled: 0,                               // live checks waiting for their delay
};

const DESC = {
  exocanthion_r: "outer corner of the subject's RIGHT eye (viewer's left)",
  exocanthion_l: "outer corner of the subject's LEFT eye (viewer's right)",
  endocanthion_r: "inner corner of the subject's right eye",
  endocanthion_l: "inner corner of the subject's left eye",
  pronasale: "tip of the nose",
  alare_r: "outermost point of the right nose wing",
  alare_l: "outermost point of the left nose wing",
  subnasale: "where the nose meets the upper lip",
  cheilion_r: "right mouth corner",
  cheilion_l: "left mouth corner",
  labrale_superius: "middle of the upper lip's edge",
  labrale_inferius: "middle of the lower lip's edge",
  pogonion: "most forward point of the chin",
  glabella: "between the eyebrows (optional)",
  nasion: "deepest point of the nose bridge (optional)",
};
// where each landmark is on the small face diagram (viewBox 100 x 124, viewer's view)
const DIAGRAM = {
  exocanthion_r: [27, 50], endocanthion_r: [42, 51], endocanthion_l: [58, 51], exocanthion_l: [73, 50],
  pronasale: [50, 70], alare_r: [42, 74], alare_l: [58, 74], subnasale: [50, 78],
  cheilion_r: [37, 91], cheilion_l: [63, 91], labrale_superius: [50, 87], labrale_inferius: [50, 96],
  pogonion: [50, 112], glabella: [50, 40], nasion: [50, 47],
};
const SHORT = (n) => n.replace("exocanthion", "exo").replace("endocanthion", "endo").replace("labrale_superius", "ls")
  .replace("labrale_inferius", "li").replace("pronasale", "prn").replace("subnasale", "sn").replace("pogonion", "pg")
  .replace("cheilion", "ch").replace("alare", "al").replace("glabella", "g").replace("nasion", "n");

// ----------------------------------------------------------------------------- server

async function api(method, path, body) {
  S.busy += 1;
  try {
    const opts = { method, headers: {} };
    if (body !== undefined) { opts.headers["Content-Type"] = "application/json"; opts.body = JSON.stringify(body); }
    const r = await fetch(path, opts);
    let data = null;
    try { data = await r.json(); } catch (e) { data = { error: `the server answered ${r.status} without JSON` }; }
    return { status: r.status, ok: r.ok, data };
  } catch (e) {
    return { status: 0, ok: false, data: { error: `the server cannot be reached (${e}); is wrinkleproc annotate still running?` } };
  } finally {
    S.busy -= 1;
  }
}
const problemsOf = (r, fallback) => (r.data && r.data.problems && r.data.problems.length ? r.data.problems
  : [{ message: (r.data && r.data.error) || fallback, severity: "error" }]);

// ----------------------------------------------------------------------------- messages

function showMessages(items, clear = true) {
  const box = $("messages");
  if (clear) box.innerHTML = "";
  for (const m of items) {
    const div = document.createElement("div");
    div.className = `msg ${m.severity || "info"}`;
    const where = m.file ? `${m.file}: ` : "";
    div.textContent = `${where}${m.message}`;
    if (m.fix) {
      const fix = document.createElement("div");
      fix.className = "fix";
      fix.textContent = `Fix: ${m.fix}`;
      div.appendChild(fix);
    }
    box.appendChild(div);
  }
}
const info = (message, severity = "info") => showMessages([{ message, severity }], false);

function setStatus() {
  const el = $("status");
  const saved = S.info && S.info.saved && (S.info.saved["landmarks.json"] || S.info.saved["strokes.json"]);
  if (S.dirty) { el.textContent = saved ? "unsaved changes" : "not saved yet"; el.className = "status dirty"; }
  else if (S.info && S.info.ready) { el.textContent = "saved · READY"; el.className = "status ready"; }
  else if (!saved) { el.textContent = "nothing saved yet"; el.className = "status"; }
  else { el.textContent = "saved · not ready"; el.className = "status saved"; }
}

// ----------------------------------------------------------------------------- undo / redo
// Every edit goes through edit(): the state before it is kept, Ctrl+Z brings it back.

const H = { past: [], future: [], key: null, at: 0 };
const snapshot = () => JSON.stringify({ lm: S.lm, strokes: S.strokes, suggested: S.suggested, auto: S.auto });
const docSnapshot = () => JSON.stringify({ lm: S.lm, strokes: S.strokes });

// key: successive edits with the same key within 1.5 s are one step (typing a number)
function edit(key, fn) {
  const now = Date.now();
  const before = snapshot();
  fn();
  if (snapshot() === before) return false;
  if (!(key && H.key === key && now - H.at < 1500)) {
    H.past.push(before);
    if (H.past.length > 500) H.past.shift();
  }
  H.future = []; H.key = key; H.at = now;
  changed();
  return true;
}
function restore(snap) {
  const d = JSON.parse(snap);
  S.lm = d.lm; S.strokes = d.strokes; S.suggested = d.suggested; S.auto = d.auto || { photo: {}, scan: {} };
  if (S.selStroke >= S.strokes.length) S.selStroke = -1;
  S.selPoint = -1; S.drawing = null; DRAG = null;
  if (S.selLm && !(S.selLm.name in S.lm[S.selLm.half])) S.selLm = null;
  S.targetPhoto = nextMissing("photo"); S.targetScan = nextMissing("scan");
  changed(); refreshLandmarks(); refreshStrokes();
}
function undo() {
  if (S.drawing) { S.drawing = null; redrawAll(); return; }
  if (!H.past.length) { info("Nothing to undo.", "warning"); return; }
  H.future.push(snapshot()); restore(H.past.pop()); H.key = null;
}
function redo() {
  if (!H.future.length) { info("Nothing to redo.", "warning"); return; }
  H.past.push(snapshot()); restore(H.future.pop()); H.key = null;
}

// after every change of the annotations: dirty flag, draft, live checks
const draftKey = () => `wrinkleproc-draft:${S.info.folder}`;
let draftTimer = null;
function changed() {
  S.dirty = docSnapshot() !== S.savedDoc; setStatus();
  $("btn-undo").disabled = !H.past.length; $("btn-redo").disabled = !H.future.length;
  clearTimeout(draftTimer);
  draftTimer = setTimeout(() => {
    try {
      if (S.dirty) localStorage.setItem(draftKey(), JSON.stringify({ at: new Date().toISOString(), lm: S.lm, strokes: S.strokes }));
      else localStorage.removeItem(draftKey());
    } catch (e) { /* storage full or disabled: the draft is a convenience only */ }
  }, 300);
  scheduleChecks();
}
function dropDraft() { clearTimeout(draftTimer); try { localStorage.removeItem(draftKey()); } catch (e) { /* ignore */ } }
function offerDraft() {
  let d = null;
  try { d = JSON.parse(localStorage.getItem(draftKey()) || "null"); } catch (e) { d = null; }
  if (!d || !d.lm) return;
  const box = $("messages"), div = document.createElement("div");
  div.className = "msg warning";
  div.textContent = `Unsaved work from ${d.at} was found for this folder. `;
  const yes = document.createElement("button"), no = document.createElement("button");
  yes.textContent = "restore it"; no.textContent = "discard it";
  yes.addEventListener("click", () => {
    edit(null, () => { S.lm = { photo: d.lm.photo || {}, scan: d.lm.scan || {} }; S.strokes = d.strokes || []; });
    S.targetPhoto = nextMissing("photo"); S.targetScan = nextMissing("scan"); S.selStroke = -1;
    div.remove(); refreshLandmarks(); refreshStrokes();
  });
  no.addEventListener("click", () => { dropDraft(); div.remove(); });
  div.append(yes, no);
  box.prepend(div);
}

// ----------------------------------------------------------------------------- zoomable view

class Viewer {
  // screen = (image + 0.5) * scale + offset: image pixel i covers [i - 0.5, i + 0.5)
  constructor(canvas, name, overlay, handlers) {
    this.c = canvas; this.name = name; this.overlay = overlay; this.h = handlers;
    this.ctx = canvas.getContext("2d");
    this.img = null; this.iw = 1; this.ih = 1; this.scale = 1; this.ox = 0; this.oy = 0;
    this.pan = null; this.labels = [];
    canvas.addEventListener("contextmenu", (e) => e.preventDefault());
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      this.zoomAt(e.deltaY < 0 ? 1.2 : 1 / 1.2, e.offsetX, e.offsetY);
    }, { passive: false });
    canvas.addEventListener("pointerdown", (e) => {
      canvas.focus();
      try { canvas.setPointerCapture(e.pointerId); } catch (err) { /* synthetic events have no pointer to capture */ }
      if (e.button === 2 || e.button === 1 || e.shiftKey) {
        this.pan = [e.offsetX, e.offsetY, this.ox, this.oy];
        return;
      }
      if (e.button === 0 && this.img && this.h.down) this.h.down(this.toImage(e.offsetX, e.offsetY), e);
    });
    canvas.addEventListener("pointermove", (e) => {
      if (this.pan) {
        this.ox = this.pan[2] + e.offsetX - this.pan[0]; this.oy = this.pan[3] + e.offsetY - this.pan[1];
        this.draw(); return;
      }
      if (this.img && this.h.move) this.h.move(this.toImage(e.offsetX, e.offsetY), e);
    });
    const up = (e) => {
      if (this.pan) { this.pan = null; return; }
      if (this.img && this.h.up) this.h.up(this.toImage(e.offsetX, e.offsetY), e);
    };
    canvas.addEventListener("pointerup", up);
    canvas.addEventListener("pointercancel", up);
    canvas.addEventListener("dblclick", (e) => { if (this.h.dbl) this.h.dbl(this.toImage(e.offsetX, e.offsetY), e); });
  }
  setImage(img, w, h, keep = false) {
    this.img = img; this.iw = w; this.ih = h;
    if (!keep) this.fit(); else this.draw();
  }
  fit() {
    this.scale = Math.min(this.c.width / this.iw, this.c.height / this.ih);
    this.ox = (this.c.width - this.iw * this.scale) / 2;
    this.oy = (this.c.height - this.ih * this.scale) / 2;
    this.draw();
  }
  zoomAt(f, sx, sy) {
    const [x, y] = this.toImage(sx, sy);
    this.scale = Math.min(Math.max(this.scale * f, 0.05), 40);
    this.ox = sx - (x + 0.5) * this.scale; this.oy = sy - (y + 0.5) * this.scale;
    this.draw();
  }
  toImage(sx, sy) { return [(sx - this.ox) / this.scale - 0.5, (sy - this.oy) / this.scale - 0.5]; }
  toScreen(x, y) { return [(x + 0.5) * this.scale + this.ox, (y + 0.5) * this.scale + this.oy]; }
  pxTol(px) { return px / this.scale; }  // screen pixels -> image pixels
  draw() {
    const g = this.ctx;
    g.setTransform(1, 0, 0, 1, 0, 0);
    g.fillStyle = this.name === "photo" ? "#222" : "#fff";
    g.fillRect(0, 0, this.c.width, this.c.height);
    this.labels = [];
    if (!this.img) return;
    g.imageSmoothingEnabled = this.scale < 2;
    g.setTransform(this.scale, 0, 0, this.scale, this.ox, this.oy);
    g.drawImage(this.img, 0, 0, this.iw, this.ih);
    g.setTransform(1, 0, 0, 1, 0, 0);
    if (this.overlay) this.overlay(g, this);
  }
}

function dot(g, v, x, y, r, fill, stroke = "#000", width = 1.5) {
  const [sx, sy] = v.toScreen(x, y);
  g.beginPath(); g.arc(sx, sy, r, 0, 2 * Math.PI);
  if (fill) { g.fillStyle = fill; g.fill(); }
  if (stroke) { g.strokeStyle = stroke; g.lineWidth = width; g.stroke(); }
  return [sx, sy];
}
function label(g, sx, sy, text, color = "#fff") {
  g.font = "bold 12px system-ui, sans-serif";
  g.lineWidth = 3; g.strokeStyle = "rgba(0,0,0,0.75)"; g.strokeText(text, sx + 7, sy - 6);
  g.fillStyle = color; g.fillText(text, sx + 7, sy - 6);
}
function polyline(g, v, pts, color, width, dash = null) {
  if (!pts || pts.length < 1) return;
  g.beginPath();
  pts.forEach((p, i) => { const [sx, sy] = v.toScreen(p[0], p[1]); if (i) g.lineTo(sx, sy); else g.moveTo(sx, sy); });
  g.strokeStyle = color; g.lineWidth = width; g.setLineDash(dash || []); g.stroke(); g.setLineDash([]);
}

// Landmark labels that do not overlap each other, the markers, or leave the canvas:
// each label takes the first free spot of a ring of candidates around its point, further
// rings if the near one is taken (then a leader line shows whose label it is).
const overlap = (a, b) => Math.max(0, Math.min(a.x + a.w, b.x + b.w) - Math.max(a.x, b.x)) *
  Math.max(0, Math.min(a.y + a.h, b.y + b.h) - Math.max(a.y, b.y));
function placeLabels(g, v, items) {
  g.font = "bold 12px system-ui, sans-serif";
  const W = v.c.width, Hc = v.c.height, pad = 3, lh = 16;
  const taken = items.map((it) => ({ x: it.sx - 6, y: it.sy - 6, w: 12, h: 12 }));
  const order = items.map((_, i) => i).sort((a, b) => items[a].sy - items[b].sy || items[a].sx - items[b].sx);
  const boxes = new Array(items.length);
  for (const i of order) {
    const it = items[i], w = g.measureText(it.text).width + 2 * pad;
    let best = null, bestCost = Infinity;
    for (const r of [9, 22, 38, 56]) {
      const cands = [[r, -lh / 2 - r * 0.6], [r, -lh / 2 + r * 0.6], [-r - w, -lh / 2 - r * 0.6], [-r - w, -lh / 2 + r * 0.6],
        [-w / 2, -r - lh], [-w / 2, r], [r, -lh / 2], [-r - w, -lh / 2]];
      for (const [dx, dy] of cands) {
        const b = { x: it.sx + dx, y: it.sy + dy, w, h: lh };
        let cost = 0;
        if (b.x < 0 || b.y < 0 || b.x + b.w > W || b.y + b.h > Hc) cost += 1e6;
        for (const t of taken) cost += overlap(b, t);
        cost += r * 0.01;  // prefer near spots
        if (cost < bestCost) { bestCost = cost; best = b; }
      }
      if (bestCost < 1) break;
    }
    taken.push(best); boxes[i] = best;
  }
  items.forEach((it, i) => {
    const b = boxes[i];
    const cx = Math.max(b.x, Math.min(it.sx, b.x + b.w)), cy = Math.max(b.y, Math.min(it.sy, b.y + b.h));
    if (Math.hypot(cx - it.sx, cy - it.sy) > 12) {
      g.strokeStyle = it.line || "rgba(0,0,0,0.6)"; g.lineWidth = 1;
      g.beginPath(); g.moveTo(it.sx, it.sy); g.lineTo(cx, cy); g.stroke();
    }
    g.fillStyle = it.bad ? "rgba(198,40,40,0.92)" : "rgba(255,255,255,0.9)";
    g.fillRect(b.x, b.y, b.w, b.h);
    g.strokeStyle = it.color; g.lineWidth = 1.5; g.strokeRect(b.x + 0.5, b.y + 0.5, b.w - 1, b.h - 1);
    g.fillStyle = it.bad ? "#fff" : "#111"; g.textBaseline = "middle";
    g.fillText(it.text, b.x + pad, b.y + lh / 2 + 0.5);
    g.textBaseline = "alphabetic";
    v.labels.push({ name: it.name, x: b.x, y: b.y, w: b.w, h: b.h, sx: it.sx, sy: it.sy });
  });
}

// ----------------------------------------------------------------------------- geometry helpers

const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]);
function segDist(p, a, b) {
  const dx = b[0] - a[0], dy = b[1] - a[1], L2 = dx * dx + dy * dy;
  const t = L2 > 0 ? Math.max(0, Math.min(1, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / L2)) : 0;
  return Math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy);
}
function strokeDist(p, pts) {
  let d = Infinity;
  for (let i = 1; i < pts.length; i++) d = Math.min(d, segDist(p, pts[i - 1], pts[i]));
  return pts.length === 1 ? dist(p, pts[0]) : d;
}
function length2d(pts) { let L = 0; for (let i = 1; i < pts.length; i++) L += dist(pts[i - 1], pts[i]); return L; }

// freehand: resample every 2 px, moving average over 7 samples (ends kept), then Douglas-Peucker at 0.6 px
function smoothFreehand(raw) {
  if (raw.length < 3) return raw.slice();
  const step = 2, res = [raw[0]];
  let carry = 0;
  for (let i = 1; i < raw.length; i++) {
    const a = raw[i - 1], b = raw[i], d = dist(a, b);
    let t = step - carry;
    while (t <= d) { res.push([a[0] + (b[0] - a[0]) * t / d, a[1] + (b[1] - a[1]) * t / d]); t += step; }
    carry = d - (t - step);
  }
  if (dist(res[res.length - 1], raw[raw.length - 1]) > 0.5) res.push(raw[raw.length - 1]);
  const k = 3, sm = res.map((p, i) => {
    if (i === 0 || i === res.length - 1) return p;
    const r = Math.min(k, i, res.length - 1 - i);
    let sx = 0, sy = 0;
    for (let j = i - r; j <= i + r; j++) { sx += res[j][0]; sy += res[j][1]; }
    return [sx / (2 * r + 1), sy / (2 * r + 1)];
  });
  return douglasPeucker(sm, 0.6);
}
function douglasPeucker(pts, eps) {
  if (pts.length < 3) return pts.slice();
  const keep = new Array(pts.length).fill(false);
  keep[0] = keep[pts.length - 1] = true;
  const stack = [[0, pts.length - 1]];
  while (stack.length) {
    const [i, j] = stack.pop();
    let best = -1, bd = eps;
    for (let m = i + 1; m < j; m++) { const d = segDist(pts[m], pts[i], pts[j]); if (d > bd) { bd = d; best = m; } }
    if (best >= 0) { keep[best] = true; stack.push([i, best], [best, j]); }
  }
  return pts.filter((_, i) => keep[i]);
}
const round2 = (v) => Math.round(v * 100) / 100;

// 3-vectors
const v3 = {
  sub: (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]],
  add: (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]],
  mul: (a, k) => [a[0] * k, a[1] * k, a[2] * k],
  dot: (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2],
  cross: (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]],
  unit: (a) => { const n = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / n, a[1] / n, a[2] / n]; },
};

// The orbit camera of wrinkleproc/camera.py (orbit_camera + look_at): yaw about up (positive
// towards the subject's left), pitch raises the eye; K is the server's last one for this view.
function orbitCamera(orbit, yaw, pitch, K, width, height) {
  const front = v3.unit(orbit.front), up = v3.unit(orbit.up), side = v3.cross(up, front);
  const a = yaw * Math.PI / 180, b = pitch * Math.PI / 180;
  const dir = v3.add(v3.mul(v3.add(v3.mul(front, Math.cos(a)), v3.mul(side, Math.sin(a))), Math.cos(b)), v3.mul(up, Math.sin(b)));
  const eye = v3.add(orbit.target, v3.mul(dir, orbit.distance));
  const z = v3.unit(v3.sub(orbit.target, eye)), x = v3.unit(v3.cross(z, up)), y = v3.cross(z, x);
  const R = [x, y, z], t = [-v3.dot(x, eye), -v3.dot(y, eye), -v3.dot(z, eye)];
  return { K, R, t, width, height };
}
function toCamera(cam, X) {
  const R = cam.R, t = cam.t;
  return [0, 1, 2].map((i) => R[i][0] * X[0] + R[i][1] * X[1] + R[i][2] * X[2] + t[i]);
}
function projectTo(cam, X) {
  const c = toCamera(cam, X), K = cam.K;
  return [(K[0][0] * c[0] + K[0][1] * c[1] + K[0][2] * c[2]) / c[2], (K[1][1] * c[1] + K[1][2] * c[2]) / c[2]];
}

// ----------------------------------------------------------------------------- the scan's point cloud
// While a view is turned, the page draws the scan itself from points spread over its surface
// (GET /api/scan/cloud), shaded like the server's render, with a depth buffer; the server's
// render replaces it when the mouse is released.  The same depth buffer tells which scan
// landmarks are hidden behind the surface in a view.

const CLOUD = { n: 0, pts: null, nrm: null, spacing: 0 };
function b64bytes(s) { const bin = atob(s), out = new Uint8Array(bin.length); for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i); return out; }
async function loadCloud() {
  const r = await api("GET", "/api/scan/cloud");
  if (!r.ok) return;
  CLOUD.n = r.data.count; CLOUD.spacing = r.data.spacing;
  CLOUD.pts = new Float32Array(b64bytes(r.data.points).buffer);
  CLOUD.nrm = new Int8Array(b64bytes(r.data.normals).buffer);
}
// depth buffer (and, with image, the shaded picture) of the cloud seen by cam
function splat(cam, image = null) {
  const w = cam.width, h = cam.height, R = cam.R, t = cam.t, K = cam.K;
  const zb = new Float32Array(w * h).fill(Infinity);
  const px = image ? image.data : null;
  if (px) for (let i = 0; i < px.length; i += 4) { px[i] = px[i + 1] = px[i + 2] = 255; px[i + 3] = 255; }
  const kx = v3.unit([-0.35, -0.45, -0.8]);  // key light in camera coordinates (render.py's default)
  const P = CLOUD.pts, N = CLOUD.nrm, fx = K[0][0], fy = K[1][1], cx = K[0][2], cy = K[1][2], sp = CLOUD.spacing;
  for (let i = 0; i < CLOUD.n; i++) {
    const X = P[3 * i], Y = P[3 * i + 1], Z = P[3 * i + 2];
    const xc = R[0][0] * X + R[0][1] * Y + R[0][2] * Z + t[0];
    const yc = R[1][0] * X + R[1][1] * Y + R[1][2] * Z + t[1];
    const zc = R[2][0] * X + R[2][1] * Y + R[2][2] * Z + t[2];
    if (zc <= 0) continue;
    const u = fx * xc / zc + cx, v = fy * yc / zc + cy;
    const r = Math.max(2, Math.round(1.4 * sp * fx / zc));  // random samples leave gaps: overlap the splats
    const u0 = Math.round(u) - (r >> 1), v0 = Math.round(v) - (r >> 1);
    if (u0 + r < 0 || v0 + r < 0 || u0 >= w || v0 >= h) continue;
    let shade = 0;
    if (px) {
      const nx = N[3 * i] / 127, ny = N[3 * i + 1] / 127, nz = N[3 * i + 2] / 127;
      let a = R[0][0] * nx + R[0][1] * ny + R[0][2] * nz, b = R[1][0] * nx + R[1][1] * ny + R[1][2] * nz,
        c = R[2][0] * nx + R[2][1] * ny + R[2][2] * nz;
      if (a * xc + b * yc + c * zc > 0) { a = -a; b = -b; c = -c; }  // face the viewer
      shade = 0.18 + 0.62 * Math.max(0, a * kx[0] + b * kx[1] + c * kx[2]);
    }
    for (let y = Math.max(0, v0); y < Math.min(h, v0 + r); y++) {
      for (let x = Math.max(0, u0); x < Math.min(w, u0 + r); x++) {
        const k = y * w + x;
        if (zc < zb[k]) {
          zb[k] = zc;
          if (px) { px[4 * k] = 219 * shade + 0.5; px[4 * k + 1] = 204 * shade + 0.5; px[4 * k + 2] = 189 * shade + 0.5; }
        }
      }
    }
  }
  return zb;
}
// is scan point X hidden by the surface in this view? (needs the cloud's depth buffer)
function hidden(view, X) {
  if (!view.zbuf) return false;
  const cam = view.camera, c = toCamera(cam, X), p = projectTo(cam, X);
  const x = Math.round(p[0]), y = Math.round(p[1]);
  if (x < 0 || y < 0 || x >= cam.width || y >= cam.height) return false;
  let zmin = Infinity;  // the nearest surface around the point (the splats leave small gaps)
  for (let dy = -2; dy <= 2; dy++) for (let dx = -2; dx <= 2; dx++) {
    const xx = x + dx, yy = y + dy;
    if (xx >= 0 && yy >= 0 && xx < cam.width && yy < cam.height) zmin = Math.min(zmin, view.zbuf[yy * cam.width + xx]);
  }
  return c[2] > zmin + 4 * CLOUD.spacing;
}

// ----------------------------------------------------------------------------- landmarks

function order() { return S.info.names; }
// the first name not placed (or being placed) on a half, after `after` in the guided order
function nextMissing(half, after = null) {
  const names = order();
  const start = after ? names.indexOf(after) + 1 : 0;
  for (let k = 0; k < names.length; k++) {
    const n = names[(start + k) % names.length];
    if (!(n in S.lm[half]) && !(half === "scan" && n in S.pending)) return n;
  }
  return null;
}
function placeLandmark(half, name, p) {
  edit(null, () => { S.lm[half][name] = p; delete S.auto[half][name]; });
  S.selLm = { half, name };
  if (half === "photo") S.targetPhoto = nextMissing("photo", name);
  else if (S.targetScan === name || !S.targetScan) S.targetScan = nextMissing("scan", name);
  refreshLandmarks();
}
function removeLandmark(halves, name) {
  edit(null, () => { for (const h of halves) { delete S.lm[h][name]; delete S.auto[h][name]; } });
  // the next one is the first missing in the guided order (not the last removed)
  S.targetPhoto = nextMissing("photo"); S.targetScan = nextMissing("scan");
  S.selLm = null; refreshLandmarks();
}
function pairCount() { return Object.keys(S.lm.photo).filter((n) => n in S.lm.scan).length; }
const offLimit = (half, name) => !!(S.check && S.check.off && S.check.off.includes(name) && name in S.lm[half]);

function refreshLandmarks() {
  $("next-photo").textContent = S.targetPhoto || "all placed";
  $("next-scan").textContent = S.targetScan || (Object.keys(S.pending).length ? "…" : "all placed");
  const n = S.targetPhoto || S.targetScan;
  $("next-desc").textContent = n ? `${n}: ${DESC[n] || ""}` : "Every landmark is placed on the photo and the scan.";
  const tb = $("lm-table").querySelector("tbody");
  tb.innerHTML = "";
  const res = (S.check && S.check.residuals) || {};
  for (const name of order()) {
    const tr = document.createElement("tr");
    tr.dataset.name = name;
    if (name === S.targetPhoto || name === S.targetScan) tr.className = "target";
    if (S.info.optional.includes(name)) tr.classList.add("optional");
    if (offLimit("photo", name)) tr.classList.add("bad");
    const cell = (half) => (half === "scan" && name in S.pending ? "<span class=wait>…</span>"
      : name in S.lm[half] ? (name in S.auto[half] ? "<span class=auto title='placed automatically: check it'>auto</span>" : "<span class=ok>✓</span>")
        : "<span class=no>–</span>");
    const r = res[name], off = r && r.pct !== null && r.pct !== undefined ? `${r.pct.toFixed(1)}` : "";
    tr.innerHTML = `<td title="${DESC[name] || ""}">${name}</td><td>${cell("photo")}</td><td>${cell("scan")}</td>` +
      `<td class="off">${off}</td><td><button data-remove="${name}" title="remove from photo and scan">×</button></td>`;
    tb.appendChild(tr);
  }
  showCheck();
  drawDiagram();
  redrawAll();
}

function showCheck() {
  const el = $("check-summary"), c = S.check, pairs = pairCount(), need = S.info.min_shared;
  el.className = "check";
  if (pairs < need) { el.textContent = `Alignment check: ${pairs} of ${need} pairs placed on both photo and scan.`; return; }
  if (!c || !c.ran) { el.textContent = "Alignment check: …"; return; }
  if (c.rms_pct_eye === null || c.rms_pct_eye === undefined) {
    el.classList.add("bad");
    el.textContent = `Alignment check: ${c.problems.map((p) => p.message).join(" ")}`;
    return;
  }
  const worst = Object.entries(c.residuals).sort((a, b) => b[1].px - a[1].px)[0];
  let s = `Alignment of ${c.pairs.length} pairs (${c.method}): RMS ${c.rms_pct_eye.toFixed(1)} % of the eye distance ` +
    `(limit ${c.limit_rms_pct} %)`;
  if (c.excluded && c.excluded.length) {
    // the nightly fit is spoilt by a few landmarks: name them, measured against the fit of the others
    const rest = c.pairs.length - c.excluded.length;
    el.classList.add("bad");
    el.textContent = `${c.excluded.map((n) => `${n} is ${c.residuals[n].pct.toFixed(0)} %`).join(", ")} of the eye distance ` +
      `away from where the other ${rest} landmarks put it (limit ${c.limit_landmark_pct} %; the other ${rest} fit with RMS ` +
      `${c.rest_rms_pct_eye.toFixed(1)} %). Off: ${c.excluded.join(", ")} (red): check ${c.excluded.length > 1 ? "them" : "it"} ` +
      `on the photo and the scan. With ${c.excluded.length > 1 ? "them" : "it"} the nightly fit has RMS ` +
      `${c.rms_pct_eye.toFixed(0)} %: Mark ready refuses until ${c.excluded.length > 1 ? "they fit" : "it fits"}.`;
    return;
  }
  if (worst) s += `, largest ${worst[0]} ${worst[1].pct.toFixed(1)} % (limit ${c.limit_landmark_pct} % per landmark)`;
  if (!c.ok) {
    el.classList.add("bad");
    s += c.off.length ? `. Off: ${c.off.join(", ")} (red): check them on the photo and the scan. Mark ready refuses until they fit.`
      : ". The nightly run would reject these landmarks: Mark ready refuses.";
  } else el.classList.add("good");
  el.textContent = s + ".";
}

function drawDiagram() {
  const svg = $("face-diagram");
  let s = `<ellipse cx="50" cy="64" rx="38" ry="52" fill="#f6e7dc" stroke="#a88" />` +
    `<path d="M20 44 q8 -6 18 -2 M62 42 q10 -4 18 2" stroke="#865" fill="none" stroke-width="2"/>` +
    `<ellipse cx="34" cy="51" rx="8" ry="3" fill="#fff" stroke="#866"/><ellipse cx="66" cy="51" rx="8" ry="3" fill="#fff" stroke="#866"/>` +
    `<path d="M50 52 L46 70 Q42 76 50 78 Q58 76 54 70 Z" fill="#edd3c2" stroke="#a77"/>` +
    `<path d="M37 91 Q50 84 63 91 Q50 100 37 91 Z" fill="#d99" stroke="#a66"/>`;
  for (const [name, [x, y]] of Object.entries(DIAGRAM)) {
    const both = name in S.lm.photo && name in S.lm.scan;
    s += `<circle cx="${x}" cy="${y}" r="1.8" fill="${offLimit("photo", name) ? "#c62828" : both ? "#2e7d32" : "#777"}"/>`;
  }
  if (S.targetScan && DIAGRAM[S.targetScan]) {
    const [x, y] = DIAGRAM[S.targetScan];
    s += `<circle cx="${x}" cy="${y}" r="5" fill="none" stroke="#1565c0" stroke-width="1.5"/>`;
  }
  if (S.targetPhoto && DIAGRAM[S.targetPhoto]) {
    const [x, y] = DIAGRAM[S.targetPhoto];
    s += `<circle cx="${x}" cy="${y}" r="3.5" fill="#c2185b"/>`;
  }
  svg.innerHTML = s;
}

async function placeAutomatically() {
  const missing = (h) => order().filter((n) => !(n in S.lm[h]) && !(h === "scan" && n in S.pending));
  if (!missing("photo").length && !missing("scan").length) {
    info("Every landmark is placed already; remove the ones you want placed automatically, then press it again.", "warning");
    return;
  }
  const btn = $("btn-auto");
  btn.disabled = true; btn.textContent = "placing…";
  showMessages([{ message: "Finding the landmarks on the photo and on the scan (a few seconds)…" }]);
  const r = await api("POST", "/api/landmarks/auto", {});
  btn.disabled = false; btn.textContent = "Place automatically";
  if (!r.ok) { showMessages([{ message: "The landmarks could not be placed automatically.", severity: "error" }, ...problemsOf(r, "the detector failed")]); return; }
  const got = { photo: 0, scan: 0 }, doubtful = [];
  edit(null, () => {
    for (const h of ["photo", "scan"]) {
      for (const [n, p] of Object.entries(r.data[h] || {})) {
        if (n in S.lm[h] || (h === "scan" && n in S.pending)) continue;  // the operator's points win
        S.lm[h][n] = p; got[h] += 1;
        const c = ((r.data.confidence || {})[h] || {})[n];
        S.auto[h][n] = typeof c === "number" ? c : null;
      }
    }
  });
  S.targetPhoto = nextMissing("photo"); S.targetScan = nextMissing("scan");
  refreshLandmarks();
  const msgs = [{ message: `Placed ${got.photo} photo and ${got.scan} scan landmarks automatically in ${r.data.seconds} s ` +
    "(orange diamonds): check each and drag any that is wrong; Ctrl+Z takes them all back." }];
  msgs.push(...(r.data.problems || []).map((p) => ({ ...p, severity: "warning" })));
  showMessages(msgs);
}

// ----------------------------------------------------------------------------- strokes

const PARAMS = ["depth_mm", "width_mm", "alpha", "A", "B", "bulge", "profile"];

function newStrokeId() {
  const ids = new Set(S.strokes.map((s) => s.id));
  let i = S.strokes.length + 1;
  while (ids.has(`w${i}`)) i += 1;
  return `w${i}`;
}

function photoMidlineX() {
  const mid = ["pronasale", "subnasale", "labrale_superius", "labrale_inferius", "pogonion", "nasion", "glabella"]
    .filter((n) => n in S.lm.photo).map((n) => S.lm.photo[n][0]);
  if (mid.length) return mid.reduce((a, b) => a + b, 0) / mid.length;
  if ("exocanthion_r" in S.lm.photo && "exocanthion_l" in S.lm.photo)
    return (S.lm.photo.exocanthion_r[0] + S.lm.photo.exocanthion_l[0]) / 2;
  return S.info.photo.width / 2;
}
// The cheek (lateral) side of a stroke, as "left"/"right" of its walking direction on the photo.
function cheekSide(pts) {
  const a = pts[0], b = pts[pts.length - 1];
  const ty = b[1] - a[1];
  const nlx = ty;  // x of the left normal of the walking direction (x right, y down): (ty, -tx)
  const midx = pts.reduce((s, p) => s + p[0], 0) / pts.length;
  const lateral = Math.sign(midx - photoMidlineX()) || 1;
  return nlx * lateral > 0 ? "left" : "right";
}

function applyPreset(st, name) {
  const p = S.info.presets[name];
  if (!p) { delete st.region; return; }
  for (const k of PARAMS) if (k in p) st[k] = p[k];
  if (p.bulge === "cheek") st.bulge = cheekSide(st.points);
  if (p.label) st.label = p.label;
  st.region = name;
}

function finishDrawing() {
  const d = S.drawing;
  S.drawing = null;
  if (!d) return;
  let pts = d.free ? smoothFreehand(d.points) : d.points.filter((p, i) => i === 0 || dist(p, d.points[i - 1]) > 1e-6);
  if (pts.length < 2 || length2d(pts) < 2) { info("The stroke was too short and was not kept.", "warning"); redrawAll(); return; }
  pts = pts.map((p) => [round2(p[0]), round2(p[1])]);
  const st = { id: newStrokeId(), points: pts };
  for (const k of PARAMS) if (k in S.info.defaults) st[k] = S.info.defaults[k];
  if (S.lastPreset) applyPreset(st, S.lastPreset);
  edit(null, () => S.strokes.push(st));
  S.selStroke = S.strokes.length - 1; S.selPoint = -1;
  refreshStrokes();
}

function strokeText(st, i) {
  const pr = S.print && S.print.strokes && S.print.strokes[i], on = strokeOnScan(i);
  const show = !pr ? "" : pr.shows ? " · ✓ shows" : " · ✗ will not show";
  const where = !on ? "" : on.status === "off" ? " · ✗ off the scan" : on.status === "clipped" ? ` · ${(100 * on.lost).toFixed(0)} % clipped` : "";
  return `${st.id} · ${st.points.length} pts · ${st.region || "custom"}${st.label ? " · " + st.label : ""}${show}${where}`;
}
function refreshStrokeList() {
  const ul = $("stroke-list");
  ul.innerHTML = "";
  S.strokes.forEach((st, i) => {
    const li = document.createElement("li");
    li.dataset.index = i;
    li.textContent = strokeText(st, i);
    const pr = S.print && S.print.strokes && S.print.strokes[i], on = strokeOnScan(i);
    if (i === S.selStroke) li.classList.add("selected");
    if ((pr && !pr.shows) || (on && on.status !== "ok")) li.classList.add("faint");
    if (on && on.problem) li.title = on.problem;
    ul.appendChild(li);
  });
}
function refreshStrokes() {
  refreshStrokeList();
  const st = S.strokes[S.selStroke];
  $("stroke-form").classList.toggle("hidden", !st);
  if (st) {
    $("f-id").value = st.id;
    $("f-label").value = st.label || "";
    $("f-preset").value = st.region && S.info.presets[st.region] ? st.region : "";
    for (const k of PARAMS) $(`f-${k}`).value = st[k] !== undefined ? st[k] : S.info.defaults[k];
    drawPlots(st);
    showPrint();
  }
  $("new-preset").value = S.lastPreset;
  refreshSuggested();
  redrawAll();
}

function strokeParams(st) {
  const d = S.info.defaults, p = {};
  for (const k of PARAMS) p[k] = st[k] !== undefined ? st[k] : d[k];
  return p;
}

function drawAxes(g, W, H, pad, xr, yr) {
  const X = (x) => pad + (x - xr[0]) / (xr[1] - xr[0]) * (W - 2 * pad);
  const Y = (y) => H - pad - (y - yr[0]) / (yr[1] - yr[0]) * (H - 2 * pad);
  g.clearRect(0, 0, W, H);
  g.strokeStyle = "#bbb"; g.lineWidth = 1;
  g.beginPath(); g.moveTo(pad, Y(0)); g.lineTo(W - pad, Y(0)); g.stroke();
  return [X, Y];
}

function drawPlots(st) {
  const p = strokeParams(st);
  const note = [];
  const ok = p.alpha > 0 && p.alpha < 1 && p.A <= p.B && p.width_mm > 0 && p.depth_mm > 0;
  // cross-section at full depth
  const cs = $("plot-s"), g = cs.getContext("2d"), W = cs.width, H = cs.height, pad = 18;
  g.clearRect(0, 0, W, H);
  if (!ok) {
    g.fillStyle = "#c62828"; g.font = "12px system-ui";
    g.fillText(p.A > p.B ? "A > B: the depth would divide by zero" : "alpha must be in (0, 1); depth, width > 0", 10, 30);
  } else {
    const r = influenceRadius(p.width_mm, p.width_mm, p.alpha);
    const n = 241, xs = [], ys = [];
    for (let i = 0; i < n; i++) {
      const l = -r + 2 * r * i / (n - 1);
      xs.push(l); ys.push(crossSection(l, p.width_mm, p.depth_mm, p.alpha, p.bulge, p.profile));
    }
    const ymax = Math.max(...ys.map(Math.abs)) * 1.1;
    const [X, Y] = drawAxes(g, W, H, pad, [-r, r], [-ymax, ymax]);
    g.strokeStyle = "#ddd"; g.setLineDash([3, 3]);
    for (const x of [-p.width_mm / 2, p.width_mm / 2]) { g.beginPath(); g.moveTo(X(x), pad); g.lineTo(X(x), H - pad); g.stroke(); }
    g.setLineDash([]);
    g.beginPath(); xs.forEach((x, i) => (i ? g.lineTo(X(x), Y(ys[i])) : g.moveTo(X(x), Y(ys[i]))));
    g.strokeStyle = "#c2185b"; g.lineWidth = 2; g.stroke();
    let area = 0;
    for (let i = 1; i < n; i++) area += (ys[i] + ys[i - 1]) / 2 * (xs[i] - xs[i - 1]);
    g.fillStyle = "#333"; g.font = "11px system-ui";
    g.fillText(`cross-section S(l) at full depth: −${p.depth_mm} mm, width ${p.width_mm} mm, α ${p.alpha}`, 4, 12);
    g.fillText(`← right of the stroke      l (mm)      left →`, W / 2 - 110, H - 4);
    g.fillText(`±${r.toFixed(2)} mm`, W - 60, H - 4);
    const neutral = Math.abs(area) < 1e-3 * p.depth_mm * p.width_mm;
    note.push(neutral ? "volume-neutral cross-section" :
      `net area ${area > 0 ? "+" : ""}${area.toFixed(3)} mm² per mm of stroke (${area > 0 ? "adds" : "removes"} material)`);
  }
  // depth along the stroke
  const cd = $("plot-d"), h = cd.getContext("2d"), W2 = cd.width, H2 = cd.height;
  h.clearRect(0, 0, W2, H2);
  if (ok) {
    const n = 201, xs = [], ys = [];
    for (let i = 0; i < n; i++) { const f = i / (n - 1); xs.push(100 * f); ys.push(depthAttenuation(f - 0.5, 1, p.depth_mm, p.A, p.B)); }
    const [X, Y] = drawAxes(h, W2, H2, pad, [0, 100], [0, p.depth_mm * 1.15]);
    h.strokeStyle = "#ddd"; h.setLineDash([3, 3]);
    for (const x of [p.A, p.B]) { h.beginPath(); h.moveTo(X(x), pad); h.lineTo(X(x), H2 - pad); h.stroke(); }
    h.setLineDash([]);
    h.beginPath(); xs.forEach((x, i) => (i ? h.lineTo(X(x), Y(ys[i])) : h.moveTo(X(x), Y(ys[i]))));
    h.strokeStyle = "#1565c0"; h.lineWidth = 2; h.stroke();
    h.fillStyle = "#333"; h.font = "11px system-ui";
    h.fillText(`depth D(l') along the stroke (width follows: W/w0 = D/d0)`, 4, 12);
    h.fillText(`first point`, 2, H2 - 4); h.fillText(`A ${p.A}%`, X(p.A) + 2, 24); h.fillText(`B ${p.B}%`, X(p.B) + 2, 36);
    h.fillText(`last point`, W2 - 56, H2 - 4);
  }
  const L = length2d(st.points);
  note.push(`${st.points.length} points, ${L.toFixed(0)} px on the photo; bulge ${p.bulge}`);
  $("f-note").textContent = note.join(" · ");
}

// the selected stroke as it will be printed (POST /api/print-preview)
function showPrint() {
  const el = $("f-print"), st = S.strokes[S.selStroke];
  el.className = "print";
  if (!st) { el.textContent = ""; return; }
  const P = S.print, pr = P && P.strokes && P.strokes[S.selStroke];
  if (!P || !P.target) { el.textContent = "Print preview: …"; return; }
  const T = P.target, f = (x) => x.toFixed(2);
  if (!pr) { el.textContent = `Print preview on ${T.label}: depth and width must be positive numbers.`; el.classList.add("bad"); return; }
  const gain = pr.gain > 1.0001 || pr.width_gain > 1.0001 ? ` after the relief gain ×${pr.gain.toFixed(1)} (width ×${pr.width_gain.toFixed(1)})` : "";
  let s = `Printed on ${T.label} (${T.printer}), ${T.ordered} (scale ${T.scale.toFixed(3)}): depth ${f(pr.printed_depth_mm)} mm` +
    `${gain}, width ${f(pr.printed_width_mm)} mm; the printer shows ≥ ${f(T.min_depth_mm)} mm deep, ≥ ${f(T.min_width_mm)} mm wide. `;
  if (pr.shows) { s += "It will show."; el.classList.add("good"); }
  else {
    el.classList.add("bad");
    s += `It will NOT show` + (pr.limited_by === "max_gain" ? ` (the gain is capped at ×${T.max_gain})` : "") +
      (pr.shows_at_height_mm ? `; it would at ${pr.shows_at_height_mm.toFixed(0)} mm tall` : "") +
      ": make it deeper, print larger or choose a finer printer.";
  }
  const on = strokeOnScan(S.selStroke);
  if (on && on.status !== "ok") { s += ` On the scan: ${on.problem}`; el.classList.remove("good"); el.classList.add("bad"); }
  el.textContent = s + ` (${P.note}.)`;
}

function refreshSuggested() {
  const open = S.suggested.filter((s) => s.status === "open");
  $("suggested").classList.toggle("hidden", S.suggested.length === 0);
  const ul = $("suggested-list");
  ul.innerHTML = "";
  S.suggested.forEach((s, i) => {
    if (s.status !== "open") return;
    const li = document.createElement("li");
    li.dataset.index = i;
    const conf = typeof s.w.confidence === "number" ? ` · confidence ${s.w.confidence.toFixed(2)}` : "";
    const on = suggestionOnScan(i);
    const where = !on ? "" : on.status === "off" ? " · ✗ off the scan" : on.status === "clipped" ? ` · ${(100 * on.lost).toFixed(0)} % clipped` : "";
    if (on && on.status !== "ok") { li.classList.add("faint"); li.title = on.problem; }
    li.innerHTML = `<span></span><button data-accept="${i}" title="becomes a stroke">accept</button>` +
      `<button data-edit="${i}" title="accept and move its points">edit</button>` +
      `<button data-reject="${i}" title="hide it">dismiss</button>`;
    li.firstChild.textContent = `${s.w.id}${conf}${where}`;
    ul.appendChild(li);
  });
  if (!open.length && S.suggested.length) ul.innerHTML = "<li class=hint>all suggestions handled</li>";
  $("btn-accept-all").disabled = !open.length;
}

function acceptSuggested(i) {
  const s = S.suggested[i];
  if (!s || s.status !== "open") return false;
  const st = JSON.parse(JSON.stringify(s.w));
  delete st.confidence;
  st.source = "suggest";
  const ids = new Set(S.strokes.map((x) => x.id));
  let id = st.id, k = 2;
  while (ids.has(id)) id = `${st.id}-${k++}`;
  st.id = id;
  S.strokes.push(st);
  s.status = "accepted";
  S.selStroke = S.strokes.length - 1;
  return true;
}

async function suggest() {
  const btn = $("btn-suggest");
  btn.disabled = true; btn.textContent = "suggesting…";
  showMessages([{ message: "Looking for wrinkles on the photo (a few seconds)…" }]);
  const r = await api("POST", "/api/suggest", { landmarks: { photo: S.lm.photo, scan: S.lm.scan } });
  btn.disabled = false; btn.textContent = "Suggest";
  if (!r.ok) { showMessages(problemsOf(r, "no suggestions")); return; }
  const have = new Set(S.suggested.map((s) => JSON.stringify(s.w.points)));
  const fresh = r.data.wrinkles.filter((w) => !have.has(JSON.stringify(w.points)));
  edit(null, () => { for (const w of fresh) S.suggested.push({ w, status: "open" }); });
  refreshStrokes();
  showMessages([{ message: `${r.data.wrinkles.length} suggested stroke(s) in ${r.data.seconds} s (dashed orange on the photo): ` +
    "accept, edit or dismiss each." }, ...(r.data.notes || []).map((n) => ({ message: n, severity: "warning" }))]);
}

// ----------------------------------------------------------------------------- live checks

let checkTimer = null, checking = Promise.resolve(), lastChecked = { lm: "", strokes: "" };
function scheduleChecks() {
  clearTimeout(checkTimer);
  S.scheduled = 1;
  checkTimer = setTimeout(() => { checking = runChecks(); }, S.info.check_delay_ms);
}
// the checks of what is on the page now (run at once if waiting for their delay)
async function flushChecks() {
  if (S.scheduled) { clearTimeout(checkTimer); checking = runChecks(); }
  await checking;
}
// the open suggestions (sent for the projection check), and their indices in S.suggested
const openSuggested = () => S.suggested.map((s, i) => [s, i]).filter(([s]) => s.status === "open");
async function runChecks() {
  S.scheduled = 0;
  const lm = { photo: S.lm.photo, scan: S.lm.scan };
  const open = openSuggested();
  // alignment + projection: when landmarks or stroke lines change; print preview: when depths or widths do
  const lmKey = JSON.stringify([lm, S.strokes.map((s) => [s.id, s.points]), open.map(([s]) => s.w.points)]);
  const stKey = JSON.stringify([S.strokes.map((s) => [s.depth_mm, s.width_mm, s.id]), S.lm.scan]);
  const jobs = [];
  if (lmKey !== lastChecked.lm) {
    lastChecked.lm = lmKey;
    if (pairCount() >= S.info.min_shared) {
      const index = open.map(([, i]) => i);
      jobs.push(api("POST", "/api/check", { landmarks: lm, strokes: S.strokes, suggested: open.map(([s]) => s.w) }).then((r) => {
        if (lastChecked.lm !== lmKey) return;  // changed meanwhile: a newer check follows
        S.check = r.data && r.data.pairs ? r.data : null;
        if (S.check) S.check.suggestedIndex = index;
        refreshLandmarks(); refreshStrokeList(); refreshSuggested(); showPrint();
      }));
    } else { S.check = null; refreshLandmarks(); refreshStrokeList(); refreshSuggested(); }
  }
  if (stKey !== lastChecked.strokes) {
    lastChecked.strokes = stKey;
    if (S.strokes.length) {
      jobs.push(api("POST", "/api/print-preview", { strokes: S.strokes, landmarks: lm }).then((r) => {
        if (lastChecked.strokes !== stKey) return;
        if (!r.ok) { S.print = null; showMessages(problemsOf(r, "no print preview"), false); return; }
        S.print = r.data; refreshStrokeList(); showPrint();
      }));
    } else S.print = null;
  }
  await Promise.all(jobs);
}
// where the nightly projection puts stroke i / suggestion i (null: not checked)
const strokeOnScan = (i) => (S.check && S.check.strokes ? S.check.strokes[i] || null : null);
function suggestionOnScan(i) {
  if (!S.check || !S.check.suggested || !S.check.suggestedIndex) return null;
  const k = S.check.suggestedIndex.indexOf(i);
  return k >= 0 ? S.check.suggested[k] : null;
}

// ----------------------------------------------------------------------------- scan views

function viewParams(which) {
  const w = S.want[which];
  return { yaw: w.yaw, pitch: w.pitch, front: $("scan-front").value, up: $("scan-up").value };
}
function resetViews() {
  S.want.front = { yaw: 0, pitch: 0 };
  S.want.turned = { yaw: Number(S.info.views.turned_yaw_deg) || 0, pitch: 0 };
  return Promise.all([loadView("front"), loadView("turned")]);
}
const VIEW_REQ = { front: 0, turned: 0 };
async function loadView(which, keep = false) {
  const params = viewParams(which), req = ++VIEW_REQ[which];
  S.rendering = (S.rendering || 0) + 1;
  try {
    const r = await api("POST", "/api/scan/view", { view: params });
    if (req !== VIEW_REQ[which]) return;  // the view was turned again meanwhile
    if (!r.ok) { showMessages(problemsOf(r, "the view could not be rendered")); return; }
    const img = new Image();
    await new Promise((res, rej) => { img.onload = res; img.onerror = rej; img.src = `data:image/png;base64,${r.data.png}`; });
    if (req !== VIEW_REQ[which]) return;
    const view = { params: r.data.view, camera: r.data.camera, orbit: r.data.orbit, zbuf: null };
    if (CLOUD.n) view.zbuf = splat(view.camera);
    S.views[which] = view;
    S.want[which] = { yaw: r.data.view.yaw, pitch: r.data.view.pitch };
    VIEWERS[which].setImage(img, r.data.camera.width, r.data.camera.height, keep);
    showAngles();
  } finally { S.rendering -= 1; }
}
function showAngles() {
  for (const which of ["front", "turned"]) {
    const w = S.want[which];
    $(`angles-${which}`).textContent = w ? `yaw ${w.yaw.toFixed(0)}° pitch ${w.pitch.toFixed(0)}°` : "";
  }
}
// the view while it is being turned: the cloud through the orbit camera at the wanted angles
const SPLAT_CANVAS = {};
let splatFrame = null;
function drawTurning(which) {
  if (splatFrame) return;
  splatFrame = requestAnimationFrame(() => {
    splatFrame = null;
    const view = S.views[which], w = S.want[which];
    if (!view || !CLOUD.n) return;
    const cam = orbitCamera(view.orbit, w.yaw, w.pitch, view.camera.K, view.camera.width, view.camera.height);
    let c = SPLAT_CANVAS[which];
    if (!c) { c = SPLAT_CANVAS[which] = document.createElement("canvas"); c.width = cam.width; c.height = cam.height; }
    const g = c.getContext("2d"), im = g.createImageData(cam.width, cam.height);
    const zbuf = splat(cam, im);
    g.putImageData(im, 0, 0);
    S.views[which] = { ...view, camera: cam, zbuf, turning: true };
    VIEWERS[which].setImage(c, cam.width, cam.height, true);
    showAngles();
  });
}

// ----------------------------------------------------------------------------- drawing overlays

function drawPhotoOverlay(g, v) {
  const showStrokes = S.mode !== "landmarks";
  if (S.mode === "strokes") {
    S.suggested.forEach((s, i) => {
      if (s.status === "open") polyline(g, v, s.w.points, i === S.hoverSuggested ? "#ffeb3b" : "#ff9800", 2, [6, 4]);
    });
  }
  S.strokes.forEach((st, i) => {
    const sel = i === S.selStroke && S.mode === "strokes";
    polyline(g, v, st.points, sel ? "#00e5ff" : (showStrokes ? "#ff5252" : "rgba(255,82,82,0.5)"), sel ? 3 : 2);
    const [sx, sy] = v.toScreen(st.points[0][0], st.points[0][1]);
    g.fillStyle = sel ? "#00e5ff" : "#ff5252"; g.beginPath(); g.arc(sx, sy, 3.5, 0, 2 * Math.PI); g.fill();
    if (sel) {
      st.points.forEach((p, j) => {
        const [qx, qy] = v.toScreen(p[0], p[1]);
        g.fillStyle = j === S.selPoint ? "#ffeb3b" : "#fff";
        g.fillRect(qx - 3, qy - 3, 6, 6); g.strokeStyle = "#000"; g.lineWidth = 1; g.strokeRect(qx - 3, qy - 3, 6, 6);
      });
      label(g, sx, sy, st.id, "#00e5ff");
    }
  });
  if (S.drawing) {
    const pts = S.drawing.points.slice();
    if (!S.drawing.free && S.drawing.hover) pts.push(S.drawing.hover);
    polyline(g, v, pts, "#ffeb3b", 2);
  }
  const items = [];
  for (const [name, p] of Object.entries(S.lm.photo)) {
    const sel = S.selLm && S.selLm.half === "photo" && S.selLm.name === name, bad = offLimit("photo", name);
    const big = S.mode === "landmarks";
    const [sx, sy] = marker(g, v, p, big ? 5 : 3, sel ? "#ffeb3b" : "#4caf50", name in S.auto.photo, bad);
    if (big) items.push({ name, sx, sy, text: SHORT(name), color: bad ? "#c62828" : "#2e7d32", bad });
  }
  if (items.length) placeLabels(g, v, items);
  if (S.mode === "preview" && S.preview && S.preview.alignment) {
    for (const [, d] of Object.entries(S.preview.alignment.landmarks || {})) {
      const a = v.toScreen(d.photo[0], d.photo[1]), b = v.toScreen(d.reprojected[0], d.reprojected[1]);
      g.strokeStyle = "#ffeb3b"; g.lineWidth = 1.5; g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.stroke();
      g.strokeStyle = "#e040fb"; g.beginPath();
      g.moveTo(b[0] - 5, b[1]); g.lineTo(b[0] + 5, b[1]); g.moveTo(b[0], b[1] - 5); g.lineTo(b[0], b[1] + 5); g.stroke();
    }
  }
}
// a landmark: circle (placed by the operator) or diamond (automatic, not yet touched); a red ring when off
function marker(g, v, p, r, fill, auto, bad, faded = false) {
  const [sx, sy] = v.toScreen(p[0], p[1]);
  g.globalAlpha = faded ? 0.45 : 1;
  g.beginPath();
  if (auto) { g.moveTo(sx, sy - r - 1.5); g.lineTo(sx + r + 1.5, sy); g.lineTo(sx, sy + r + 1.5); g.lineTo(sx - r - 1.5, sy); g.closePath(); }
  else g.arc(sx, sy, r, 0, 2 * Math.PI);
  g.fillStyle = auto && fill !== "#ffeb3b" ? "#ff9800" : fill; g.fill();
  g.strokeStyle = "#000"; g.lineWidth = 1.5; g.stroke();
  if (bad) { g.beginPath(); g.arc(sx, sy, r + 5, 0, 2 * Math.PI); g.strokeStyle = "#e53935"; g.lineWidth = 2.5; g.stroke(); }
  g.globalAlpha = 1;
  return [sx, sy];
}

function drawScanOverlay(which) {
  return (g, v) => {
    const view = S.views[which];
    if (!view) return;
    const s3 = S.preview && S.preview.strokes3d;  // drawn first: the labels stay readable over them
    if (s3 && s3.wrinkles) {
      for (const w of s3.wrinkles) polyline(g, v, w.points3d.map((X) => projectTo(view.camera, X)), "#d81b60", 2);
    }
    const items = [];
    for (const [name, X] of Object.entries(S.lm.scan)) {
      const p = projectTo(view.camera, X);
      const sel = S.selLm && S.selLm.half === "scan" && S.selLm.name === name, bad = offLimit("scan", name);
      const behind = hidden(view, X);
      const [sx, sy] = marker(g, v, p, 4.5, sel ? "#ffeb3b" : "#42a5f5", name in S.auto.scan, bad, behind);
      if (!behind) items.push({ name, sx, sy, text: SHORT(name), color: bad ? "#c62828" : "#1565c0", bad });
    }
    for (const [name, job] of Object.entries(S.pending)) {
      if (job.which !== which || job.turn !== VIEW_TURN[which]) continue;
      const [sx, sy] = v.toScreen(job.p[0], job.p[1]);
      g.beginPath(); g.arc(sx, sy, 6, 0, 2 * Math.PI); g.setLineDash([3, 2]); g.strokeStyle = "#c2185b"; g.lineWidth = 2; g.stroke(); g.setLineDash([]);
      items.push({ name, sx, sy, text: `${SHORT(name)} …`, color: "#c2185b" });
    }
    if (items.length) placeLabels(g, v, items);
    if (DRAG && DRAG.kind === "scan" && DRAG.view === which && DRAG.at) dot(g, v, DRAG.at[0], DRAG.at[1], 5, null, "#c2185b", 2);
  };
}

let VIEWERS = {};
function redrawAll() { for (const v of Object.values(VIEWERS)) v.draw(); }

// ----------------------------------------------------------------------------- interaction

let DRAG = null, TURN = null;
const VIEW_TURN = { front: 0, turned: 0 };  // counts the turns of each view (a pending pick's marker belongs to one)

function nearestPhotoLandmark(p, v) {
  let best = null, bd = v.pxTol(8);
  for (const [name, q] of Object.entries(S.lm.photo)) { const d = dist(p, q); if (d < bd) { bd = d; best = name; } }
  return best;
}

const photoHandlers = {
  down(p) {
    if (S.mode === "landmarks") {
      const hit = nearestPhotoLandmark(p, VIEWERS.photo);
      if (hit) { S.selLm = { half: "photo", name: hit }; DRAG = { kind: "photo", name: hit, moved: false, before: snapshot() }; redrawAll(); return; }
      if (!S.targetPhoto) { info("Every landmark is placed on the photo; click a row of the table to place one again.", "warning"); return; }
      placeLandmark("photo", S.targetPhoto, [round2(p[0]), round2(p[1])]);
    } else if (S.mode === "strokes") {
      if (S.tool === "polyline") {
        if (!S.drawing) S.drawing = { points: [], free: false };
        const last = S.drawing.points[S.drawing.points.length - 1];
        if (!last || dist(last, p) > 1e-6) S.drawing.points.push([p[0], p[1]]);
        redrawAll();
      } else if (S.tool === "freehand") {
        S.drawing = { points: [[p[0], p[1]]], free: true };
      } else {
        const st = S.strokes[S.selStroke], tol = VIEWERS.photo.pxTol(8);
        if (st) {
          let j = -1, bd = tol;
          st.points.forEach((q, k) => { const d = dist(p, q); if (d < bd) { bd = d; j = k; } });
          if (j >= 0) { S.selPoint = j; DRAG = { kind: "vertex", stroke: S.selStroke, index: j, before: snapshot() }; redrawAll(); return; }
        }
        let best = -1, bd = tol;
        S.strokes.forEach((s, k) => { const d = strokeDist(p, s.points); if (d < bd) { bd = d; best = k; } });
        S.selStroke = best; S.selPoint = -1; refreshStrokes();
      }
    }
  },
  move(p, e) {
    if (DRAG && DRAG.kind === "photo" && (e.buttons & 1)) {
      S.lm.photo[DRAG.name] = [round2(p[0]), round2(p[1])]; delete S.auto.photo[DRAG.name]; DRAG.moved = true; VIEWERS.photo.draw();
    } else if (DRAG && DRAG.kind === "vertex" && (e.buttons & 1)) {
      S.strokes[DRAG.stroke].points[DRAG.index] = [round2(p[0]), round2(p[1])]; DRAG.moved = true; VIEWERS.photo.draw();
    } else if (S.drawing && S.drawing.free && (e.buttons & 1)) {
      const pts = S.drawing.points;
      if (dist(pts[pts.length - 1], p) >= 0.5) pts.push([p[0], p[1]]);
      VIEWERS.photo.draw();
    } else if (S.drawing && !S.drawing.free) {
      S.drawing.hover = p; VIEWERS.photo.draw();
    }
  },
  up() {
    if (DRAG) {
      const d = DRAG;
      DRAG = null;
      if (d.moved) {
        H.past.push(d.before); H.future = []; H.key = null; changed();  // one undo step for the whole drag
        if (d.kind === "vertex") refreshStrokes(); else refreshLandmarks();
      }
      return;
    }
    if (S.drawing && S.drawing.free) finishDrawing();
  },
  dbl() { if (S.drawing && !S.drawing.free) finishDrawing(); },
};

// Scan views: press on a landmark and drag to move it; press elsewhere and drag to turn the
// view (left-right: yaw, up-down: pitch); a click without movement places the next landmark.
const CLICK_PX = 4;
function scanHandlers(which) {
  return {
    down(p, e) {
      if (!S.views[which]) return;
      const cam = S.views[which].camera, v = VIEWERS[which];
      if (S.mode === "landmarks") {
        let hit = null, bd = v.pxTol(8);
        for (const [name, X] of Object.entries(S.lm.scan)) {
          if (hidden(S.views[which], X)) continue;
          const d = dist(p, projectTo(cam, X)); if (d < bd) { bd = d; hit = name; }
        }
        if (hit) { S.selLm = { half: "scan", name: hit }; DRAG = { kind: "scan", view: which, name: hit, at: null }; redrawAll(); return; }
      }
      TURN = { which, x: e.clientX, y: e.clientY, p, yaw: S.want[which].yaw, pitch: S.want[which].pitch, moved: false };
    },
    move(p, e) {
      if (DRAG && DRAG.kind === "scan" && DRAG.view === which && (e.buttons & 1)) { DRAG.at = p; VIEWERS[which].draw(); return; }
      if (TURN && TURN.which === which && (e.buttons & 1)) {
        const dx = e.clientX - TURN.x, dy = e.clientY - TURN.y;
        if (!TURN.moved && Math.hypot(dx, dy) < CLICK_PX) return;
        TURN.moved = true;
        const k = S.info.views.drag_deg_per_px;
        S.want[which] = { yaw: TURN.yaw - dx * k, pitch: Math.max(-85, Math.min(85, TURN.pitch + dy * k)) };
        drawTurning(which);
      }
    },
    up(p) {
      if (DRAG && DRAG.kind === "scan") {
        const d = DRAG;
        DRAG = null;
        if (d.at) queuePick(which, d.name, d.at, true); else redrawAll();
        return;
      }
      const t = TURN;
      TURN = null;
      if (!t || t.which !== which) return;
      if (t.moved) {
        VIEW_TURN[which] += 1;
        loadView(which, true);
        return;
      }
      if (S.mode !== "landmarks") return;
      if (!S.targetScan) { info("Every landmark is placed on the scan; click a row of the table to place one again.", "warning"); return; }
      queuePick(which, S.targetScan, t.p, false);
    },
  };
}

// Picks are sent in order and each is assigned to the landmark that was next when it was
// clicked, however quickly the clicks come: the next landmark advances at the click.
let pickChain = Promise.resolve();
function queuePick(which, name, p, moving) {
  const view = S.views[which];
  if (!view) return;
  if (view.turning) { info("The view is still turning: click again when it is drawn sharp.", "warning"); return; }
  const job = { which, name, p, params: { ...view.params }, moving, turn: VIEW_TURN[which] };
  S.pending[name] = job;
  if (!moving) S.targetScan = nextMissing("scan", name);
  pickChain = pickChain.then(() => runPick(job));
  refreshSoon();  // the table and views at the next frame: a burst of clicks is taken at once
}
let refreshFrame = null;
function refreshSoon() {
  if (refreshFrame === null) refreshFrame = requestAnimationFrame(() => { refreshFrame = null; refreshLandmarks(); });
}
async function runPick(job) {
  const r = await api("POST", "/api/scan/pick", { view: job.params, x: job.p[0], y: job.p[1] });
  if (S.pending[job.name] === job) delete S.pending[job.name];
  if (!r.ok || !r.data.hit) {
    if (!r.ok) showMessages(problemsOf(r, "the pick failed"));
    else info(`No scan surface under that point: ${job.name} was not ${job.moving ? "moved" : "placed"}.`, "warning");
    if (!job.moving && !(job.name in S.lm.scan)) S.targetScan = nextMissing("scan");
    refreshLandmarks();
    return;
  }
  edit(null, () => { S.lm.scan[job.name] = r.data.point; delete S.auto.scan[job.name]; });
  S.selLm = { half: "scan", name: job.name };
  if (!S.targetScan) S.targetScan = nextMissing("scan");
  refreshLandmarks();
}

function deleteSelection() {
  if (S.mode === "landmarks" && S.selLm) { removeLandmark([S.selLm.half], S.selLm.name); return; }
  if (S.mode === "strokes") {
    const st = S.strokes[S.selStroke];
    if (!st) return;
    if (S.selPoint >= 0) {
      if (st.points.length <= 2) { info("A stroke needs two points: delete the stroke instead.", "warning"); return; }
      edit(null, () => st.points.splice(S.selPoint, 1)); S.selPoint = -1;
    } else { edit(null, () => S.strokes.splice(S.selStroke, 1)); S.selStroke = -1; }
    refreshStrokes();
  }
}

// ----------------------------------------------------------------------------- save / ready / preview

function documents() {
  const files = {};
  const hasLm = Object.keys(S.lm.photo).length || Object.keys(S.lm.scan).length;
  if (hasLm || S.info.landmarks) files["landmarks.json"] = { photo: S.lm.photo, scan: S.lm.scan };
  if (S.strokes.length || S.info.strokes) {
    files["strokes.json"] = { wrinkles: S.strokes.map((st) => {
      const o = {};
      for (const [k, v] of Object.entries(st)) if (v !== undefined && v !== "") o[k] = v;
      return o;
    }) };
  }
  return files;
}

async function save() {
  if (Object.keys(S.pending).length) await pickChain;
  const files = documents(), doc = docSnapshot();
  if (!Object.keys(files).length) { showMessages([{ message: "Nothing to save yet.", severity: "warning" }]); return false; }
  const r = await api("POST", "/api/save", { files });
  if (!r.ok) {
    showMessages([{ message: "Not saved: nothing was written. Fix these and save again.", severity: "error" }, ...problemsOf(r, "not saved")]);
    $("status").textContent = "not saved"; $("status").className = "status error";
    return false;
  }
  S.savedDoc = doc;
  dropDraft();
  for (const n of r.data.written) S.info.saved[n] = true;
  if (files["landmarks.json"]) S.info.landmarks = files["landmarks.json"];
  if (files["strokes.json"]) S.info.strokes = files["strokes.json"];
  const msgs = [{ message: `Saved ${r.data.written.join(" and ")}` + (r.data.backups.length ? ` (previous versions kept in ${r.data.backups.join(", ")})` : "") + "." }];
  if (r.data.ready_withdrawn) {
    S.info.ready = false;
    msgs.push({ message: "READY was withdrawn because the files changed.", fix: "mark the folder ready again when it is complete.", severity: "warning" });
  }
  showMessages(msgs.concat(r.data.problems || []));
  changed();
  return true;
}

async function markReady() {
  if ((S.dirty || Object.keys(S.pending).length) && !(await save())) return;
  const r = await api("POST", "/api/ready", {});
  if (!r.ok) {
    showMessages([{ message: "Not marked ready:", severity: "error" },
      ...(r.data.problems || []).filter((p) => p.severity === "error"), ...(r.data.error ? [{ message: r.data.error, severity: "error" }] : [])]);
    return;
  }
  S.info.ready = true; setStatus();
  const n = Object.keys(r.data.manifest.files).length;
  showMessages([{ message: `READY written with the checksums of ${n} files; the folder will be processed in the next nightly run.` },
    ...(r.data.problems || []).filter((p) => p.severity !== "error" && p.code !== "waiting")]);
}

async function preview() {
  if ((S.dirty || Object.keys(S.pending).length) && !(await save())) return;
  $("preview-summary").textContent = "Aligning and projecting…";
  setMode("preview");
  const r = await api("POST", "/api/preview", {});
  S.preview = r.data || {};
  const tb = $("residuals").querySelector("tbody");
  tb.innerHTML = "";
  const al = S.preview.alignment;
  if (al) {
    const eye = al.eye_distance_px || NaN;
    $("preview-summary").textContent = `${al.method} (${al.reason}): RMS ${al.rms_px.toFixed(2)} px = ` +
      `${al.rms_pct_eye.toFixed(2)}% of the eye distance` + (S.preview.ok ? "" : " — rejected, see below");
    Object.entries(al.residuals_px).sort((a, b) => b[1] - a[1]).forEach(([n, px]) => {
      const tr = document.createElement("tr");
      tr.innerHTML = `<td>${n}</td><td class="${px > 0.05 * eye ? "bad" : ""}">${px.toFixed(2)}</td>`;
      tb.appendChild(tr);
    });
  } else {
    $("preview-summary").textContent = "No alignment: see the problems below.";
  }
  const img = $("overlay");
  if (S.preview.overlay) { img.src = `/api/preview/overlay.png?t=${Date.now()}`; img.classList.remove("hidden"); }
  else img.classList.add("hidden");
  const msgs = (S.preview.problems || []).slice();
  if (!r.ok && !msgs.length) msgs.push({ message: S.preview.error || "the preview failed", severity: "error" });
  if (S.preview.summary) for (const w of S.preview.summary.warnings || []) msgs.push({ message: w, severity: "warning" });
  if (r.ok) msgs.unshift({ message: `Preview: ${S.preview.summary.wrinkles} wrinkle(s) projected onto the scan (pink lines on the scan views).` });
  showMessages(msgs);
  redrawAll();
}

// ----------------------------------------------------------------------------- mode and wiring

function setMode(mode) {
  if (S.drawing) finishDrawing();
  S.mode = mode;
  document.querySelectorAll(".tabs button").forEach((b) => b.classList.toggle("active", b.dataset.mode === mode));
  $("side-landmarks").classList.toggle("hidden", mode !== "landmarks");
  $("side-strokes").classList.toggle("hidden", mode !== "strokes");
  $("side-preview").classList.toggle("hidden", mode !== "preview");
  $("photo-hint").textContent = mode === "landmarks" ? "click: place the next landmark" :
    mode === "strokes" ? "draw along each wrinkle, starting at its deep end if it has one" : "placed (green) vs reprojected (pink) landmarks";
  $("scan-hint").textContent = mode === "landmarks" ? "click: place the next landmark · drag: turn the view" : "drag: turn the view";
  redrawAll();
}
function setTool(tool) {
  if (S.drawing) finishDrawing();
  S.tool = tool;
  const r = document.querySelector(`input[name=tool][value=${tool}]`);
  if (r) r.checked = true;
}

function wire() {
  document.querySelectorAll(".tabs button").forEach((b) => b.addEventListener("click", () => setMode(b.dataset.mode)));
  document.querySelectorAll("[data-zoom]").forEach((b) => b.addEventListener("click", () => {
    const v = VIEWERS[b.dataset.zoom], f = Number(b.dataset.f);
    if (f === 0) v.fit(); else v.zoomAt(f, v.c.width / 2, v.c.height / 2);
  }));
  $("btn-save").addEventListener("click", save);
  $("btn-ready").addEventListener("click", markReady);
  $("btn-preview").addEventListener("click", preview);
  $("btn-undo").addEventListener("click", undo);
  $("btn-redo").addEventListener("click", redo);
  $("btn-finish").addEventListener("click", () => finishDrawing());
  $("btn-auto").addEventListener("click", placeAutomatically);
  $("btn-suggest").addEventListener("click", suggest);
  $("scan-refresh").addEventListener("click", () => { VIEW_TURN.front += 1; VIEW_TURN.turned += 1; resetViews(); });
  for (const id of ["scan-front", "scan-up"]) {
    const sel = $(id);
    for (const a of ["+x", "-x", "+y", "-y", "+z", "-z"]) { const o = document.createElement("option"); o.textContent = a; sel.appendChild(o); }
    sel.addEventListener("change", () => { VIEW_TURN.front += 1; VIEW_TURN.turned += 1; resetViews(); });
  }
  $("lm-table").addEventListener("click", (e) => {
    const rm = e.target.dataset && e.target.dataset.remove;
    if (rm) { removeLandmark(["photo", "scan"], rm); e.stopPropagation(); return; }
    const tr = e.target.closest("tr");
    if (tr && tr.dataset.name) { S.targetPhoto = S.targetScan = tr.dataset.name; refreshLandmarks(); }
  });
  document.querySelectorAll("input[name=tool]").forEach((r) => r.addEventListener("change", () => setTool(r.value)));
  $("stroke-list").addEventListener("click", (e) => {
    const li = e.target.closest("li");
    if (li && li.dataset.index !== undefined) { S.selStroke = Number(li.dataset.index); S.selPoint = -1; refreshStrokes(); }
  });
  for (const sel of [$("f-preset"), $("new-preset")]) {
    for (const [name, p] of Object.entries(S.info.presets)) {
      const o = document.createElement("option"); o.value = name; o.textContent = `${name.replace("_", " ")}`; o.title = p.label || ""; sel.appendChild(o);
    }
  }
  $("new-preset").addEventListener("change", () => { S.lastPreset = $("new-preset").value; });
  $("f-preset").addEventListener("change", () => {
    const st = S.strokes[S.selStroke], name = $("f-preset").value;
    if (!st) return;
    S.lastPreset = name;
    edit(null, () => { if (name) applyPreset(st, name); else delete st.region; });
    refreshStrokes();
  });
  const onField = (k, parse) => () => {
    const st = S.strokes[S.selStroke];
    if (!st) return;
    const raw = $(`f-${k}`).value;
    let val = raw;
    if (parse) { val = Number(raw); if (raw === "" || !isFinite(val)) return; }
    edit(`field:${S.selStroke}:${k}`, () => { st[k] = val; });
    drawPlots(st); refreshStrokeList(); redrawAll();
  };
  for (const k of ["depth_mm", "width_mm", "alpha", "A", "B"]) $(`f-${k}`).addEventListener("input", onField(k, true));
  for (const k of ["bulge", "profile"]) $(`f-${k}`).addEventListener("change", onField(k, false));
  $("f-id").addEventListener("input", onField("id", false));
  $("f-label").addEventListener("input", onField("label", false));
  $("btn-delete-stroke").addEventListener("click", () => {
    if (S.selStroke < 0) return;
    edit(null, () => S.strokes.splice(S.selStroke, 1)); S.selStroke = -1; refreshStrokes();
  });
  $("btn-reverse").addEventListener("click", () => {
    const st = S.strokes[S.selStroke];
    if (!st) return;
    edit(null, () => {
      st.points.reverse();
      const p = strokeParams(st);
      st.A = 100 - p.B; st.B = 100 - p.A;
      if (p.bulge === "left") st.bulge = "right"; else if (p.bulge === "right") st.bulge = "left";
    });
    refreshStrokes();
  });
  $("suggested-list").addEventListener("click", (e) => {
    const d = e.target.dataset;
    if (d.accept !== undefined) { edit(null, () => acceptSuggested(Number(d.accept))); refreshStrokes(); }
    else if (d.edit !== undefined) { edit(null, () => acceptSuggested(Number(d.edit))); setTool("select"); refreshStrokes(); }
    else if (d.reject !== undefined) { edit(null, () => { S.suggested[Number(d.reject)].status = "rejected"; }); refreshStrokes(); }
  });
  $("suggested-list").addEventListener("mouseover", (e) => {
    const li = e.target.closest("li"); S.hoverSuggested = li ? Number(li.dataset.index) : -1; VIEWERS.photo.draw();
  });
  // every open suggestion that lies wholly on the scan (one off the scan would reject the customer,
  // a clipped one makes it warn: those are the operator's call, one by one)
  $("btn-accept-all").addEventListener("click", async () => {
    const btn = $("btn-accept-all");
    btn.disabled = true; btn.textContent = "checking…";
    await flushChecks();
    btn.textContent = "accept all shown";
    const off = [], clipped = [];
    edit(null, () => S.suggested.forEach((s, i) => {
      if (s.status !== "open") return;
      const on = suggestionOnScan(i);
      if (on && on.status === "off") off.push(s.w.id);
      else if (on && on.status === "clipped") clipped.push(s.w.id);
      else acceptSuggested(i);
    }));
    refreshStrokes();
    const why = [];
    if (off.length) why.push(`${off.join(", ")} fall off the scan (the nightly run would reject the folder)`);
    if (clipped.length) why.push(`${clipped.join(", ")} run partly off the scan (the nightly run would warn)`);
    if (why.length) info(`Not accepted: ${why.join("; ")}. Accept one anyway with its own button, then redraw it.`, "warning");
  });
  document.addEventListener("keydown", (e) => {
    const mod = e.ctrlKey || e.metaKey, key = e.key.toLowerCase();
    if (mod && key === "z") { e.preventDefault(); if (e.shiftKey) redo(); else undo(); return; }
    if (mod && key === "y") { e.preventDefault(); redo(); return; }
    if (mod && key === "s") { e.preventDefault(); save(); return; }
    if (e.target.tagName === "INPUT" || e.target.tagName === "SELECT" || e.target.tagName === "TEXTAREA") return;
    if (e.key === "Delete" || e.key === "Backspace") { e.preventDefault(); deleteSelection(); }
    else if (e.key === "Enter") finishDrawing();
    else if (e.key === "Escape") { S.drawing = null; DRAG = null; TURN = null; redrawAll(); }
    else if (!mod && ["1", "2", "3"].includes(e.key)) setMode(["landmarks", "strokes", "preview"][Number(e.key) - 1]);
    else if (!mod && S.mode === "strokes" && { p: 1, f: 1, v: 1 }[key]) setTool({ p: "polyline", f: "freehand", v: "select" }[key]);
  });
  window.addEventListener("beforeunload", (e) => { if (S.dirty) { e.preventDefault(); e.returnValue = ""; } });
}

async function main() {
  const r = await api("GET", "/api/state");
  if (!r.ok) { showMessages([{ message: r.data.error || "cannot load the folder", severity: "error" }, ...(r.data.problems || [])]); return; }
  S.info = r.data;
  $("customer").textContent = S.info.customer;
  document.title = `annotate ${S.info.customer}`;
  const lm = S.info.landmarks;
  if (lm && typeof lm === "object") { S.lm.photo = { ...(lm.photo || {}) }; S.lm.scan = { ...(lm.scan || {}) }; }
  const st = S.info.strokes;
  if (st && Array.isArray(st.wrinkles)) S.strokes = JSON.parse(JSON.stringify(st.wrinkles));
  const sg = S.info.suggested;
  if (sg && Array.isArray(sg.wrinkles)) S.suggested = sg.wrinkles.filter((w) => w && Array.isArray(w.points)).map((w) => ({ w, status: "open" }));
  S.savedDoc = docSnapshot();
  S.targetPhoto = nextMissing("photo"); S.targetScan = nextMissing("scan");
  VIEWERS = {
    photo: new Viewer($("photo"), "photo", drawPhotoOverlay, photoHandlers),
    front: new Viewer($("scan-front-view"), "front", drawScanOverlay("front"), scanHandlers("front")),
    turned: new Viewer($("scan-turned-view"), "turned", drawScanOverlay("turned"), scanHandlers("turned")),
  };
  wire();
  $("scan-front").value = S.info.views.front; $("scan-up").value = S.info.views.up;
  $("btn-preview").disabled = !S.info.preview_available;
  if (!S.info.preview_available) $("btn-preview").title = "the alignment stage is not installed";
  setMode("landmarks"); setStatus(); refreshLandmarks(); refreshStrokes(); scheduleChecks();
  $("btn-undo").disabled = $("btn-redo").disabled = true;
  showMessages(S.info.problems || []);
  offerDraft();
  const photo = new Image();
  await new Promise((res) => { photo.onload = res; photo.onerror = res; photo.src = "/api/photo"; });
  VIEWERS.photo.setImage(photo, S.info.photo.width, S.info.photo.height);
  if (photo.naturalWidth && (photo.naturalWidth !== S.info.photo.width || photo.naturalHeight !== S.info.photo.height)) {
    showMessages([{ severity: "warning", file: S.info.photo.name,
      message: `the browser shows the photo as ${photo.naturalWidth}x${photo.naturalHeight} but the file is ` +
        `${S.info.photo.width}x${S.info.photo.height} pixels.`,
      fix: "export the photo again with its pixels rotated (no EXIF rotation flag), then annotate it." }], false);
  }
  await Promise.all([resetViews(), loadCloud()]);
  for (const which of ["front", "turned"]) if (S.views[which] && CLOUD.n) S.views[which].zbuf = splat(S.views[which].camera);
  redrawAll();
  document.body.dataset.loaded = "1";
}

// Hooks for the end-to-end test and for scripting the page.
window.wp = {
  S, H, shape: { crossSection, depthAttenuation, balanceFactor, influenceRadius, erf },
  viewers: () => VIEWERS,
  // page coordinates of image point (x, y) of a view ("photo", "front", "turned")
  screenOf(name, x, y) {
    const v = VIEWERS[name], r = v.c.getBoundingClientRect();
    const [sx, sy] = v.toScreen(x, y);
    return { x: r.left + v.c.clientLeft + sx, y: r.top + v.c.clientTop + sy };
  },
  project: (name, X) => projectTo(S.views[name].camera, X),
  hidden: (name, X) => hidden(S.views[name], X),
  orbitCamera,
  labels: (name) => VIEWERS[name].labels,
  // requests in flight, picks queued, live checks waiting, views rendering
  busy: () => S.busy + Object.keys(S.pending).length + S.scheduled + (S.rendering || 0),
  undo, redo, smoothFreehand,
};

main();
