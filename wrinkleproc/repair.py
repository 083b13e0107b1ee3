"""Repair: turn a scan into one closed, outward-oriented solid with a flat base at the neck.

Order of stages (each step is in :func:`repair_mesh`):

1. diagnose the input (boundary loops, non-manifold edges, shells, self-intersections,
   orientation) for the report;
2. clean with pymeshlab (duplicates, null faces, non-manifold edges and vertices,
   coherent orientation);
3. remove debris (components much smaller than the main body);
4. find the neck (the largest boundary loop, or the lowest large loop along ``up``), close
   every other hole up to ``hole_max_mm`` across; larger holes reject the scan;
5. cap the neck with a fan and orient every shell outward by its signed volume
   (pymeshlab's re-orientation can leave a mesh inside-out; manifold3d accepts inside-out
   meshes with negative volume, so the sign is checked here);
6. hand the closed shells to manifold3d, union overlapping shells, trim the capped neck
   flat with ``trim_by_plane`` just above the rim;
7. cut out and refill self-intersecting patches (manifold3d does not test for them);
8. prove the result: manifold3d status NoError, positive volume, one shell.

Repair runs BEFORE carving in the pipeline: carving keeps a closed mesh closed, so the
wrinkles are never exposed to hole filling or cleaning. Running repair after carving is
also safe (a test proves the groove survives): a carved closed solid passes through
cleaning untouched.

Core functions work on vertices (n, 3) float64 and faces (m, 3) int64 in millimetres.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import manifold3d as m3
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from wrinkleproc import meshio, meshlab
from wrinkleproc.budget import Budget, budget_seconds
from wrinkleproc.config import load_config, section
from wrinkleproc.fileio import write_json
from wrinkleproc.meshops import (boundary_cycles, boundary_loops, directed_edge_counts, duplicate_face_count,
                                 edge_counts, edge_key, edges_of, face_areas, face_components, face_normals,
                                 from_manifold, loops_geometry, prove, signed_volumes, surface_area, to_manifold)
from wrinkleproc.errors import MeshRejected, Problem, WrinkleprocError

def _settings(settings: dict | None) -> dict:
    """Repair settings: ``print.repair`` of config/config.yaml (every default is there,
    documented in config/README.md) with ``settings`` merged over it."""
    return {**section(None, "print.repair"), **(settings or {})}


# --------------------------------------------------------------------------- geometry


_SI_PAIR_BUDGET = 2_000_000
#: pymeshlab's uniform grid is left at most this many cells per face covered by face
#: bounding boxes; the largest faces beyond are tested by :func:`_special_crossings`
#: (each is tested against every face in every cell it covers)
_GRID_CELLS_PER_FACE = 16
#: faces longer than this many grid cells are tested without pymeshlab
_LONG_FACE = 8.0
#: brute-force bounding-box tests allowed per exact test (≈ 0.5 s)
_BOX_TESTS = 50_000_000


def self_intersecting_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mask (m,) of faces that cross a non-adjacent face, verified in float64.

    pymeshlab finds the candidates (it computes in float32 and flags near-coplanar
    neighbours of finely subdivided regions: 2,284 false hits on a 1M-triangle subdivision
    of a clean head); pymeshlab flags both faces of a crossing pair, so each candidate is
    re-tested exactly against the non-adjacent candidates near it with edge–triangle tests
    (Möller–Trumbore). Touching or coplanar contacts do not count. When the candidate
    neighbourhoods exceed ``_SI_PAIR_BUDGET`` pairs, the pymeshlab candidates are returned
    unverified.

    pymeshlab's test uses a uniform grid over the bounding box: a few faces far away
    (stray data 10⁶ sizes off) or spanning the whole mesh make it quadratic (8.7 s for 18k
    triangles with far debris; minutes at 100k).  Those faces (outside a robust box around
    the face centres, or the largest faces when together they cover too many grid cells)
    are left out of pymeshlab's test and checked exactly against every face near them
    (:func:`_special_crossings`)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    out = np.zeros(len(f), dtype=bool)
    if len(f) == 0:
        return out
    special = _grid_unfriendly(v, f)
    core = np.flatnonzero(~special)
    if len(core):
        sv, sf = _subset(v, f, ~special)
        cand = core[np.flatnonzero(meshlab.self_intersecting_faces(sv, sf))]
        out |= _verify_candidates(v, f, cand)
    if special.any():
        out |= _special_crossings(v, f, special)
    return out


def _grid_unfriendly(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Mask (m,) of faces that would make a uniform grid over the bounding box degenerate:
    a corner outside the robust box of the face centres (median ± twice the largest
    interquartile range, which holds a whole head and leaves stray far-away data out),
    or, when the faces' bounding boxes cover more than ``_GRID_CELLS_PER_FACE`` cells per
    face of a grid with one cell per face over that box, the largest faces until the rest
    do not; and faces longer than ``_LONG_FACE`` grid cells (the slivers of a planar cut:
    849 of them on a relief's back made pymeshlab take 1.9 of its 2.2 s)."""
    tri = v[f]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    c = tri.mean(axis=1)
    q1, med, q3 = np.quantile(c, [0.25, 0.5, 0.75], axis=0)
    half = 2.0 * float((q3 - q1).max()) + 1e-300  # the middle half of the faces, grown 4x: outliers stay out
    box_lo, box_hi = np.maximum(med - half, lo.min(axis=0)), np.minimum(med + half, hi.max(axis=0))
    outside = (lo < box_lo).any(axis=1) | (hi > box_hi).any(axis=1)
    if ((hi.max(axis=0) - lo.min(axis=0)) <= 4.0 * (box_hi - box_lo)).all():
        outside[:] = False  # nothing stretches the grid: the central box is most of the bounding box
        box_lo, box_hi = lo.min(axis=0), hi.max(axis=0)
    ext = np.maximum(box_hi - box_lo, 1e-3 * float((box_hi - box_lo).max()) + 1e-300)
    cell = float(np.prod(ext) / len(f)) ** (1.0 / 3.0)
    cells = np.where(outside, 0.0, np.prod(np.floor((hi - lo) / cell) + 1.0, axis=1))
    big = np.zeros(len(f), dtype=bool)
    if cells.sum() > _GRID_CELLS_PER_FACE * len(f):
        # the largest faces go, until the rest cover at most that many cells in all
        order = np.argsort(-cells)
        rest = cells.sum() - np.cumsum(cells[order])
        big[order[: int(np.searchsorted(-rest, -_GRID_CELLS_PER_FACE * len(f))) + 1]] = True
    # slivers of planar cuts (flat bases and backs cut by manifold3d) share cells with each other
    long_ = np.linalg.norm(hi - lo, axis=1) > _LONG_FACE * cell
    return outside | big | long_


