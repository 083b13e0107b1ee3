"""Border closure (method.md §4: the case table), emitted as triangles.

A cell with no hanging midpoint is emitted as itself (a quad as two triangles over its
shorter diagonal); with one, as a fan from that midpoint (the paper's transition split
ABC + E on BC -> ABE, AEC; a quad's pentagon fans from the midpoint or a corner opposite
it, whichever gives the shorter longest diagonal); with two or more, as a fan around its
centroid.  Every case is crack-free.
"""

from __future__ import annotations

import numpy as np

from wrinkleproc.carving.refine import Cells, VertexStore, centroids


def emit(state: Cells, store: VertexStore) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (t, 3) closing every cell of ``state``, and the cell of each (t,).
    Centroids of fanned cells are appended to ``store``."""
    cells = state.cells
    m = len(cells)
    valid = state.keys >= 0
    midv = np.where(valid, state.mids, -1)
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
    V, Nn = store.arrays()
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
        O = store.add(*centroids(cells[r], V, Nn))
        V, Nn = store.arrays()
        for i in range(n):
            out.append(np.column_stack([O, p[:, i], p[:, (i + 1) % n]]))
            owner.append(r)
    tris = np.concatenate(out).astype(np.int64)
    own = np.concatenate(owner).astype(np.int64)
    return tris, own
