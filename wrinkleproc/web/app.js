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
  views: { front: null, turned: null },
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
  if (S.dirty) { el.textContent = "unsaved changes"; el.className = "status dirty"; }
  else if (S.info && S.info.ready) { el.textContent = "saved · READY"; el.className = "status ready"; }
  else { el.textContent = "saved · not ready"; el.className = "status saved"; }
}
// Unsaved work survives a closed tab or a crash: a draft per folder in the browser's storage.
const draftKey = () => `wrinkleproc-draft:${S.info.folder}`;
let draftTimer = null;
function touch() {
  S.dirty = true; setStatus();
  clearTimeout(draftTimer);
  draftTimer = setTimeout(() => {
    try { localStorage.setItem(draftKey(), JSON.stringify({ at: new Date().toISOString(), lm: S.lm, strokes: S.strokes })); }
    catch (e) { /* storage full or disabled: the draft is a convenience only */ }
  }, 300);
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
    S.lm = { photo: d.lm.photo || {}, scan: d.lm.scan || {} }; S.strokes = d.strokes || [];
    S.targetPhoto = nextMissing("photo"); S.targetScan = nextMissing("scan"); S.selStroke = -1;
    div.remove(); touch(); refreshLandmarks(); refreshStrokes();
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
    this.pan = null;
    canvas.addEventListener("contextmenu", (e) => e.preventDefault());
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      this.zoomAt(e.deltaY < 0 ? 1.2 : 1 / 1.2, e.offsetX, e.offsetY);
    }, { passive: false });
    canvas.addEventListener("pointerdown", (e) => {
      canvas.focus();
      canvas.setPointerCapture(e.pointerId);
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
  g.font = "11px system-ui, sans-serif";
  g.lineWidth = 3; g.strokeStyle = "rgba(0,0,0,0.7)"; g.strokeText(text, sx + 7, sy - 5);
  g.fillStyle = color; g.fillText(text, sx + 7, sy - 5);
}
function polyline(g, v, pts, color, width, dash = null) {
  if (!pts || pts.length < 1) return;
  g.beginPath();
  pts.forEach((p, i) => { const [sx, sy] = v.toScreen(p[0], p[1]); if (i) g.lineTo(sx, sy); else g.moveTo(sx, sy); });
  g.strokeStyle = color; g.lineWidth = width; g.setLineDash(dash || []); g.stroke(); g.setLineDash([]);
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

// ----------------------------------------------------------------------------- landmarks

function order() { return S.info.names; }
function nextMissing(half, after = null) {
  const names = order();
  const start = after ? names.indexOf(after) + 1 : 0;
  for (let k = 0; k < names.length; k++) {
    const n = names[(start + k) % names.length];
    if (!(n in S.lm[half])) return n;
  }
  return null;
}
function placeLandmark(half, name, p) {
  S.lm[half][name] = p;
  S.selLm = { half, name };
  if (half === "photo") S.targetPhoto = nextMissing("photo", name);
  else S.targetScan = nextMissing("scan", name);
  touch(); refreshLandmarks();
}
function removeLandmark(half, name) {
  delete S.lm[half][name];
  if (half === "photo") S.targetPhoto = name; else S.targetScan = name;
  S.selLm = null; touch(); refreshLandmarks();
}

function refreshLandmarks() {
  $("next-photo").textContent = S.targetPhoto || "all placed";
  $("next-scan").textContent = S.targetScan || "all placed";
  const n = S.targetPhoto || S.targetScan;
  $("next-desc").textContent = n ? `${n}: ${DESC[n] || ""}` : "Every landmark is placed on the photo and the scan.";
  const tb = $("lm-table").querySelector("tbody");
  tb.innerHTML = "";
  for (const name of order()) {
    const tr = document.createElement("tr");
    tr.dataset.name = name;
    if (name === S.targetPhoto || name === S.targetScan) tr.className = "target";
    if (S.info.optional.includes(name)) tr.classList.add("optional");
    const cell = (half) => (name in S.lm[half] ? "<span class=ok>✓</span>" : "<span class=no>–</span>");
    tr.innerHTML = `<td title="${DESC[name] || ""}">${name}</td><td>${cell("photo")}</td><td>${cell("scan")}</td>` +
      `<td><button data-remove="${name}" title="remove from photo and scan">×</button></td>`;
    tb.appendChild(tr);
  }
  drawDiagram();
  redrawAll();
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
    s += `<circle cx="${x}" cy="${y}" r="1.8" fill="${both ? "#2e7d32" : "#777"}"/>`;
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
  const tx = b[0] - a[0], ty = b[1] - a[1];
  const nlx = ty;  // left normal of the walking direction (x right, y down): (ty, -tx)
  const midx = pts.reduce((s, p) => s + p[0], 0) / pts.length;
  const lateral = Math.sign(midx - photoMidlineX()) || 1;
  return nlx * lateral > 0 ? "left" : "right";
}

function applyPreset(st, name) {
  const p = S.info.presets[name];
  if (!p) { st.region = undefined; return; }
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
  S.strokes.push(st);
  S.selStroke = S.strokes.length - 1; S.selPoint = -1;
  touch(); refreshStrokes();
}

function refreshStrokes() {
  const ul = $("stroke-list");
  ul.innerHTML = "";
  S.strokes.forEach((st, i) => {
    const li = document.createElement("li");
    li.dataset.index = i;
    li.textContent = `${st.id} · ${st.points.length} pts · ${st.region || "custom"}${st.label ? " · " + st.label : ""}`;
    if (i === S.selStroke) li.className = "selected";
    ul.appendChild(li);
  });
  const st = S.strokes[S.selStroke];
  $("stroke-form").classList.toggle("hidden", !st);
  if (st) {
    $("f-id").value = st.id;
    $("f-label").value = st.label || "";
    $("f-preset").value = st.region && S.info.presets[st.region] ? st.region : "";
    for (const k of PARAMS) $(`f-${k}`).value = st[k] !== undefined ? st[k] : S.info.defaults[k];
    drawPlots(st);
  }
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
    li.innerHTML = `<span></span><button data-accept="${i}">accept</button><button data-reject="${i}">reject</button>`;
    li.firstChild.textContent = `${s.w.id}${conf}`;
    ul.appendChild(li);
  });
  if (!open.length && S.suggested.length) ul.innerHTML = "<li class=hint>all suggestions handled</li>";
}

