"""Relief gain: print-aware wrinkle exaggeration (issue 12, docs/printing.md "Relief gain").

A wrinkle 0.3 mm deep on the face printed at scale s = 0.43 is 0.13 mm deep: below every
process's engraved-detail minimum.  Miniature sculptors and the fabrication literature
(Herholz et al. 2017, unsharp masking geometry; Pintus et al. 2010, shape enhancement for
rapid prototyping) deepen such detail before printing.  Here each wrinkle's d0 and w0 are
multiplied by a gain *before carving*, so the carved groove is still the paper's profile
(shape.py and method.md stay exact), only deeper and wider.

The rule (``mode = auto``), all depths at print scale s, T = min_engraved_depth (1 + margin):

* **Lift, not stretch.**  Every wrinkle is lifted by the same printed amount
  ``lift = max(0, T - s d_min)``, d_min = the shallowest wrinkle that can reach T within the
  cap: printed depth ``s d + lift``, gain ``g = 1 + lift / (s d)``.  The shallowest wrinkle
  lands on T with the margin, deeper ones stay deeper by exactly their face difference
  times s (a per-wrinkle "reach T" gain would flatten every shallow wrinkle onto the same
  depth T and lose their order).
* **Cap.**  ``g <= max_gain``; a wrinkle that needs more is carved at the cap and reported
  as still below the minimum, with the print size at which it would show.
* **Wall.**  The carved depth never exceeds ``wall_share`` (30 %) of the wall under the
  wrinkle at any point of its line (D(l') <= share x thickness(l'), the thickness measured
  by an inward ray); the gain never goes below 1 (the customer's own depth is kept).
* **Width.**  The groove widens to at least the printer's minimum width (with the margin)
  and ``clear_ratio`` (1.5) x its printed depth, so powder or resin can be cleared from it.

``mode = <number>``: that gain for every wrinkle (the wall limit and the width rule still
apply); ``mode = off``: gain 1 (today's behaviour).

Core: :func:`plan_gains` (pure, arrays) and :func:`plan_relief` (wrinkles + mesh ->
:class:`ReliefResult`); :meth:`ReliefResult.apply` returns the gained wrinkles to carve.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from wrinkleproc import layout, shape
from wrinkleproc.carving import Wrinkle3D
from wrinkleproc.config import section
from wrinkleproc.embree import intersector
from wrinkleproc.meshops import unit

def _defaults() -> dict:
    """The ``relief`` section of config/config.yaml (the one home of its defaults)."""
    return section(None, "relief")


def relief_settings(cfg: dict | None, order_value=None) -> dict:
    """The ``relief`` section of a loaded configuration (defaults from config/config.yaml); an order's
    ``relief:`` value (auto / off / a number) overrides ``mode``."""
    out = section(cfg, "relief")
    if order_value is not None:
        out["mode"] = order_value
    out["mode"] = parse_mode(out["mode"])
    return out


def parse_mode(value) -> str | float:
    """``auto`` / ``off`` / a fixed gain >= 1 (YAML ``off`` may arrive as False)."""
    if value is False or value is None:
        return "off"
    if value is True:
        return "auto"
    if isinstance(value, str) and value.strip().lower() in ("auto", "off"):
        return value.strip().lower()
    try:
        g = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"relief must be auto, off or a number >= 1, got {value!r}") from None
    if not math.isfinite(g) or g < 1:
        raise ValueError(f"a fixed relief gain must be a number >= 1, got {value!r}")
    return g


@dataclass
class WrinkleGain:
    """One wrinkle's gain.  Face depths/widths in mm on the face; printed ones in print mm."""

    id: str
    depth_mm: float                 # d0 as asked (face)
    width_mm: float                 # w0 as asked (face)
    gain: float                     # depth gain g >= 1
    width_gain: float               # width gain >= 1
    carved_depth_mm: float          # g d0: what carving uses (face)
    carved_width_mm: float          # width_gain w0 (face)
    printed_depth_mm: float         # s g d0
    printed_width_mm: float         # s width_gain w0
    target_depth_mm: float          # printed depth the rule aimed at before the caps
    wall_mm: float | None           # thinnest wall under the wrinkle's line (print mm)
    limited_by: str                 # "" | "max_gain" | "wall" | "fold" (see :func:`unfold`)
    shows: bool                     # printed depth and width reach the printer's minimum
    shows_at_height_mm: float | None = None  # print height at which it would (when it does not)
    shows_at_scale: float | None = None

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class ReliefResult:
    """The gain rule applied to one customer's wrinkles (see the module docstring)."""

    mode: str | float
    scale: float
    max_gain: float
    margin: float
    wall_share: float
    min_depth_mm: float
    min_width_mm: float
    target_depth_mm: float
    lift_mm: float
    print_height_mm: float | None
    wrinkles: list[WrinkleGain] = field(default_factory=list)

    @property
    def changed(self) -> bool:
        return any(w.gain > 1 + 1e-9 or w.width_gain > 1 + 1e-9 for w in self.wrinkles)

    def gain_range(self) -> tuple[float, float]:
        g = [w.gain for w in self.wrinkles] or [1.0]
        return float(min(g)), float(max(g))

    @property
    def rule(self) -> str:
        if self.mode == "off":
            return "relief off: wrinkles carved as measured on the face"
        if isinstance(self.mode, float):
            return (f"fixed gain x{self.mode:g} on every wrinkle, limited to {100 * self.wall_share:.0f} % of the "
                    f"wall; widths >= {self.min_width_mm * (1 + self.margin):.2f} mm and >= 1.5 x depth")
        return (f"printed depth = s d + {self.lift_mm:.3f} mm (s = {self.scale:.4f}; target "
                f"{self.target_depth_mm:.3f} mm = {self.min_depth_mm:g} mm minimum + {100 * self.margin:.0f} %), "
                f"gain <= {self.max_gain:g}, depth <= {100 * self.wall_share:.0f} % of the wall; widths >= "
                f"{self.min_width_mm * (1 + self.margin):.2f} mm and >= 1.5 x depth")

    def summary(self, printer: str | None = None) -> str:
        """Half a sentence for the report's "changed for printing" line ("" when unchanged)."""
        if not self.changed:
            return ""
        lo, hi = self.gain_range()
        g = f"×{lo:.1f}" if abs(hi - lo) < 0.05 else f"×{lo:.1f}–{hi:.1f}"
        where = f" to show on {printer}" if printer else ""
        if self.print_height_mm:
            where += f" at {self.print_height_mm:.0f} mm"
        return f"wrinkles deepened {g}{where}"

    def apply(self, wrinkles: list[Wrinkle3D]) -> list[Wrinkle3D]:
        """The wrinkles to carve: d0 and w0 multiplied by their gains (same order)."""
        by_id = {g.id: g for g in self.wrinkles}
        out = []
        for w in wrinkles:
            g = by_id.get(w.id)
            out.append(w if g is None else replace(w, depth_mm=g.carved_depth_mm, width_mm=g.carved_width_mm))
        return out

    def retreat(self, ids, keep: float) -> "ReliefResult":
        """This plan with the gains of the wrinkles ``ids`` brought toward 1 (their depth and
        width gains g -> 1 + keep (g - 1): keep 0 is the wrinkle as drawn), marked
        ``limited_by = "fold"``; where one then no longer shows, the print height at which it
        would as drawn (without gain).  The other wrinkles keep their gains."""
        out = []
        for g in self.wrinkles:
            if g.id in ids:
                gd, gw = 1.0 + keep * (g.gain - 1.0), 1.0 + keep * (g.width_gain - 1.0)
                pd, pw = self.scale * gd * g.depth_mm, self.scale * gw * g.width_mm
                shows = bool(pd >= self.min_depth_mm - 1e-9 and pw >= self.min_width_mm - 1e-9)
                at_scale = at_height = None
                if not shows and g.depth_mm > 0 and g.width_mm > 0:
                    at_scale = max(self.min_depth_mm / g.depth_mm, self.min_width_mm / g.width_mm)
                    at_height = self.print_height_mm * at_scale / self.scale if self.print_height_mm else None
                g = replace(g, gain=gd, width_gain=gw, carved_depth_mm=gd * g.depth_mm,
                            carved_width_mm=gw * g.width_mm, printed_depth_mm=pd, printed_width_mm=pw,
                            limited_by="fold", shows=shows, shows_at_height_mm=at_height, shows_at_scale=at_scale)
            out.append(g)
        return replace(self, wrinkles=out)

    def to_json(self) -> dict:
        d = asdict(self)
        d["rule"] = self.rule
        d["gain_min"], d["gain_max"] = self.gain_range()
        return d


