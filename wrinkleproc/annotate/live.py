"""What the annotation page checks while the operator works (issue 18), by the nightly run's code.

- :func:`check_alignment`: once ``limits.min_shared_landmarks`` pairs are placed, the
  alignment the nightly run will compute from them (:func:`wrinkleproc.alignment.align`,
  same method, same EXIF focal length) and its residual per landmark, in px and in % of
  the photo's outer-eye distance; the problems are the nightly run's own rejections
  (``alignment.max_rms_pct_eye``, ``alignment.max_landmark_pct_eye``, a face seen from
  behind).  When the nightly run rejects the pairs, :func:`outliers` names the fewest
  landmarks without which the others fit, measured against the fit of the others.  The
  page marks the landmarks over the per-landmark limit; Save warns, Mark ready refuses.
- :func:`check_projection`: with that alignment, where the nightly projection
  (:func:`wrinkleproc.projection.project_strokes`) puts each stroke or suggestion: on the
  scan, clipped, or off it (which the nightly run rejects).
- :func:`print_target` / :func:`print_preview`: each stroke as it will be printed for the
  order's printer and size, after the relief gain (:func:`wrinkleproc.relief.plan_relief`,
  the same rule as the nightly ``relief`` stage) and whether it will show.  The wall limit
  (30 % of the wall under the wrinkle) needs the wrinkle on the repaired solid and is
  applied in the nightly run only; the page says so.

Pure functions over the documents the page sends (``landmarks.json`` / ``strokes.json``
layouts) and arrays; no files, no HTTP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh

from wrinkleproc import layout, relief
from wrinkleproc.alignment import align, alignment_config
from wrinkleproc.carving import Wrinkle3D
from wrinkleproc.config import section
from wrinkleproc.errors import InputError, Problem
from wrinkleproc.landmarks import NAMES
from wrinkleproc.projection import project_strokes

# --------------------------------------------------------------------------- alignment


@dataclass
class AlignmentCheck:
    """The alignment of the placed pairs, as the nightly run will compute it.

    pairs : names placed on both the photo and the scan (in :data:`NAMES` order)
    residuals : {name: {"px": reprojection error, "pct": % of the eye distance}}
    off : names whose residual exceeds ``limit_landmark_pct`` (largest first)
    problems : the nightly run's rejections of these landmarks (errors); empty = accepted
    result : the :class:`~wrinkleproc.alignment.AlignmentResult` (None below ``min_pairs``)
    excluded : when the nightly run rejects the pairs, the fewest landmarks without which the
        others fit (:func:`outliers`); the residuals are then those of the fit without them,
        in % of the eye distance of that fit (a misplaced eye corner also spoils the photo's
        eye distance): the landmark that is wrong stands out instead of every one of them
    """

    pairs: list[str]
    min_pairs: int
    limit_rms_pct: float
    limit_landmark_pct: float
    method: str | None = None
    rms_px: float | None = None
    rms_pct_eye: float | None = None
    eye_distance_px: float | None = None
    residuals: dict[str, dict] = field(default_factory=dict)
    off: list[str] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    result: object | None = field(default=None, repr=False)
    excluded: list[str] = field(default_factory=list)
    rest_rms_pct_eye: float | None = None

    @property
    def ran(self) -> bool:
        return self.method is not None or bool(self.problems)

    @property
    def ok(self) -> bool:
        return not any(p.severity == "error" for p in self.problems)

    def to_json(self) -> dict:
        return {"pairs": self.pairs, "min_pairs": self.min_pairs, "ran": self.ran, "ok": self.ok,
                "method": self.method, "rms_px": self.rms_px, "rms_pct_eye": self.rms_pct_eye,
                "eye_distance_px": self.eye_distance_px, "limit_rms_pct": self.limit_rms_pct,
                "limit_landmark_pct": self.limit_landmark_pct, "residuals": self.residuals, "off": self.off,
                "excluded": self.excluded, "rest_rms_pct_eye": self.rest_rms_pct_eye,
                "problems": [p.to_json() for p in self.problems]}


def _point(v, dim: int) -> np.ndarray | None:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return None
    return a[:dim] if len(a) >= dim and np.isfinite(a[:dim]).all() else None


def landmark_pairs(landmarks: dict, mm_per_unit: float = 1.0) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(names, photo (n, 2) px, scan (n, 3) mm) of the names placed on both halves of a
    landmarks.json document (malformed points are left out: Save reports them)."""
    photo = (landmarks or {}).get("photo") or {}
    scan = (landmarks or {}).get("scan") or {}
    names, P, X = [], [], []
    extra = [n for n in photo if n not in NAMES and n in scan]
    for n in list(NAMES) + sorted(extra):
        p, x = _point(photo.get(n), 2), _point(scan.get(n), 3)
        if p is not None and x is not None:
            names.append(n)
            P.append(p)
            X.append(x * float(mm_per_unit))
    return names, np.array(P, float).reshape(-1, 2), np.array(X, float).reshape(-1, 3)