function acceptSuggested(i) {
  const s = S.suggested[i];
  if (!s || s.status !== "open") return;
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
  touch(); refreshStrokes();
}

// ----------------------------------------------------------------------------- scan views

function viewParams(which) {
  const yaw = which === "front" ? 0 : Number($("scan-yaw").value) || 0;
  return { yaw, pitch: 0, front: $("scan-front").value, up: $("scan-up").value };
}
function projectTo(cam, X) {
  const R = cam.R, t = cam.t, K = cam.K;
  const c = [0, 1, 2].map((i) => R[i][0] * X[0] + R[i][1] * X[1] + R[i][2] * X[2] + t[i]);
  return [(K[0][0] * c[0] + K[0][1] * c[1] + K[0][2] * c[2]) / c[2], (K[1][1] * c[1] + K[1][2] * c[2]) / c[2]];
}
async function loadView(which, keep = false) {
  const params = viewParams(which);
  const r = await api("POST", "/api/scan/view", { view: params });
  if (!r.ok) { showMessages(r.data.problems && r.data.problems.length ? r.data.problems : [{ message: r.data.error, severity: "error" }]); return; }
  const img = new Image();
  await new Promise((res, rej) => { img.onload = res; img.onerror = rej; img.src = `data:image/png;base64,${r.data.png}`; });
  S.views[which] = { params, camera: r.data.camera };
  VIEWERS[which].setImage(img, r.data.camera.width, r.data.camera.height, keep);
}

// ----------------------------------------------------------------------------- drawing overlays

