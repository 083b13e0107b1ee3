"""Basic operations on triangle meshes as arrays: one home for each (issue 15).

Every stage (repair, carving, layout, inspection, thickening, decimation) works on
``vertices (n, 3) float64`` and ``faces (m, 3) int64``; the small array functions they
share live here, in the style of ``trimesh.triangles`` / ``trimesh.grouping``: pure,
vectorised, no Python loops over faces or vertices.  The conversions to and from
manifold3d (float32 / uint32, as it stores them) live here too, so that no stage writes
them again.  Distances and closest points (to triangles, between vertex sets, faces near
others) are in :mod:`wrinkleproc.proximity`.
"""

from __future__ import annotations

import manifold3d as m3
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

#: edge keys pack two vertex indices (< 2**31) into one int64: (lo << 32) | hi
KEY_SHIFT = np.int64(32)
KEY_MASK = (np.int64(1) << KEY_SHIFT) - 1


# --------------------------------------------------------------------------- sets of integers


def unique_ints(a: np.ndarray) -> np.ndarray:
    """``np.unique(a)`` of an integer array (sorted distinct values, flattened) by one sort.
    numpy >= 2.3 answers ``np.unique`` without ``return_*`` flags from a hash table, slower
    than a sort for the stages' index arrays: 16-48x for shuffled face corners and 50-125x
    for distinct edge keys at 10^5-10^6 faces (numpy 2.4.6, benchmarks/bench_unique.py), 6x
    for a scan's faces in their own order (bruno's solid: 0.042 against 0.007 s)."""
    s = np.sort(np.asarray(a).ravel())
    if len(s) < 2:
        return s
    keep = np.empty(len(s), dtype=bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]


def argsort_ints(a: np.ndarray) -> np.ndarray:
    """``np.argsort(a, kind="stable")`` of a 1-D array of non-negative integers: one sort of the
    values packed with their positions (``value << bits | position``) where that fits in 63
    bits, the stable argsort otherwise.  numpy sorts int64 values several times faster than it
    argsorts them stably (a 1M mesh's 2.85M face corners: 0.13-0.20 -> 0.03-0.07 s, with and
    without AVX-512); the permutation is the same."""
    a = np.asarray(a)
    n = len(a)
    if n < 2 or a.ndim != 1 or a.dtype.kind not in "iu":
        return np.argsort(a, kind="stable")
    bits = (n - 1).bit_length()
    if int(a.min()) < 0 or int(a.max()).bit_length() + bits > 63:
        return np.argsort(a, kind="stable")
    k = (a.astype(np.int64) << bits) | np.arange(n, dtype=np.int64)
    k.sort()
    return k & ((1 << bits) - 1)


def union_ints(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.union1d(a, b)`` of integer arrays (:func:`unique_ints` of both)."""
    return unique_ints(np.concatenate([np.asarray(a).ravel(), np.asarray(b).ravel()]))


# --------------------------------------------------------------------------- per face


def face_cross(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) cross products (b − a) × (c − a): direction = face normal, length = 2 × area."""
    # np.cross's own products and differences, written out on the corners' columns: the same
    # bits, without its (m, 3, 3) gather and axis shuffles (a third of the time at 1M faces;
    # np.take gathers rows twice as fast as fancy indexing)
    a = np.take(vertices, faces[:, 0], axis=0)
    u = np.take(vertices, faces[:, 1], axis=0) - a
    w = np.take(vertices, faces[:, 2], axis=0) - a
    out = np.empty_like(u)
    out[:, 0] = u[:, 1] * w[:, 2] - u[:, 2] * w[:, 1]
    out[:, 1] = u[:, 2] * w[:, 0] - u[:, 0] * w[:, 2]
    out[:, 2] = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
    return out


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) triangle areas."""
    if len(faces) == 0:
        return np.zeros(0)
    return 0.5 * np.linalg.norm(face_cross(vertices, faces), axis=1)


def surface_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Total area of the faces."""
    return float(face_areas(vertices, faces).sum())