def _verify_candidates(v: np.ndarray, f: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """Mask (m,) of the candidate faces that really cross another candidate (float64)."""
    out = np.zeros(len(f), dtype=bool)
    if len(cand) == 0:
        return out
    # pymeshlab flags both faces of every crossing pair, so the partners of a true crossing
    # are candidates too: only candidate-candidate pairs need testing
    if len(cand) ** 2 // 2 <= _BOX_TESTS:
        a, b = _box_pairs(v, f, cand, cand)
    else:
        tri = v[f[cand]]
        centre = tri.mean(axis=1)
        rad = np.linalg.norm(tri - centre[:, None, :], axis=2).max(axis=1)
        tree = cKDTree(centre)
        radius = rad + float(rad.max())
        n_pairs = int(tree.query_ball_point(centre, radius, return_length=True).sum())
        if n_pairs > _SI_PAIR_BUDGET:
            out[cand] = True  # unverifiable within budget: trust pymeshlab
            return out
        lists = tree.query_ball_point(centre, radius)
        lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
        a = np.repeat(np.arange(len(cand)), lens)
        b = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
        keep = a < b  # each unordered pair once, no self pairs
        a, b = cand[a[keep]], cand[b[keep]]
    hit_a, hit_b = _crossing_pairs(v, f, a, b)
    out[hit_a] = True
    out[hit_b] = True
    return out


def _box_pairs(v: np.ndarray, f: np.ndarray, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All pairs (a in A, b in B, a != b, each unordered pair once) whose bounding boxes
    overlap, by brute force in chunks of ``_BOX_TESTS // 20`` box tests."""
    ta, tb = v[f[A]], v[f[B]]  # only the faces asked about (not the whole mesh)
    lo_a, hi_a, lo_b, hi_b = ta.min(axis=1), ta.max(axis=1), tb.min(axis=1), tb.max(axis=1)
    in_a = np.zeros(len(f), dtype=bool)
    in_a[A] = True
    step = max(1, (_BOX_TESTS // 20) // max(len(B), 1))
    pa, pb = [], []
    for i in range(0, len(A), step):  # |A| / step chunks, each a vectorised (step, |B|) test
        ai = A[i:i + step]
        la, ha = lo_a[i:i + step], hi_a[i:i + step]
        ok = np.ones((len(ai), len(B)), dtype=bool)
        for k in range(3):
            ok &= (la[:, k][:, None] <= hi_b[:, k][None, :]) & (lo_b[:, k][None, :] <= ha[:, k][:, None])
        r, c = np.nonzero(ok)
        x, y = ai[r], B[c]
        keep = (x != y) & ~(in_a[y] & (y < x))  # a pair inside A once
        pa.append(x[keep])
        pb.append(y[keep])
    return np.concatenate(pa), np.concatenate(pb)


def _crossing_pairs(v: np.ndarray, f: np.ndarray, a: np.ndarray, b: np.ndarray,
                    chunk: int = 2_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Of the face pairs (a[i], b[i]), those that cross: overlapping bounding boxes, no
    shared vertex, each straddling the other's plane, an edge of one piercing the other's
    interior (float64).  Cheap rejections first; the edge tests run on the few left."""
    ha, hb = [], []
    for i in range(0, len(a), chunk):  # chunks bound the memory
        pa, pb = a[i:i + chunk], b[i:i + chunk]
        ta, tb = v[f[pa]], v[f[pb]]
        keep = ((ta.min(axis=1) <= tb.max(axis=1)) & (tb.min(axis=1) <= ta.max(axis=1))).all(axis=1)
        pa, pb, ta, tb = pa[keep], pb[keep], ta[keep], tb[keep]
        fa, fb = f[pa], f[pb]
        shared = np.zeros(len(pa), dtype=bool)
        for x in range(3):
            for y in range(3):
                shared |= fa[:, x] == fb[:, y]
        pa, pb, ta, tb = pa[~shared], pb[~shared], ta[~shared], tb[~shared]
        keep = _straddles(ta, tb) & _straddles(tb, ta)
        pa, pb, ta, tb = pa[keep], pb[keep], ta[keep], tb[keep]
        if len(pa) == 0:
            continue
        hit = _edges_cross(ta, tb) | _edges_cross(tb, ta)
        ha.append(pa[hit])
        hb.append(pb[hit])
    if not ha:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(ha), np.concatenate(hb)


def _straddles(t1: np.ndarray, t2: np.ndarray) -> np.ndarray:
    """(p,) bool: do the corners of t2[i] lie on both sides of (or on) t1[i]'s plane?"""
    n = np.cross(t1[:, 1] - t1[:, 0], t1[:, 2] - t1[:, 0])
    d = np.einsum("pkj,pj->pk", t2 - t1[:, :1, :], n)
    return (d.min(axis=1) <= 0) & (d.max(axis=1) >= 0)


def _special_crossings(v: np.ndarray, f: np.ndarray, special: np.ndarray) -> np.ndarray:
    """Mask (m,) of faces crossing one of the ``special`` faces (far away, huge or long),
    found without a grid.

    When few enough, every special face's bounding box is tested against every face's.
    Otherwise special faces sharing a plane (the flat base or back that manifold3d's
    ``trim_by_plane`` triangulates into long slivers) are tested only against the faces
    reaching that plane: a face crossing a triangle has a point within the plane band of
    that triangle's corners.  The remaining special faces are tested against the ordinary
    faces (bounding radius up to R, the 99.9th percentile) found by a KD-tree within their
    radius + R, and against the few longer ones and each other by bounding boxes.  Beyond
    ``_SI_PAIR_BUDGET`` × 10 pairs or ``_BOX_TESTS`` box tests those special faces are
    reported as intersecting, unverified, rather than spend minutes (repair then cuts
    them out and refills the hole)."""
    out = np.zeros(len(f), dtype=bool)
    S = np.flatnonzero(special)
    everything = np.arange(len(f))
    if len(S) * len(f) <= _BOX_TESTS:  # few enough: every box against every box, vectorised
        ha, hb = _crossing_pairs(v, f, *_box_pairs(v, f, S, everything))
        out[ha] = True
        out[hb] = True
        return out
    a_parts, b_parts = [], []
    rest = []
    for group, n0, d0 in _plane_groups(v, f, S):
        if n0 is None:
            rest.append(group)
            continue
        band = float(np.abs(v[f[group]].reshape(-1, 3) @ n0 - d0).max()) + 1e-9 * float(np.ptp(v, axis=0).max())
        h = v @ n0 - d0
        hf = h[f]
        reach = (hf.min(axis=1) <= band) & (hf.max(axis=1) >= -band)
        reach[group] = False  # faces of one plane do not cross each other (coplanar contact does not count)
        near = np.flatnonzero(reach)
        if len(group) * len(near) > _BOX_TESTS:
            rest.append(group)
            continue
        pa, pb = _box_pairs(v, f, group, near)
        a_parts.append(pa)
        b_parts.append(pb)
    R_ = np.concatenate(rest) if rest else np.zeros(0, dtype=np.int64)
    if len(R_) and len(R_) * len(f) <= _BOX_TESTS:
        pa, pb = _box_pairs(v, f, R_, everything)
        a_parts.append(pa)
        b_parts.append(pb)
    elif len(R_):
        got = _kd_pairs(v, f, R_, special)
        if got is None:
            out[R_] = True
        else:
            a_parts.append(got[0])
            b_parts.append(got[1])
    if a_parts:
        ha, hb = _crossing_pairs(v, f, np.concatenate(a_parts), np.concatenate(b_parts))
        out[ha] = True
        out[hb] = True
    return out


def _plane_groups(v: np.ndarray, f: np.ndarray, S: np.ndarray, min_faces: int = 8):
    """Special faces grouped by their plane (normal to 1e-5, offset to 1e-6 of the size):
    yields (faces, unit normal, offset) for planes holding at least ``min_faces`` faces,
    then (the other faces, None, None) as one group."""
    tri = v[f[S]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nn = np.linalg.norm(n, axis=1)
    ok = nn > 0
    n = np.divide(n, nn[:, None], out=np.zeros_like(n), where=ok[:, None])
    d = np.einsum("ij,ij->i", n, tri[:, 0])
    scale = float(np.ptp(v, axis=0).max()) or 1.0
    key = np.column_stack([np.round(n * 1e5), np.round(d / (1e-6 * scale))]).astype(np.int64)
    _, lab, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    lab = lab.reshape(-1)
    planar = ok & (cnt[lab] >= min_faces)
    for g in _split_by(lab[planar], np.flatnonzero(planar)):
        yield S[g], _unit_vec(n[g].mean(axis=0)), float(np.median(d[g]))
    other = np.flatnonzero(~planar)
    if len(other):
        yield S[other], None, None


def _split_by(labels: np.ndarray, idx: np.ndarray) -> list[np.ndarray]:
    if len(idx) == 0:
        return []
    o = np.argsort(labels, kind="stable")
    cut = np.flatnonzero(np.diff(labels[o])) + 1
    return np.split(idx[o], cut)


def _kd_pairs(v: np.ndarray, f: np.ndarray, S: np.ndarray, special: np.ndarray):
    """Candidate pairs of special faces ``S`` with all faces by a KD-tree of the ordinary
    faces' centres (and bounding boxes for the long ones), or None beyond the budget."""
    C = np.flatnonzero(~special)
    tri = v[f]
    centre = tri.mean(axis=1)
    rad = np.linalg.norm(tri - centre[:, None, :], axis=2).max(axis=1)
    R = float(np.quantile(rad[C], 0.999)) if len(C) else 0.0
    short, long_ = C[rad[C] <= R], C[rad[C] > R]
    a_parts, b_parts = [], []
    if len(short):
        tree = cKDTree(centre[short])
        lens = tree.query_ball_point(centre[S], rad[S] + R, return_length=True)
        if int(lens.sum()) > 10 * _SI_PAIR_BUDGET:
            return None
        if lens.sum():
            lists = tree.query_ball_point(centre[S], rad[S] + R)
            a_parts.append(np.repeat(S, lens))
            b_parts.append(short[np.concatenate([np.asarray(x, dtype=np.int64) for x in lists if len(x)])])
    B = np.concatenate([np.flatnonzero(special), long_])
    if len(S) * len(B) > _BOX_TESTS:
        return None
    pa, pb = _box_pairs(v, f, S, B)
    return np.concatenate(a_parts + [pa]), np.concatenate(b_parts + [pb])


def _edges_cross(t1: np.ndarray, t2: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """(p,) bool: does an edge of triangle t1[i] (p, 3, 3) pierce the interior of t2[i]?"""
    hit = np.zeros(len(t1), dtype=bool)
    a, b, c = t2[:, 0], t2[:, 1], t2[:, 2]
    e1, e2 = b - a, c - a
    for k in range(3):  # the three edges
        p0, p1 = t1[:, k], t1[:, (k + 1) % 3]
        d = p1 - p0
        h = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, h)
        scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * np.linalg.norm(d, axis=1)
        ok = np.abs(det) > 1e-12 * scale
        inv = np.divide(1.0, det, out=np.zeros_like(det), where=ok)
        sv = p0 - a
        u = inv * np.einsum("ij,ij->i", sv, h)
        q = np.cross(sv, e1)
        w = inv * np.einsum("ij,ij->i", d, q)
        t = inv * np.einsum("ij,ij->i", e2, q)
        hit |= ok & (u > tol) & (w > tol) & (u + w < 1 - tol) & (t > tol) & (t < 1 - tol)
    return hit


def diagnose(vertices: np.ndarray, faces: np.ndarray, *, self_intersections: bool = True) -> dict:
    """What is wrong with a mesh, as plain numbers for the report.

    Keys: vertices, faces, boundary_edges, boundary_loops, non_manifold_edges, shells,
    duplicate_faces, degenerate_faces, winding_consistent, watertight, signed_volume
    (None unless watertight), self_intersecting_faces (None when not computed).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    out: dict = {"vertices": int(len(vertices)), "faces": int(len(faces))}
    if len(faces) == 0:
        out.update(boundary_edges=0, boundary_loops=0, non_manifold_edges=0, shells=0, duplicate_faces=0,
                   degenerate_faces=0, winding_consistent=True, watertight=False, signed_volume=None,
                   self_intersecting_faces=0)
        return out
    ec = edge_counts(faces)
    counts = ec[1]
    dcounts, _ = directed_edge_counts(faces)
    area2 = 2.0 * face_areas(vertices, faces)
    scale = float(np.ptp(vertices, axis=0).max()) or 1.0
    watertight = bool((counts == 2).all())
    out.update(
        boundary_edges=int((counts == 1).sum()),
        boundary_loops=len(boundary_loops(faces, ec)),
        non_manifold_edges=int((counts > 2).sum()),
        shells=int(face_components(faces, len(vertices)).max() + 1),
        duplicate_faces=duplicate_face_count(faces),
        degenerate_faces=int((area2 <= 1e-12 * scale * scale).sum()),
        winding_consistent=bool((dcounts == 1).all()),
        watertight=watertight,
        signed_volume=float(signed_volumes(vertices, faces)[0]) if watertight else None,
        self_intersecting_faces=int(self_intersecting_faces(vertices, faces).sum()) if self_intersections else None,
    )
    return out


# --------------------------------------------------------------------------- report


@dataclass
class RepairReport:
    """What repair found and did. ``before``/``after`` are :func:`diagnose` dicts;
    ``proof`` is manifold3d's verdict on the output; ``actions`` in order of execution;
    ``kept`` is the comparison with the input (:class:`Kept`); ``relief`` the back
    surface of a relief (``base: relief``)."""

    customer: str
    file: str
    before: dict
    after: dict = field(default_factory=dict)
    proof: dict = field(default_factory=dict)
    actions: list[str] = field(default_factory=list)
    neck: dict | None = None
    holes_closed: int = 0
    debris_removed: int = 0
    shells_flipped: int = 0
    self_intersections_removed: int = 0
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0
    kept: dict = field(default_factory=dict)
    relief: dict | None = None

    def to_json(self) -> dict:
        d = asdict(self)
        for key in ("neck", "relief"):
            if d[key] is not None:
                d[key] = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in d[key].items()}
        return d


def _reject(customer: str, file: str, message: str, fix: str, code: str) -> MeshRejected:
    return MeshRejected(Problem(customer, file, message, fix, code))


# --------------------------------------------------------------------------- never less than given


@dataclass
class Kept:
    """How much of its input a repair result keeps (:func:`compare_to_input`).

    area, vertices : share of the input's surface (area-weighted samples, duplicate faces
                     once) and of its vertices lying within ``tolerance`` of the result or
                     inside it (enclosed inner shells such as eyeballs are not lost)
    bbox           : smallest ratio of the result's extent to the extent of the input's main
                     part (largest area; central 98 % of it) over its main axes (those
                     > 5 % of the largest): removed debris and stray shells do not count
    hausdorff      : largest distance from an input sample to the result (one-sided,
                     scan units); ``hausdorff_p99`` the 99th percentile
    tolerance      : the distance that counts as kept, ``keep_tol_frac`` × the diagonal of
                     the input's main part (relative, so it holds in any units)
    """

    area: float
    vertices: float
    bbox: float
    hausdorff: float
    hausdorff_p99: float
    tolerance: float
    samples: int

    def to_json(self) -> dict:
        return asdict(self)

    def shortfalls(self, s: dict) -> list[str]:
        """What falls short of the configured shares, in words (empty: the result keeps enough)."""
        out = []
        if self.area < s["min_area_kept"]:
            out.append(f"{100 * self.area:.0f} % of the scan's surface (at least {100 * s['min_area_kept']:.0f} % required)")
        if self.vertices < s["min_vertices_kept"]:
            out.append(f"{100 * self.vertices:.0f} % of its points (at least {100 * s['min_vertices_kept']:.0f} %)")
        if self.bbox < s["min_bbox_kept"]:
            out.append(f"{100 * self.bbox:.0f} % of its size along one axis (at least {100 * s['min_bbox_kept']:.0f} %)")
        return out


def compare_to_input(v_in: np.ndarray, f_in: np.ndarray, v_out: np.ndarray, f_out: np.ndarray, *,
                     tol_frac: float = 0.005, samples: int = 20_000, keep_side: list | None = None,
                     seed: int = 0) -> Kept:
    """Compare a repair result with its input: how much of the input's surface, vertices and
    size the result keeps, and the one-sided Hausdorff distance input → result.

    The input is sampled (``samples`` area-weighted points — a face's weight capped at 10×
    the 99th-percentile face area, duplicate faces counted once — plus up to ``samples`` of
    its vertices); the result is covered by a point cloud (its
    vertices and random points on faces larger than (tolerance/2)²) and a KD-tree gives
    each input sample's distance to it (an upper bound of the distance to the surface, by
    at most the cloud spacing); samples farther away count as kept when they lie inside
    the result (embree ray test), since a solid that encloses them has lost nothing
    visible.  The result must be a closed solid.  ``keep_side`` = [(normal (3,), offset), ...] restricts the
    comparison to the input on the kept side (p·normal ≥ offset) of deliberate planar cuts
    (the neck's flat base, a relief's back).  pymeshlab's Hausdorff filter is not used: it
    took 80 s on a 1.3M-triangle sphere with half its surface missing (its grid search
    widens around every far sample), exactly the case this must catch.
    """
    v_in = np.asarray(v_in, dtype=np.float64)
    fi = _unique_faces(np.asarray(f_in, dtype=np.int64))
    area = face_areas(v_in, fi)
    good = np.isfinite(area) & (area > 0)
    if not good.any() or len(f_out) == 0:
        lost = 0.0 if good.any() else 1.0
        return Kept(lost, lost, lost, float("inf") if good.any() else 0.0, 0.0, 0.0, 0)
    rng = np.random.default_rng(seed)
    idx = np.flatnonzero(good)
    # area-weighted, each face's weight capped at 10x the 99th percentile face: stray
    # triangles spanning 10^5 mm (which repair removes) would otherwise be "the surface"
    cap = 10.0 * float(np.quantile(area[idx], 0.99))
    w = np.minimum(area[idx], cap)
    pick = idx[rng.choice(len(idx), size=samples, p=w / w.sum())]
    r1, r2 = rng.random((2, samples))
    over = r1 + r2 > 1
    r1[over], r2[over] = 1 - r1[over], 1 - r2[over]
    tri = v_in[fi[pick]]
    pts = tri[:, 0] + r1[:, None] * (tri[:, 1] - tri[:, 0]) + r2[:, None] * (tri[:, 2] - tri[:, 0])
    verts = v_in[np.unique(fi[good])]
    if len(verts) > samples:
        verts = verts[rng.choice(len(verts), samples, replace=False)]
    # the size to keep is the main part's (largest area): debris and stray shells that repair
    # removes on purpose do not count towards it, a piece of the main part does
    # (parts as joined by ordinary faces: a huge stray triangle does not make far junk "main")
    ordinary = good & (area <= cap)
    lab = np.full(len(fi), -1, dtype=np.int64)
    lab[ordinary] = face_components(fi[ordinary], len(v_in))
    main_label = int(np.argmax(np.bincount(lab[ordinary], weights=area[ordinary]))) if ordinary.any() else -1
    in_main = lab[pick] == main_label
    for normal, offset in keep_side or []:
        n = np.asarray(normal, dtype=np.float64)
        side = pts @ n >= offset
        pts, in_main = pts[side], in_main[side]
        verts = verts[verts @ n >= offset]
    if len(pts) == 0:
        return Kept(1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0)
    lo, hi = np.quantile(pts[in_main] if in_main.sum() >= 10 else pts, [0.01, 0.99], axis=0)
    ext_in = hi - lo
    tol = tol_frac * float(np.linalg.norm(ext_in))
    v_out = np.asarray(v_out, dtype=np.float64)
    tree = cKDTree(_surface_cloud(v_out, np.asarray(f_out, dtype=np.int64), tol / 2, rng))
    d_pts = tree.query(pts)[0]
    d_v = tree.query(verts)[0] if len(verts) else np.zeros(0)
    # input inside the result is kept too (eyeballs, inner shells, a second layer: the
    # union encloses them); a fragment does not enclose what it lost
    out_mesh = trimesh.Trimesh(v_out, f_out, process=False)
    kept_p = d_pts <= tol
    kept_v = d_v <= tol
    if (~kept_p).any():
        kept_p[~kept_p] = out_mesh.contains(pts[~kept_p])
    if (~kept_v).any():
        kept_v[~kept_v] = out_mesh.contains(verts[~kept_v])
    ext_out = np.ptp(v_out, axis=0)
    main = ext_in > 0.05 * ext_in.max()
    bbox = float(np.min(np.minimum(ext_out[main] / ext_in[main], 1.0))) if main.any() else 1.0
    return Kept(area=float(kept_p.mean()), vertices=float(kept_v.mean()) if len(kept_v) else 1.0,
                bbox=bbox, hausdorff=float(d_pts.max()), hausdorff_p99=float(np.quantile(d_pts, 0.99)),
                tolerance=tol, samples=int(len(pts)))


def _unique_faces(f: np.ndarray) -> np.ndarray:
    """Faces with duplicates (same vertex set, any winding) removed."""
    if len(f) < 2:
        return f
    srt = np.sort(f, axis=1)
    order = np.lexsort((srt[:, 2], srt[:, 1], srt[:, 0]))
    s = srt[order]
    first = np.r_[True, (s[1:] != s[:-1]).any(axis=1)]
    return f[order[first]]


def _surface_cloud(v: np.ndarray, f: np.ndarray, spacing: float, rng: np.random.Generator,
                   max_points: int = 500_000) -> np.ndarray:
    """Points covering a surface: its vertices, plus ⌈area / spacing²⌉ random points on
    every face larger than spacing² (spacing grown until at most ``max_points``)."""
    area = face_areas(v, f)
    area = np.where(np.isfinite(area), area, 0.0)
    spacing = max(spacing, 1e-300)
    while True:
        k = np.where(area > spacing ** 2, np.ceil(area / spacing ** 2), 0).astype(np.int64)
        if k.sum() <= max_points:
            break
        spacing *= 1.5
    if k.sum() == 0:
        return v
    fid = np.repeat(np.arange(len(f)), k)
    r1, r2 = rng.random((2, len(fid)))
    over = r1 + r2 > 1
    r1[over], r2[over] = 1 - r1[over], 1 - r2[over]
    tri = v[f[fid]]
    pts = tri[:, 0] + r1[:, None] * (tri[:, 1] - tri[:, 0]) + r2[:, None] * (tri[:, 2] - tri[:, 0])
    return np.vstack([v, pts])


# --------------------------------------------------------------------------- face-only scans


def face_only_rim(vertices: np.ndarray, faces: np.ndarray, up: np.ndarray | None = None,
                  settings: dict | None = None) -> dict | None:
    """The open rim of a face-only scan (open behind the ears), or None.

    A scan is face-only when its widest boundary loop is ``face_rim_min_mm`` to
    ``face_rim_max_mm`` across (equal-area diameter; a neck is 90–130 mm) and the scan reaches less than
    ``face_rim_depth_ratio`` × that size behind it along the loop's normal (a head or a
    bust cut at the neck or shoulders extends 1.5–3 times its opening along it).  With
    ``up``, the rim must not face up or down (that is a neck).  Vertices in mm.
    Returns {size, diameter, centre, normal, edges, depth, loop} or None.
    """
    s = _settings(settings)
    v = np.asarray(vertices, dtype=np.float64)
    cycles, _ = boundary_cycles(np.asarray(faces, dtype=np.int64))
    if not cycles:
        return None
    g = loops_geometry(v, cycles)
    i = _face_rim_index(v, cycles, g, None if up is None else _unit_vec(up), s)
    if i is None:
        return None
    return {"size": float(g["size"][i]), "diameter": float(g["diameter"][i]), "centre": g["centre"][i],
            "normal": g["normal"][i], "edges": int(g["edges"][i]),
            "depth": float(np.ptp(v @ g["normal"][i])), "loop": cycles[i]}


def _face_rim_index(v: np.ndarray, cycles: list, g: dict, up: np.ndarray | None, s: dict) -> int | None:
    if not cycles:
        return None
    i = int(np.argmax(g["size"]))
    n = g["normal"][i]
    if not s["face_rim_min_mm"] <= g["size"][i] <= s["face_rim_max_mm"] or not np.any(n):
        return None
    if up is not None and abs(float(np.dot(n, up))) > 0.7:
        return None  # a loop facing up or down is a neck (or the top of the head)
    depth = float(np.ptp(v @ n))
    return i if depth <= s["face_rim_depth_ratio"] * g["size"][i] else None


def _unit_vec(x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    n = np.linalg.norm(x)
    return x / n if n > 0 and np.isfinite(n) else np.array([0.0, 0.0, 1.0])


def _relief_back(v: np.ndarray, rim: np.ndarray | None, fwd: np.ndarray, depth: float | None, s: dict) -> dict:
    """Where a relief's flat back goes (plane ``p·fwd = back_offset``): ``depth`` behind the
    frontmost point when given; otherwise (auto) the walls are built down to
    ``relief_back_mm`` behind the face-only rim's deepest point (or, without a rim, to the
    back of the scan) and the back is then placed through the widest cross-section
    (:func:`_widest_section`): a back crossing receding sides leaves knife-thin edges where
    it meets them at an angle, and walls leaving a rim behind the widest point make a step."""
    h = v @ fwd
    front = float(h.max())
    if depth is not None:
        back = front - float(depth)
    elif rim is not None:
        back = float(h[rim].min()) - float(s["relief_back_mm"])
    else:
        back = float(h.min())
    return {"front": front, "back_offset": back, "depth_mm": front - back, "normal": fwd, "auto": depth is None}


def _cut_relief_back(man: m3.Manifold, fwd: np.ndarray, back: float, plate: float) -> tuple[m3.Manifold, float]:
    """Cut everything behind the plane ``p·fwd = back`` (manifold3d ``trim_by_plane``: one
    exact planar back) and push that back ``plate`` further back, with walls straight along
    ``fwd`` from its outline: the relief stands on a plate whose edges are square, instead
    of thinning out to nothing where the face meets the back at an angle.  Built on the
    arrays (no boolean: a union with a coplanar slab left crossing slivers).  Returns
    (solid, plate thickness used)."""
    fwd = _unit_vec(fwd)
    man = man.trim_by_plane(tuple(map(float, fwd)), float(back))
    if plate <= 0:
        return man, 0.0
    v, f = from_manifold(man)
    h = v @ fwd
    tol = 1e-5 * float(np.ptp(v, axis=0).max())
    on = np.abs(h - back) <= tol
    nrm = face_normals(v, f)
    back_faces = on[f].all(axis=1) & (nrm @ fwd < -0.999)
    if not back_faces.any():
        return man, 0.0
    bf = f[back_faces]
    d = edges_of(bf)
    keys = edge_key(d[:, 0], d[:, 1], directed=True)
    rev = edge_key(d[:, 1], d[:, 0], directed=True)
    rim = d[~np.isin(rev, keys)]  # directed outline edges a -> b of the back region
    moved = np.unique(bf)
    new_index = np.full(len(v), -1, dtype=np.int64)
    new_index[moved] = len(v) + np.arange(len(moved))
    v2 = np.vstack([v, v[moved] - float(plate) * fwd])
    a, b_ = rim[:, 0], rim[:, 1]
    a2, b2 = new_index[a], new_index[b_]
    walls = np.vstack([np.column_stack([a, b_, b2]), np.column_stack([a, b2, a2])])
    f2 = np.vstack([f[~back_faces], new_index[bf], walls])
    out = to_manifold(v2, f2)
    if out.status() != m3.Error.NoError or out.volume() <= man.volume():
        return man, 0.0  # the outline was not one clean region: keep the plain cut
    return out, float(plate)


def _widest_section(man: m3.Manifold, fwd: np.ndarray, lo: float, hi: float, n: int = 40) -> float:
    """Offset along ``fwd`` in [lo, hi] where the solid's cross-section is largest (there
    the sides run parallel to ``fwd``, so they meet a back at that offset square)."""
    z = _unit_vec(fwd)
    x = _unit_vec(np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0]))
    rot = man.transform(np.column_stack([np.vstack([x, np.cross(z, x), z]), np.zeros(3)]).tolist())
    best = lo
    for _ in range(2):  # a coarse scan, then a fine one around its maximum
        offsets = np.linspace(lo, hi, n + 2)[1:-1]
        areas = np.array([rot.slice(float(t)).area() for t in offsets])  # n slices, not per vertex
        if not (areas > 0).any():
            return best
        i = int(np.argmax(areas))
        best = float(offsets[i])
        step = offsets[1] - offsets[0]
        lo, hi = best - step, best + step
    return best


def _relief_skirt(v: np.ndarray, f: np.ndarray, rim: np.ndarray, fwd: np.ndarray,
                  back: float) -> tuple[np.ndarray, np.ndarray]:
    """Close a face-only scan behind its rim: walls straight back (along −fwd) from the rim
    to a plane a little behind the back (and behind the rim), capped there with a fan; the
    caller cuts the flat back with ``trim_by_plane`` at ``back``, so the cap and the walls'
    far ends are cut away and the back is one exact plane."""
    h = v @ fwd
    beyond = min(back, float(h[rim].min())) - max(1.0, 0.02 * float(np.ptp(h)))
    n = len(v)
    proj = v[rim] + (beyond - h[rim])[:, None] * fwd[None, :]
    a = rim
    b = np.roll(rim, -1)
    a2 = n + np.arange(len(rim))
    b2 = np.roll(a2, -1)
    walls = np.vstack([np.column_stack([b, a, a2]), np.column_stack([b, a2, b2])])
    return fan_caps(np.vstack([v, proj]), np.vstack([f, walls]), [a2])


def fan_caps(vertices: np.ndarray, faces: np.ndarray, loops: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Close ordered boundary loops with fans around their centroids (one new vertex each),
    all at once (one array copy, not one per loop)."""
    if not loops:
        return vertices, faces
    lens = np.array([len(lp) for lp in loops])
    a = np.concatenate(loops)
    start = np.r_[0, np.cumsum(lens)[:-1]]
    nxt = np.arange(len(a)) + 1
    nxt[start + lens - 1] = start
    centres = np.add.reduceat(vertices[a], start, axis=0) / lens[:, None]
    c = len(vertices) + np.repeat(np.arange(len(loops)), lens)
    cap = np.column_stack([a[nxt], a, c])
    return np.vstack([vertices, centres]), np.vstack([faces, cap])


# --------------------------------------------------------------------------- repair


def repair_mesh(
    mesh: trimesh.Trimesh,
    *,
    customer: str = "",
    file: str = "scan",
    up: np.ndarray | None = None,
    forward: np.ndarray | None = None,
    relief: bool = False,
    relief_depth_mm: float | None = None,
    settings: dict | None = None,
) -> tuple[trimesh.Trimesh, RepairReport]:
    """Repair a scan (mm) into one closed, outward-oriented solid with a flat base at the neck.

    mesh : the scan, vertices welded by position (see :func:`wrinkleproc.meshio.load_mesh`)
    up   : optional (3,) unit vector of the head's up direction in scan coordinates; without
           it the neck is the largest boundary loop and "up" points from it into the body.
    relief : make a relief (``base: relief``): a face-only scan is closed behind its rim by
           straight walls and a flat back perpendicular to ``forward`` (the direction the
           face looks; without it, the rim's normal towards the face); False: a face-only
           scan is refused.
    relief_depth_mm : the back this far behind the frontmost point (cutting what lies
           behind); None: ``relief_depth_mm`` of the settings, and when that is None too,
           just behind the rim (:func:`_relief_back`).
    Returns (solid as ``trimesh.Trimesh(process=False)``, :class:`RepairReport`).
    The result is compared with the input (:func:`compare_to_input`): a result keeping less
    than the configured shares of the input's surface, points or size is refused
    (``lost-surface``), never returned.
    Raises :class:`MeshRejected` naming what is wrong in shop language.
    """
    t0 = time.perf_counter()
    s = _settings(settings)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) == 0 or len(v) < 3:
        raise _reject(customer, file, "the scan holds no surface (no triangles).", "rescan or re-export the scan.", "empty-mesh")
    if not np.isfinite(v).all():
        raise _reject(customer, file, "the scan has vertices with invalid (NaN/infinite) coordinates.",
                      "re-export the scan from the scanner software.", "bad-coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise _reject(customer, file, "the scan's triangles refer to points that do not exist.",
                      "re-export the scan from the scanner software.", "bad-coordinates")
    used = v[np.unique(f)]
    extent = float(np.ptp(used, axis=0).max())
    if not extent > 0:
        raise _reject(customer, file, "all points of the scan lie on one spot: it has no size.",
                      "re-export the scan from the scanner software.", "no-surface")
    body = _robust_extent(used)  # stray far-away pieces are debris, removed below
    if body > s["max_extent"] or float(np.abs(used).max()) > 1e6 * s["max_extent"]:
        raise _reject(customer, file, f"the scan is {body:.3g} units across (points up to {np.abs(used).max():.3g} "
                      "units from the origin): far beyond any scanned person in millimetres.",
                      "re-export the scan in millimetres (check the scanner software's unit and scale).", "bad-coordinates")
    try:
        depth = relief_depth_mm if relief_depth_mm is not None else s["relief_depth_mm"]
        solid, rep, keep_side = _repair(v, f, customer, file, up, forward, relief, depth, s)
    except meshlab.MeshLabError as exc:
        raise _reject(customer, file, f"the scan's surface is too broken to repair: pymeshlab's {exc.filter} refused it "
                      f"({exc.reason}).", "rescan the person, or export the scanner's closed ('watertight') model.",
                      "repair-failed") from None
    if rep.actions == [_UNCHANGED]:  # the input itself, proven: nothing can have been lost
        kept = Kept(1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0)
    else:
        kept = compare_to_input(v, f, solid.vertices, solid.faces, tol_frac=s["keep_tol_frac"], keep_side=keep_side)
    rep.kept = kept.to_json()
    short = kept.shortfalls(s)
    if short:
        hint = ""
        if extent < 50.0:
            hint = (f" The scan is only {extent:.3g} units across: if it is not in millimetres, give its units "
                    "(order.yaml `scan_units`, or `wrinkleproc repair --units`).")
        raise _reject(customer, file, "repair would return only a fragment of the scan: the result keeps "
                      + "; ".join(short) + "." + hint,
                      "check the scan's units, or rescan the person as one closed surface.", "lost-surface")
    rep.seconds = time.perf_counter() - t0
    return solid, rep