function drawPhotoOverlay(g, v) {
  const showStrokes = S.mode !== "landmarks";
  // suggested strokes (dashed)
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
  // landmarks
  for (const [name, p] of Object.entries(S.lm.photo)) {
    const sel = S.selLm && S.selLm.half === "photo" && S.selLm.name === name;
    const [sx, sy] = dot(g, v, p[0], p[1], S.mode === "landmarks" ? 5 : 3, sel ? "#ffeb3b" : "#4caf50", "#000");
    if (S.mode === "landmarks") label(g, sx, sy, SHORT(name));
  }
  // preview: reprojected scan landmarks and residual vectors
  if (S.mode === "preview" && S.preview && S.preview.alignment) {
    for (const [name, d] of Object.entries(S.preview.alignment.landmarks || {})) {
      const a = v.toScreen(d.photo[0], d.photo[1]), b = v.toScreen(d.reprojected[0], d.reprojected[1]);
      g.strokeStyle = "#ffeb3b"; g.lineWidth = 1.5; g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.stroke();
      g.strokeStyle = "#e040fb"; g.beginPath();
      g.moveTo(b[0] - 5, b[1]); g.lineTo(b[0] + 5, b[1]); g.moveTo(b[0], b[1] - 5); g.lineTo(b[0], b[1] + 5); g.stroke();
    }
  }
}

function drawScanOverlay(which) {
  return (g, v) => {
    const view = S.views[which];
    if (!view) return;
    for (const [name, X] of Object.entries(S.lm.scan)) {
      const p = projectTo(view.camera, X);
      const sel = S.selLm && S.selLm.half === "scan" && S.selLm.name === name;
      const [sx, sy] = dot(g, v, p[0], p[1], 4.5, sel ? "#ffeb3b" : "#42a5f5", "#000");
      label(g, sx, sy, SHORT(name), "#0d47a1");
    }
    if (DRAG && DRAG.kind === "scan" && DRAG.view === which && DRAG.at) dot(g, v, DRAG.at[0], DRAG.at[1], 5, null, "#c2185b", 2);
    const s3 = S.preview && S.preview.strokes3d;
    if (s3 && s3.wrinkles) {
      for (const w of s3.wrinkles) polyline(g, v, w.points3d.map((X) => projectTo(view.camera, X)), "#d81b60", 2);
    }
  };
}

let VIEWERS = {};
function redrawAll() { for (const v of Object.values(VIEWERS)) v.draw(); }

// ----------------------------------------------------------------------------- interaction

let DRAG = null;

function nearestPhotoLandmark(p, v) {
  let best = null, bd = v.pxTol(8);
  for (const [name, q] of Object.entries(S.lm.photo)) { const d = dist(p, q); if (d < bd) { bd = d; best = name; } }
  return best;
}