# --------------------------------------------------------------------------- the rule


def plan_gains(depth_mm, width_mm, scale: float, min_depth_mm: float, min_width_mm: float, *,
               mode="auto", max_gain: float | None = None, margin: float | None = None,
               clear_ratio: float | None = None, wall_depth_mm=None) -> dict:
    """Depth and width gains for wrinkles (k,) of face depth/width (mm) at print scale s.

    wall_depth_mm : (k,) deepest face depth d0 the wall allows for each wrinkle (inf: no
                    limit), from :func:`wall_limits`.
    Returns arrays {gain, width_gain, target (printed target before caps), limited_by
    (str), lift} -- see the module docstring for the rule.
    """
    dflt = _defaults()
    max_gain = float(dflt["max_gain"] if max_gain is None else max_gain)
    margin = float(dflt["margin"] if margin is None else margin)
    clear_ratio = float(dflt["clear_ratio"] if clear_ratio is None else clear_ratio)
    d = np.asarray(depth_mm, dtype=np.float64)
    w = np.asarray(width_mm, dtype=np.float64)
    k = len(d)
    s = float(scale)
    wall = np.full(k, np.inf) if wall_depth_mm is None else np.asarray(wall_depth_mm, dtype=np.float64)
    mode = parse_mode(mode)
    T = float(min_depth_mm) * (1.0 + margin)
    sd = s * d
    limited = np.array([""] * k, dtype=object)
    lift = 0.0
    if mode == "off":
        g = np.ones(k)
        target = sd.copy()
    elif isinstance(mode, float):
        g = np.full(k, mode)
        target = sd * mode
    else:
        G = float(max_gain)
        reach = (d > 0) & (sd * G >= T)
        if reach.any():
            lift = max(0.0, T - float(sd[reach].min()))
        elif (d > 0).any():  # none can reach: every one goes to the cap
            lift = np.inf
        target = sd + lift
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(d > 0, target / np.where(d > 0, sd, 1.0), 1.0)
        capped = g > G
        g = np.where(capped, G, g)
        limited[capped] = "max_gain"
        target = np.where(np.isfinite(target), target, sd * G)
    with np.errstate(divide="ignore", invalid="ignore"):
        g_wall = np.where(d > 0, wall / np.where(d > 0, d, 1.0), np.inf)
    walled = (g > g_wall) & (g > 1.0)
    g = np.where(walled, np.maximum(1.0, g_wall), g)
    limited[walled] = "wall"
    g = np.maximum(g, 1.0)
    if mode == "off":
        gw = np.ones(k)
    else:
        need_w = np.maximum(float(min_width_mm) * (1.0 + margin), clear_ratio * s * g * d)
        with np.errstate(divide="ignore", invalid="ignore"):
            gw = np.maximum(1.0, need_w / (s * w))
        if isinstance(mode, float):
            gw = np.maximum(gw, g)
    return {"gain": g, "width_gain": gw, "target": target, "limited_by": limited, "lift": float(lift)}