_UNCHANGED = "already a closed, outward-oriented solid: nothing to repair"


def _repair(v: np.ndarray, f: np.ndarray, customer: str, file: str, up, forward, relief: bool,
            relief_depth_mm: float | None, s: dict) -> tuple[trimesh.Trimesh, RepairReport, list]:
    """The repair steps; returns (solid, report, the planar cuts made on purpose)."""
    t0 = time.perf_counter()
    before = diagnose(v, f, self_intersections=False)
    topo_clean = (before["watertight"] and before["winding_consistent"] and before["shells"] == 1
                  and not before["duplicate_faces"] and not before["degenerate_faces"]
                  and (before["signed_volume"] or 0) > 0)
    if topo_clean and s["check_self_intersections"]:  # only a clean solid can skip repair
        before["self_intersecting_faces"] = int(self_intersecting_faces(v, f).sum())
    rep = RepairReport(customer, file, before=before)
    b = rep.before
    keep_side: list = []
    if topo_clean and not b["self_intersecting_faces"] and not relief:
        man = to_manifold(v, f)
        if man.status() == m3.Error.NoError and len(man.decompose()) == 1:
            rep.actions.append(_UNCHANGED)
            v, f = from_manifold(man)
            return (*_finish(man, v, f, rep, s, t0, b["self_intersecting_faces"], after=dict(b)), keep_side)

    # 2. clean: dangling faces at non-manifold edges first (fins, faces spanning the scan),
    # then pymeshlab (duplicates, null faces, the remaining non-manifold edges and vertices)
    v, f, n_dangling = _drop_dangling_faces(v, f)
    if n_dangling:
        rep.actions.append(f"removed {n_dangling} stray triangle(s) hanging off non-manifold edges")
    nm = int((edge_counts(f)[1] > 2).sum()) if len(f) else 0
    v, f = meshlab.clean(v, f, non_manifold_edges=nm > 0, reorient=not b["winding_consistent"] or n_dangling > 0)
    rep.actions.append("cleaned (duplicates, null faces, non-manifold edges/vertices, coherent winding)")
    if len(f) == 0:
        raise _reject(customer, file, "nothing is left of the scan after removing broken triangles.",
                      "rescan; the file holds no usable surface.", "no-surface")

    # 3. debris
    v, f, n_debris = _remove_debris(v, f, s["debris_frac"])
    rep.debris_removed = n_debris
    if n_debris:
        rep.actions.append(f"removed {n_debris} small loose part(s) (debris)")
    extent = float(np.ptp(v, axis=0).max())
    if extent > s["max_extent"]:
        raise _reject(customer, file, f"the scan is {extent:.3g} units across: it holds parts far away from the person "
                      "(stray data or a unit error in the export).",
                      "re-export the scan in millimetres and remove stray parts in the scanner software.",
                      "bad-coordinates")
    # parts far from the person would stretch every uniform grid below (pymeshlab's hole
    # filling and self-intersection tests): open ones are stray data, closed ones a second body
    far, far_closed, keep = _far_parts(v, f)
    if far_closed is not None:
        raise _reject(customer, file, f"the scan holds a second closed part {far_closed:.3g} units away from the "
                      "person (another object), not joined to it.",
                      "send a scan of one person as one piece: remove the other part in the scanner software.",
                      "separate-bodies")
    if far:
        v, f = _subset(v, f, keep)
        rep.actions.append(f"removed {far} open stray part(s) far away from the person")

    # 4. holes, neck, face-only rim
    up_vec = None if up is None else _unit_vec(up)
    cycles, unwalkable = boundary_cycles(f)
    g = loops_geometry(v, cycles)
    rim_i = _face_rim_index(v, cycles, g, up_vec, s)
    if rim_i is not None and not relief:
        raise _reject(customer, file,
                      f"the scan is a face only: it is open behind (one opening {g['size'][rim_i]:.0f} mm across, "
                      f"the scan {np.ptp(v @ g['normal'][rim_i]):.0f} mm deep behind it), so it cannot be closed "
                      "into a bust.",
                      "set `base: relief` in order.yaml to print a relief, or rescan the whole head.", "face-only")
    skip = {rim_i} if rim_i is not None else set()
    neck_i = _pick_neck(v, cycles, g, up_vec, s, skip)
    others = [i for i in range(len(cycles)) if i != neck_i and i not in skip]
    large = [i for i in others if g["size"][i] > s["hole_max_mm"]]
    if large:
        order = sorted(large, key=lambda i: -g["size"][i])
        sizes = ", ".join(f"{g['size'][i]:.0f}" for i in order[:5])
        raise _reject(
            customer, file,
            f"scan has {len(large)} hole(s) larger than {s['hole_max_mm']:.0f} mm (across: {sizes} mm)"
            + (" besides the neck." if neck_i is not None else "."),
            "rescan the person, covering the areas with holes (top of the head, under the chin, behind the ears).",
            "large-holes",
        )
    neck = None
    caps = []
    if neck_i is not None:
        neck_loop = cycles[neck_i]
        neck = {k: (g[k][neck_i] if k in ("centre", "normal") else float(g[k][neck_i]))
                for k in ("diameter", "size", "perimeter", "centre", "normal")}
        neck["edges"] = int(g["edges"][neck_i])
        rim = v[neck_loop]
        if up_vec is None:
            body_dir = v.mean(axis=0) - neck["centre"]
            n = neck["normal"] if np.linalg.norm(neck["normal"]) > 0 else _unit_vec(body_dir)
            up_vec = n if np.dot(n, body_dir) >= 0 else -n
        neck = {**neck, "up": up_vec, "rim_top": float((rim @ up_vec).max()), "rim_bottom": float((rim @ up_vec).min())}
        caps.append(neck_loop)
    relief_info = None
    if relief:
        e = v[f[:, [1, 2, 0]]] - v[f]
        scan_edge = float(np.quantile(np.linalg.norm(e, axis=2), 0.99))  # the scan's own (long) edge length
        fwd = _relief_forward(v, cycles, g, rim_i, forward, up_vec)
        relief_info = _relief_back(v, None if rim_i is None else cycles[rim_i], fwd, relief_depth_mm, s)
        if rim_i is not None:
            v, f = _relief_skirt(v, f, cycles[rim_i], fwd, relief_info["back_offset"])
            rep.actions.append(f"closed the face-only scan behind its rim ({g['size'][rim_i]:.0f} mm across)")
    v, f = fan_caps(v, f, caps)
    if others:
        v, f = meshlab.close_holes(v, f, int(g["edges"][others].max()) + 1)
    # fallback for holes pymeshlab refused: fan caps
    limit = max(s["hole_max_mm"], neck["size"] if neck else 0.0) * 1.01
    rest, _ = boundary_cycles(f)
    gr = loops_geometry(v, rest)
    small = [lp for lp, size in zip(rest, gr["size"]) if size <= limit]
    v, f = fan_caps(v, f, small)
    fan_fallback = bool(small)
    rep.holes_closed = len(others)
    if others:
        rep.actions.append(f"closed {len(others)} small hole(s)")
    v, f, healed = _heal_topology(v, f)
    if healed:
        rep.actions.append(f"cut out and refilled {healed} triangle(s) around edges that could not be oriented")
    if boundary_loops(f):
        # an open part that cannot be closed: drop it if it is small, reject otherwise
        area_before = surface_area(v, f)
        v, f = meshlab.clean(v, f)
        v, f, _ = _drop_open_components(v, f)
        if len(f) == 0 or surface_area(v, f) < 0.5 * area_before:  # never hand back a fragment as the head
            raise _reject(customer, file, "the scan's surface has openings that cannot be closed "
                          "(or it is a loose set of surfaces that do not enclose a volume).",
                          "rescan the person as one closed surface (or export the scanner's 'watertight' model).",
                          "not-closable")

    # 5. orientation: coherent winding (patches and caps included), then sign by signed volume
    dcounts, _ = directed_edge_counts(f)
    if (dcounts > 1).any():  # caps and patches disagree with their neighbours
        v, f = meshlab.reorient(v, f)
    v, f, flipped, n_flat = _orient_outward(v, f)
    rep.shells_flipped = flipped
    if flipped:
        rep.actions.append(f"turned {flipped} inside-out shell(s) outward (signed volume)")
    if len(f) == 0:
        raise _reject(customer, file, "the scan's surfaces enclose no volume (flat or paper-thin parts only).",
                      "rescan the person as one closed surface.", "no-volume")

    # 6. manifold3d: union of shells, flat base at the neck, flat back of a relief
    man = to_manifold(v, f)
    if man.status() != m3.Error.NoError:
        raise _reject(customer, file, f"the scan could not be made into a closed surface (manifold3d: {man.status().name}).",
                      "rescan, or export the scanner's closed ('watertight') model.", "not-manifold")
    man = _union_shells(man)
    if neck is not None:
        margin = min(s["base_margin_mm"], 0.02 * float(np.ptp(v @ neck["up"])))
        offset = neck["rim_top"] + margin
        man = man.trim_by_plane(tuple(map(float, neck["up"])), float(offset))
        neck["base_offset"] = float(offset)
        keep_side.append((neck["up"], float(offset)))
        rep.actions.append(f"capped the neck ({neck['diameter']:.1f} mm across) and cut a flat base {margin:.2f} mm above its rim")
        rep.neck = neck
    if relief_info is not None and relief_info["auto"]:
        # the back through the widest cross-section: the sides meet it square (no knife edges
        # where a back crosses receding sides, no step where walls leave a receding rim)
        relief_info["back_offset"] = _widest_section(man, relief_info["normal"], relief_info["back_offset"],
                                                     relief_info["front"])
        relief_info["depth_mm"] = relief_info["front"] - relief_info["back_offset"]
    if relief_info is not None:
        man, plate = _cut_relief_back(man, relief_info["normal"], relief_info["back_offset"], s["relief_plate_mm"])
        # the cut back and the walls are long slivers: split them to the scan's edge length
        # (carving refines whole triangles next to a wrinkle; a 170 mm sliver became 68k faces)
        man = man.refine_to_length(scan_edge)
        keep_side.append((relief_info["normal"], relief_info["back_offset"]))
        relief_info["plate_mm"] = plate
        relief_info["depth_mm"] = float(relief_info["depth_mm"] + plate)
        relief_info["back_offset"] = float(relief_info["back_offset"] - plate)
        rep.actions.append(f"cut a flat back {relief_info['depth_mm']:.0f} mm behind the frontmost point, on a "
                           f"{plate:.1f} mm plate (relief)")
        rep.relief = relief_info
    v, f = from_manifold(man)

    # 7. self-intersections (within a shell; unions between shells removed the others)
    last_si = None
    if (s["check_self_intersections"] and b["self_intersecting_faces"] == 0 and not fan_fallback and not healed
            and relief_info is None):
        # nothing crossed before; pymeshlab's hole patches refuse self-intersection, the neck
        # fan is cut away with the trim, and manifold3d's booleans create no crossings
        last_si = 0
    elif s["check_self_intersections"]:
        n_cur = len(man.decompose())
        for _ in range(int(s["self_intersection_rounds"])):
            bad = self_intersecting_faces(v, f)
            last_si = int(bad.sum())
            if not bad.any():
                break
            v2, f2 = meshlab.remove_faces_and_close(v, f, bad, max_edges=max(1000, int(bad.sum()) * 6))
            v2, f2, _ = _drop_open_components(*meshlab.clean(v2, f2))
            v2, f2, _, _ = _orient_outward(v2, f2)
            man2 = to_manifold(v2, f2)
            if man2.status() != m3.Error.NoError or man2.is_empty():
                break
            man2 = _union_shells(man2)
            n2 = len(man2.decompose())
            if n2 > n_cur:
                break  # cutting split the body (two lobes fused into one shell): keep the solid
            v3, f3 = from_manifold(man2)
            step = compare_to_input(v, f, v3, f3, tol_frac=s["keep_tol_frac"], samples=5000)
            if step.shortfalls(s):
                break  # refilling would cut away real surface (large triangles around the crossing): keep the solid
            rep.self_intersections_removed += int(bad.sum())
            man, n_cur, last_si = man2, n2, None
            v, f = from_manifold(man)
        if rep.self_intersections_removed:
            rep.actions.append(f"cut out and refilled {rep.self_intersections_removed} self-intersecting triangle(s)")

    # 8. keep one body, prove
    parts = man.decompose() if man.status() == m3.Error.NoError else []
    if len(parts) > 1:
        vols = np.array([p.volume() for p in parts])
        main = int(np.argmax(vols))
        significant = vols >= s["min_shell_volume_frac"] * vols[main] * 10
        if significant.sum() > 1:
            raise _reject(
                customer, file,
                f"the scan consists of {int(significant.sum())} separate bodies (not joined into one solid).",
                "send a scan of one person as one piece, or join the parts in the scanner software.",
                "separate-bodies",
            )
        rep.actions.append(f"dropped {len(parts) - 1} tiny separate piece(s)")
        man = parts[main]
        v, f = from_manifold(man)
        last_si = None
    return (*_finish(man, v, f, rep, s, t0, last_si), keep_side)