def check_alignment(landmarks: dict, photo_size: tuple[int, int], *, mm_per_unit: float = 1.0,
                    focal_px: float | None = None, config: dict | None = None, customer: str = "") -> AlignmentCheck:
    """The nightly alignment of the operator's pairs (see the module docstring); nothing is
    computed below ``limits.min_shared_landmarks`` pairs."""
    cfg = alignment_config(config)
    min_pairs = int(section(config, "limits")["min_shared_landmarks"])
    names, P, X = landmark_pairs(landmarks, mm_per_unit)
    out = AlignmentCheck(names, min_pairs, float(cfg["max_rms_pct_eye"]), float(cfg["max_landmark_pct_eye"]))
    if len(names) < min_pairs:
        return out
    kw = dict(focal_px=focal_px, focal_source="exif" if focal_px else None, customer=customer, config=config)
    try:
        res = align(P, X, names, photo_size, **kw)
    except InputError as exc:  # the nightly run's rejection: keep its words, then measure anyway
        out.problems = list(exc.problems)
        try:
            res = align(P, X, names, photo_size, check=False, **kw)
        except InputError:  # duplicated or collinear points: no fit at all
            return out
    eye = float(res.eye_distance_px)
    out.method, out.eye_distance_px, out.result = res.method, eye, res
    out.rms_px = float(res.rms_px) if math.isfinite(res.rms_px) else None
    out.rms_pct_eye = float(res.rms_pct_eye) if math.isfinite(res.rms_pct_eye) else None
    for n, v in res.residuals_px.items():
        pct = 100.0 * float(v) / eye if eye > 0 else float("inf")
        out.residuals[n] = {"px": float(v), "pct": pct if math.isfinite(pct) else None}
    if out.problems and len(names) > min_pairs:
        found = outliers(P, X, names, photo_size, kw, out.limit_rms_pct, out.limit_landmark_pct, min_pairs)
        if found is not None:
            out.excluded, r_px, eye_rest, out.rest_rms_pct_eye = found
            out.residuals = {n: {"px": float(v), "pct": float(100.0 * v / eye_rest)} for n, v in zip(names, r_px)}
    out.off = [n for n, r in sorted(out.residuals.items(), key=lambda kv: -kv[1]["px"])
               if r["pct"] is None or r["pct"] > out.limit_landmark_pct]
    return out


def _eye_px(res, names: list[str], X: np.ndarray) -> float | None:
    """The outer-eye distance of a fit, from the scan's eye corners projected (independent of
    where the photo's eye corners were put)."""
    if "exocanthion_r" not in names or "exocanthion_l" not in names:
        return None
    uv = res.project(X[[names.index("exocanthion_r"), names.index("exocanthion_l")]])
    d = float(np.linalg.norm(uv[0] - uv[1]))
    return d if math.isfinite(d) and d > 0 else None


