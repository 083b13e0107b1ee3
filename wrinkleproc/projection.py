"""Projection of the photo strokes onto the scan surface (method.md §6, paper §2.2.2).

Each stroke (pixels, drawing order) is resampled at ≤ ``projection.max_step_px`` (1 px),
one ray is cast per sample with the alignment's camera (through the camera centre for
perspective, along the view axis for the orthographic methods) and the first hit on a
front-facing triangle is kept.  Samples whose ray misses the scan, or whose hit jumps away
from its neighbour by more than ``projection.max_jump_mm`` (the stroke crossed a
silhouette), split the stroke; the longest connected run is kept and the rest is reported
as lost (a warning naming the wrinkle and the fraction).  A wrinkle that loses more than
``projection.max_fraction_lost`` (half) is rejected.  The kept 3D polyline is resampled by
arc length at ≤ W/``projection.samples_per_width`` (W/4).

Output (``strokes3d.json``, read by the carving stage)::

    {"units": "mm", "view_dir": [x, y, z],
     "wrinkles": [{"id", "points3d": [[x, y, z], ...], "depth_mm", "width_mm", "alpha",
                   "A", "B", "bulge", "profile", "fraction_lost", "length_mm",
                   "points2d": [[u, v], ...]}]}
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from wrinkleproc.config import section
from wrinkleproc.embree import intersector
from wrinkleproc.errors import InputError, Problem
from wrinkleproc.render import first_hits

PARAMS = ("depth_mm", "width_mm", "alpha", "A", "B", "bulge", "profile")

def projection_config(config: dict | None) -> dict:
    return section(config, "projection")


@dataclass
class ProjectionResult:
    """strokes3d   : the strokes3d.json document (dict)
    fraction_lost  : {wrinkle id: fraction of the stroke's length (px) not on the scan}
    length_mm      : {wrinkle id: 3D length of the kept polyline}
    warnings       : operator-facing warnings (Problem, severity "warning")
    kept2d         : {wrinkle id: (k, 2) px of the kept part, for the overlay}
    """

    strokes3d: dict
    fraction_lost: dict[str, float] = field(default_factory=dict)
    length_mm: dict[str, float] = field(default_factory=dict)
    warnings: list[Problem] = field(default_factory=list)
    kept2d: dict[str, np.ndarray] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"fraction_lost": self.fraction_lost, "length_mm": self.length_mm,
                "warnings": [w.to_json() for w in self.warnings]}


# --------------------------------------------------------------------------------------
# geometry


def resample_polyline(points: np.ndarray, max_step: float) -> np.ndarray:
    """(k, d) polyline -> (m, d): every segment split evenly so no step exceeds ``max_step``.

    Original vertices are kept; zero-length segments are dropped.
    """
    P = np.asarray(points, float)
    if len(P) < 2:
        return P.copy()
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 0])
    P = P[keep]
    if len(P) < 2:
        return P.copy()
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    n = np.maximum(1, np.ceil(seg / max_step - 1e-9)).astype(int)
    idx = np.repeat(np.arange(len(seg)), n)
    frac = np.concatenate([np.arange(k) / k for k in n])
    out = P[idx] + frac[:, None] * (P[idx + 1] - P[idx])
    return np.vstack([out, P[-1:]])


def resample_by_arclength(points: np.ndarray, max_step: float) -> np.ndarray:
    """(k, 3) polyline -> (m, 3) points evenly spaced by arc length at ≤ ``max_step``
    (first and last point kept)."""
    P = np.asarray(points, float)
    if len(P) < 2:
        return P.copy()
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    L = s[-1]
    if L <= 0:
        return P[:1].copy()
    m = int(np.ceil(L / max_step - 1e-9)) + 1
    t = np.linspace(0.0, L, max(m, 2))
    return np.column_stack([np.interp(t, s, P[:, j]) for j in range(P.shape[1])])


def polyline_length(points: np.ndarray) -> float:
    P = np.asarray(points, float)
    return float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum()) if len(P) > 1 else 0.0


def front_hits(mesh: trimesh.Trimesh, origins: np.ndarray, dirs: np.ndarray, *, max_hits: int = 8, rmi=None):
    """First hit of each ray on a front-facing triangle (face normal against the ray).

    Returns (face (n,) int64, -1 where none, points (n, 3) NaN where none).  Rays whose
    first hit is back-facing (inside of an open scan, an inner shell) are continued past
    it, up to ``max_hits`` surfaces.
    """
    rmi = rmi or intersector(mesh)
    n = len(origins)
    face = np.full(n, -1, dtype=np.int64)
    pts = np.full((n, 3), np.nan)
    todo = np.arange(n)
    org = np.asarray(origins, float).copy()
    d = np.asarray(dirs, float)
    eps = 1e-4 * float(mesh.scale if len(mesh.vertices) else 1.0)
    fn = mesh.face_normals
    for _ in range(max(1, int(max_hits))):
        if len(todo) == 0:
            break
        f, p, _t = first_hits(mesh, org[todo], d[todo], rmi)
        hit = f >= 0
        front = np.zeros(len(todo), bool)
        front[hit] = np.einsum("ij,ij->i", fn[f[hit]], d[todo][hit]) < 0
        face[todo[front]] = f[front]
        pts[todo[front]] = p[front]
        cont = hit & ~front
        org[todo[cont]] = p[cont] + eps * d[todo][cont]
        todo = todo[cont]
    return face, pts


def project_points(mesh: trimesh.Trimesh, alignment, pixels: np.ndarray, *, rmi=None, max_hits: int = 8):
    """(n, 2) photo pixels -> (face (n,), points (n, 3) NaN where the scan is not hit).

    Rays come from ``alignment.rays``; orthographic rays start in front of the whole mesh.
    """
    px = np.asarray(pixels, float).reshape(-1, 2)
    near = None
    if getattr(alignment, "orthographic", False):
        c = mesh.bounds.mean(axis=0)
        depth_c = float(c @ alignment.view_dir)
        depth_lm = float(np.mean(alignment.scan_points @ alignment.view_dir))
        near = (depth_lm - depth_c) + float(np.linalg.norm(mesh.extents)) + 1.0
    origins, dirs = alignment.rays(px, near=near) if near is not None else alignment.rays(px)
    return front_hits(mesh, origins, dirs, max_hits=max_hits, rmi=rmi)


def _runs(ok: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of the runs of True in a boolean array."""
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


# --------------------------------------------------------------------------------------
# public entry point


def wrinkle_parameters(wrinkle: dict, config: dict | None) -> dict:
    """The carving parameters of one stroke, defaults from config ``wrinkle_defaults``."""
    defaults = section(config, "wrinkle_defaults")
    return {k: (wrinkle[k] if wrinkle.get(k) is not None else defaults[k]) for k in PARAMS}


def project_strokes(mesh: trimesh.Trimesh, alignment, wrinkles: list[dict], *, customer: str = "",
                    config: dict | None = None) -> ProjectionResult:
    """Carry the photo strokes onto the scan.

    mesh : the scan in mm; alignment : AlignmentResult (project / rays / view_dir);
    wrinkles : strokes.json ``wrinkles`` (``id``, ``points`` [[x, y], ...] px, parameters).
    Returns ProjectionResult; raises InputError naming every wrinkle that loses more than
    ``projection.max_fraction_lost`` of its length, or when there are no strokes at all.
    """
    cfg = projection_config(config)
    rmi = intersector(mesh)
    w, h = alignment.image_size
    out, problems, warnings = [], [], []
    result = ProjectionResult(strokes3d={})
    if not wrinkles:
        raise InputError(Problem(customer, "strokes.json", "strokes.json holds no wrinkle strokes.",
                                 "draw the wrinkles on the annotation page and save", "no-strokes"))
    for i, wr in enumerate(wrinkles):
        wid = str(wr.get("id", f"wrinkle_{i + 1}"))
        params = wrinkle_parameters(wr, config)
        pts2 = np.asarray(wr.get("points", []), float)
        if pts2.ndim != 2 or pts2.shape[0] < 2 or pts2.shape[1] != 2 or not np.all(np.isfinite(pts2)):
            problems.append(Problem(customer, "strokes.json",
                                    f"wrinkle {wid} needs at least two finite [x, y] points.",
                                    "redraw that wrinkle on the annotation page", "bad-stroke"))
            continue
        dense = resample_polyline(pts2, float(cfg["max_step_px"]))
        if len(dense) < 2:
            problems.append(Problem(customer, "strokes.json", f"wrinkle {wid} has zero length.",
                                    "redraw that wrinkle on the annotation page", "bad-stroke"))
            continue
        inside = (dense[:, 0] >= -0.5) & (dense[:, 0] <= w - 0.5) & (dense[:, 1] >= -0.5) & (dense[:, 1] <= h - 0.5)
        face, p3 = project_points(mesh, alignment, dense, rmi=rmi, max_hits=int(cfg["max_hits"]))
        ok = (face >= 0) & inside
        # a jump between neighbouring samples means the stroke crossed a silhouette
        step = np.linalg.norm(np.diff(p3, axis=0), axis=1)
        jump = ~(step <= float(cfg["max_jump_mm"]))  # NaN counts as a jump
        seg_ok = ok[:-1] & ok[1:] & ~jump
        # runs of connected good segments, measured by their length in px
        seglen = np.linalg.norm(np.diff(dense, axis=0), axis=1)
        total = float(seglen.sum())
        best, best_len = None, 0.0
        for a, b in _runs(seg_ok):
            ln = float(seglen[a:b].sum())
            if ln > best_len:
                best, best_len = (a, b + 1), ln
        lost = 1.0 - best_len / total if total > 0 else 1.0
        result.fraction_lost[wid] = float(lost)
        if best is None or lost > float(cfg["max_fraction_lost"]):
            where = "misses the scan entirely" if best is None else f"loses {100 * lost:.0f}% of its length"
            problems.append(Problem(customer, "strokes.json",
                                    f"wrinkle {wid} {where} when projected onto the scan (outside the face or "
                                    f"across its silhouette); limit {100 * float(cfg['max_fraction_lost']):.0f}%.",
                                    "redraw that wrinkle on the face, or check the landmarks (alignment)",
                                    "stroke-off-scan"))
            continue
        if lost > float(cfg["warn_fraction_lost"]):
            warnings.append(Problem(customer, "strokes.json",
                                    f"wrinkle {wid}: {100 * lost:.0f}% of the stroke is not on the scan and "
                                    "was clipped.", "check the overlay; redraw the wrinkle if it matters",
                                    "stroke-clipped", "warning"))
        a, b = best
        kept3 = p3[a:b]
        width = float(params["width_mm"])
        if not width > 0:
            problems.append(Problem(customer, "strokes.json", f"wrinkle {wid}: width_mm must be > 0.",
                                    "set a positive width", "bad-width"))
            continue
        poly = resample_by_arclength(kept3, width / float(cfg["samples_per_width"]))
        length = polyline_length(poly)
        result.length_mm[wid] = length
        result.kept2d[wid] = dense[a:b]
        out.append({"id": wid, "points3d": poly.tolist(), **params, "fraction_lost": float(lost),
                    "length_mm": length, "points2d": alignment.project(poly).tolist()})
    if problems:
        raise InputError(problems)
    result.warnings = warnings
    result.strokes3d = {"units": "mm", "view_dir": alignment.view_dir.tolist(), "method": alignment.method,
                        "wrinkles": out}
    return result