def wall_limits(mesh: trimesh.Trimesh, wrinkles: list[Wrinkle3D], share: float = 0.30,
                ) -> tuple[np.ndarray, np.ndarray]:
    """Per wrinkle: (deepest face depth d0 the wall allows (mm), thinnest wall under the
    line (mm)), both in the mesh's units (scan mm).

    Along each line (sampled at <= w0/2), one inward ray per sample along the local skin
    normal (area-weighted face normals within w0 of the sample) gives the wall t(l').  The
    carved depth at l' is d0 f(l') (f = the DAF / d0), so d0 <= share t(l') / f(l') at every
    sample; samples whose ray escapes (an open mesh) do not limit.
    """
    k = len(wrinkles)
    allow = np.full(k, np.inf)
    thinnest = np.full(k, np.nan)
    if k == 0 or len(mesh.faces) == 0:
        return allow, thinnest
    centres = np.asarray(mesh.triangles_center)
    fn = np.asarray(mesh.face_normals) * np.asarray(mesh.area_faces)[:, None]
    tree = cKDTree(centres)
    pts, nrm, frac, owner = [], [], [], []
    for i, w in enumerate(wrinkles):
        p = np.asarray(w.points, dtype=np.float64)
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
        s = np.r_[0.0, np.cumsum(seg)]
        L = float(s[-1])
        if L <= 0:
            continue
        n = int(min(2000, max(8, math.ceil(L / max(w.width * 0.5, 1e-9)))))
        ts = np.linspace(0.0, L, n + 1)
        q = np.column_stack([np.interp(ts, s, p[:, j]) for j in range(3)])
        f = shape.depth_attenuation(ts - L / 2, L, 1.0, w.A, w.B)
        pts.append(q)
        frac.append(f)
        owner.append(np.full(len(q), i))
        # skin normal: area-weighted face normals near the sample (few hundred samples, not faces)
        near = tree.query_ball_point(q, max(w.width, 1e-6))
        nn = np.array([fn[ix].sum(axis=0) if ix else np.zeros(3) for ix in near])
        missing = np.linalg.norm(nn, axis=1) == 0
        if missing.any():
            _, j = tree.query(q[missing])
            nn[missing] = fn[j]
        nrm.append(unit(nn))
    if not pts:
        return allow, thinnest
    q = np.vstack(pts)
    n = np.vstack(nrm)
    f = np.concatenate(frac)
    own = np.concatenate(owner)
    lift = 2.0 * max(w.width for w in wrinkles)  # start outside the skin, so the ray crosses it first
    origins = q + n * lift
    locs, ridx, _ = intersector(mesh).intersects_location(origins, -n, multiple_hits=True)
    t = np.full(len(q), np.nan)
    if len(ridx):
        # hits along each ray sorted by distance: the skin is the hit nearest the sample q
        # (at distance ~lift), the far side of the wall is the next hit after it
        dist = np.einsum("ij,ij->i", locs - origins[ridx], -n[ridx])
        order = np.lexsort((dist, ridx))
        ridx, dist = ridx[order], dist[order]
        pos = np.arange(len(ridx))
        near = np.lexsort((np.abs(dist - lift), ridx))  # per ray, the skin hit first
        head = near[np.r_[True, ridx[near][1:] != ridx[near][:-1]]]
        nxt = pos[head] + 1
        has = (nxt < len(ridx))
        has[has] = ridx[nxt[has]] == ridx[head[has]]
        t[ridx[head[has]]] = dist[nxt[has]] - dist[head[has]]
    ok = np.isfinite(t) & (f > 1e-6)
    for i in range(k):
        m = ok & (own == i)
        if m.any():
            allow[i] = float(np.min(share * t[m] / f[m]))
            thinnest[i] = float(np.min(t[m]))
    return allow, thinnest


