"""Distances and closest points on triangle meshes as arrays: point to triangle (exact,
vectorised row by row), the closest surface point near a point, vertices matched between two
states of a mesh (and within one, by a 64-bit hash of each row), the faces a change touched, the faces that could touch a set of faces, and the faces near polylines.
Split from :mod:`wrinkleproc.meshops` (the topology and manifold3d conversions stay there)."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from wrinkleproc.meshops import all_of, any_of, faces_in, faces_touching, vertex_mark


def in_box(P: np.ndarray, lo, hi, *, strict: bool = False) -> np.ndarray:
    """(k,) bool: rows of P inside [lo, hi] (``strict``: the open box), by columns (numpy reduces the
    short axis of an (n, 3) array several times slower)."""
    out = np.ones(len(P), dtype=bool)
    for ax in range(3):
        c = P[:, ax]
        out &= (c > lo[ax]) & (c < hi[ax]) if strict else (c >= lo[ax]) & (c <= hi[ax])
    return out


def point_triangle_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(k,) distances from points p (k, 3) to triangles (a, b, c) (k, 3 each), row by row."""
    p = np.asarray(p, dtype=np.float64)
    q = _closest_to_origin(a - p, b - p, c - p)
    return np.sqrt(np.einsum("ij,ij->i", q, q))


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(k, 3) closest points to p ((k, 3), or (3,) for all rows) on triangles (a, b, c)
    (k, 3 each), by Voronoi regions of the triangle (Ericson, Real-Time Collision
    Detection §5.1.5; degenerate triangles fall back to their nearest corner or edge)."""
    p = np.broadcast_to(np.asarray(p, dtype=np.float64), a.shape)
    return p + _closest_to_origin(a - p, b - p, c - p)


def _closest_to_origin(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(k, 3) closest points to the origin on triangles (a, b, c) given relative to the query
    point (Ericson §5.1.5 with p = 0: half the temporaries of the general form, 2x faster)."""
    ab, ac = b - a, c - a
    d1, d2 = -np.einsum("ij,ij->i", ab, a), -np.einsum("ij,ij->i", ac, a)
    d3, d4 = -np.einsum("ij,ij->i", ab, b), -np.einsum("ij,ij->i", ac, b)
    d5, d6 = -np.einsum("ij,ij->i", ab, c), -np.einsum("ij,ij->i", ac, c)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        q = a + ab * v[:, None] + ac * w[:, None]  # interior
        # edges
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
    e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    q = np.where(e_bc[:, None], b + (c - b) * t_bc[:, None], q)
    q = np.where(e_ac[:, None], a + ac * t_ac[:, None], q)
    q = np.where(e_ab[:, None], a + ab * t_ab[:, None], q)
    # corners
    q = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, q)
    q = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, q)
    q = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, q)
    return q


def closest_point_near(vertices: np.ndarray, faces: np.ndarray, point: np.ndarray,
                       radius: float) -> tuple[np.ndarray, int] | None:
    """The closest point on the surface to ``point`` (3,) and its face, searched among the
    faces with a vertex within ``radius`` (a box) of it, the search box doubled up to 8x
    until faces are found; None when none are.  A box test over the vertices costs
    milliseconds at 1M triangles, where an R-tree over all faces costs seconds to build:
    for a handful of queries near the surface (a wrinkle's centre) this is the cheap way."""
    p = np.asarray(point, dtype=np.float64)
    for r in radius * 2.0 ** np.arange(4):
        near = np.all(np.abs(vertices - p) <= r, axis=1)
        cand = np.flatnonzero(near[faces].any(axis=1))
        if len(cand):
            a, b, c = (vertices[faces[cand, i]] for i in range(3))
            cp = closest_on_triangles(p, a, b, c)
            i = int(np.argmin(np.linalg.norm(cp - p, axis=1)))
            return cp[i], int(cand[i])
    return None