def _robust_extent(p: np.ndarray) -> float:
    """Largest extent of the central part of a point set (median ± twice the largest
    interquartile range, clipped to the points): the body, without stray far points."""
    q1, med, q3 = np.quantile(p, [0.25, 0.5, 0.75], axis=0)
    half = 2.0 * float((q3 - q1).max())
    lo = np.maximum(med - half, p.min(axis=0))
    hi = np.minimum(med + half, p.max(axis=0))
    return float((hi - lo).max())


def _relief_forward(v: np.ndarray, cycles: list, g: dict, rim_i: int | None, forward, up) -> np.ndarray:
    """The direction a relief's face looks: ``forward`` made perpendicular to ``up``, or the
    face-only rim's normal pointing from the rim towards the face."""
    if forward is not None:
        fwd = _unit_vec(forward)
        if up is not None:
            fwd = _unit_vec(fwd - np.dot(fwd, up) * up)
        return fwd
    if rim_i is not None:
        n = g["normal"][rim_i]
        return n if np.dot(v.mean(axis=0) - g["centre"][rim_i], n) >= 0 else -n
    return np.array([0.0, 0.0, 1.0])


def _drop_dangling_faces(v: np.ndarray, f: np.ndarray, rounds: int = 3) -> tuple[np.ndarray, np.ndarray, int]:
    """Remove faces that hang off a non-manifold edge less connected than the others there.

    At an edge shared by three or more faces, a face whose other two edges are shared with
    fewer neighbours than some other face on that edge (a fin, or a stray triangle spanning
    the scan whose other edges are open) is the intruder; the well-connected faces stay.
    pymeshlab's own repair removes the smallest faces instead, which on such input cuts
    holes into the scan.  Ties (e.g. two closed bodies sharing an edge) are left to
    pymeshlab.  Returns (v, f, faces removed)."""
    removed = 0
    for _ in range(rounds):
        if len(f) == 0:
            break
        _, counts, inv = edge_counts(f)
        ce = counts[inv].reshape(-1, 3)
        if not (ce > 2).any():
            break
        conn = (ce >= 2).sum(axis=1)  # edges of each face shared with a neighbour
        best = np.zeros(len(counts), dtype=np.int64)
        np.maximum.at(best, inv, np.repeat(conn, 3))
        at_nm = (ce > 2)
        worse = at_nm & (conn[:, None] < best[inv].reshape(-1, 3))
        drop = worse.any(axis=1)
        if not drop.any():
            break
        removed += int(drop.sum())
        f = f[~drop]
    return v, f, removed