def plan_relief(wrinkles: list[Wrinkle3D], scale: float, profile: dict, settings: dict | None = None, *,
                mesh: trimesh.Trimesh | None = None, print_height_mm: float | None = None) -> ReliefResult:
    """Gains for a customer's wrinkles (face mm) at print scale ``scale`` on ``profile``.

    mesh : the solid that will be carved (scan mm), for the wall limit (None: no limit).
    print_height_mm : the figurine's height, for "would show at ... mm tall".
    """
    st = {**_defaults(), **(settings or {})}
    mode = parse_mode(st["mode"])
    dmin = float(profile.get("min_engraved_depth_mm") or 0.0)
    wmin = float(profile.get("min_engraved_width_mm") or 0.0)
    s = float(scale)
    d = np.array([w.depth_mm for w in wrinkles], dtype=np.float64)
    wd = np.array([w.width_mm for w in wrinkles], dtype=np.float64)
    if mesh is not None and mode != "off" and len(wrinkles):
        allow, thin = wall_limits(mesh, wrinkles, float(st["wall_share"]))
    else:
        allow, thin = np.full(len(wrinkles), np.inf), np.full(len(wrinkles), np.nan)
    plan = plan_gains(d, wd, s, dmin, wmin, mode=mode, max_gain=float(st["max_gain"]), margin=float(st["margin"]),
                      clear_ratio=float(st["clear_ratio"]), wall_depth_mm=allow)
    res = ReliefResult(mode, s, float(st["max_gain"]), float(st["margin"]), float(st["wall_share"]), dmin, wmin,
                       dmin * (1 + float(st["margin"])), plan["lift"] if np.isfinite(plan["lift"]) else 0.0,
                       print_height_mm)
    for i, w in enumerate(wrinkles):
        g, gw = float(plan["gain"][i]), float(plan["width_gain"][i])
        pd, pw = s * g * d[i], s * gw * wd[i]
        shows = bool(pd >= dmin - 1e-9 and pw >= wmin - 1e-9)
        at_scale = at_height = None
        if not shows and d[i] > 0:
            # deepest face depth this rule can reach at any size (the wall limit scales with s too)
            if mode == "off":
                reach = d[i]
            elif isinstance(mode, float):
                reach = max(d[i], min(mode * d[i], allow[i]))
            else:
                reach = max(d[i], min(float(st["max_gain"]) * d[i], allow[i]))
            wreach = wd[i] * (1.0 if mode == "off" else np.inf)
            at_scale = float(max(dmin / reach, wmin / wreach if np.isfinite(wreach) else 0.0))
            at_height = float(print_height_mm * at_scale / s) if print_height_mm else None
        res.wrinkles.append(WrinkleGain(
            w.id, float(d[i]), float(wd[i]), g, gw, g * float(d[i]), gw * float(wd[i]), pd, pw,
            float(plan["target"][i]), float(thin[i] * s) if np.isfinite(thin[i]) else None,
            str(plan["limited_by"][i]), shows, at_height, at_scale))
    return res