def mix64(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser over uint64 values: every input bit reaches every output bit."""
    with np.errstate(over="ignore"):
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return x ^ (x >> np.uint64(31))


def row_hash(a: np.ndarray) -> np.ndarray:
    """(k,) uint64 hash of the rows of a (k, 3) array of 64-bit values (their bits as they are;
    equal rows, equal hashes).  Mixed, not multiplied: coordinates from float32 scans end in 29
    zero bits, whose high bits a plain multiply would drop."""
    b = np.ascontiguousarray(a).reshape(-1, 3).view(np.uint64)
    return mix64(b[:, 0] ^ mix64(b[:, 1] ^ mix64(b[:, 2])))


def match_rows(V: np.ndarray, Vo: np.ndarray) -> np.ndarray:
    """For each row of Vo, the index of the bit-identical row of V (-1 if none): a 64-bit
    hash of the coordinates' bits, sorted, then verified."""
    hi, ho = row_hash(np.asarray(V, dtype=np.float64)), row_hash(np.asarray(Vo, dtype=np.float64))
    order = np.argsort(hi, kind="stable")
    hs = hi[order]
    pos = np.minimum(np.searchsorted(hs, ho), len(V) - 1)
    cand = order[pos]
    ok = (hs[pos] == ho) & np.all(V[cand] == Vo, axis=1)
    return np.where(ok, cand, -1)


def canonical_rows(V: np.ndarray) -> np.ndarray:
    """For each row of V, the index of the first bit-identical row (``match_rows(V, V)`` from one
    sort of the rows' hashes, no search: 1 -> 0.3 s at 2.1M vertices); verified, a row whose hash
    collides with another's is its own."""
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    if len(V) == 0:
        return np.zeros(0, dtype=np.int64)
    hv = row_hash(V)
    order = np.argsort(hv, kind="stable")
    hs = hv[order]
    at = np.arange(len(V))
    starts = np.maximum.accumulate(np.where(np.r_[True, hs[1:] != hs[:-1]], at, 0))
    canon = np.empty(len(V), dtype=np.int64)
    canon[order] = order[starts]
    return np.where(np.all(V[canon] == V, axis=1), canon, at)


def match_points(V: np.ndarray, Vo: np.ndarray, tol: float) -> np.ndarray:
    """For each row of Vo, the index of a row of V within ``tol`` (the nearest; -1 if none)."""
    if len(V) == 0 or len(Vo) == 0:
        return np.full(len(Vo), -1, dtype=np.int64)
    d, i = cKDTree(V).query(Vo, distance_upper_bound=tol)
    return np.where(np.isfinite(d), i, -1).astype(np.int64)


def changed_faces(vertices: np.ndarray, faces: np.ndarray, ref_vertices: np.ndarray, ref_faces: np.ndarray,
                  tol: float) -> np.ndarray:
    """(m,) bool: faces of a mesh that are not faces of a reference mesh, comparing by
    geometry (each corner within ``tol`` of the reference face's corner), not by index:
    whatever a stage did, a face it moved, added or re-triangulated counts as changed.
    When ``faces`` use under half the vertices (a few faces of a large mesh), only theirs are
    matched, against the reference vertices in their box grown by ``tol``, and compared with
    the reference faces on those vertices: a small tree and a few keys, not the whole mesh's."""
    V = np.asarray(vertices, dtype=np.float64)
    R = np.asarray(ref_vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    ref_faces = np.asarray(ref_faces, dtype=np.int64).reshape(-1, 3)
    used = np.flatnonzero(vertex_mark(faces, len(V)))
    if 2 * len(used) >= len(V) or len(R) == 0:
        idx = match_points(R, V, tol)
    else:
        idx = np.full(len(V), -1, dtype=np.int64)
        Vu = V[used]
        lo, hi = Vu.min(axis=0) - tol, Vu.max(axis=0) + tol
        box = in_box(R, lo, hi)
        near = np.flatnonzero(box)
        got = match_points(R[near], Vu, tol)
        idx[used] = np.where(got >= 0, near[np.maximum(got, 0)], -1)
        ref_faces = ref_faces[all_of(box, ref_faces)]  # a face matched lies on matched vertices only
    mapped = idx[faces]
    kept = (mapped >= 0).all(axis=1)
    out = np.ones(len(faces), dtype=bool)
    out[kept] = ~faces_in(mapped[kept], ref_faces, len(R))
    return out


def faces_near(vertices: np.ndarray, faces: np.ndarray, mask: np.ndarray, *,
               touching: np.ndarray | None = None) -> np.ndarray:
    """(m,) bool: the faces that could touch a face in ``mask`` (those included), by
    bounding spheres (centroid, farthest corner): two triangles whose spheres are apart
    cannot meet.  Only faces whose bounding box meets the masked faces' box are looked at (a
    face that touches one lies partly inside it: a few masked faces of a large mesh cost what
    their neighbourhood costs).  Among those, faces far larger than the rest (a plinth's, a
    cut plane's) are always included and searched around one by one, so the query radius
    stays that of ordinary faces; ordinary faces are tested by their distance to the nearest
    masked centroid (those sharing a vertex with a masked face are near without a test: their
    spheres meet there; ``touching``: :func:`faces_touching` of ``mask`` when the caller has it)."""
    mask = np.asarray(mask, dtype=bool)
    out = mask.copy()
    if not mask.any() or mask.all():
        return out
    faces = np.asarray(faces)
    vertices = np.asarray(vertices)
    out |= faces_touching(faces, mask, len(vertices)) if touching is None else touching
    cand = np.flatnonzero((boxes_meet(vertices, faces, vertices[faces[mask].ravel()]) & ~out) | mask)  # and the masked
    tri = vertices[faces[cand]]
    centre = tri.mean(axis=1)
    rad = np.linalg.norm(tri - centre[:, None, :], axis=2).max(axis=1)
    big = rad > 4.0 * float(np.percentile(rad, 99))  # refined regions make the median small: not a measure of "big"
    out[cand[big]] = True
    small = np.flatnonzero(~big)  # positions in cand
    if len(small) == 0:
        return out
    r_small = float(rad[small].max())
    is_m = mask[cand]
    m_small = np.flatnonzero(is_m & ~big)
    ask = small[~out[cand[small]]]
    if len(m_small) and len(ask):
        reach = float(rad[m_small].max()) + r_small
        d, _ = cKDTree(centre[m_small]).query(centre[ask], distance_upper_bound=reach)
        out[cand[ask[np.isfinite(d)]]] = True
    m_big = np.flatnonzero(is_m & big)
    if len(m_big):  # few (a plinth's, a cut's): their neighbourhoods one by one
        hits = cKDTree(centre[small]).query_ball_point(centre[m_big], rad[m_big] + r_small)
        near = [np.asarray(h, dtype=np.int64) for h in hits]
        out[cand[small[np.concatenate(near)]]] = True
    return out


def boxes_meet(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(m,) bool: faces whose bounding box meets the bounding box of ``points`` (k, 3): a face
    misses it only when its three corners lie beyond the same side (a 6-bit side code per
    vertex, and-ed over the corners: no (m, 3, 3) gather)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    code = np.zeros(len(vertices), dtype=np.uint8)
    for k in range(3):
        code |= (vertices[:, k] < lo[k]).astype(np.uint8) << (2 * k)
        code |= (vertices[:, k] > hi[k]).astype(np.uint8) << (2 * k + 1)
    c = code[faces]
    return (c[:, 0] & c[:, 1] & c[:, 2]) == 0


def faces_near_lines(vertices: np.ndarray, faces: np.ndarray, lines: list[tuple[np.ndarray, float]],
                     edges: float = 2.0) -> np.ndarray:
    """(m,) bool: faces with a vertex within ``radius`` (+ ``edges`` local edge lengths) of a
    polyline.  ``lines`` = [(points (k, 3), radius)], same units as the mesh (the wrinkles'
    regions: locked by the decimation, named by the inspection's crossing check)."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    near_v = np.zeros(len(V), dtype=bool)
    if len(F) == 0:
        return np.zeros(0, dtype=bool)
    lines = [(np.asarray(p, dtype=np.float64), float(r)) for p, r in lines]
    lines = [(p, r) for p, r in lines if len(p) >= 2 and r > 0]
    if not lines:
        return np.zeros(len(F), dtype=bool)
    # the vertices and faces inside the box around every line, once (the whole mesh once, not a
    # pass over it per wrinkle); each wrinkle's own box is searched within them
    lo = np.min([p.min(axis=0) - 3 * r for p, r in lines], axis=0)
    hi = np.max([p.max(axis=0) + 3 * r for p, r in lines], axis=0)
    in_all = np.flatnonzero(in_box(V, lo, hi))
    V_all = V[in_all]
    F_all = F[any_of(vertex_mark(in_all, len(V)), F)]
    for p, radius in lines:  # a few wrinkles, not faces
        box = in_all[in_box(V_all, p.min(axis=0) - 3 * radius, p.max(axis=0) + 3 * radius)]
        if len(box) == 0:
            continue
        fb = F_all[any_of(vertex_mark(box, len(V)), F_all)]
        e = np.linalg.norm(V[fb[:, 0]] - V[fb[:, 1]], axis=1)
        band = float(radius + edges * (np.percentile(e, 95) if len(e) else 0.0))
        step = max(band / 8.0, 1e-9)  # polyline samples: distance to samples within step/2 of the true one
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
        s = np.r_[0.0, np.cumsum(seg)]
        ts = np.linspace(0.0, s[-1], max(2, math.ceil(s[-1] / step) + 1))
        q = np.column_stack([np.interp(ts, s, p[:, j]) for j in range(3)])
        d, _ = cKDTree(q).query(V[box], distance_upper_bound=band + step, workers=2)
        near_v[box[np.isfinite(d)]] = True
    return any_of(near_v, F)