def _finish(man: m3.Manifold, v: np.ndarray, f: np.ndarray, rep: RepairReport, s: dict, t0: float,
            known_si: int | None, after: dict | None = None) -> tuple[trimesh.Trimesh, RepairReport]:
    """Prove the result with manifold3d, fill in the report, or reject."""
    proof = prove(man)
    rep.proof = proof
    if proof["status"] != "NoError" or proof["volume"] <= 0 or proof["shells"] != 1:
        raise _reject(rep.customer, rep.file, f"repair could not produce one closed solid (manifold3d {proof['status']}, "
                      f"{proof['shells']} shell(s), volume {proof['volume']:.3g}).",
                      "rescan, or export the scanner's closed ('watertight') model.", "repair-failed")
    if after is not None:  # unchanged input (fast path): its diagnosis stands
        rep.after = {**after, "vertices": int(len(v)), "faces": int(len(f)), "signed_volume": proof["volume"]}
    else:
        rep.after = diagnose(v, f, self_intersections=s["check_self_intersections"] and known_si is None)
    if known_si is not None:
        rep.after["self_intersecting_faces"] = known_si
    if rep.after.get("self_intersecting_faces"):
        rep.warnings.append(f"{rep.after['self_intersecting_faces']} triangle(s) still intersect each other; "
                            "slicers usually cope, check the preview")
    rep.seconds = time.perf_counter() - t0
    return trimesh.Trimesh(v, f, process=False), rep