def outliers(P: np.ndarray, X: np.ndarray, names: list[str], photo_size: tuple[int, int], kw: dict,
             limit_rms_pct: float, limit_one_pct: float, min_pairs: int, most: int = 2):
    """The fewest landmarks (at most ``most``, greedy leave-one-out) without which the other
    pairs fit within the nightly limits.  Returns (names left out, residual px of every pair
    under the fit of the others, that fit's eye distance px, its RMS % of it), or None when
    no such small set exists (the landmarks disagree as a whole: wrong scan axes, a swapped
    side...)."""
    keep = list(range(len(names)))
    out: list[int] = []
    while len(out) < most and len(keep) - 1 >= min_pairs:
        best = None
        for j in keep:
            rest = [i for i in keep if i != j]
            try:
                r = align(P[rest], X[rest], [names[i] for i in rest], photo_size, check=False, **kw)
            except InputError:
                continue
            if math.isfinite(r.rms_px) and (best is None or r.rms_px < best[1].rms_px):
                best = (j, r)
        if best is None:
            return None
        j, r = best
        keep.remove(j)
        out.append(j)
        eye = _eye_px(r, names, X) or float(r.eye_distance_px)
        if not (math.isfinite(eye) and eye > 0):
            return None
        res_px = np.linalg.norm(r.project(X) - P, axis=1)
        rest_rms = 100.0 * float(np.sqrt(np.mean(res_px[keep] ** 2))) / eye
        if rest_rms <= limit_rms_pct and 100.0 * res_px[keep].max() / eye <= limit_one_pct:
            return [names[i] for i in out], res_px, eye, rest_rms
    return None


# --------------------------------------------------------------------------- projection


#: the projection's problem codes that name one stroke (``wrinkle <id> ...``)
_STROKE_CODES = ("stroke-off-scan", "bad-stroke", "bad-width")


def check_projection(mesh_mm: trimesh.Trimesh, alignment, strokes: list[dict], *, config: dict | None = None,
                     customer: str = "") -> list[dict]:
    """Per stroke (same order): where the nightly projection puts it on the scan, with this
    alignment: ``{"status": "ok" | "clipped" | "off", "lost": fraction of its length not
    on the scan (None when off), "problem": the nightly run's words}``.  "off" strokes make
    the nightly run reject the customer; "clipped" ones make it warn.

    One :func:`~wrinkleproc.projection.project_strokes` call for all strokes; when it
    rejects some, a second call without them measures the others."""
    items = [w for w in strokes if isinstance(w, dict)]
    idx = [i for i, w in enumerate(strokes) if isinstance(w, dict)]
    seen: dict[str, int] = {}
    ids = []
    for w in items:  # ids made unique, so that each answer names one stroke
        wid = str(w.get("id", "w"))
        seen[wid] = seen.get(wid, 0) + 1
        ids.append(wid if seen[wid] == 1 else f"{wid}#{seen[wid]}")
    docs = [{**w, "id": wid} for w, wid in zip(items, ids)]
    out: list[dict] = [{"status": "off", "lost": None, "problem": "not a stroke"} for _ in strokes]
    off: dict[str, Problem] = {}
    todo = docs
    for _ in range(3):
        if not todo:
            break
        try:
            res = project_strokes(mesh_mm, alignment, todo, customer=customer, config=config)
        except InputError as exc:
            named = {wid: p for p in exc.problems if p.code in _STROKE_CODES
                     for wid in ids if p.message.startswith(f"wrinkle {wid} ") or p.message.startswith(f"wrinkle {wid}:")}
            if not named:  # not about single strokes: nothing to measure
                return [{"status": "off", "lost": None, "problem": exc.problems[0].message} for _ in strokes]
            off.update(named)
            todo = [d for d in todo if d["id"] not in named]
            continue
        clipped = {wid for wid in ids for p in res.warnings if p.message.startswith(f"wrinkle {wid}:")}
        for d in todo:
            lost = float(res.fraction_lost.get(d["id"], 0.0))
            warn = next((p.message for p in res.warnings if p.message.startswith(f"wrinkle {d['id']}:")), "")
            out[idx[ids.index(d["id"])]] = {"status": "clipped" if d["id"] in clipped else "ok", "lost": lost,
                                            "problem": warn}
        break
    for wid, p in off.items():
        out[idx[ids.index(wid)]] = {"status": "off", "lost": None, "problem": p.message}
    return out


