"""Adaptive refinement inside the influence regions (method.md §4, paper §2.2.4).

Small passes over a :class:`Cells` record, in the manner of trimesh's
``subdivide_to_size``: :func:`mark` picks the cells with an emitted edge longer than the
local target, :func:`refine_pass` splits them (plus the closure) and returns a new
record.  Vertices live in an append-only :class:`VertexStore` (the input's vertices
first, never moved or copied; new midpoints and centroids appended).

A cell is a triangle or a quad: ``cells`` (m, 4) global vertex indices, -1 in column 3
for a triangle.  A triangle splits into 3 quads through its centroid and edge midpoints,
a quad into 4; between passes a cell may hold *hanging* midpoints on its edges (a
neighbour was split), which :mod:`.emit` closes with the case table at the end.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from wrinkleproc.carving.line import DEFAULT_TARGET, WrinkleLine
from wrinkleproc.meshops import KEY_MASK, KEY_SHIFT, edge_key, unique_ints, unit


class GrowWorkSet(Exception):
    """Refinement needs to split an edge on the work set's frozen border: grow the work
    set and start again."""


class VertexStore:
    """Append-only positions and normals (n, 3) with spare capacity: appending never
    copies the input's vertices (a 1M-triangle scan has 500k of them)."""

    def __init__(self, V: np.ndarray, N: np.ndarray, spare: int):
        cap = len(V) + max(1024, spare)
        self._V = np.empty((cap, 3))
        self._N = np.empty((cap, 3))
        self._V[:len(V)] = V
        self._N[:len(V)] = N
        self.n = len(V)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Views (n, 3) of the positions and normals so far."""
        return self._V[:self.n], self._N[:self.n]

    def add(self, P: np.ndarray, Nrm: np.ndarray) -> np.ndarray:
        """Append points with normals; returns their indices."""
        k = len(P)
        if self.n + k > len(self._V):
            cap = max(2 * len(self._V), self.n + k)
            for name in ("_V", "_N"):
                buf = np.empty((cap, 3))
                buf[:self.n] = getattr(self, name)[:self.n]
                setattr(self, name, buf)
        ids = np.arange(self.n, self.n + k)
        self._V[self.n:self.n + k] = P
        self._N[self.n:self.n + k] = Nrm
        self.n += k
        return ids


@dataclass(frozen=True)
class Cells:
    """The refinement state: one row per cell (never modified; passes return a new one).

    cells    : (m, 4) corners, -1 in column 3 for a triangle
    keys     : (m, 4) edge keys of the sides (-1 for a triangle's 4th side)
    mids     : (m, 4) hanging midpoint vertex on each side (-1 if none)
    root     : (m,) the work-set index of the input face the cell comes from
    is_orig  : (m,) an unrefined input face
    mid_keys, mid_vert : sorted keys of every split edge and its midpoint vertex
    frozen   : sorted keys of the work set's border edges (never split)
    passes   : refinement passes so far
    """

    cells: np.ndarray
    keys: np.ndarray
    mids: np.ndarray
    root: np.ndarray
    is_orig: np.ndarray
    mid_keys: np.ndarray
    mid_vert: np.ndarray
    frozen: np.ndarray
    passes: int = 0


def in_sorted(keys: np.ndarray, sorted_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(found mask, index into sorted_ref) for each key."""
    if len(sorted_ref) == 0:
        return np.zeros(keys.shape, bool), np.zeros(keys.shape, np.int64)
    keys = np.asarray(keys)
    idx = np.searchsorted(sorted_ref, keys)
    idx = np.minimum(idx, len(sorted_ref) - 1)
    return sorted_ref[idx] == keys, idx


def cell_edges(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge endpoint arrays (m, 4) of cells (m, 4); a triangle's 4th edge is (-1, -1)."""
    tri = cells[:, 3] < 0
    a = cells.copy()
    b = np.roll(cells, -1, axis=1)
    b[tri, 2] = cells[tri, 0]
    a[tri, 3] = -1
    b[tri, 3] = -1
    return a, b


def initial_cells(faces: np.ndarray, frozen_keys: np.ndarray) -> Cells:
    """The work set's input faces (m, 3) as unrefined triangle cells."""
    cells = np.full((len(faces), 4), -1, np.int64)
    cells[:, :3] = faces
    ea, eb = cell_edges(cells)
    empty = np.zeros(0, np.int64)
    return Cells(cells=cells, keys=np.where(ea >= 0, edge_key(ea, eb), -1), mids=np.full(cells.shape, -1, np.int64),
                 root=np.arange(len(cells)), is_orig=np.ones(len(cells), bool), mid_keys=empty, mid_vert=empty,
                 frozen=np.sort(frozen_keys))


def centroids(c: np.ndarray, V: np.ndarray, Nn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroids and averaged unit normals of cells (n, 4)."""
    tri = c[:, 3] < 0
    cc = np.where(c < 0, c[:, :1], c)
    cnt = np.where(tri, 3.0, 4.0)[:, None]
    pc = (V[cc].sum(axis=1) - np.where(tri[:, None], V[cc[:, 0]], 0.0)) / cnt
    nc = unit(Nn[cc].sum(axis=1) - np.where(tri[:, None], Nn[cc[:, 0]], 0.0))
    return pc, nc


def mark(state: Cells, V: np.ndarray, idx: np.ndarray, lines: list[WrinkleLine], k: float, floor: float,
         target: str = DEFAULT_TARGET) -> np.ndarray:
    """Cells among ``idx`` with an emitted edge longer than the local target h(P).

    The emitted edges of a cell are its sides and, for a quad, the shorter diagonal
    (emit splits a quad over it).  Each distinct side is evaluated once
    (:meth:`WrinkleLine.segment_target`: h at the segment's nearest possible point to the
    line, at both ends and the middle of its l' extent)."""
    if len(idx) == 0:
        return idx
    Ki = state.keys[idx]
    valid = Ki >= 0
    uk, inv = np.unique(Ki[valid], return_inverse=True)
    a, b = uk >> KEY_SHIFT, uk & KEY_MASK
    M = 0.5 * (V[a] + V[b])
    e = np.linalg.norm(V[a] - V[b], axis=1)
    h = np.full(len(uk), np.inf)
    for ln in lines:
        np.minimum(h, ln.segment_target(M, e, k, floor, target), out=h)
    over = np.zeros(Ki.shape, bool)
    over[valid] = (e > h)[inv]
    split = over.any(axis=1)
    # quads whose sides meet the target: the emitted (shorter) diagonal must too
    q = np.flatnonzero(~split & (state.cells[idx, 3] >= 0))
    if len(q):
        c = state.cells[idx[q]]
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


def _closure(state: Cells, n_vertices: int, marked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cells to split (mask) and the edges they split (sorted keys): the marked cells
    plus those the 1-irregular rule and the quality rule force (a cell next to a split
    half-edge of its own edge; a triangle with >= 2 or a quad with >= 3 split edges).
    Only cells with a corner on a newly split edge are looked at."""
    cells, K, MID = state.cells, state.keys, state.mids
    is_marked = np.zeros(len(cells), bool)
    is_marked[marked] = True
    cc_all = np.where(cells < 0, cells[:, :1], cells)
    nedges = np.where(cells[:, 3] < 0, 3, 4)
    E = unique_ints(K[marked][K[marked] >= 0])
    E_new = E
    while True:
        vm = np.zeros(n_vertices, bool)
        vm[E_new >> KEY_SHIFT] = True
        vm[E_new & KEY_MASK] = True
        cand = np.flatnonzero(~is_marked & vm[cc_all].any(axis=1))
        if len(cand) == 0:
            break
        Kc, Mc = K[cand], MID[cand]
        in_E = in_sorted(Kc, E)[0] & (Kc >= 0)
        hm = Mc >= 0
        ea, eb = cell_edges(cells[cand])
        mm = np.maximum(Mc, 0)
        nested = (in_sorted(edge_key(ea, mm), E)[0] | in_sorted(edge_key(mm, eb), E)[0]) & hm
        nsplit = (in_E | hm).sum(axis=1)
        force = nested.any(axis=1) | ((nsplit >= nedges[cand] - 1) & (nsplit > 0))
        f = cand[force]
        if len(f) == 0:
            break
        is_marked[f] = True
        Kf = K[f]
        Kf = unique_ints(Kf[Kf >= 0])
        E_new = Kf[~in_sorted(Kf, E)[0]]
        if len(E_new) == 0:
            break
        E = np.insert(E, np.searchsorted(E, E_new), E_new)  # both sorted, disjoint: np.union1d merged (no re-sort)
    return is_marked, E


def refine_pass(state: Cells, store: VertexStore, marked: np.ndarray) -> tuple[Cells, np.ndarray]:
    """Split the marked cells plus the closure.  Returns the new state and the indices of
    the children in it (the only cells whose target test can change).  Raises
    :class:`GrowWorkSet` when a frozen border edge would be split."""
    cells, K, MID = state.cells, state.keys, state.mids.copy()
    is_marked, E = _closure(state, store.n, marked)
    if len(state.frozen) and in_sorted(E, state.frozen)[0].any():
        raise GrowWorkSet()
    marked = np.flatnonzero(is_marked)
    cc_all = np.where(cells < 0, cells[:, :1], cells)
    # midpoints: existing (hanging) or new
    found, _ = in_sorted(E, state.mid_keys)
    new = E[~found]
    V, Nn = store.arrays()
    a, b = new >> KEY_SHIFT, new & KEY_MASK
    ids = store.add(0.5 * (V[a] + V[b]), unit(Nn[a] + Nn[b]))
    mk = np.concatenate([state.mid_keys, new])
    mv = np.concatenate([state.mid_vert, ids])
    o = np.argsort(mk)  # keys are distinct
    mid_keys, mid_vert = mk[o], mv[o]
    # unsplit neighbours of the new midpoints get them as hanging midpoints
    if len(new):
        vm = np.zeros(store.n, bool)
        vm[a] = True
        vm[b] = True
        nb = np.flatnonzero(~is_marked & vm[cc_all].any(axis=1))
        if len(nb):
            Kn = K[nb]
            hit, hi = in_sorted(Kn, new)
            hit &= Kn >= 0
            r, cidx = np.nonzero(hit)
            MID[nb[r], cidx] = ids[hi[r, cidx]]
    # centroids
    c = cells[marked]
    V, Nn = store.arrays()
    O = store.add(*centroids(c, V, Nn))
    # children: corner i -> (c_i, m_i, O, m_{i-1})
    _, mi = in_sorted(K[marked], mid_keys)
    Mv = mid_vert[mi]  # (n, 4); garbage in col 3 for triangles
    tri = c[:, 3] < 0
    kids, kroot = [], []
    mroot = state.root[marked]
    for sel, n in ((np.flatnonzero(tri), 3), (np.flatnonzero(~tri), 4)):
        if len(sel):
            for i in range(n):
                kids.append(np.column_stack([c[sel, i], Mv[sel, i], O[sel], Mv[sel, (i - 1) % n]]))
                kroot.append(mroot[sel])
    kids = np.concatenate(kids)
    kK = edge_key(kids, np.roll(kids, -1, axis=1))
    hit, hi = in_sorted(kK, mid_keys)
    kM = np.where(hit, mid_vert[hi], -1)
    keep = np.flatnonzero(~is_marked)
    out = replace(state, cells=np.concatenate([cells[keep], kids]), keys=np.concatenate([K[keep], kK]),
                  mids=np.concatenate([MID[keep], kM]), root=np.concatenate([state.root[keep]] + kroot),
                  is_orig=np.r_[state.is_orig[keep], np.zeros(len(kids), bool)], mid_keys=mid_keys,
                  mid_vert=mid_vert, passes=state.passes + 1)
    return out, np.arange(len(keep), len(out.cells))


def refine(state: Cells, store: VertexStore, lines: list[WrinkleLine], k: float, floor: float,
           target: str = DEFAULT_TARGET, max_passes: int = 64) -> Cells:
    """Mark and split until no cell is marked (at most ``max_passes``)."""
    test = np.arange(len(state.cells))
    for _ in range(max_passes):
        marked = mark(state, store.arrays()[0], test, lines, k, floor, target)
        if len(marked) == 0:
            break
        state, test = refine_pass(state, store, marked)
    return state