def _bad_faces(f: np.ndarray) -> np.ndarray:
    """Mask (m,) of faces touching an edge that is open, non-manifold, or traversed the same
    way by both of its faces (orientation conflict)."""
    _, counts, inv = edge_counts(f)
    dcounts, dinv = directed_edge_counts(f)
    bad_edge = (counts[inv] != 2) | (dcounts[dinv] > 1)
    return bad_edge.reshape(-1, 3).any(axis=1)


def _heal_topology(v: np.ndarray, f: np.ndarray, rounds: int = 3) -> tuple[np.ndarray, np.ndarray, int]:
    """Cut out faces around orientation conflicts and non-manifold edges, refill, re-orient.

    A scan whose winding cannot be made coherent (a locally non-orientable patch) gives
    edges walked the same way by both faces; removing a ring of faces there and refilling
    the hole makes it orientable. Returns (v, f, faces removed in total)."""
    total = 0
    for _ in range(rounds):
        bad = _bad_faces(f)
        if not bad.any():
            break
        total += int(bad.sum())
        v, f = meshlab.remove_faces_and_close(v, f, bad, max_edges=max(1000, 8 * int(bad.sum())))
        v, f = meshlab.reorient(v, f)
    return v, f, total


def _remove_debris(v: np.ndarray, f: np.ndarray, frac: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Drop components whose bounding-box diagonal is below ``frac`` × the main part's
    (:func:`_main_part`: a junk component of a few triangles spanning far away has the
    largest box and the largest area, and measured against it the head itself looked like
    debris)."""
    lab = face_components(f, len(v))
    k = lab.max() + 1
    if k == 1:
        return v, f, 0
    corner = v[f].reshape(-1, 3)
    lab3 = np.repeat(lab, 3)
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    np.minimum.at(lo, lab3, corner)
    np.maximum.at(hi, lab3, corner)
    diag = np.linalg.norm(hi - lo, axis=1)
    main = _main_part(v, f, lab, k)
    keep = diag >= frac * diag[main]
    v2, f2 = _subset(v, f, keep[lab])
    return v2, f2, int((~keep).sum())


def _main_part(v: np.ndarray, f: np.ndarray, lab: np.ndarray, k: int) -> int:
    """The person: the component of largest area, each face's area capped at 10× the 99th
    percentile (a few stray triangles spanning 10⁵ mm have more area than a head)."""
    area = face_areas(v, f)
    area = np.where(np.isfinite(area), area, 0.0)
    area = np.minimum(area, 10.0 * float(np.quantile(area, 0.99)))
    return int(np.argmax(np.bincount(lab, weights=area, minlength=k)))


def _far_parts(v: np.ndarray, f: np.ndarray) -> tuple[int, float | None, np.ndarray]:
    """Loose parts farther than the main part's (:func:`_main_part`) bounding-box diagonal from
    its box: (how many, the distance to the nearest closed one or None, face mask keeping
    everything but the open far ones)."""
    lab = face_components(f, len(v))
    k = int(lab.max()) + 1
    keep = np.ones(len(f), dtype=bool)
    if k == 1:
        return 0, None, keep
    corner = v[f].reshape(-1, 3)
    lab3 = np.repeat(lab, 3)
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    np.minimum.at(lo, lab3, corner)
    np.maximum.at(hi, lab3, corner)
    main = _main_part(v, f, lab, k)
    diag = float(np.linalg.norm(hi[main] - lo[main]))
    gap = np.linalg.norm(np.maximum(0.0, np.maximum(lo - hi[main], lo[main] - hi)), axis=1)
    gap[main] = 0.0
    far = gap > diag
    if not far.any():
        return 0, None, keep
    _, counts, inv = edge_counts(f)
    open_part = np.zeros(k, dtype=bool)
    open_part[lab[(counts[inv] != 2).reshape(-1, 3).any(axis=1)]] = True
    closed_far = far & ~open_part
    keep = ~(far & open_part)[lab]
    return int(far.sum()), (float(gap[closed_far].min()) if closed_far.any() else None), keep


def _subset(v: np.ndarray, f: np.ndarray, face_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    f = f[face_mask]
    used, inv = np.unique(f, return_inverse=True)
    return v[used], inv.reshape(-1, 3).astype(np.int64)


def _drop_open_components(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Remove every component that still has a boundary or non-manifold edge."""
    if len(f) == 0:
        return v, f, 0
    lab = face_components(f, len(v))
    _, counts, inv = edge_counts(f)
    bad_face = (counts[inv] != 2).reshape(-1, 3).any(axis=1)
    bad_comp = np.zeros(lab.max() + 1, dtype=bool)
    bad_comp[lab[bad_face]] = True
    v2, f2 = _subset(v, f, ~bad_comp[lab])
    return v2, f2, int(bad_comp.sum())


def _orient_outward(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Flip closed shells with negative signed volume; drop shells of (near) zero volume.

    Returns (v, f, shells flipped, shells dropped as flat)."""
    if len(f) == 0:
        return v, f, 0, 0
    lab = face_components(f, len(v))
    vol = signed_volumes(v, f, lab)
    ext = float(np.ptp(v, axis=0).max())
    flat = np.abs(vol) <= 1e-9 * ext ** 3
    flip = (vol < 0) & ~flat
    f = f.copy()
    rows = flip[lab]
    f[rows] = f[rows][:, ::-1]
    if flat.any():
        v, f = _subset(v, f, ~flat[lab])
    return v, f, int(flip.sum()), int(flat.sum())


def _union_shells(man: m3.Manifold) -> m3.Manifold:
    """Union of a manifold's shells (overlapping closed shells become one solid)."""
    parts = man.decompose()
    if len(parts) <= 1:
        return man
    return m3.Manifold.batch_boolean(parts, m3.OpType.Add)


def _pick_neck(v: np.ndarray, loops: list[np.ndarray], g: dict, up: np.ndarray | None, s: dict,
               skip: set | None = None) -> int | None:
    """Index of the neck loop or None: the widest loop at least ``neck_min_mm`` across
    (``skip``: loops that are not candidates, e.g. a face-only rim); with ``up`` given,
    only loops facing down (normal within 60° of ±up) in the lower half of the scan count."""
    cand = [i for i in range(len(loops)) if g["size"][i] >= s["neck_min_mm"] and i not in (skip or set())]
    if up is not None:
        h = v @ up
        mid = 0.5 * (h.min() + h.max())
        cand = [i for i in cand if abs(np.dot(g["normal"][i], up)) >= 0.5 and g["centre"][i] @ up <= mid]
    if not cand:
        return None
    return max(cand, key=lambda i: g["perimeter"][i])


# --------------------------------------------------------------------------- units


#: a head (or a face) is this tall, in mm; the size check allows 0.8x-1.2x of it
HEAD_SIZE_MM = (150.0, 300.0)
UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


def size_problem(vertices: np.ndarray, faces: np.ndarray, units: str | None, *, customer: str = "",
                 file: str = "scan") -> Problem | None:
    """Is the scan's size plausible for a head in the given units (None: assumed mm)?

    A head is 150–300 mm tall (largest extent of the body, stray far points left out;
    0.8–1.2× allowed).  Returns None when plausible; an error Problem when no units were
    given and other units make it plausible (the fix names them: a 0.2 m face read as mm
    is 0.2 mm); otherwise a warning Problem (given units, or no units fit: not a head)."""
    v = np.asarray(vertices, dtype=np.float64)[np.unique(np.asarray(faces))]
    if len(v) < 3 or not np.isfinite(v).all():
        return None
    k = UNITS_MM[units or "mm"]
    ext = _robust_extent(v)
    lo, hi = HEAD_SIZE_MM
    if 0.8 * lo <= ext * k <= 1.2 * hi:
        return None
    fits = [u for u, f in UNITS_MM.items() if 0.8 * lo <= ext * f <= 1.2 * hi]
    what = (f"the scan is {ext:.3g} units across: in {units or 'mm'} that is {ext * k:.4g} mm, not the "
            f"{lo:.0f}-{hi:.0f} mm of a head")
    if units is None and fits:
        return Problem(customer, file, what + f"; it is most likely in {fits[0]}.",
                       f"give the units: `--units {fits[0]}` (in a customer folder: `scan_units: {fits[0]}` in order.yaml).",
                       "implausible-scale")
    return Problem(customer, file, what + ".", "check the scan's units (`--units mm|cm|m`); repaired as given.",
                   "implausible-scale", severity="warning")


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="scan mesh (STL, PLY, OBJ, OFF, GLB)")
    parser.add_argument("output", help="repaired solid in millimetres (.stl binary or .ply)")
    parser.add_argument("--units", choices=sorted(UNITS_MM), help="units of the input (default: mm, refused when "
                        "its size says otherwise)")
    parser.add_argument("--json", metavar="REPORT", help="write the repair report as JSON")
    parser.add_argument("--customer", default="", help="customer id for messages (default: the input's folder name)")
    parser.add_argument("--up", type=float, nargs=3, metavar=("X", "Y", "Z"), help="head up direction in scan coordinates")
    parser.add_argument("--forward", type=float, nargs=3, metavar=("X", "Y", "Z"),
                        help="direction the face looks (for --relief; default: from the face-only rim)")
    parser.add_argument("--relief", type=float, nargs="?", const=0.0, metavar="DEPTH_MM",
                        help="make a relief: close a face-only scan with a flat back (DEPTH_MM behind the frontmost "
                             "point; default print.repair.relief_depth_mm, else just behind the scan's rim)")
    parser.add_argument("--config", help="configuration file (default config/config.yaml)")


def repair_settings(cfg: dict | None) -> dict:
    """The ``print.repair`` section of the configuration (defaults from config/config.yaml)."""
    return section(cfg, "print.repair")


def run(args: argparse.Namespace) -> int:
    """``wrinkleproc repair``: exit 0 repaired, 2 refused (reasons on stderr), 1 internal error."""
    name = Path(args.input).name
    # customer folders are named by customer id: default to the input's folder name
    args.customer = args.customer or Path(args.input).resolve().parent.name

    def refuse(problems: list[Problem]) -> int:
        for p in problems:
            print(f"rejected: {p.line()}", file=sys.stderr)
        if args.json:
            write_json(args.json, {"status": "rejected", "problems": [p.to_json() for p in problems]})
        return 2

    try:
        cfg = load_config(args.config)
        settings = repair_settings(cfg)
        mesh = meshio.load_mesh(args.input)
        size = size_problem(mesh.vertices, mesh.faces, args.units, customer=args.customer, file=name)
        if size is not None and size.severity == "error":
            return refuse([size])
        if size is not None:
            print(size.line(), file=sys.stderr)
        if args.units:
            mesh = trimesh.Trimesh(np.asarray(mesh.vertices) * UNITS_MM[args.units], mesh.faces, process=False)
        relief = args.relief is not None
        budget = Budget("repair", budget_seconds("repair", len(mesh.faces), cfg), args.customer, name)
        solid, rep = budget.run(repair_mesh, mesh, customer=args.customer, file=name, up=args.up, forward=args.forward,
                                relief=relief, relief_depth_mm=args.relief or None, settings=settings)
    except meshio.MeshFileError as exc:
        return refuse([exc.problem(args.customer)])
    except WrinkleprocError as exc:
        return refuse(exc.problems)
    except Exception as exc:  # noqa: BLE001  # a bug, not bad input: one line for the operator, the traceback on request
        print(f"internal error while repairing {name} ({type(exc).__name__}: {exc}); report it to the developers"
              + ("" if os.environ.get("WRINKLEPROC_DEBUG") else " (WRINKLEPROC_DEBUG=1 shows the traceback)."),
              file=sys.stderr)
        if os.environ.get("WRINKLEPROC_DEBUG"):
            traceback.print_exc()
            print(getattr(exc, "child_traceback", ""), file=sys.stderr)
        return 1
    out = Path(args.output)
    (meshio.save_ply if out.suffix.lower() == ".ply" else meshio.save_stl)(solid, out)
    if args.json:
        write_json(args.json, {"status": "ok", **rep.to_json(), "size_warning": size.to_json() if size else None})
    print(f"repaired {name}: {len(solid.faces)} triangles, volume {rep.proof['volume']:.1f} mm^3 -> {out}")
    for a in rep.actions:
        print(f"  - {a}")
    for w in rep.warnings:
        print(f"  [warning] {w}")
    return 0