# --------------------------------------------------------------------------- print preview


@dataclass
class PrintTarget:
    """The order as it will be printed, for the stroke form's preview.

    scale : print mm per face mm (:func:`wrinkleproc.layout.print_scale` on the scan);
    height_mm : the figurine's height at that scale; relief : the ``relief`` settings with
    the order's ``relief:`` over the configuration's.
    """

    printer: str
    label: str
    profile: dict
    scale: float
    height_mm: float
    relief: dict
    ordered: str

    def to_json(self) -> dict:
        p = self.profile
        return {"printer": self.printer, "label": self.label, "scale": self.scale, "height_mm": self.height_mm,
                "ordered": self.ordered, "min_depth_mm": float(p.get("min_engraved_depth_mm") or 0.0),
                "min_width_mm": float(p.get("min_engraved_width_mm") or 0.0),
                "relief_mode": self.relief["mode"], "max_gain": float(self.relief["max_gain"])}


def print_target(mesh_mm: trimesh.Trimesh, order: dict, config: dict | None, printers: dict,
                 up: np.ndarray | None) -> PrintTarget:
    """The printer, scale and height of an order (order.yaml over the configuration, as the
    pipeline reads it).  Raises KeyError naming an unknown printer."""
    pcfg = section(config, "print")
    name = order.get("printer") or (config or {}).get("printer")
    if name not in printers:
        raise KeyError(name)
    height, scale = order.get("height_mm"), order.get("scale")
    if height is None and scale is None:
        height = float(pcfg["height_mm"])
    base = order.get("base", pcfg["base"])
    s = layout.print_scale(mesh_mm, height_mm=height, scale=scale, base=base, up=up, settings=pcfg)
    if height:
        tall = float(height)
    else:
        axis = np.asarray(up, float) if up is not None else np.array([0.0, 0.0, 1.0])
        tall = float(np.ptp(np.asarray(mesh_mm.vertices) @ (axis / np.linalg.norm(axis)))) * s
    ordered = f"{float(height):g} mm tall" if height else f"scale {float(scale):g}"
    profile = printers[name]
    return PrintTarget(name, str(profile.get("label", name)), profile, float(s), tall,
                       relief.relief_settings(config, order.get("relief")), ordered)


def _positive(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) and x > 0 else None


def print_preview(strokes: list[dict], target: PrintTarget, defaults: dict) -> list[dict | None]:
    """Per stroke (same order; None for a stroke without a valid depth and width): depth
    and width on the face, the relief gains, printed depth and width, whether it shows
    and, when it does not, the height at which it would.  The gain rule is shared by all
    the customer's wrinkles (the lift is set by the shallowest), so every stroke is passed."""
    items, index = [], []
    for i, st in enumerate(strokes or []):
        if not isinstance(st, dict):
            continue
        d = _positive(st.get("depth_mm", defaults.get("depth_mm")))
        w = _positive(st.get("width_mm", defaults.get("width_mm")))
        if d is None or w is None:
            continue
        items.append(Wrinkle3D(str(st.get("id", i)), np.zeros((2, 3)), depth_mm=d, width_mm=w))
        index.append(i)
    out: list[dict | None] = [None] * len(strokes or [])
    if not items:
        return out
    # no mesh: the wall limit needs the wrinkle on the repaired solid (nightly only)
    res = relief.plan_relief(items, target.scale, target.profile, target.relief, mesh=None,
                             print_height_mm=target.height_mm)
    for i, g in zip(index, res.wrinkles):
        out[i] = {"depth_mm": g.depth_mm, "width_mm": g.width_mm, "gain": g.gain, "width_gain": g.width_gain,
                  "printed_depth_before_gain_mm": target.scale * g.depth_mm,
                  "printed_depth_mm": g.printed_depth_mm, "printed_width_mm": g.printed_width_mm,
                  "limited_by": g.limited_by, "shows": g.shows, "shows_at_height_mm": g.shows_at_height_mm}
    return out
