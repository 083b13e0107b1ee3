"""Wrinkle carving (method.md §3-§5): influence region, adaptive subdivision, displacement.

Core (pure functions on arrays):

* :func:`carve` ``(vertices (n,3) float64, faces (m,3) int64, wrinkles) -> CarveResult``
* :func:`carve_mesh` ``(trimesh.Trimesh, wrinkles, **kw) -> (trimesh.Trimesh, CarveResult)``

Edges: :func:`load_strokes3d` reads ``strokes3d.json``; ``wrinkleproc carve`` is the CLI.

How it works (details and the reasons in docs/carving.md):

1. **Local work mesh.**  Only original faces that the influence regions can touch
   (plus two rings of neighbours) are copied into a work set of *cells*; the rest of the
   mesh is never looked at again, so the work scales with the wrinkles' share of the
   surface.  The work set's outer edges are frozen (never split); if the refinement ever
   needs to split one, the work set grows and the refinement restarts.
2. **Refinement (paper §2.2.4).**  A cell (triangle or quad) with an emitted edge (its
   sides, a quad's shorter diagonal) longer than the local target h(P) at that edge is
   split the paper's way: a triangle into 3 quads through its centroid and edge
   midpoints, a quad into 4 quads.  h is ``carving.target`` (default ``graded``:
   sqrt(W(l') w0)/k for |u| = 2l/W <= 2, growing outside while the sampling error stays
   below the core's; ``width``: W(l')/k; ``error``: sqrt(W w0)/k), never below the floor.
   Between passes the mesh may hold hanging midpoints; the closure keeps it 1-irregular
   (a cell next to a split half-edge of its own edge is split too; a triangle with >= 2
   or a quad with >= 3 split edges is split for quality) and only visits cells sharing a
   vertex with a newly split edge.  Repeated until no cell is marked.
3. **Border closure (case table, emitted as triangles).**  A cell with no hanging
   midpoint is emitted as itself (quad: two triangles over its shorter diagonal); with one,
   as a fan from that midpoint (the paper's transition split ABC + E on BC -> ABE, AEC);
   with two or more, as a fan around its centroid.  Every case is crack-free.
4. **Displacement (§5).**  Every vertex inside a region moves by S along the smooth
   normal of the original surface (area-weighted at original vertices, averaged for new
   vertices).  Overlapping wrinkles combine as ``min_i min(S_i, 0) + max_i max(S_i, 0)``:
   the deepest furrow and the highest bulge win, and a furrow cuts into another
   wrinkle's bulge; both terms are continuous, so crossings have neither spikes (no
   double depth) nor steps.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from wrinkleproc import shape
from wrinkleproc.errors import InputError, Problem
from wrinkleproc.meshops import KEY_MASK, KEY_SHIFT, edge_key, face_areas, unit, vertex_normals

__all__ = [
    "Wrinkle3D",
    "WrinkleStats",
    "CarveResult",
    "load_strokes3d",
    "carve",
    "carve_mesh",
    "vertex_normals",
    "add_arguments",
    "run",
]

DEFAULTS = {"depth_mm": 0.4, "width_mm": 1.2, "alpha": 0.5, "A": 20.0, "B": 80.0, "bulge": "both", "profile": "paper"}
TARGETS = ("graded", "width", "error")
DEFAULT_TARGET = "graded"
FLOOR_LEVEL = math.sqrt(2.0)  # where the floor binds, edges end in [floor/sqrt2, floor*sqrt2]
U_CORE = 2.0  # graded target: h = sqrt(W w0)/k for |u| = 2l/W <= U_CORE, growing outside


# --------------------------------------------------------------------------------------
# Input
# --------------------------------------------------------------------------------------


@dataclass
class Wrinkle3D:
    """One wrinkle line on the scan.

    points   : (n, 3) float64, scan units, drawing order (first point is l' = -L/2)
    depth_mm, width_mm : d0 and w0 in mm on the face; ``mm_per_unit`` converts to scan units
    """

    id: str
    points: np.ndarray
    depth_mm: float = DEFAULTS["depth_mm"]
    width_mm: float = DEFAULTS["width_mm"]
    alpha: float = DEFAULTS["alpha"]
    A: float = DEFAULTS["A"]
    B: float = DEFAULTS["B"]
    bulge: str = DEFAULTS["bulge"]
    profile: str = DEFAULTS["profile"]
    mm_per_unit: float = 1.0

    @property
    def depth(self) -> float:
        """d0 in scan units."""
        return self.depth_mm / self.mm_per_unit

    @property
    def width(self) -> float:
        """w0 in scan units."""
        return self.width_mm / self.mm_per_unit

    @classmethod
    def from_json(cls, d: dict, defaults: dict | None = None, *, mm_per_unit: float = 1.0,
                  customer: str = "", file: str = "strokes3d.json") -> "Wrinkle3D":
        """Build from one ``strokes3d.json`` wrinkle; missing parameters from ``defaults``
        (config ``wrinkle_defaults``).  Raises InputError naming the wrinkle and the fix."""
        dflt = dict(DEFAULTS)
        dflt.update({k: v for k, v in (defaults or {}).items() if k in DEFAULTS})
        wid = str(d.get("id", "?"))

        def bad(msg: str, fix: str, code: str = "bad-wrinkle") -> InputError:
            return InputError(Problem(customer, file, f"wrinkle {wid!r}: {msg}", fix, code))

        try:
            pts = np.asarray(d["points3d"], dtype=np.float64)
        except KeyError:
            raise bad("has no points3d.", "re-run the projection stage (wrinkleproc align).") from None
        except (TypeError, ValueError):
            raise bad("points3d is not a list of [x, y, z].", "re-run the projection stage.") from None
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
            raise bad("points3d is not a list of finite [x, y, z].", "re-run the projection stage.")
        if len(pts) >= 2:
            keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 0]
            pts = pts[keep]
        if len(pts) < 2:
            raise bad("has fewer than two distinct points.", "redraw the stroke longer, or delete it.")
        vals = {}
        for key in ("depth_mm", "width_mm", "alpha", "A", "B"):
            v = d.get(key, dflt[key])
            try:
                vals[key] = float(v)
            except (TypeError, ValueError):
                raise bad(f"{key} = {v!r} is not a number.", f"set {key} to a number.") from None
            if not math.isfinite(vals[key]):
                raise bad(f"{key} = {v!r} is not finite.", f"set {key} to a number.")
        if vals["depth_mm"] < 0:
            raise bad(f"depth_mm = {vals['depth_mm']} is negative.", "give the depth as a positive number of mm.")
        if vals["width_mm"] <= 0:
            raise bad(f"width_mm = {vals['width_mm']} must be > 0.", "give the width as a positive number of mm.")
        if not 0 < vals["alpha"] < 1:
            raise bad(f"alpha = {vals['alpha']} is outside (0, 1).", "use alpha between 0 and 1 (paper default 0.5).")
        A, B = vals["A"], vals["B"]
        if not (0 <= A <= 100 and 0 <= B <= 100):
            raise bad(f"A = {A}, B = {B} must be percentages in [0, 100].", "use 0 <= A <= B <= 100.")
        if A > B:
            raise bad(f"A = {A} > B = {B}: the depth attenuation needs A <= B (method.md Erratum 2; "
                      "the paper's crow's-feet A = 30, B = 0 is meant as A = 0, B = 30).",
                      "swap A and B, or use A = 0, B = 30 for a crow's foot.", "a-greater-than-b")
        bulge = d.get("bulge", dflt["bulge"])
        if bulge not in shape.BULGES:
            raise bad(f"bulge = {bulge!r} is not one of {', '.join(shape.BULGES)}.", "use both, left or right.")
        profile = d.get("profile", dflt["profile"])
        if profile not in shape.PROFILES:
            raise bad(f"profile = {profile!r} is not one of {', '.join(shape.PROFILES)}.", "use paper or balanced.")
        return cls(wid, pts, vals["depth_mm"], vals["width_mm"], vals["alpha"], A, B, bulge, profile,
                   float(mm_per_unit))


def load_strokes3d(path_or_dict, defaults: dict | None = None, *, customer: str = "") -> list[Wrinkle3D]:
    """Read ``strokes3d.json`` (a path or the parsed dict) into wrinkles.

    ``defaults`` are config ``wrinkle_defaults`` (loaded from the configuration when None).
    Unknown keys (``view_dir``, ``normals3d``, ``source``, ...) are ignored.
    """
    file = "strokes3d.json"
    if isinstance(path_or_dict, (str, os.PathLike)):
        p = Path(path_or_dict)
        file = p.name
        customer = customer or p.parent.name
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(Problem(customer, file, "the 3D wrinkle file does not exist.",
                                     "run the projection stage (wrinkleproc align) first.", "missing-file")) from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(Problem(customer, file, f"is not valid JSON ({exc}).",
                                     "re-run the projection stage to rewrite it.", "bad-json")) from None
    else:
        data = path_or_dict
    if defaults is None:
        try:
            from wrinkleproc.config import load_config

            defaults = load_config().get("wrinkle_defaults", {})
        except Exception:  # noqa: BLE001 - a missing config must not block reading strokes
            defaults = {}
    if not isinstance(data, dict) or not isinstance(data.get("wrinkles"), list):
        raise InputError(Problem(customer, file, "has no 'wrinkles' list.",
                                 "re-run the projection stage to rewrite it.", "bad-strokes3d"))
    mpu = data.get("mm_per_unit", 1.0)
    try:
        mpu = float(mpu)
    except (TypeError, ValueError):
        mpu = float("nan")
    if not (math.isfinite(mpu) and mpu > 0):
        raise InputError(Problem(customer, file, f"mm_per_unit = {data.get('mm_per_unit')!r} is not a positive number.",
                                 "remove it (scan in mm) or give the scan's mm per unit.", "bad-units"))
    units = data.get("units", "mm")
    if units != "mm":
        raise InputError(Problem(customer, file, f"units = {units!r}; depths and widths must be given in mm.",
                                 "write the wrinkle parameters in mm and set units to 'mm'.", "bad-units"))
    out = []
    seen = set()
    for i, d in enumerate(data["wrinkles"]):
        if not isinstance(d, dict):
            raise InputError(Problem(customer, file, f"wrinkle #{i} is not an object.",
                                     "re-run the projection stage.", "bad-wrinkle"))
        d = dict(d)
        d.setdefault("id", f"w{i}")
        w = Wrinkle3D.from_json(d, defaults, mm_per_unit=mpu, customer=customer, file=file)
        if w.id in seen:
            w.id = f"{w.id}#{i}"
        seen.add(w.id)
        out.append(w)
    return out


# --------------------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------------------


def _in_sorted(keys: np.ndarray, sorted_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(found mask, index into sorted_ref) for each key."""
    if len(sorted_ref) == 0:
        return np.zeros(keys.shape, bool), np.zeros(keys.shape, np.int64)
    keys = np.asarray(keys)
    idx = np.searchsorted(sorted_ref, keys)
    idx = np.minimum(idx, len(sorted_ref) - 1)
    return sorted_ref[idx] == keys, idx


def _grading(alpha: float, profile: str, bulge: str, u_core: float = U_CORE):
    """Growth factor G(u) >= 1 of the graded target (tabulated: u (n,), G (n,)).

    The linear-interpolation error of S over a segment of length h is about
    h^2/8 |S''| = h^2/8 * 4D/W^2 * |f''(u)| (f(u) = (u^2 - 1) exp(-alpha u^2), lobes scaled
    by the balanced factor).  With g(u) = max_{v >= u} |f''(v)| (an envelope, so a
    segment whose nearest point is at u is covered over its whole length),
    G(u) = 1 for u <= u_core (the profile's core, edges sqrt(W w0)/k = W/k at full width)
    and max(1, sqrt(g(0) / g(u))) beyond: edges there may grow as long as their error
    stays below the largest error of the core (g(0) = max |f''|, 2 (1 + alpha) at the
    centre for the paper profile).  G is 1 up to u_core, then about 2 (alpha = 0.5: 2.1 at
    u = 2, 3.0 at 3, 7.4 at 4) and unbounded where S vanishes."""
    u = np.linspace(0.0, 24.0, 4801)
    ex = np.exp(-alpha * u * u)
    fpp = np.abs(2.0 * ex * ((1 + alpha) - (5 * alpha + 2 * alpha**2) * u * u + 2 * alpha**2 * u**4))
    scale = shape.balance_factor(alpha, bulge) if profile == "balanced" else 1.0
    fpp = np.where(u > 1.0, fpp * max(1.0, scale), fpp)
    g = np.maximum.accumulate(fpp[::-1])[::-1]
    g = np.maximum(g, 1e-300)
    gc = float(g[0])
    G = np.where(u <= u_core, 1.0, np.sqrt(gc / g))
    return u, np.maximum(G, 1.0)


class _Line:
    """A wrinkle's polyline with its attenuation, radius and closest-point queries (scan units)."""

    def __init__(self, w: Wrinkle3D):
        self.w = w
        p = np.asarray(w.points, dtype=np.float64)
        self.a = p[:-1]
        self.d = p[1:] - p[:-1]
        self.seglen = np.linalg.norm(self.d, axis=1)
        self.dir = self.d / self.seglen[:, None]
        self.cum = np.r_[0.0, np.cumsum(self.seglen)]
        self.L = float(self.cum[-1])
        self.d0, self.w0 = w.depth, w.width
        self.r_max = float(shape.influence_radius(self.w0, self.w0, w.alpha))
        self.r_min = self.w0 / 2.0
        spacing = max(self.r_min / 2.0, self.L / 20000.0)
        nseg = np.maximum(np.ceil(self.seglen / spacing).astype(np.int64), 1)
        sid = np.repeat(np.arange(len(self.seglen)), nseg)
        start = np.repeat(np.cumsum(nseg) - nseg, nseg)
        frac = (np.arange(len(sid)) - start) / nseg[sid]
        samples = self.a[sid] + frac[:, None] * self.d[sid]
        self.samples = np.vstack([samples, p[-1:]])
        self.sample_seg = np.r_[sid, len(self.seglen) - 1]
        self.tree = cKDTree(self.samples)
        self.lo = p.min(axis=0)
        self.hi = p.max(axis=0)
        self.grade_u, self.grade_G = _grading(w.alpha, w.profile, w.bulge)

    def W(self, lp):
        return shape.width_attenuation(lp, self.L, self.w0, self.w.A, self.w.B)

    def D(self, lp):
        return shape.depth_attenuation(lp, self.L, self.d0, self.w.A, self.w.B)

    def r(self, lp):
        return shape.influence_radius(self.W(lp), self.w0, self.w.alpha)

    def target(self, lp, l, k: float, floor: float, mode: str = DEFAULT_TARGET):
        """Local target edge length h at arc position ``lp`` and distance ``l`` (arrays);
        inf outside the influence region.  See docs/carving.md "Refinement target"."""
        W = self.W(lp)
        inside = l <= shape.influence_radius(W, self.w0, self.w.alpha)
        floor = FLOOR_LEVEL * floor  # stop at the halving level nearest the floor (docs)
        if mode == "width":
            h = np.maximum(floor, W / k)
        elif mode == "error":
            h = np.maximum(floor, np.sqrt(W * self.w0) / k)
        else:  # graded
            ok = W > 0
            with np.errstate(divide="ignore", invalid="ignore"):
                u = np.where(ok, 2.0 * l / np.where(ok, W, 1.0), np.inf)
            G = np.interp(np.minimum(u, self.grade_u[-1]), self.grade_u, self.grade_G)
            G[u >= self.grade_u[-1]] = np.inf
            with np.errstate(invalid="ignore"):
                h = np.where(ok, np.maximum(floor, np.sqrt(W * self.w0) / k * G), np.inf)
        return np.where(inside, h, np.inf)

    def segment_target(self, M: np.ndarray, e: np.ndarray, k: float, floor: float, mode: str = DEFAULT_TARGET):
        """Target h for segments with midpoints M (n, 3) and lengths e (n,): the minimum of
        :meth:`target` at the segment's nearest possible distance ``max(0, l(M) - e/2)`` and
        at l'(M) - e/2, l'(M), l'(M) + e/2 (conservative over the segment); inf if the
        segment cannot reach the region."""
        h = np.full(len(M), np.inf)
        if len(M) == 0:
            return h
        near = np.flatnonzero(self.near_box(M, self.r_max + e.max() / 2))
        if len(near) == 0:
            return h
        en = e[near]
        dist, lp, *_ = self.project(M[near], self.r_max + en.max() / 2)
        ok = np.isfinite(dist)
        near, dist, lp, en = near[ok], dist[ok], lp[ok], en[ok]
        l_eff = np.maximum(0.0, dist - en / 2)
        hh = np.minimum.reduce([self.target(lp + s * en / 2, l_eff, k, floor, mode) for s in (-1.0, 0.0, 1.0)])
        h[near] = hh
        return h

    def near_box(self, P: np.ndarray, margin: float) -> np.ndarray:
        """Mask of points inside the line's bounding box grown by ``margin``."""
        return np.all((P >= self.lo - margin) & (P <= self.hi + margin), axis=1)

    def project(self, P: np.ndarray, upper: float, nn: int = 2):
        """Closest points on the line for points within ``upper`` (others: dist = inf).

        P : (N, 3). Returns dist (N,), lp (N,), C (N, 3), seg (N,) int, t (N,) in [0, 1].
        ``nn``: nearest line samples whose segments (and their neighbours) are searched;
        1 is enough for the refinement targets, the displacement uses 2.
        """
        N = len(P)
        dist = np.full(N, np.inf)
        lp = np.zeros(N)
        C = np.zeros((N, 3))
        seg = np.zeros(N, np.int64)
        tt = np.zeros(N)
        if N == 0:
            return dist, lp, C, seg, tt
        k = min(nn, len(self.samples))
        dd, ii = self.tree.query(P, k=k, distance_upper_bound=upper + self.r_min)
        dd = dd.reshape(N, k)
        ii = ii.reshape(N, k)
        near = np.flatnonzero(np.isfinite(dd[:, 0]))
        if len(near) == 0:
            return dist, lp, C, seg, tt
        Pn = P[near]
        ii = ii[near]
        ii = np.where(ii >= len(self.samples), ii[:, :1], ii)
        s0 = self.sample_seg[ii]  # (n, k)
        nseg = len(self.seglen)
        cand = np.concatenate([s0 - 1, s0, s0 + 1], axis=1).clip(0, nseg - 1)  # (n, 3k)
        best_d2 = np.full(len(near), np.inf)
        best_s = np.zeros(len(near), np.int64)
        best_t = np.zeros(len(near))
        inv = 1.0 / self.seglen**2
        px, py, pz = Pn[:, 0], Pn[:, 1], Pn[:, 2]
        for j in range(cand.shape[1]):
            s_ = cand[:, j]
            a = self.a[s_]
            d = self.d[s_]
            rx, ry, rz = px - a[:, 0], py - a[:, 1], pz - a[:, 2]
            t = np.clip((rx * d[:, 0] + ry * d[:, 1] + rz * d[:, 2]) * inv[s_], 0.0, 1.0)
            ex, ey, ez = rx - t * d[:, 0], ry - t * d[:, 1], rz - t * d[:, 2]
            d2 = ex * ex + ey * ey + ez * ez
            b = d2 < best_d2
            best_d2[b] = d2[b]
            best_s[b] = s_[b]
            best_t[b] = t[b]
        dist[near] = np.sqrt(best_d2)
        C[near] = self.a[best_s] + best_t[:, None] * self.d[best_s]
        seg[near] = best_s
        tt[near] = best_t
        lp[near] = self.cum[best_s] + best_t * self.seglen[best_s] - self.L / 2.0
        dist[dist > upper] = np.inf
        return dist, lp, C, seg, tt

    def height(self, P: np.ndarray, N: np.ndarray):
        """Displacement S_i at points P (M,3) with unit normals N (M,3).

        Returns (S (M,), inside (M,) bool) -- S = 0 outside the influence region."""
        S = np.zeros(len(P))
        inside = np.zeros(len(P), bool)
        box = np.flatnonzero(self.near_box(P, self.r_max))
        if len(box) == 0:
            return S, inside
        dist = np.full(len(P), np.inf)
        lp = np.zeros(len(P))
        C = np.zeros((len(P), 3))
        seg = np.zeros(len(P), np.int64)
        t = np.zeros(len(P))
        dist[box], lp[box], C[box], seg[box], t[box] = self.project(P[box], self.r_max)
        inside = np.isfinite(dist)
        inside[inside] = dist[inside] <= self.r(lp[inside])
        if not inside.any():
            return S, inside
        ix = np.flatnonzero(inside)
        v = P[ix] - C[ix]
        n = N[ix]
        b = np.cross(self.dir[seg[ix]], n)  # t x n ; negative component = viewer's left
        proj = np.einsum("ij,ij->i", v, b)
        side = -np.sign(proj)
        cap = ((seg[ix] == 0) & (t[ix] <= 0.0)) | ((seg[ix] == len(self.seglen) - 1) & (t[ix] >= 1.0))
        if cap.any():
            vt = v[cap] - np.einsum("ij,ij->i", v[cap], n[cap])[:, None] * n[cap]
            nv = np.linalg.norm(vt, axis=1)
            bn = np.linalg.norm(b[cap], axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                frac = np.where((nv > 0) & (bn > 0), -proj[cap] / (nv * bn), 0.0)
            side[cap] = np.clip(frac, -1.0, 1.0)
        w = self.w
        S[ix] = shape.cross_section(dist[ix], self.W(lp[ix]), self.D(lp[ix]), w.alpha, w.bulge, w.profile, side)
        return S, inside


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------


@dataclass
class WrinkleStats:
    """Per-wrinkle statistics (mm, mm², mm³)."""

    id: str
    length_mm: float
    depth_mm: float
    width_mm: float
    alpha: float
    A: float
    B: float
    bulge: str
    profile: str
    region_area_mm2: float = 0.0
    vertices_moved: int = 0
    triangles_added: int = 0
    deepest_mm: float = 0.0          # deepest displacement achieved on the mesh inside the region
    deepest_pct_of_d0: float = 0.0
    net_volume_mm3: float = 0.0      # measured: sum over vertices of S_i * vertex area
    net_volume_analytic_mm3: float = 0.0  # shape.net_volume (ends' caps excluded)

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class CarveResult:
    """Carved mesh and statistics.

    vertices : (n', 3) float64 -- the input's vertices first (same order), new ones after
    faces    : (m', 3) int64 -- untouched input faces first (input order), new ones after
    """

    vertices: np.ndarray
    faces: np.ndarray
    wrinkles: list[WrinkleStats] = field(default_factory=list)
    triangles_in: int = 0
    triangles_out: int = 0
    vertices_added: int = 0
    refine_passes: int = 0
    work_faces: int = 0             # input faces copied into the local work set
    work_rings: int = 0
    region_share: float = 0.0       # share of the input surface area inside any region
    volume_change_mm3: float = 0.0  # measured net volume change of all wrinkles together
    max_displacement_mm: float = 0.0
    seconds: float = 0.0
    k: float = 8.0
    floor_mm: float = 0.02
    target: str = DEFAULT_TARGET

    @property
    def triangles_added(self) -> int:
        return self.triangles_out - self.triangles_in

    def to_json(self) -> dict:
        return {
            "triangles_in": self.triangles_in,
            "triangles_out": self.triangles_out,
            "triangles_added": self.triangles_added,
            "vertices_added": self.vertices_added,
            "refine_passes": self.refine_passes,
            "work_faces": self.work_faces,
            "work_rings": self.work_rings,
            "region_share": self.region_share,
            "volume_change_mm3": self.volume_change_mm3,
            "max_displacement_mm": self.max_displacement_mm,
            "seconds": self.seconds,
            "k": self.k,
            "floor_mm": self.floor_mm,
            "target": self.target,
            "wrinkles": [w.to_json() for w in self.wrinkles],
        }


# --------------------------------------------------------------------------------------
# Work set selection
# --------------------------------------------------------------------------------------


class _Incidence:
    """Vertex -> face incidence (CSR) of the input mesh."""

    def __init__(self, faces: np.ndarray, n: int):
        flat = faces.ravel()
        self.order = np.argsort(flat) // 3  # order within a vertex is irrelevant (faces_of uniques)
        self.count = np.bincount(flat, minlength=n)
        self.ptr = np.r_[0, np.cumsum(self.count)]

    def faces_of(self, verts: np.ndarray) -> np.ndarray:
        verts = np.asarray(verts, dtype=np.int64)
        lens = self.count[verts]
        tot = int(lens.sum())
        if tot == 0:
            return np.zeros(0, np.int64)
        starts = np.repeat(self.ptr[verts] - (np.cumsum(lens) - lens), lens)
        return np.unique(self.order[starts + np.arange(tot)])


def _select_work(V, F, lines, inc: _Incidence, rings: int, face_maxedge, big_thresh):
    """Input faces the regions may touch (plus ``rings`` rings of neighbours)."""
    sel = []
    big = np.flatnonzero(face_maxedge > big_thresh)
    # one pass over all vertices with the union of the lines' boxes, then per line on the subset
    gm = max(ln.r_max for ln in lines) + big_thresh
    lo = np.min([ln.lo for ln in lines], axis=0) - gm
    hi = np.max([ln.hi for ln in lines], axis=0) + gm
    cand = np.flatnonzero((V[:, 0] >= lo[0]) & (V[:, 0] <= hi[0]) & (V[:, 1] >= lo[1]) & (V[:, 1] <= hi[1])
                          & (V[:, 2] >= lo[2]) & (V[:, 2] <= hi[2]))
    Vc = V[cand]
    for ln in lines:
        margin = ln.r_max + big_thresh
        box = cand[ln.near_box(Vc, margin)]
        if len(box):
            dist = ln.project(V[box], margin)[0]
            cv = box[np.isfinite(dist)]
            if len(cv):
                sel.append(inc.faces_of(cv))
        if len(big):
            cen = V[F[big]].mean(axis=1)
            R = np.linalg.norm(V[F[big]] - cen[:, None], axis=2).max(axis=1)
            dist = ln.project(cen, ln.r_max + R.max())[0]
            hit = np.isfinite(dist) & (dist - R <= ln.r_max)
            sel.append(big[hit])
    if not sel:
        return np.zeros(0, np.int64)
    cur = np.unique(np.concatenate(sel))
    for _ in range(rings):
        grown = np.union1d(cur, inc.faces_of(np.unique(F[cur])))
        if len(grown) == len(cur):
            break
        cur = grown
    return cur


def _cell_edges(cells: np.ndarray):
    """Edge endpoint arrays (m, 4) of cells (m, 4); a triangle's 4th edge is (-1, -1)."""
    tri = cells[:, 3] < 0
    a = cells.copy()
    b = np.roll(cells, -1, axis=1)
    b[tri, 2] = cells[tri, 0]
    a[tri, 3] = -1
    b[tri, 3] = -1
    return a, b


class _Grow(Exception):
    pass


# --------------------------------------------------------------------------------------
# Refinement
# --------------------------------------------------------------------------------------


class _Refiner:
    """Adaptive refinement of the work cells (global vertex indices).

    State per cell (m rows): ``cells`` (m, 4) corners (-1 in column 3 for a triangle),
    ``K`` (m, 4) cached edge keys (-1 for a triangle's 4th edge), ``MID`` (m, 4) the
    hanging midpoint vertex on each edge (-1 if none), ``root``, ``is_orig``.
    """

    def __init__(self, V, N, cells, frozen_keys):
        # vertex store with spare capacity: appending never copies the input's vertices
        cap = len(V) + max(1024, 8 * len(cells))
        self._V = np.empty((cap, 3))
        self._N = np.empty((cap, 3))
        self._V[:len(V)] = V
        self._N[:len(V)] = N
        self.nv = len(V)
        self.cells = cells  # (m, 4) int64, -1 in col 3 for triangles
        ea, eb = _cell_edges(cells)
        self.K = np.where(ea >= 0, edge_key(ea, eb), -1)
        self.MID = np.full(cells.shape, -1, np.int64)
        self.root = np.arange(len(cells))  # work-set index of the input face a cell comes from
        self.is_orig = np.ones(len(cells), bool)  # an unrefined input face
        self.frozen = np.sort(frozen_keys)
        self.mid_keys = np.zeros(0, np.int64)
        self.mid_vert = np.zeros(0, np.int64)
        self.passes = 0

    def vertices(self):
        """Views (nv, 3) of the positions and normals so far."""
        return self._V[:self.nv], self._N[:self.nv]

    def _add(self, P, Nrm):
        n = len(P)
        if self.nv + n > len(self._V):
            cap = max(2 * len(self._V), self.nv + n)
            for name in ("_V", "_N"):
                buf = np.empty((cap, 3))
                buf[:self.nv] = getattr(self, name)[:self.nv]
                setattr(self, name, buf)
        ids = np.arange(self.nv, self.nv + n)
        self._V[self.nv:self.nv + n] = P
        self._N[self.nv:self.nv + n] = Nrm
        self.nv += n
        return ids

    def mark(self, idx, lines, k, floor, target=DEFAULT_TARGET):
        """Cells among ``idx`` with an emitted edge longer than the local target h(P).

        The emitted edges of a cell are its sides and, for a quad, the shorter diagonal
        (``emit`` splits a quad over it).  Each distinct side is evaluated once
        (:meth:`_Line.segment_target`: h at the segment's nearest possible point to the
        line, at both ends and the middle of its l' extent)."""
        if len(idx) == 0:
            return idx
        V, _ = self.vertices()
        Ki = self.K[idx]
        valid = Ki >= 0
        uk, inv = np.unique(Ki[valid], return_inverse=True)
        a = uk >> KEY_SHIFT
        b = uk & KEY_MASK
        M = 0.5 * (V[a] + V[b])
        e = np.linalg.norm(V[a] - V[b], axis=1)
        h = np.full(len(uk), np.inf)
        for ln in lines:
            np.minimum(h, ln.segment_target(M, e, k, floor, target), out=h)
        over = np.zeros(Ki.shape, bool)
        over[valid] = (e > h)[inv]
        split = over.any(axis=1)
        # quads whose sides meet the target: the emitted (shorter) diagonal must too
        q = np.flatnonzero(~split & (self.cells[idx, 3] >= 0))
        if len(q):
            c = self.cells[idx[q]]
            d02 = np.linalg.norm(V[c[:, 0]] - V[c[:, 2]], axis=1)
            d13 = np.linalg.norm(V[c[:, 1]] - V[c[:, 3]], axis=1)
            s = d02 <= d13
            dl = np.where(s, d02, d13)
            Md = np.where(s[:, None], V[c[:, 0]] + V[c[:, 2]], V[c[:, 1]] + V[c[:, 3]]) * 0.5
            hd = np.full(len(q), np.inf)
            for ln in lines:
                np.minimum(hd, ln.segment_target(Md, dl, k, floor, target), out=hd)
            split[q[dl > hd]] = True
        return idx[split]

    def refine_pass(self, marked):
        """Split the marked cells plus the closure (1-irregular, quality rule); returns the
        indices of the children (the only cells whose target test can change)."""
        cells, K, MID = self.cells, self.K, self.MID
        m = len(cells)
        is_marked = np.zeros(m, bool)
        is_marked[marked] = True
        cc_all = np.where(cells < 0, cells[:, :1], cells)
        nedges = np.where(cells[:, 3] < 0, 3, 4)
        E = np.unique(K[marked][K[marked] >= 0])
        E_new = E
        # closure: only cells with a corner on a newly split edge can change status
        while True:
            vm = np.zeros(self.nv, bool)
            vm[E_new >> KEY_SHIFT] = True
            vm[E_new & KEY_MASK] = True
            cand = np.flatnonzero(~is_marked & vm[cc_all].any(axis=1))
            if len(cand) == 0:
                break
            Kc, Mc = K[cand], MID[cand]
            validc = Kc >= 0
            in_E = _in_sorted(Kc, E)[0] & validc
            hm = Mc >= 0
            ea, eb = _cell_edges(cells[cand])
            mm = np.maximum(Mc, 0)
            nested = (_in_sorted(edge_key(ea, mm), E)[0] | _in_sorted(edge_key(mm, eb), E)[0]) & hm
            nsplit = (in_E | hm).sum(axis=1)
            force = nested.any(axis=1) | ((nsplit >= nedges[cand] - 1) & (nsplit > 0))
            f = cand[force]
            if len(f) == 0:
                break
            is_marked[f] = True
            Kf = K[f]
            Kf = np.unique(Kf[Kf >= 0])
            E_new = Kf[~_in_sorted(Kf, E)[0]]
            if len(E_new) == 0:
                break
            E = np.union1d(E, E_new)
        if len(self.frozen) and _in_sorted(E, self.frozen)[0].any():
            raise _Grow()
        marked = np.flatnonzero(is_marked)
        # midpoints: existing (hanging) or new
        found, _ = _in_sorted(E, self.mid_keys)
        new = E[~found]
        V, Nn = self.vertices()
        a = new >> KEY_SHIFT
        b = new & KEY_MASK
        ids = self._add(0.5 * (V[a] + V[b]), unit(Nn[a] + Nn[b]))
        mk = np.concatenate([self.mid_keys, new])
        mv = np.concatenate([self.mid_vert, ids])
        o = np.argsort(mk)  # keys are distinct
        self.mid_keys, self.mid_vert = mk[o], mv[o]
        # unsplit neighbours of the new midpoints get them as hanging midpoints
        if len(new):
            vm = np.zeros(self.nv, bool)
            vm[a] = True
            vm[b] = True
            nb = np.flatnonzero(~is_marked & vm[cc_all].any(axis=1))
            if len(nb):
                Kn = K[nb]
                hit, hi = _in_sorted(Kn, new)
                hit &= Kn >= 0
                r, cidx = np.nonzero(hit)
                MID[nb[r], cidx] = ids[hi[r, cidx]]
        # centroids
        c = cells[marked]
        tri = c[:, 3] < 0
        cc = cc_all[marked]
        V, Nn = self.vertices()
        cnt = np.where(tri, 3.0, 4.0)[:, None]
        pc = (V[cc].sum(axis=1) - np.where(tri[:, None], V[cc[:, 0]], 0.0)) / cnt
        nc = unit(Nn[cc].sum(axis=1) - np.where(tri[:, None], Nn[cc[:, 0]], 0.0))
        O = self._add(pc, nc)
        # children: corner i -> (c_i, m_i, O, m_{i-1})
        _, mi = _in_sorted(K[marked], self.mid_keys)
        Mv = self.mid_vert[mi]  # (n, 4); garbage in col 3 for triangles
        kids, kroot = [], []
        mroot = self.root[marked]
        t = np.flatnonzero(tri)
        if len(t):
            for i in range(3):
                kids.append(np.column_stack([c[t, i], Mv[t, i], O[t], Mv[t, (i - 1) % 3]]))
                kroot.append(mroot[t])
        q = np.flatnonzero(~tri)
        if len(q):
            for i in range(4):
                kids.append(np.column_stack([c[q, i], Mv[q, i], O[q], Mv[q, (i - 1) % 4]]))
                kroot.append(mroot[q])
        kids = np.concatenate(kids)
        kK = edge_key(kids, np.roll(kids, -1, axis=1))
        hit, hi = _in_sorted(kK, self.mid_keys)
        kM = np.where(hit, self.mid_vert[hi], -1)
        keep = np.flatnonzero(~is_marked)
        self.cells = np.concatenate([cells[keep], kids])
        self.K = np.concatenate([K[keep], kK])
        self.MID = np.concatenate([MID[keep], kM])
        self.root = np.concatenate([self.root[keep]] + kroot)
        self.is_orig = np.r_[self.is_orig[keep], np.zeros(len(kids), bool)]
        self.passes += 1
        # indices (in the new cell array) of the children, to test in the next pass
        return np.arange(len(keep), len(self.cells))

    def emit(self):
        """Close hanging midpoints with the case table; return (tris (t,3), cell_of_tri (t,))."""
        cells = self.cells
        m = len(cells)
        valid = self.K >= 0
        midv = np.where(valid, self.MID, -1)
        has_mid = midv >= 0
        poly = np.full((m, 8), -1, np.int64)
        poly[:, 0::2] = cells
        poly[:, 1::2] = midv
        order = np.argsort(poly < 0, axis=1, kind="stable")
        poly = np.take_along_axis(poly, order, axis=1)
        nv = (poly >= 0).sum(axis=1)
        ncorner = valid.sum(axis=1)
        nh = nv - ncorner
        out, owner = [], []
        V, Nn = self.vertices()
        # no hanging midpoint
        r = np.flatnonzero((nh == 0) & (ncorner == 3))
        out.append(poly[r, :3])
        owner.append(r)
        r = np.flatnonzero((nh == 0) & (ncorner == 4))
        if len(r):
            p = poly[r, :4]
            d02 = np.linalg.norm(V[p[:, 0]] - V[p[:, 2]], axis=1)
            d13 = np.linalg.norm(V[p[:, 1]] - V[p[:, 3]], axis=1)
            s = d02 <= d13
            t1 = np.where(s[:, None], p[:, [0, 1, 2]], p[:, [0, 1, 3]])
            t2 = np.where(s[:, None], p[:, [0, 2, 3]], p[:, [1, 2, 3]])
            out += [t1, t2]
            owner += [r, r]
        # one hanging midpoint: fan from it
        for n in range(4, 6):
            r = np.flatnonzero((nh == 1) & (nv == n))
            if len(r) == 0:
                continue
            p = poly[r, :n]
            ismid = p == np.max(np.where(has_mid[r], midv[r], -1), axis=1)[:, None]
            start = np.argmax(ismid, axis=1)
            rot = (start[:, None] + np.arange(n)) % n
            p = np.take_along_axis(p, rot, axis=1)
            if n == 5:
                # quad + midpoint (pentagon m, c1, c2, c3, c0): fan from the midpoint, or from
                # one of the two corners opposite it, whichever has the shorter longest
                # diagonal (fans from m's neighbours would hold a flat triangle)
                def dl(i, j):
                    return np.linalg.norm(V[p[:, i]] - V[p[:, j]], axis=1)
                opts = np.stack([np.maximum(dl(0, 2), dl(0, 3)), np.maximum(dl(2, 4), dl(2, 0)),
                                 np.maximum(dl(3, 0), dl(3, 1))], axis=1)
                s = np.array([0, 2, 3])[np.argmin(opts, axis=1)]
                p = np.take_along_axis(p, (s[:, None] + np.arange(5)) % 5, axis=1)
            for i in range(1, n - 1):
                out.append(p[:, [0, i, i + 1]])
                owner.append(r)
        # two or more: centroid fan
        for n in range(5, 9):
            r = np.flatnonzero((nh >= 2) & (nv == n))
            if len(r) == 0:
                continue
            p = poly[r, :n]
            c = cells[r]
            tri = c[:, 3] < 0
            cc = np.where(c < 0, c[:, :1], c)
            cnt = np.where(tri, 3.0, 4.0)[:, None]
            pc = (V[cc].sum(axis=1) - np.where(tri[:, None], V[cc[:, 0]], 0.0)) / cnt
            nc = unit(Nn[cc].sum(axis=1) - np.where(tri[:, None], Nn[cc[:, 0]], 0.0))
            O = self._add(pc, nc)
            V, Nn = self.vertices()
            for i in range(n):
                out.append(np.column_stack([O, p[:, i], p[:, (i + 1) % n]]))
                owner.append(r)
        tris = np.concatenate(out).astype(np.int64)
        own = np.concatenate(owner).astype(np.int64)
        return tris, own


# --------------------------------------------------------------------------------------
# Carving
# --------------------------------------------------------------------------------------


def carve(vertices: np.ndarray, faces: np.ndarray, wrinkles: list[Wrinkle3D], k: float = 8.0,
          floor_mm: float = 0.02, target: str = DEFAULT_TARGET) -> CarveResult:
    """Carve ``wrinkles`` into the mesh.

    vertices : (n, 3) float64 scan coordinates; faces : (m, 3) int64, consistently
    oriented (outward normals for a closed solid).  Refines until every emitted edge in a
    region is at most the local target h(P), never below ``floor_mm`` (mm on the face):
    ``target="graded"`` (default) h = sqrt(W(l') w0)/k for |u| = 2l/W <= 2, growing where
    the profile is flat (same sampling error as at |u| = 2); ``"width"`` h = W(l')/k
    everywhere in the region (method.md §4 literally); ``"error"`` h = sqrt(W(l') w0)/k
    everywhere.  See docs/carving.md.
    Returns a :class:`CarveResult`; a closed manifold input gives a closed manifold output.
    """
    t0 = time.perf_counter()
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise ValueError("vertices must be (n, 3) and faces (m, 3)")
    if len(F) and (F.min() < 0 or F.max() >= len(V)):
        raise ValueError("faces index outside the vertex array")
    if not k > 0:
        raise ValueError("k must be > 0")
    if target not in TARGETS:
        raise ValueError(f"target must be one of {TARGETS}")
    wrinkles = list(wrinkles)
    mpu = wrinkles[0].mm_per_unit if wrinkles else 1.0
    floor = float(floor_mm) / mpu
    lines = [_Line(w) for w in wrinkles]
    nV0, nF0 = len(V), len(F)
    stats = [WrinkleStats(w.id, ln.L * mpu, w.depth_mm, w.width_mm, w.alpha, w.A, w.B, w.bulge, w.profile)
             for w, ln in zip(wrinkles, lines)]
    res = CarveResult(V, F, stats, nF0, nF0, k=float(k), floor_mm=float(floor_mm), target=target)
    if not lines or nF0 == 0:
        res.vertices, res.faces = V.copy(), F.copy()
        res.seconds = time.perf_counter() - t0
        return res

    inc = _Incidence(F, nV0)
    # one pass over the whole mesh: longest edge (work-set selection) and total area
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    e3 = e2 - e1
    face_maxedge = np.sqrt(np.maximum(np.maximum(np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e2, e2)),
                                      np.einsum("ij,ij->i", e3, e3)))
    cx = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    cy = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    cz = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    total_area = 0.5 * float(np.sqrt(cx * cx + cy * cy + cz * cz).sum())
    del e1, e2, e3, cx, cy, cz
    big_thresh = float(np.partition(face_maxedge, int(0.99 * (nF0 - 1)))[int(0.99 * (nF0 - 1))]) \
        if nF0 > 100 else float(face_maxedge.max())

    rings = 2
    while True:
        work = _select_work(V, F, lines, inc, rings, face_maxedge, big_thresh)
        if len(work) == 0:
            res.seconds = time.perf_counter() - t0
            return res
        whole = len(work) == nF0
        # normals over the work set and its outer ring (exact for every work vertex)
        wv = np.unique(F[work])
        ring = inc.faces_of(wv)
        normals = vertex_normals(V, F[ring], nV0)
        # frozen edges: work edges shared with a face outside the work set
        frozen = np.zeros(0, np.int64)
        if not whole:
            outside = np.setdiff1d(ring, work, assume_unique=True)
            if len(outside):
                fo = F[outside]
                ko = np.unique(edge_key(fo, np.roll(fo, -1, axis=1)).ravel())
                fw = F[work]
                kw = edge_key(fw, np.roll(fw, -1, axis=1)).ravel()
                frozen = np.intersect1d(kw, ko)
        cells = np.full((len(work), 4), -1, np.int64)
        cells[:, :3] = F[work]
        ref = _Refiner(V, normals, cells, frozen)
        try:
            test = np.arange(len(work))
            for _ in range(64):
                marked = ref.mark(test, lines, k, floor, target)
                if len(marked) == 0:
                    break
                test = ref.refine_pass(marked)
            break
        except _Grow:
            if whole:
                raise
            rings = rings + 3 if rings < 8 else 10**9
            continue

    tris, own = ref.emit()
    Vall, Nall = ref.vertices()
    # untouched input faces stay as they are (same order); everything else is new
    one_tri = np.bincount(own, minlength=len(ref.cells)) == 1
    unchanged = ref.is_orig[own] & one_tri[own]
    changed_work = np.ones(len(work), bool)
    changed_work[ref.root[own[unchanged]]] = False
    keep_face = np.ones(nF0, bool)
    keep_face[work[changed_work]] = False
    new_tris = tris[~unchanged]
    F_out = np.concatenate([F[keep_face], new_tris])

    # displacement of every vertex of the work set
    work_verts = np.unique(np.concatenate([F[work].ravel(), new_tris.ravel()]))
    P = Vall[work_verts]
    Nw = Nall[work_verts]
    neg = np.zeros(len(P))
    pos = np.zeros(len(P))
    per = []
    for ln in lines:
        S, inside = ln.height(P, Nw)
        per.append((S, inside))
        neg = np.minimum(neg, np.minimum(S, 0.0))
        pos = np.maximum(pos, np.maximum(S, 0.0))
    disp = neg + pos
    V_out = Vall.copy()
    V_out[work_verts] = P + disp[:, None] * Nw

    # vertex areas (on the refined, undisplaced surface) for volumes and region areas
    loc = np.full(len(Vall), -1, np.int64)
    loc[work_verts] = np.arange(len(work_verts))
    vA = np.zeros(len(work_verts))
    outf = np.concatenate([F[work][~changed_work], new_tris])
    oarea = face_areas(Vall, outf)
    for j in range(3):
        vA += np.bincount(loc[outf[:, j]], oarea / 3.0, minlength=len(work_verts))

    # attribute each changed input face (and the triangles that replace it) to the nearest wrinkle
    changed_idx = np.flatnonzero(changed_work)
    rcen = V[F[work[changed_idx]]].mean(axis=1)
    best = np.zeros(len(rcen), np.int64)
    bd = np.full(len(rcen), np.inf)
    any_inside = np.zeros(len(P), bool)
    mpu3 = mpu ** 3
    for i, (ln, (S, inside), st) in enumerate(zip(lines, per, stats)):
        any_inside |= inside
        st.region_area_mm2 = float(vA[inside].sum() * mpu * mpu)
        st.vertices_moved = int(np.count_nonzero(inside & (S != 0)))
        if inside.any():
            st.deepest_mm = float(max(0.0, -disp[inside].min()) * mpu)
        st.deepest_pct_of_d0 = 100.0 * st.deepest_mm / st.depth_mm if st.depth_mm > 0 else 0.0
        st.net_volume_mm3 = float((S * vA).sum() * mpu3)
        st.net_volume_analytic_mm3 = shape.net_volume(ln.L, ln.d0, ln.w0, ln.w.alpha, ln.w.A, ln.w.B,
                                                      ln.w.profile, ln.w.bulge) * mpu3
        if len(rcen):
            d = ln.project(rcen, np.inf)[0] / ln.r_max
            b = d < bd
            best[b] = i
            bd[b] = d[b]
    owner_of_work = np.full(len(work), -1, np.int64)
    owner_of_work[changed_idx] = best
    new_owner = owner_of_work[ref.root[own[~unchanged]]]
    cn = np.bincount(new_owner, minlength=len(lines))
    co = np.bincount(best, minlength=len(lines))
    for i, st in enumerate(stats):
        st.triangles_added = int(cn[i] - co[i])

    res.vertices = V_out
    res.faces = F_out
    res.triangles_out = len(F_out)
    res.vertices_added = len(V_out) - nV0
    res.refine_passes = ref.passes
    res.work_faces = len(work)
    res.work_rings = rings
    res.region_share = float(vA[any_inside].sum() / total_area) if total_area > 0 else 0.0
    res.volume_change_mm3 = float((disp * vA).sum() * mpu3)
    res.max_displacement_mm = float(np.abs(disp).max() * mpu) if len(disp) else 0.0
    res.seconds = time.perf_counter() - t0
    return res


def carve_mesh(mesh, wrinkles, **kw):
    """Carve a trimesh; returns (new trimesh.Trimesh built with process=False, CarveResult)."""
    import trimesh

    res = carve(np.asarray(mesh.vertices), np.asarray(mesh.faces), wrinkles, **kw)
    return trimesh.Trimesh(res.vertices, res.faces, process=False), res


# --------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scan", help="input mesh in scan units (mm unless strokes3d.json gives mm_per_unit)")
    p.add_argument("strokes3d", help="strokes3d.json written by the projection stage")
    p.add_argument("out_mesh", help="carved mesh to write (PLY)")
    p.add_argument("--k", type=float, default=None, help="refine until edges are <= W(l')/k (config carving.k, 8)")
    p.add_argument("--floor-mm", type=float, default=None, help="never refine below this edge length (0.02 mm)")
    p.add_argument("--target", choices=list(TARGETS), default=None,
                   help="refinement target (config carving.target, graded): graded = sqrt(W w0)/k near the "
                        "line growing where |S| is flat; width = W(l')/k everywhere in the region (the "
                        "method's literal rule); error = sqrt(W w0)/k everywhere")
    p.add_argument("--json", dest="json_out", default=None, help="write per-wrinkle statistics here")
    p.add_argument("--config", default=None, help="configuration file (default config/config.yaml)")


def run(args) -> int:
    import trimesh

    from wrinkleproc.config import load_config
    from wrinkleproc.errors import WrinkleprocError
    from wrinkleproc.fileio import atomic_path, write_json

    scan = Path(args.scan)
    customer = scan.parent.name
    try:
        cfg = load_config(args.config)
        ccfg = cfg.get("carving", {}) or {}
        k = args.k if args.k is not None else float(ccfg.get("k", 8))
        floor = args.floor_mm if args.floor_mm is not None else float(ccfg.get("floor_mm", 0.02))
        target = args.target or str(ccfg.get("target", DEFAULT_TARGET))
        wrinkles = load_strokes3d(args.strokes3d, cfg.get("wrinkle_defaults", {}), customer=customer)
        if not scan.exists():
            raise InputError(Problem(customer, scan.name, "the scan file does not exist.",
                                     "check the path (or run the repair stage first).", "missing-file"))
        try:
            mesh = trimesh.load(str(scan), force="mesh", process=False)
        except Exception as exc:  # noqa: BLE001 - any reader failure is the file's fault
            raise InputError(Problem(customer, scan.name, f"cannot be read as a mesh ({exc}).",
                                     "export the scan again as PLY, OBJ or STL.", "bad-mesh")) from None
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise InputError(Problem(customer, scan.name, "contains no triangles.",
                                     "export the scan again as a triangle mesh.", "bad-mesh"))
        out, res = carve_mesh(mesh, wrinkles, k=k, floor_mm=floor, target=target)
        with atomic_path(args.out_mesh) as tmp:
            out.export(str(tmp), file_type="ply")
        if args.json_out:
            write_json(args.json_out, res.to_json())
    except WrinkleprocError as exc:
        for line in exc.reasons:
            print(line, file=sys.stderr)
        return 2
    print(f"carved {len(wrinkles)} wrinkle(s): {res.triangles_in} -> {res.triangles_out} triangles "
          f"in {res.seconds:.2f} s; wrote {args.out_mesh}")
    for w in res.wrinkles:
        print(f"  {w.id}: L={w.length_mm:.1f} mm, deepest {w.deepest_mm:.3f} mm ({w.deepest_pct_of_d0:.0f}% of d0), "
              f"net volume {w.net_volume_mm3:+.3f} mm3, +{w.triangles_added} triangles")
    return 0