def for_order(solid: trimesh.Trimesh, wrinkles: list[Wrinkle3D], order: dict, profile: dict, config: dict | None,
              up: np.ndarray | None) -> ReliefResult:
    """The pipeline's gain step: the print scale layout will use for this solid, the
    order's ``relief`` over the configuration, then :func:`plan_relief` with the wall limit
    measured on the solid that will be carved."""
    st = relief_settings(config, order.get("relief"))
    pcfg = (config or {}).get("print") or {}
    s = layout.print_scale(solid, height_mm=order.get("height_mm"), scale=order.get("scale"),
                           base=order.get("base", "flat"), up=up, settings=pcfg)
    height = order.get("height_mm")
    if not height:
        axis = np.asarray(up, dtype=np.float64) if up is not None else np.array([0.0, 0.0, 1.0])
        height = float(np.ptp(np.asarray(solid.vertices) @ (axis / np.linalg.norm(axis)))) * s
    return plan_relief(wrinkles, s, profile, st, mesh=solid if st["mode"] != "off" else None,
                       print_height_mm=float(height))


#: how much of a folding wrinkle's gain :func:`unfold` keeps each time it gives some back (the
#: last: none, the wrinkle as drawn)
UNFOLD_KEEP = (0.5, 0.0)


def unfold(res: ReliefResult, wrinkles: list[Wrinkle3D], carve) -> tuple:
    """Carve ``res.apply(wrinkles)`` with ``carve`` (wrinkles -> (mesh, CarveResult)); where the
    carving turned a gained wrinkle's triangles over (``folded_faces``: a groove deeper, or
    reaching further, than the surface is round there -- a scan's eye socket, an ear -- so the
    print would cross itself), carve again with that wrinkle's gains brought toward 1 (half of
    the excess the first time, all of it the second: :data:`UNFOLD_KEEP`), until no gained
    wrinkle folds.  The depth *and* the width gain go: on Nefertiti's empty eye socket a crow's
    foot folded at the width the printer's minimum asked for at every depth gain, and not at the
    width drawn.  A wrinkle that folds as drawn is the operator's (the inspection names it).
    Returns (plan, mesh, CarveResult, [(id, gain, width gain, triangles turned over) of each
    wrinkle given back, as planned])."""
    mesh, cres = carve(res.apply(wrinkles))
    first: dict = {}
    times: dict = {}
    while True:
        gains = {g.id: g for g in res.wrinkles}
        folding = {st.id for st in cres.wrinkles if st.folded_faces and st.id in gains
                   and (gains[st.id].gain > 1 + 1e-9 or gains[st.id].width_gain > 1 + 1e-9)}
        if not folding:
            break
        for st in cres.wrinkles:
            if st.id in folding and st.id not in first:
                first[st.id] = (gains[st.id].gain, gains[st.id].width_gain, st.folded_faces)
        for wid in folding:  # each wrinkle's own step: half, then none (so at most two rounds each)
            keep = UNFOLD_KEEP[min(times.get(wid, 0), len(UNFOLD_KEEP) - 1)]
            times[wid] = times.get(wid, 0) + 1
            res = res.retreat({wid}, keep)
        mesh, cres = carve(res.apply(wrinkles))
    return res, mesh, cres, [(i, *v) for i, v in first.items()]