const photoHandlers = {
  down(p, e) {
    if (S.mode === "landmarks") {
      const hit = nearestPhotoLandmark(p, VIEWERS.photo);
      if (hit) { S.selLm = { half: "photo", name: hit }; DRAG = { kind: "photo", name: hit, moved: false }; redrawAll(); return; }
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
          if (j >= 0) { S.selPoint = j; DRAG = { kind: "vertex", stroke: S.selStroke, index: j }; redrawAll(); return; }
        }
        let best = -1, bd = tol;
        S.strokes.forEach((s, k) => { const d = strokeDist(p, s.points); if (d < bd) { bd = d; best = k; } });
        S.selStroke = best; S.selPoint = -1; refreshStrokes();
      }
    }
  },
  move(p, e) {
    if (DRAG && DRAG.kind === "photo" && (e.buttons & 1)) {
      S.lm.photo[DRAG.name] = [round2(p[0]), round2(p[1])]; DRAG.moved = true; VIEWERS.photo.draw();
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
  up(p, e) {
    if (DRAG) {
      const moved = DRAG.moved, kind = DRAG.kind;
      DRAG = null;
      if (moved) { touch(); if (kind === "vertex") refreshStrokes(); else refreshLandmarks(); }
      return;
    }
    if (S.drawing && S.drawing.free) finishDrawing();
  },
  dbl() { if (S.drawing && !S.drawing.free) finishDrawing(); },
};

function scanHandlers(which) {
  return {
    down(p) {
      if (S.mode !== "landmarks" || !S.views[which]) return;
      const cam = S.views[which].camera, v = VIEWERS[which];
      let hit = null, bd = v.pxTol(8);
      for (const [name, X] of Object.entries(S.lm.scan)) { const d = dist(p, projectTo(cam, X)); if (d < bd) { bd = d; hit = name; } }
      if (hit) { S.selLm = { half: "scan", name: hit }; DRAG = { kind: "scan", view: which, name: hit, at: null }; redrawAll(); return; }
      if (!S.targetScan) { info("Every landmark is placed on the scan; click a row of the table to place one again.", "warning"); return; }
      pickScan(which, S.targetScan, p);
    },
    move(p, e) {
      if (DRAG && DRAG.kind === "scan" && DRAG.view === which && (e.buttons & 1)) { DRAG.at = p; VIEWERS[which].draw(); }
    },
    up(p) {
      if (DRAG && DRAG.kind === "scan") {
        const d = DRAG;
        DRAG = null;
        if (d.at) pickScan(which, d.name, d.at, true); else redrawAll();
      }
    },
  };
}

async function pickScan(which, name, p, moving = false) {
  const r = await api("POST", "/api/scan/pick", { view: S.views[which].params, x: p[0], y: p[1] });
  if (!r.ok) { showMessages([{ message: r.data.error || "the pick failed", severity: "error" }]); return; }
  if (!r.data.hit) { info(`No scan surface under that point: ${name} was not ${moving ? "moved" : "placed"}.`, "warning"); redrawAll(); return; }
  if (moving) { S.lm.scan[name] = r.data.point; S.selLm = { half: "scan", name }; touch(); refreshLandmarks(); }
  else placeLandmark("scan", name, r.data.point);
}

function deleteSelection() {
  if (S.mode === "landmarks" && S.selLm) { removeLandmark(S.selLm.half, S.selLm.name); return; }
  if (S.mode === "strokes") {
    const st = S.strokes[S.selStroke];
    if (!st) return;
    if (S.selPoint >= 0) {
      if (st.points.length <= 2) { info("A stroke needs two points: delete the stroke instead.", "warning"); return; }
      st.points.splice(S.selPoint, 1); S.selPoint = -1;
    } else { S.strokes.splice(S.selStroke, 1); S.selStroke = -1; }
    touch(); refreshStrokes();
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
  const files = documents();
  if (!Object.keys(files).length) { showMessages([{ message: "Nothing to save yet.", severity: "warning" }]); return false; }
  const r = await api("POST", "/api/save", { files });
  if (!r.ok) {
    const probs = r.data.problems && r.data.problems.length ? r.data.problems : [{ message: r.data.error, severity: "error" }];
    showMessages([{ message: "Not saved: nothing was written. Fix these and save again.", severity: "error" }, ...probs]);
    $("status").textContent = "not saved"; $("status").className = "status error";
    return false;
  }
  S.dirty = false;
  dropDraft();
  if (files["landmarks.json"]) S.info.landmarks = files["landmarks.json"];
  if (files["strokes.json"]) S.info.strokes = files["strokes.json"];
  const msgs = [{ message: `Saved ${r.data.written.join(" and ")}` + (r.data.backups.length ? ` (previous versions kept in ${r.data.backups.join(", ")})` : "") + "." }];
  if (r.data.ready_withdrawn) {
    S.info.ready = false;
    msgs.push({ message: "READY was withdrawn because the files changed.", fix: "mark the folder ready again when it is complete.", severity: "warning" });
  }
  showMessages(msgs.concat(r.data.problems || []));
  setStatus();
  return true;
}

async function markReady() {
  if (S.dirty && !(await save())) return;
  const r = await api("POST", "/api/ready", {});
  if (!r.ok) {
    showMessages([{ message: "Not marked ready: wrinkleproc check finds problems.", severity: "error" },
      ...(r.data.problems || []).filter((p) => p.severity === "error"), ...(r.data.error ? [{ message: r.data.error, severity: "error" }] : [])]);
    return;
  }
  S.info.ready = true; setStatus();
  const n = Object.keys(r.data.manifest.files).length;
  showMessages([{ message: `READY written with the checksums of ${n} files; the folder will be processed in the next nightly run.` },
    ...(r.data.problems || []).filter((p) => p.severity !== "error")]);
}

async function preview() {
  if (S.dirty && !(await save())) return;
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
  $("scan-hint").textContent = mode === "landmarks" ? "click: place the next landmark on the surface" : "";
  redrawAll();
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
  $("btn-finish").addEventListener("click", () => finishDrawing());
  $("scan-refresh").addEventListener("click", () => { loadView("front"); loadView("turned"); });
  for (const id of ["scan-front", "scan-up"]) {
    const sel = $(id);
    for (const a of ["+x", "-x", "+y", "-y", "+z", "-z"]) { const o = document.createElement("option"); o.textContent = a; sel.appendChild(o); }
  }
  $("lm-table").addEventListener("click", (e) => {
    const rm = e.target.dataset && e.target.dataset.remove;
    if (rm) { delete S.lm.photo[rm]; delete S.lm.scan[rm]; S.targetPhoto = S.targetScan = rm; S.selLm = null; touch(); refreshLandmarks(); e.stopPropagation(); return; }
    const tr = e.target.closest("tr");
    if (tr && tr.dataset.name) { S.targetPhoto = S.targetScan = tr.dataset.name; refreshLandmarks(); }
  });
  document.querySelectorAll("input[name=tool]").forEach((r) => r.addEventListener("change", () => {
    if (S.drawing) finishDrawing();
    S.tool = r.value;
  }));
  $("stroke-list").addEventListener("click", (e) => {
    const li = e.target.closest("li");
    if (li && li.dataset.index !== undefined) { S.selStroke = Number(li.dataset.index); S.selPoint = -1; refreshStrokes(); }
  });
  const presetSel = $("f-preset");
  for (const [name, p] of Object.entries(S.info.presets)) {
    const o = document.createElement("option"); o.value = name; o.textContent = `${name.replace("_", " ")}`; o.title = p.label || ""; presetSel.appendChild(o);
  }
  presetSel.addEventListener("change", () => {
    const st = S.strokes[S.selStroke];
    if (!st) return;
    S.lastPreset = presetSel.value;
    if (presetSel.value) applyPreset(st, presetSel.value); else st.region = undefined;
    touch(); refreshStrokes();
  });
  const onField = (k, parse) => () => {
    const st = S.strokes[S.selStroke];
    if (!st) return;
    const raw = $(`f-${k}`).value;
    if (parse) { const v = Number(raw); if (raw === "" || !isFinite(v)) return; st[k] = v; } else st[k] = raw;
    touch(); drawPlots(st); redrawAll();
    if (k === "id" || k === "label") { const li = $("stroke-list").children[S.selStroke]; if (li) li.textContent = `${st.id} · ${st.points.length} pts · ${st.region || "custom"}`; }
  };
  for (const k of ["depth_mm", "width_mm", "alpha", "A", "B"]) $(`f-${k}`).addEventListener("input", onField(k, true));
  for (const k of ["bulge", "profile"]) $(`f-${k}`).addEventListener("change", onField(k, false));
  $("f-id").addEventListener("input", onField("id", false));
  $("f-label").addEventListener("input", onField("label", false));
  $("btn-delete-stroke").addEventListener("click", () => {
    if (S.selStroke < 0) return;
    S.strokes.splice(S.selStroke, 1); S.selStroke = -1; touch(); refreshStrokes();
  });
  $("btn-reverse").addEventListener("click", () => {
    const st = S.strokes[S.selStroke];
    if (!st) return;
    st.points.reverse();
    const p = strokeParams(st);
    st.A = 100 - p.B; st.B = 100 - p.A;
    if (p.bulge === "left") st.bulge = "right"; else if (p.bulge === "right") st.bulge = "left";
    touch(); refreshStrokes();
  });
  $("suggested-list").addEventListener("click", (e) => {
    const a = e.target.dataset.accept, r = e.target.dataset.reject;
    if (a !== undefined) acceptSuggested(Number(a));
    else if (r !== undefined) { S.suggested[Number(r)].status = "rejected"; refreshSuggested(); redrawAll(); }
  });
  $("suggested-list").addEventListener("mouseover", (e) => {
    const li = e.target.closest("li"); S.hoverSuggested = li ? Number(li.dataset.index) : -1; VIEWERS.photo.draw();
  });
  $("btn-accept-all").addEventListener("click", () => S.suggested.forEach((s, i) => s.status === "open" && acceptSuggested(i)));
  document.addEventListener("keydown", (e) => {
    if (e.target.tagName === "INPUT" || e.target.tagName === "SELECT") return;
    if ((e.ctrlKey || e.metaKey) && e.key === "s") { e.preventDefault(); save(); }
    else if (e.key === "Delete" || e.key === "Backspace") { e.preventDefault(); deleteSelection(); }
    else if (e.key === "Enter") finishDrawing();
    else if (e.key === "Escape") { S.drawing = null; DRAG = null; redrawAll(); }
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
  S.targetPhoto = nextMissing("photo"); S.targetScan = nextMissing("scan");
  VIEWERS = {
    photo: new Viewer($("photo"), "photo", drawPhotoOverlay, photoHandlers),
    front: new Viewer($("scan-front-view"), "front", drawScanOverlay("front"), scanHandlers("front")),
    turned: new Viewer($("scan-turned-view"), "turned", drawScanOverlay("turned"), scanHandlers("turned")),
  };
  wire();
  $("scan-front").value = S.info.views.front; $("scan-up").value = S.info.views.up;
  $("scan-yaw").value = S.info.views.turned_yaw_deg;
  $("btn-preview").disabled = !S.info.preview_available;
  if (!S.info.preview_available) $("btn-preview").title = "the alignment stage is not installed";
  setMode("landmarks"); setStatus(); refreshLandmarks(); refreshStrokes();
  showMessages(S.info.problems || []);
  offerDraft();
  const photo = new Image();
  await new Promise((res) => { photo.onload = res; photo.onerror = res; photo.src = "/api/photo"; });
  VIEWERS.photo.setImage(photo, S.info.photo.width, S.info.photo.height);
  if (photo.naturalWidth && (photo.naturalWidth !== S.info.photo.width || photo.naturalHeight !== S.info.photo.height)) {
    showMessages([{ severity: "warning", file: S.info.photo.name,
      message: `the browser shows the photo as ${photo.naturalWidth}x${photo.naturalHeight} but the file is ` +
        `${S.info.photo.width}x${S.info.photo.height} pixels: it carries an EXIF rotation.`,
      fix: "export the photo again without the rotation flag (rotate the pixels), then annotate it." }], false);
  }
  await Promise.all([loadView("front"), loadView("turned")]);
  document.body.dataset.loaded = "1";
}

// Hooks for the end-to-end test and for scripting the page.
window.wp = {
  S, shape: { crossSection, depthAttenuation, balanceFactor, influenceRadius, erf },
  viewers: () => VIEWERS,
  // page coordinates of image point (x, y) of a view ("photo", "front", "turned")
  screenOf(name, x, y) {
    const v = VIEWERS[name], r = v.c.getBoundingClientRect();
    const [sx, sy] = v.toScreen(x, y);
    return { x: r.left + v.c.clientLeft + sx, y: r.top + v.c.clientTop + sy };
  },
  project: (name, X) => projectTo(S.views[name].camera, X),
  busy: () => S.busy,
  smoothFreehand,
};

main();
