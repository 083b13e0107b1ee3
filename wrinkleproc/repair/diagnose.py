"""Diagnosis: what is wrong with a mesh (:func:`diagnose`, numbers for the report) and the
exact self-intersection test (:func:`self_intersecting_faces`, also inspection's check).

The self-intersection test casts a ray along every edge in Embree (a BVH: no grid to
degenerate on far-away or huge faces, the cause of the hang of issue 16) and verifies each
edge–face hit in float64 (docs/printing.md "The self-intersection test").
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.spatial import cKDTree

from wrinkleproc.embree import Scene
from wrinkleproc.meshops import (
    argsort_ints,
    boundary_loops,
    directed_edge_counts,
    duplicate_face_count,
    edge_counts,
    face_areas,
    face_components,
    faces_touching,
    signed_volumes,
    unique_ints,
)
from wrinkleproc.proximity import canonical_rows, faces_near, in_box, row_hash

#: brute-force bounding-box tests allowed per exact test (≈ 0.5 s)
_BOX_TESTS = 50_000_000

#: ray batches at least twice this long are cast in two threads
_THREAD_RAYS = 50_000

#: how many surfaces one edge's ray may pass before its faces are tested against their neighbours
_RAY_STEPS = 16


def self_intersecting_faces(vertices: np.ndarray, faces: np.ndarray, *, rays=None,
                            edges: tuple | None = None, contact: float | None = None) -> np.ndarray:
    """Mask (m,) of faces that cross a non-adjacent face (sharing no vertex), in float64.

    Two triangles cross exactly when an edge of one pierces the other, so a ray is cast
    along every edge (Embree, float32, robust mode, cut off at the edge's far end) and
    every face it meets — not only the first: each ray goes on past what it met — is a
    candidate partner of the faces on that edge.  Each candidate pair is then tested
    exactly in float64 (no shared vertex, each straddling the other's plane, an edge
    piercing the other's interior: Möller–Trumbore).  Touching or coplanar contacts do
    not count.  A BVH has no uniform grid to degenerate: faces 10⁶ sizes away or spanning
    the mesh cost what other faces cost (pymeshlab's grid took 65 s on a head with a
    planted spike, this test 5 s; docs/printing.md).  Coordinates go to float32 centred on
    the median vertex, scaled so the central 98 % of the mesh spans 100 units, so stray
    far-away data does not cost the head its precision.  ``rays``: the Embree intersector
    of a mesh with exactly these vertices and faces (``embree.intersector``), to share its scene;
    ``edges``: :func:`meshops.edge_counts` of ``faces`` when the caller has it (a sort of the 3m
    edges: 0.2 s at 384k faces); ``contact``: the crossing depth below which two faces only touch,
    for faces that are part of a larger mesh (its :func:`contact_tolerance`; these faces' own by
    default)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    out = np.zeros(len(f), dtype=bool)
    if len(f) == 0:
        return out
    edges, _, inv = edge_counts(f) if edges is None else edges
    he, hf, rest = _edge_ray_hits(v, f, edges, _Rays.of(rays) if rays is not None else _Rays.build(v, f))
    he, hf = _apart(f, edges, he, hf)  # most hits are the faces around an edge's own ends
    he, hf = _apart(f, edges, *_with_ring(f, he, hf))
    if len(he):  # a ray passes only one of faces lying on each other (duplicates): it meets them all
        he, hf = _apart(f, edges, *_with_coincident(v, f, he, hf))
    # the faces on each hit edge (two on a closed mesh) against the face its ray met
    rows, half_edges = _members(inv, he)
    pa, pb = half_edges // 3, hf[rows]
    contact = contact_tolerance(v, f) if contact is None else float(contact)
    if len(rest):  # rays that met too many surfaces (stacked layers, an edge in a flat base): their faces
        on_rest = np.zeros(len(edges), dtype=bool)  # against the faces near them (planes, bounding spheres)
        on_rest[rest] = True
        A = unique_ints(np.flatnonzero(on_rest[inv]) // 3)
        got = _near_pairs(v, f, A, contact)
        if got is None:
            out[A] = True  # unverifiable within the budget: reported (repair cuts them out and refills)
        else:
            pa, pb = np.concatenate([pa, got[0]]), np.concatenate([pb, got[1]])
    ha, hb = _crossing_pairs(v, f, pa, pb, contact)
    out[ha] = True
    out[hb] = True
    return out


def self_intersecting_faces_near(vertices: np.ndarray, faces: np.ndarray, mask: np.ndarray, *,
                                 rays=None, edges: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Crossing faces, tested where a face of ``mask`` takes part: the exact test
    (:func:`self_intersecting_faces`) on the faces that could touch a masked face
    (:func:`proximity.faces_near`, the masked ones included).  Every crossing pair with a masked
    face is found; a pair of other faces only when both lie in that neighbourhood.  When the
    neighbourhood is more than half the mesh (a third with ``rays``, the mesh's Embree intersector,
    which the full test shares) the full test runs instead (then cheaper than the subset's
    bookkeeping and its own scene); ``edges``: the mesh's :func:`meshops.edge_counts`, for it.
    Returns (crossing (m,), covered (m,)): the faces whose every possible crossing was tested
    (``mask``, or all faces after the full test)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    mask = np.asarray(mask, dtype=bool)
    out = np.zeros(len(f), dtype=bool)
    if not mask.any():
        return out, mask
    # the faces sharing a vertex with a masked one are among those near it (a vertex mark, ~50 ms
    # at 1M): when they are most of the mesh already, the neighbourhood is not worth finding (that
    # costs as much as a third of the full test when a decimation's new faces are everywhere)
    # with the mesh's own scene at hand the full test saves building one: it wins sooner
    limit = 0.35 if rays is not None else 0.5
    touching = faces_touching(f, mask, len(v))
    sel = faces_near(v, f, mask, touching=touching) if touching.mean() <= 0.9 * limit else None
    if sel is None or sel.mean() > limit:
        return self_intersecting_faces(v, f, rays=rays, edges=edges), np.ones(len(f), dtype=bool)
    used, inv = np.unique(f[sel], return_inverse=True)
    # contacts by the whole mesh's size, as the full test has them (the neighbourhood's own, smaller,
    # made float-resolution contacts crossings: 1,703 faces for the full test's 1,681 on a 1M head)
    out[sel] = self_intersecting_faces(v[used], inv.reshape(-1, 3), contact=contact_tolerance(v, f))
    return out, mask


#: crossings shallower than this share of the mesh's size are contacts (see contact_tolerance)
_CONTACT = 2.0 ** -20


def contact_tolerance(v: np.ndarray, f: np.ndarray) -> float:
    """How far a face must pass through another's plane, on both sides, to cross it: 2^-20 of
    the size of the central 98 % of the mesh's vertices (0.14 µm for a 150 mm print; stray
    far-away data does not widen it).  Shallower 'crossings' are contacts at float
    resolution — the output STL stores float32 (8 nm steps at 100 mm), and a decimation's or
    a boolean's collapses leave thousands of them, which float32 rays find or miss depending
    on the scene's origin; no printer resolves them (layers are 16 µm and more)."""
    used = np.zeros(len(v), dtype=bool)
    used[f.ravel()] = True
    if not used.any():
        return 0.0
    lo, hi = np.quantile(v[used], [0.01, 0.99], axis=0)
    return _CONTACT * float((hi - lo).max())


def _apart(f: np.ndarray, edges: np.ndarray, he: np.ndarray, hf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hits (edge he[i] met face hf[i]) on faces that share no vertex with the edge."""
    fh, a, b = f[hf], edges[he, 0], edges[he, 1]
    shared = np.zeros(len(hf), dtype=bool)
    for c in range(3):  # by columns (numpy reduces a short last axis slowly: meshops.all_of)
        shared |= (fh[:, c] == a) | (fh[:, c] == b)
    return he[~shared], hf[~shared]


def _near_pairs(v: np.ndarray, f: np.ndarray, A: np.ndarray, contact: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Pairs (a in A, b) of faces that may cross: the faces of A lying in a common plane (a flat
    base's cap) with the faces that reach that plane (:func:`_in_plane_pairs`); the others by
    bounding spheres (centroid, farthest corner): a KD-tree of the centroids of the
    ordinary faces (radius up to the 99.9th percentile), and every larger face (a plinth's, a
    cut's: few) with every face of A; None beyond ``_BOX_TESTS`` pairs."""
    tri = v[f]
    centre = tri.mean(axis=1)
    rad = np.linalg.norm(tri - centre[:, None, :], axis=2).max(axis=1)
    r_max = float(np.quantile(rad, 0.999))
    big = np.flatnonzero(rad > r_max)
    # a large face's sphere holds every face within its size (a 4M-triangle head's base cap: 10^5
    # faces each, beyond the budget); the faces that can cross it are those that reach its plane
    flat_a, flat_b, A = _in_plane_pairs(v, f, A, contact)
    if len(A) == 0:
        return flat_a, flat_b
    reach = rad[A] + r_max
    # the tree holds only the centroids that can lie within reach of a face of A: inside the box
    # of A's centroids grown by the largest reach (a flat base's edges: not the whole head)
    lo, hi = centre[A].min(axis=0) - reach.max(), centre[A].max(axis=0) + reach.max()
    small = np.flatnonzero((rad <= r_max) & in_box(centre, lo, hi))
    tree = cKDTree(centre[small])
    n = tree.query_ball_point(centre[A], reach, return_length=True)
    if int(n.sum()) + len(A) * len(big) + len(flat_a) > _BOX_TESTS:
        return None
    lists = tree.query_ball_point(centre[A], reach)
    near = small[np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])] if n.sum() else np.zeros(0, np.int64)
    return (np.concatenate([np.repeat(A, n), np.repeat(A, len(big)), flat_a]),
            np.concatenate([near, np.tile(big, len(A)), flat_b]))


def _in_plane_pairs(v: np.ndarray, f: np.ndarray, A: np.ndarray, tol: float,
                    planes: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (a, b) whose bounding boxes overlap, for the faces a of A that lie in a common
    plane (every corner within ``tol`` of the plane of the largest of them; up to ``planes``
    planes), b among the faces that reach that plane's slab (the slab as thick as its faces'
    corners lie off the plane).  Every face crossing such an a is among them: a crossing shares
    a point with a, which lies in the slab.  Returns (a, b, the faces of A in no plane)."""
    got_a, got_b = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    left, alone = np.asarray(A, dtype=np.int64), []
    while len(left) > 1 and len(got_a) <= planes:
        t = v[f[left]]
        nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        size = np.linalg.norm(nrm, axis=1)
        k = int(np.argmax(size))
        if size[k] == 0.0:
            break
        unit = nrm[k] / size[k]
        off = np.abs(t @ unit - float(unit @ t[k, 0])).max(axis=1)
        on = off <= tol
        if on.sum() < 2:  # the largest face is alone in its plane: the spheres' search has it
            if len(alone) >= planes:
                break
            alone.append(left[k])
            left = np.delete(left, k)
            continue
        slab = float(off[on].max())
        d = v @ unit - float(unit @ t[k, 0])
        d0, d1, d2 = d[f[:, 0]], d[f[:, 1]], d[f[:, 2]]  # column by column (see meshops.all_of)
        near = np.flatnonzero((np.minimum(np.minimum(d0, d1), d2) <= slab)
                              & (np.maximum(np.maximum(d0, d1), d2) >= -slab))
        if on.sum() * len(near) > _BOX_TESTS:
            break
        a, b = _box_pairs(v, f, left[on], near)
        got_a.append(a)
        got_b.append(b)
        left = left[~on]
    return np.concatenate(got_a), np.concatenate(got_b), np.concatenate([np.asarray(alone, np.int64), left])


def _with_ring(f: np.ndarray, he: np.ndarray, hf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hits (edge he[i] met face hf[i]) with every face sharing a vertex with a face met
    added.  Where two edges cross (within float32 rounding: the skew edges of a fold, a pleat
    a decimation left), the float32 ray may meet the neighbour across the edge or around the
    vertex instead of the face it crosses in float64; the exact test then decides among them."""
    if len(he) == 0:
        return he, hf
    at = (3 * hf[:, None] + np.arange(3)).ravel()  # the corners of each face met
    rows, corners = _members_at(f.ravel(), at)  # the faces around each
    return np.repeat(he, 3)[rows], corners // 3


def _with_coincident(v: np.ndarray, f: np.ndarray, he: np.ndarray, hf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hits (edge he[i] met face hf[i]) with every face at the same three corner positions
    as a face met added (a duplicate, or the shared face of two joined solids)."""
    canon = canonical_rows(v)  # one index per distinct position
    # one hash per set of corner positions: a collision only adds a candidate pair, which the exact
    # test decides (exact keys took np.unique over rows past 2^21 vertices: 10 s of a 4.2M-face test)
    key = row_hash(np.sort(canon[f], axis=1))
    rows, faces_ = _members_at(key, hf)
    return he[rows], faces_


def _members(labels: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every position j with labels[j] == wanted[i], for each i, flat: (i, j) per member."""
    order = argsort_ints(labels)
    ls = labels[order]
    first = np.searchsorted(ls, wanted, "left")
    n = np.searchsorted(ls, wanted, "right") - first
    return _spread(order, first, n)


def _members_at(labels: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_members` of ``labels[at]``: the values wanted given by where they are, so each one's
    run of equal labels is known from the sort, without a search (two binary searches of 0.9M
    values in 4.2M took 2 s)."""
    order = argsort_ints(labels)  # vertex indices packed; 64-bit row hashes by the stable argsort
    ls = labels[order]
    new = np.r_[True, ls[1:] != ls[:-1]]
    start = np.flatnonzero(new)
    run = np.empty(len(labels), dtype=np.int64)
    run[order] = np.cumsum(new) - 1
    r = run[at]
    return _spread(order, start[r], np.diff(np.r_[start, len(labels)])[r])


def _spread(order: np.ndarray, first: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(i, order[first[i] + t]) for t < n[i], flat."""
    rows = np.repeat(np.arange(len(first)), n)
    return rows, order[np.repeat(first, n) + np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)]


class _Rays:
    """Ray casts in the mesh's own coordinates against an Embree scene built in float32 from
    ``(vertices - origin) * scale``: each ray stops at ``far``; returns (face or -1, distance)."""

    def __init__(self, scene, origin: np.ndarray, scale: float):
        self.scene, self.origin, self.scale = scene, np.asarray(origin, dtype=np.float64), float(scale)

    @classmethod
    def build(cls, v: np.ndarray, f: np.ndarray) -> "_Rays":
        """A robust scene centred on the median vertex, the central 98 % of the mesh 100 units
        across: stray far-away data does not cost the rest its float32 precision."""
        lo, centre, hi = np.quantile(v, [0.01, 0.5, 0.99], axis=0)
        scale = 100.0 / max(float((hi - lo).max()), 1e-300)
        # embree.Scene: the arrays handed to Embree (embreex's TriangleMesh copies them one element
        # at a time, 0.7-2.5 s at 1M); robust, the same hits (tests/test_printprep.py)
        return cls(Scene(((v - centre) * scale).astype(np.float32), f), centre, scale)

    @classmethod
    def of(cls, rays) -> "_Rays":
        """Over the scene of the Embree intersector of the same mesh (``embree.intersector``: one
        scene for inspection's rays and the report's previews)."""
        wrap = rays._scene  # embree.ScaledScene (or trimesh's _EmbreeWrap): .scene, .origin, .scale
        return cls(wrap.scene, wrap.origin, wrap.scale)

    def ulp(self, p: np.ndarray) -> np.ndarray:
        """A safe step at points p (n, 3): a few float32 steps of the scaled coordinates."""
        q = np.abs((p - self.origin) * self.scale)
        return 2e-5 * np.maximum(1.0, np.maximum(np.maximum(q[:, 0], q[:, 1]), q[:, 2]) / 100.0) / self.scale

    def cast(self, o: np.ndarray, d: np.ndarray, far: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Large batches in two threads (Embree's run releases the GIL: 2.5 -> 1.1 s for 2M rays)."""
        o = ((o - self.origin) * self.scale).astype(np.float32)
        d = d.astype(np.float32)
        far = (np.maximum(far, 0.0) * self.scale).astype(np.float32)
        if isinstance(self.scene, Scene):  # casts on two threads itself
            prim, tfar = self.scene.cast(o, d, far)
            return prim, tfar.astype(np.float64) / self.scale
        if len(o) < 2 * _THREAD_RAYS:
            return self._run(o, d, far)
        h = len(o) // 2
        with ThreadPoolExecutor(2) as pool:
            first = pool.submit(self._run, o[:h], d[:h], far[:h])
            p2, t2 = self._run(o[h:], d[h:], far[h:])
            p1, t1 = first.result()
        return np.concatenate([p1, p2]), np.concatenate([t1, t2])

    def _run(self, o: np.ndarray, d: np.ndarray, far: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        res = self.scene.run(o, d, dists=far, output=1)
        return res["primID"].astype(np.int64), res["tfar"].astype(np.float64) / self.scale


def _edge_ray_hits(v: np.ndarray, f: np.ndarray, edges: np.ndarray, rays: _Rays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (edge, face) where a ray cast from an edge's first vertex toward its second
    meets a face before the far end: (edge indices, face indices, edges still unfinished
    after ``_RAY_STEPS`` hits).  A small offset at both ends keeps the faces around the
    edge's own vertices out (those share a vertex and could not count anyway); no larger,
    so a crossing a hair from an edge's end is still seen."""
    a = v[edges[:, 0]]
    d = v[edges[:, 1]] - a
    L = np.linalg.norm(d, axis=1)
    d = np.divide(d, L[:, None], out=np.zeros_like(d), where=L[:, None] > 0)
    eps = rays.ulp(a)
    t = eps.copy()
    step = eps.copy()
    last = np.full(len(edges), -1, dtype=np.int64)
    live = np.flatnonzero(L > 3.0 * eps)
    got_e, got_f = [], []
    for _ in range(_RAY_STEPS):
        if len(live) == 0:
            break
        prim, dist = rays.cast(a[live] + d[live] * t[live, None], d[live], L[live] - eps[live] - t[live])
        hit = prim >= 0
        idx, tri = live[hit], prim[hit]
        got_e.append(idx)
        got_f.append(tri)
        stuck = last[idx] == tri  # met the same face again (float32): step farther each time
        step[idx] = np.where(stuck, 4.0 * step[idx], eps[idx])
        last[idx] = tri
        t[idx] += dist[hit] + step[idx]  # on past what it met
        live = idx[t[idx] < L[idx] - 2.0 * eps[idx]]
    cat = (lambda x: np.concatenate(x) if x else np.zeros(0, dtype=np.int64))
    return cat(got_e), cat(got_f), live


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


def _crossing_pairs(v: np.ndarray, f: np.ndarray, a: np.ndarray, b: np.ndarray, contact: float = 0.0,
                    chunk: int = 2_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Of the face pairs (a[i], b[i]), those that cross: overlapping bounding boxes, no
    shared vertex, each straddling the other's plane by more than ``contact`` (a length), an
    edge of one piercing the other's interior (float64).  Cheap rejections first; the edge
    tests run on the few left."""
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
        keep = _straddles(ta, tb, contact) & _straddles(tb, ta, contact)
        pa, pb, ta, tb = pa[keep], pb[keep], ta[keep], tb[keep]
        if len(pa) == 0:
            continue
        hit = _edges_cross(ta, tb) | _edges_cross(tb, ta)
        ha.append(pa[hit])
        hb.append(pb[hit])
    if not ha:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(ha), np.concatenate(hb)


def _straddles(t1: np.ndarray, t2: np.ndarray, contact: float = 0.0, rel: float = 1e-9) -> np.ndarray:
    """(p,) bool: do the corners of t2[i] lie on both sides of t1[i]'s plane, beyond ``contact``
    and ``rel`` x the pair's size?  Corners within that of the plane are on it: a face that only
    touches the plane, or lies in it (the faces of a flat base, 1e-13 mm apart after a cut),
    does not cross."""
    n = np.cross(t1[:, 1] - t1[:, 0], t1[:, 2] - t1[:, 0])
    nn = np.linalg.norm(n, axis=1)
    d = np.einsum("pkj,pj->pk", t2 - t1[:, :1, :], n) / np.where(nn > 0, nn, np.inf)[:, None]
    size = np.maximum(np.ptp(t1, axis=1).max(axis=1), np.ptp(t2, axis=1).max(axis=1))
    tol = np.maximum(rel * size, contact)
    return (d.min(axis=1) < -tol) & (d.max(axis=1) > tol)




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
    dcounts, _ = directed_edge_counts(faces, ec)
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
        self_intersecting_faces=int(self_intersecting_faces(vertices, faces, edges=ec).sum()) if self_intersections
        else None,
    )
    return out