def unit(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` scaled to length 1 (zero rows stay zero)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v, dtype=np.float64), where=n > 0)


def unit_vector(x) -> np.ndarray:
    """One direction (3,) scaled to length 1; a zero or non-finite one becomes +z."""
    x = np.asarray(x, dtype=np.float64)
    n = np.linalg.norm(x)
    return x / n if n > 0 and np.isfinite(n) else np.array([0.0, 0.0, 1.0])


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) unit face normals (zero for degenerate faces)."""
    return unit(face_cross(vertices, faces))


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, n_vertices: int | None = None) -> np.ndarray:
    """Area-weighted smooth vertex normals, (n, 3) unit (zero rows for unused vertices)."""
    n = len(vertices) if n_vertices is None else n_vertices
    fn = face_cross(vertices, faces)  # |fn| = 2 * area: area weighting for free
    out = np.zeros((n, 3))
    for j in range(3):  # the three corners, not the faces
        for c in range(3):
            out[:, c] += np.bincount(faces[:, j], fn[:, c], minlength=n)
    return unit(out)


def signed_volumes(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray | None = None) -> np.ndarray:
    """Signed volume per component (k,) (or a 1-array for the whole mesh); > 0 = outward."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    if labels is None:
        return np.array([vol.sum()])
    return np.bincount(labels, weights=vol)


# --------------------------------------------------------------------------- edges


def edges_of(faces: np.ndarray) -> np.ndarray:
    """Directed edges (3m, 2) of faces (m, 3): (a,b), (b,c), (c,a) per face, face-major."""
    return faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)


def edge_key(a: np.ndarray, b: np.ndarray, *, directed: bool = False) -> np.ndarray:
    """One int64 key per edge (a, b) (indices < 2**31): fast 1-D uniques and lookups
    instead of ``np.unique(axis=0)``.  Undirected by default (the key of (a, b) and
    (b, a) is the same)."""
    a = np.asarray(a).astype(np.int64)
    b = np.asarray(b).astype(np.int64)
    if directed:
        return (a << KEY_SHIFT) | b
    return (np.minimum(a, b) << KEY_SHIFT) | np.maximum(a, b)


def key_vertices(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two vertex indices of edge keys (inverse of :func:`edge_key`)."""
    return keys >> KEY_SHIFT, keys & KEY_MASK


def edge_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected unique edges (e, 2), how many faces use each (e,), inverse (3m,)."""
    d = edges_of(faces)
    keys, inv, counts = np.unique(edge_key(d[:, 0], d[:, 1]), return_inverse=True, return_counts=True)
    uniq = np.column_stack(key_vertices(keys))
    return uniq, counts, inv.reshape(-1)


def directed_edge_counts(faces: np.ndarray, _counts: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """How many faces traverse each distinct directed edge the same way, and the inverse: the
    index of each of the 3m directed edges into those counts.  ``_counts`` is
    :func:`edge_counts` of ``faces`` when the caller has it already: the directed edges are
    then its edges and a direction bit, counted without a second sort (0.5 s at 1M faces)."""
    d = edges_of(faces)
    if _counts is None:
        _, inv, counts = np.unique(edge_key(d[:, 0], d[:, 1], directed=True), return_inverse=True,
                                   return_counts=True)
        return counts, inv.reshape(-1)
    slot = 2 * np.asarray(_counts[2]) + (d[:, 0] > d[:, 1])  # an edge and its direction
    counts = np.bincount(slot, minlength=2 * len(_counts[0]))
    present = counts > 0
    return counts[present], (np.cumsum(present) - 1)[slot]


def closed_oriented(faces: np.ndarray) -> bool:
    """Is every edge used by exactly two faces, once each way (closed, consistently oriented)?"""
    d = edges_of(np.asarray(faces, dtype=np.int64))
    k = np.sort(edge_key(d[:, 0], d[:, 1], directed=True))
    if len(k) == 0 or (k[1:] == k[:-1]).any():
        return False
    # the directed edges are distinct: each one's reverse is among them iff the reversed keys,
    # sorted, are the keys (a second sort: cache-friendly, unlike a searchsorted of 3m random keys)
    return bool(np.array_equal(k, np.sort(edge_key(d[:, 1], d[:, 0], directed=True))))


def duplicate_face_count(faces: np.ndarray) -> int:
    """Number of faces repeating another face's vertex set."""
    if len(faces) < 2:
        return 0
    k = np.sort(_face_keys(faces, int(np.max(faces)) + 1))  # one key per vertex set (a lexsort: 3x the time)
    return int((k[1:] == k[:-1]).sum())


def all_of(mask: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m,) bool: all three corners of each face in ``mask`` (``mask[F].all(axis=1)`` by
    columns: numpy reduces a short last axis slowly, 3-4x the time at 1M faces)."""
    return mask[F[:, 0]] & mask[F[:, 1]] & mask[F[:, 2]]


def any_of(mask: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m,) bool: ``mask[F].any(axis=1)`` by columns (see :func:`all_of`)."""
    return mask[F[:, 0]] | mask[F[:, 1]] | mask[F[:, 2]]


def vertex_mark(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(n_vertices,) bool: the vertices ``faces`` use."""
    mark = np.zeros(n_vertices, dtype=bool)
    mark[np.asarray(faces).ravel()] = True
    return mark


def compact(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """(the vertices ``faces`` use, sorted; the faces renumbered to them): np.unique's answer
    by a mark and a running count instead of a sort of 3m indices."""
    mark = vertex_mark(faces, n_vertices)
    return np.flatnonzero(mark), (np.cumsum(mark) - 1)[faces]


def faces_touching(faces: np.ndarray, mask: np.ndarray, n_vertices: int) -> np.ndarray:
    """(m,) bool: the faces sharing a vertex with a face of ``mask`` (those included)."""
    faces = np.asarray(faces)
    return any_of(vertex_mark(faces[mask], n_vertices), faces)


def face_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Labels (m,) of face-connected components (faces sharing a vertex are connected)."""
    m = len(faces)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    # the vertices joined along two edges of each face (a graph of n nodes and 2m edges rather
    # than faces and vertices, 2.5x faster at 1M faces); the components numbered in the order
    # of their first face, as a graph of faces and vertices would number them
    f = np.asarray(faces, dtype=np.int64)
    if 6 * m < n_vertices:  # a few faces of a large mesh: a graph of the vertices they use only
        used, f = compact(f, n_vertices)
        n_vertices = len(used)
    g = sp.coo_matrix((np.ones(2 * m, dtype=np.int32), (np.concatenate([f[:, 0], f[:, 1]]),
                                                         np.concatenate([f[:, 1], f[:, 2]]))),
                      shape=(n_vertices, n_vertices))
    _, vlab = connected_components(g, directed=False)
    ids, first, inv = np.unique(vlab[f[:, 0]], return_index=True, return_inverse=True)
    rank = np.empty(len(ids), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(ids))
    return rank[inv.reshape(-1)]


def component_boxes(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray,
                    k: int) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box (lo (k, 3), hi (k, 3)) of each face component (``labels`` per face)."""
    corner = vertices[faces].reshape(-1, 3)
    lab3 = np.repeat(labels, 3)
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    np.minimum.at(lo, lab3, corner)
    np.maximum.at(hi, lab3, corner)
    return lo, hi


def boundary_loops(faces: np.ndarray, _counts: tuple | None = None) -> list[np.ndarray]:
    """Boundary loops: the simple cycles of :func:`boundary_cycles`, then its unwalkable
    vertex sets (unordered).  ``_counts`` is :func:`edge_counts` of ``faces`` when the
    caller has it already."""
    cycles, unwalkable = boundary_cycles(faces, _counts)
    return cycles + unwalkable


def _used_once(d: np.ndarray) -> np.ndarray:
    """(3m,) bool: the directed edges ``d`` (:func:`edges_of`) whose edge no other face uses.  One
    sort of the keys and a search among the few used once (np.unique's inverse and counts cost
    two argsorts: a closed 4.2M-triangle head's boundary 3.9 s, this 1.0 s)."""
    k = edge_key(d[:, 0], d[:, 1])
    s = np.sort(k)
    lone = np.ones(len(s), dtype=bool)
    lone[1:] &= s[1:] != s[:-1]
    lone[:-1] &= s[:-1] != s[1:]
    return keys_in(k, s[lone])


def boundary_cycles(faces: np.ndarray, _counts: tuple | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Ordered boundary loops as simple cycles, and the boundary parts that cannot be walked.

    Returns ``(cycles, unwalkable)``: each cycle is a vertex index array walked in the
    direction of its faces' edges (a cap face (b, a, centre) on edge a→b matches the
    orientation) with no vertex twice; where two holes touch at a vertex ("pinch"), the
    walk is split there into simple cycles.  Boundary components whose edges disagree in
    direction (a vertex with more outgoing than incoming boundary edges: inconsistent
    winding) cannot be walked; they are returned as unordered vertex sets.

    Vectorised: O(k log k) in the number of boundary edges k (list ranking by pointer
    jumping); only cycles through a pinch vertex are split in a Python loop over their
    own vertices.
    """
    if len(faces) == 0:
        return [], []
    d = edges_of(faces)
    bd = d[_counts[1][_counts[2]] == 1] if _counts is not None else d[_used_once(d)]
    if len(bd) == 0:
        return [], []
    verts, local = np.unique(bd, return_inverse=True)
    local = local.reshape(-1, 2)
    n, k = len(verts), len(local)
    g = sp.coo_matrix((np.ones(k), (local[:, 0], local[:, 1])), shape=(n, n))
    ncomp, lab = connected_components(g, directed=False)
    out_deg = np.bincount(local[:, 0], minlength=n)
    in_deg = np.bincount(local[:, 1], minlength=n)
    bad_comp = np.zeros(ncomp, dtype=bool)
    bad_comp[lab[out_deg != in_deg]] = True
    unwalkable = _groups(np.flatnonzero(bad_comp[lab]), lab)
    good = np.flatnonzero(~bad_comp[lab[local[:, 0]]])
    if len(good) == 0:
        return [], [verts[u] for u in unwalkable]
    e = local[good]
    m = len(e)
    # successor of edge (a -> b): pair the i-th incoming edge of b with its i-th outgoing edge
    by_src = argsort_ints(e[:, 0])
    by_dst = argsort_ints(e[:, 1])
    succ = np.empty(m, dtype=np.int64)
    succ[by_dst] = by_src
    # cycles of the permutation ``succ``; rank within each cycle from its smallest edge
    cg = sp.coo_matrix((np.ones(m), (np.arange(m), succ)), shape=(m, m))
    _, cyc = connected_components(cg, directed=True, connection="weak")
    root = np.full(cyc.max() + 1, m, dtype=np.int64)
    np.minimum.at(root, cyc, np.arange(m))
    is_root = root[cyc] == np.arange(m)
    # break each cycle before its root; rank = steps from the root (pointer jumping)
    nxt = np.where(is_root[succ], -1, succ)
    dist = (nxt >= 0).astype(np.int64)  # steps to the end of the chain, accumulated
    jump = nxt.copy()
    while (jump >= 0).any():
        ok = jump >= 0
        dist[ok] += dist[jump[ok]]
        jump = np.where(ok, jump[np.maximum(jump, 0)], -1)
        jump[~ok] = -1
    length = np.bincount(cyc, minlength=cyc.max() + 1)
    rank = length[cyc] - 1 - dist  # 0 at the root, increasing along succ
    order = np.lexsort((rank, cyc))
    starts = np.flatnonzero(np.r_[True, cyc[order][1:] != cyc[order][:-1]])
    walks = np.split(e[order, 0], starts[1:])
    cycles = []
    for w in walks:  # one entry per loop (hundreds), not per vertex
        if len(np.unique(w)) == len(w):
            cycles.append(verts[w])
        else:
            cycles.extend(verts[c] for c in _split_pinched(w))
    return [c for c in cycles if len(c) >= 3], [verts[u] for u in unwalkable]


def _groups(idx: np.ndarray, lab: np.ndarray) -> list[np.ndarray]:
    """``idx`` grouped by ``lab[idx]`` (one sort, no per-group scan)."""
    if len(idx) == 0:
        return []
    o = idx[argsort_ints(lab[idx])]
    cut = np.flatnonzero(np.diff(lab[o])) + 1
    return np.split(o, cut)


def _split_pinched(walk: np.ndarray) -> list[np.ndarray]:
    """Split a closed walk that passes a vertex more than once into simple cycles."""
    out, stack, pos = [], [], {}
    for x in walk.tolist():  # a loop over one pinched rim's vertices
        if x in pos:
            i = pos[x]
            out.append(np.array(stack[i:], dtype=np.int64))
            for y in stack[i + 1:]:
                del pos[y]
            del stack[i + 1:]
        else:
            pos[x] = len(stack)
            stack.append(x)
    if len(stack) >= 1:
        out.append(np.array(stack, dtype=np.int64))
    return out


def loops_geometry(vertices: np.ndarray, loops: list[np.ndarray]) -> dict[str, np.ndarray]:
    """:func:`loop_geometry` of many ordered loops at once, as arrays (one row per loop):
    diameter, size, perimeter, centre (k, 3), normal (k, 3), edges."""
    if not loops:
        z = np.zeros(0)
        return {"diameter": z, "size": z, "perimeter": z, "centre": np.zeros((0, 3)), "normal": np.zeros((0, 3)),
                "edges": np.zeros(0, dtype=np.int64)}
    lens = np.array([len(lp) for lp in loops], dtype=np.int64)
    idx = np.concatenate(loops)
    start = np.r_[0, np.cumsum(lens)[:-1]]
    nxt = np.arange(len(idx)) + 1
    nxt[start + lens - 1] = start  # wrap each loop
    p = vertices[idx]
    q = p[nxt]
    centre = np.add.reduceat(p, start, axis=0) / lens[:, None]
    hi = np.maximum.reduceat(p, start, axis=0)
    lo = np.minimum.reduceat(p, start, axis=0)
    perim = np.add.reduceat(np.linalg.norm(q - p, axis=1), start)
    c = np.repeat(centre, lens, axis=0)
    area_vec = 0.5 * np.add.reduceat(np.cross(p - c, q - c), start, axis=0)
    norm = np.linalg.norm(area_vec, axis=1)
    return {"diameter": np.linalg.norm(hi - lo, axis=1), "size": 2.0 * np.sqrt(norm / np.pi), "perimeter": perim,
            "centre": centre, "normal": unit(area_vec), "edges": lens}


def loop_geometry(vertices: np.ndarray, loop: np.ndarray) -> dict:
    """Diameter, size, perimeter, centroid, unit normal (vector-area direction) of a loop.

    ``size`` is the diameter of the disk of the same (vector) area: a zero-width crack left
    by a needle triangle is long but has size ~0; a round hole's size is its diameter."""
    p = vertices[loop]
    centre = p.mean(axis=0)
    diam = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    perim = float(np.linalg.norm(p - np.roll(p, -1, axis=0), axis=1).sum())
    area_vec = 0.5 * np.cross(p - centre, np.roll(p, -1, axis=0) - centre).sum(axis=0)
    norm = np.linalg.norm(area_vec)
    normal = area_vec / norm if norm > 0 else np.zeros(3)
    size = float(2.0 * np.sqrt(norm / np.pi))
    return {"diameter": diam, "size": size, "perimeter": perim, "centre": centre, "normal": normal,
            "edges": int(len(loop))}


# --------------------------------------------------------------------------- manifold3d


def submesh(vertices: np.ndarray, faces: np.ndarray, face_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The faces selected by ``face_mask`` with only the vertices they use (renumbered)."""
    used, f = compact(np.asarray(faces[face_mask], dtype=np.int64).reshape(-1, 3), len(vertices))
    return vertices[used], f


def to_manifold(vertices: np.ndarray, faces: np.ndarray) -> m3.Manifold:
    """manifold3d solid from arrays (float32 positions, as manifold3d stores them)."""
    mesh = m3.Mesh(vert_properties=np.ascontiguousarray(vertices, dtype=np.float32),
                   tri_verts=np.ascontiguousarray(faces, dtype=np.uint32))
    return m3.Manifold(mesh)


def from_manifold(man: m3.Manifold) -> tuple[np.ndarray, np.ndarray]:
    """Arrays (vertices (n, 3) float64, faces (m, 3) int64) of a manifold3d solid."""
    mesh = man.to_mesh()
    v = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    f = np.asarray(mesh.tri_verts, dtype=np.int64)
    return v, f


def prove(vertices, faces: np.ndarray | None = None) -> dict:
    """manifold3d's verdict on a mesh (arrays, or a ``Manifold`` as the only argument):
    status name, volume, number of shells."""
    man = vertices if isinstance(vertices, m3.Manifold) else to_manifold(vertices, faces)
    status = man.status()
    shells = len(man.decompose()) if status == m3.Error.NoError and not man.is_empty() else 0
    return {"status": status.name, "volume": float(man.volume()), "shells": shells}


def to_manifold64(vertices: np.ndarray, faces: np.ndarray) -> m3.Manifold:
    """manifold3d solid from arrays in double precision (``Mesh64``): vertices that a boolean
    leaves alone come back bit-exact (thickening relies on it)."""
    # nanobind refuses read-only arrays (e.g. views of another manifold's mesh): require writeable
    mesh = m3.Mesh64(vert_properties=np.require(vertices, np.float64, ["C", "W"]),
                     tri_verts=np.require(faces, np.uint64, ["C", "W"]))
    return m3.Manifold(mesh)


def from_manifold64(man: m3.Manifold) -> tuple[np.ndarray, np.ndarray]:
    """Arrays (vertices (n, 3) float64, faces (m, 3) int64) of a solid, in double precision."""
    mesh = man.to_mesh64()
    v = np.array(np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3], order="C")
    f = np.array(mesh.tri_verts, dtype=np.int64)
    return v, f


def faces_in(faces: np.ndarray, other: np.ndarray, n_vertices: int) -> np.ndarray:
    """(m,) bool: rows of ``faces`` whose vertex set is a row of ``other`` (indices into the
    same vertex array of ``n_vertices``; rows with a negative index never match)."""
    other = np.asarray(other, dtype=np.int64).reshape(-1, 3)
    other = other[(other >= 0).all(axis=1)]
    return keys_in(*_face_key_pair(faces, other, n_vertices))


def faces_in_each_other(a: np.ndarray, b: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`faces_in` (a, b), :func:`faces_in` (b, a)) with each side's keys made once
    (for rows without negative indices: those are not dropped here)."""
    ka, kb = _face_key_pair(a, b, n_vertices)
    return keys_in(ka, kb), keys_in(kb, ka)


def _face_key_pair(a: np.ndarray, b: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_face_keys` of two face sets of one vertex array, comparable with each other.  Past
    2^21 vertices the vertices the two sets use are numbered anew first, so that three indices
    still fit in one int64 key (a decimation tile of a 4.2M-face mesh uses ~10^5 of its 2.2M
    vertices; keys over the whole numbering are 24-byte rows, which np.isin sorts slowly: 4 s of
    that decimation).  A negative index stays negative (its row matches no valid row)."""
    a = np.asarray(a, dtype=np.int64).reshape(-1, 3)
    b = np.asarray(b, dtype=np.int64).reshape(-1, 3)
    if n_vertices >= 2**21:
        used = np.zeros(n_vertices, dtype=bool)
        used[a[a >= 0]] = True
        used[b[b >= 0]] = True
        m = int(used.sum())
        if m < 2**21:
            rank = np.cumsum(used) - 1
            a, b = (np.where(x >= 0, rank[np.maximum(x, 0)], -1) for x in (a, b))
            n_vertices = m
    return _face_keys(a, n_vertices), _face_keys(b, n_vertices)


def open_edges(faces: np.ndarray) -> np.ndarray:
    """(3m,) bool over :func:`edges_of` ``(faces)``: the directed edges whose reverse is not
    among them (a face set's outline; none on a closed, consistently oriented mesh)."""
    d = edges_of(np.asarray(faces, dtype=np.int64))
    return ~keys_in(edge_key(d[:, 0], d[:, 1], directed=True), edge_key(d[:, 1], d[:, 0], directed=True))


def keys_in(keys: np.ndarray, among: np.ndarray, *, among_sorted: bool = False) -> np.ndarray:
    """``np.isin(keys, among)``; for integer keys by one sort of ``among`` (none when
    ``among_sorted``) and a binary search (np.isin sorts both sides together: 2-3x the time at
    1M keys)."""
    if keys.dtype.kind not in "iu" or len(among) == 0 or len(keys) == 0:
        return np.isin(keys, among)
    s = among if among_sorted else np.sort(among)
    pos = np.minimum(np.searchsorted(s, keys), len(s) - 1)
    return s[pos] == keys


def _face_keys(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """One key per face for its vertex set (order-free)."""
    a = np.sort(np.asarray(faces, dtype=np.int64).reshape(-1, 3), axis=1)
    if n_vertices < 2**21:  # three 21-bit indices in one int64
        return (a[:, 0] * n_vertices + a[:, 1]) * n_vertices + a[:, 2]
    return np.ascontiguousarray(a).view(np.dtype((np.void, 24))).ravel()


# --------------------------------------------------------------------------- plane cuts


def successor_cycles(succ: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cycles of a permutation ``succ`` (k,): (cycle label (k,), rank (k,) = steps from the
    cycle's smallest element along ``succ``).  Vectorised (pointer jumping, O(k log k))."""
    k = len(succ)
    if k == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    g = sp.coo_matrix((np.ones(k), (np.arange(k), succ)), shape=(k, k))
    _, cyc = connected_components(g, directed=True, connection="weak")
    root = np.full(cyc.max() + 1, k, dtype=np.int64)
    np.minimum.at(root, cyc, np.arange(k))
    is_root = root[cyc] == np.arange(k)
    nxt = np.where(is_root[succ], -1, succ)  # each cycle broken before its root
    dist = (nxt >= 0).astype(np.int64)
    jump = nxt.copy()
    while (jump >= 0).any():
        ok = jump >= 0
        dist[ok] += dist[jump[ok]]
        jump = np.where(ok, jump[np.maximum(jump, 0)], -1)
    length = np.bincount(cyc)
    return cyc.astype(np.int64), length[cyc] - 1 - dist


def cut_by_plane(vertices: np.ndarray, faces: np.ndarray, normal, offset: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The part {x : normal . x >= offset} of a closed mesh, capped: faces on the kept side
    stay as they are (same indices), faces across the plane are split, the cross-section
    is closed by manifold3d's polygon triangulation.  Only the faces across the plane are
    touched (a local operation, unlike a manifold3d ``trim_by_plane`` that rebuilds the
    whole solid).

    Returns (vertices (n + k, 3): the input's followed by the k points on the plane, faces
    (m', 3) int64 indexing them (unused input vertices are left in place), offset used).
    A vertex within 1e-12 of the solid's size from the plane would make a zero-length
    edge: the plane is moved that much towards the removed side until none is.  Raises
    ValueError when the section is not closed loops (an open or pinched mesh at the plane).
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    n = unit_vector(normal)
    h = V @ n  # every vertex, used or not (cheaper than finding the used ones)
    tol = 1e-12 * max(1.0, max(float(V.max()), -float(V.min())) if len(V) else 1.0)  # max |V| without an |V| copy
    offset = float(offset)
    for _ in range(8):
        if not (np.abs(h - offset) <= tol).any():
            break
        offset -= 4.0 * tol
    d = h - offset
    pos = d > 0
    fp = pos[F]
    npos = fp[:, 0].astype(np.int64) + fp[:, 1] + fp[:, 2]  # fp.sum(axis=1), by columns (3x faster)
    keep = np.take(F, np.flatnonzero(npos == 3), axis=0)  # F[npos == 3], twice as fast
    across = np.flatnonzero((npos == 1) | (npos == 2))
    if len(across) == 0:
        return V, keep, offset
    C = F[across]
    one = npos[across] == 1
    odd = np.argmax(np.where(one[:, None], fp[across], ~fp[across]), axis=1)  # the vertex alone on its side
    r = np.arange(len(C))
    a, b, c = C[r, odd], C[r, (odd + 1) % 3], C[r, (odd + 2) % 3]
    keys, inv = np.unique(np.concatenate([edge_key(a, b), edge_key(c, a)]), return_inverse=True)
    lo, hi = key_vertices(keys)
    t = d[lo] / (d[lo] - d[hi])
    P = V[lo] + (V[hi] - V[lo]) * t[:, None]
    base = len(V)
    pab, pca = base + inv[: len(C)], base + inv[len(C):]
    pieces = np.vstack([np.column_stack([a, pab, pca])[one],
                        np.column_stack([pab, b, c])[~one], np.column_stack([pab, c, pca])[~one]])
    # cap edges run against the kept faces' section edges: one outgoing edge per new point
    src = np.where(one, pca, pab) - base
    dst = np.where(one, pab, pca) - base
    succ = np.full(len(P), -1, dtype=np.int64)
    succ[src] = dst
    if (succ < 0).any() or len(src) != len(P):  # not one closed section (an open or pinched input)
        raise ValueError("cut_by_plane: the section is not closed loops (the mesh is open or pinched at the plane)")
    cyc, rank = successor_cycles(succ)
    order = np.lexsort((rank, cyc))
    starts = np.flatnonzero(np.r_[True, np.diff(cyc[order]) != 0])
    loops = np.split(order, starts[1:])
    e1 = unit_vector(np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0]))
    e2 = np.cross(-n, e1)  # (e1, e2, -n) right-handed: counter-clockwise loops face -n, out of the kept part
    xy = np.column_stack([P @ e1, P @ e2])
    tri = np.asarray(m3.triangulate([xy[lp] for lp in loops]), dtype=np.int64)  # one entry per loop, not per vertex
    cap = np.concatenate(loops)[tri] + base if len(tri) else np.zeros((0, 3), dtype=np.int64)
    return np.vstack([V, P]), np.vstack([keep, pieces, cap]), offset


def face_normals_areas(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m, 3) unit face normals and (m,) areas from one cross product (a stage that needs
    both on a large mesh pays for one)."""
    if len(faces) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    cr = face_cross(vertices, faces)
    norm = np.linalg.norm(cr, axis=1)
    return np.divide(cr, norm[:, None], out=np.zeros_like(cr), where=norm[:, None] > 0), 0.5 * norm
