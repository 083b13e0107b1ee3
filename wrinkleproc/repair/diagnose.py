"""Diagnosis: what is wrong with a mesh (:func:`diagnose`, numbers for the report) and the
exact self-intersection test (:func:`self_intersecting_faces`, also inspection's check).

pymeshlab's test uses a uniform grid over the bounding box; faces far away or spanning the
mesh make it quadratic (the cause of the hang of issue 16, docs/printing.md "The
self-intersection test and its slow cases"): they are kept out of it and tested here.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from wrinkleproc import meshlab
from wrinkleproc.meshops import (boundary_loops, directed_edge_counts, duplicate_face_count, edge_counts,
                                 face_areas, face_components, signed_volumes, submesh, unit_vector)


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
        sv, sf = submesh(v, f, ~special)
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
        yield S[g], unit_vector(n[g].mean(axis=0)), float(np.median(d[g]))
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
