"""The union of a solid and a small closed part (thin-wall thickening's slabs), computed on
the patch of the solid in a box around the part (docs/printing.md "Thin-wall thickening").

:func:`box_patch` cuts the solid by the box's six planes (:func:`meshops.cut_by_plane` on
the strip of faces that reach the box's slab along one axis) and caps it;
:func:`unite_locally` unites that patch and the part with manifold3d's exact boolean and
splices the result back in where the patch's rim was left as it was; :func:`unite_whole`
is the fallback, the union with the whole solid.  The box test is :func:`proximity.in_box`
(thickening and decimation use it too).
"""

from __future__ import annotations

import math

import manifold3d as m3
import numpy as np

from wrinkleproc.meshops import (all_of, compact, cut_by_plane, edge_key, edges_of, faces_in_each_other, open_edges,
                                 from_manifold64, to_manifold64)
from wrinkleproc.proximity import in_box, match_rows


def edge_scale(V: np.ndarray, F: np.ndarray, areas: np.ndarray, slab: m3.Manifold) -> float:
    """The size of the largest ordinary face near a slab (scan mm): the patch around it
    must be wider than a face, so that the faces split at its rim stay away from the slab."""
    lo, hi = np.split(np.asarray(slab.bounding_box(), dtype=np.float64), 2)
    c = 0.5 * (lo + hi)
    r = 0.5 * (hi - lo) + 0.1 * float(np.max(hi - lo))
    near = np.flatnonzero((np.abs(V[:, 0] - c[0]) <= r[0]) & (np.abs(V[:, 1] - c[1]) <= r[1])
                          & (np.abs(V[:, 2] - c[2]) <= r[2]))  # by columns (see all_of)
    if len(near) == 0:
        return 0.0
    mark = np.zeros(len(V), dtype=bool)
    mark[near] = True
    f = mark[F[:, 0]]  # faces by their first corner: plenty for a size
    a = areas[f] if f.any() else areas
    return float(math.sqrt(2.0 * np.percentile(a, 99.5)))


def box_patch(V: np.ndarray, F: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The solid inside the box [lo, hi], closed by caps on the box's faces: six plane cuts
    (:func:`meshops.cut_by_plane`) of the faces that reach the box's slab along one axis.
    Returns (vertices, faces, the input faces used, the input vertex of each of the first
    ``len(used)`` vertices; the rest are the new points on the box)."""
    inside = [(V[:, ax] >= lo[ax]) & (V[:, ax] <= hi[ax]) for ax in range(3)]
    ax = int(np.argmin([m.sum() for m in inside]))  # the axis whose slab holds the fewest vertices
    # "beyond a plane" with a slack: cut_by_plane moves a plane up to 32e-12 x the mesh's size outwards
    # off a vertex lying on it, so a face beyond the plane by less can still reach the cut (its section
    # would lack that face: a sphere in an integer box did)
    slack = 1e-10 * max(1.0, float(np.abs(V).max(initial=0.0)))
    below, above = V[:, ax] < lo[ax] - slack, V[:, ax] > hi[ax] + slack
    cand = np.flatnonzero(~(all_of(below, F) | all_of(above, F)))
    used, Fc = compact(F[cand], len(V))
    Vc = V[used]
    order = [ax] + [b for b in range(3) if b != ax]
    Fc = Fc[~_never_cut(Vc, Fc, lo, hi, order, slack)]
    for a in order:
        # a cut's cap needs only the faces across its plane: after the first axis, the faces
        # that miss this axis' slab can go (the two cuts would drop them anyway)
        lo_side, hi_side = Vc[:, a] < lo[a] - slack, Vc[:, a] > hi[a] + slack
        Fc = np.take(Fc, np.flatnonzero(~(all_of(lo_side, Fc) | all_of(hi_side, Fc))), axis=0)
        e = np.zeros(3)
        e[a] = 1.0
        Vc, Fc, _ = cut_by_plane(Vc, Fc, e, float(lo[a]))
        Vc, Fc, _ = cut_by_plane(Vc, Fc, -e, -float(hi[a]))
    return Vc, Fc, cand, used


def _never_cut(Vc: np.ndarray, Fc: np.ndarray, lo: np.ndarray, hi: np.ndarray, order: list, slack: float = 0.0) -> np.ndarray:
    """(k,) bool: the faces of a strip that :func:`box_patch`'s six cuts (axes in ``order``)
    would drop without ever splitting them or capping with them: strictly inside the first
    axis' slab (both of its cuts keep them as they are: a cut's plane only moves outwards)
    and then wholly outside the second axis' slab, or strictly inside it and wholly outside
    the third's.  Dropping them first leaves every cut's loops, caps and face order as they
    were, and the first cuts work on the box's neighbourhood instead of the whole strip."""
    def inside(a):
        c = Vc[:, a]
        return all_of((c > lo[a]) & (c < hi[a]), Fc)

    def outside(a):  # beyond a plane by more than the slack a cut may move it outwards
        c = Vc[:, a]
        return all_of(c < lo[a] - slack, Fc) | all_of(c > hi[a] + slack, Fc)

    a, b, c = order
    return inside(a) & (outside(b) | (inside(b) & outside(c)))


def _boundary(faces: np.ndarray) -> np.ndarray:
    """Sorted directed keys of a face set's open edges (those whose reverse is not in it)."""
    d = edges_of(faces)
    return np.sort(edge_key(d[:, 0], d[:, 1], directed=True)[open_edges(faces)])


def unite_locally(V: np.ndarray, F: np.ndarray, areas: np.ndarray, slab: m3.Manifold, margin: float):
    """Union of the solid (V, F) and a slab, computed on the patch of the solid in a box
    around the slab only.

    The patch (the solid cut by the box ``margin`` around the slab, capped) and the slab go
    through manifold3d's exact union; its faces strictly inside the box shrunk by
    ``margin / 2`` replace the input's faces there.  That is a closed solid again when the
    replaced faces and the new ones have the same open rim (checked): then the rim faces
    were out of the slab's reach and the union left them as they were.  Returns (vertices:
    V followed by the new ones, indices of the faces removed, the faces added, volume
    added, cavities filled), or None when the patch cannot be used (the caller then unites
    the whole solid)."""
    lo, hi = np.split(np.asarray(slab.bounding_box(), dtype=np.float64), 2)
    lo, hi = lo - margin, hi + margin
    try:
        Vc, Fc, cand, gv = box_patch(V, F, lo, hi)
    except ValueError:  # a cut whose section is not closed loops (cut_by_plane): the whole union instead
        return None
    if len(Fc) == 0:
        return None
    used, Fp = compact(Fc, len(Vc))
    Vp = Vc[used]
    n = len(V)
    used = np.where(used < len(gv), gv[np.minimum(used, len(gv) - 1)], n)  # patch vertex -> input vertex (n: on the box)
    patch = to_manifold64(Vp, Fp)
    if patch.status() != m3.Error.NoError or patch.volume() <= 0:
        return None
    out, filled = _union([patch, slab])
    if out is None:
        return None
    gain = out.volume() - patch.volume()
    if gain <= 0:
        return None
    Vu, Fu = from_manifold64(out)
    ilo, ihi = lo + 0.5 * margin, hi - 0.5 * margin
    Fu = Fu[all_of(in_box(Vu, ilo, ihi, strict=True), Fu)]
    inner = np.zeros(len(V), dtype=bool)
    inner[gv] = in_box(V[gv], ilo, ihi, strict=True)
    R = cand[all_of(inner, F[cand])]  # the input's faces that may be replaced
    hit = match_rows(Vp, Vu)
    g = np.where(hit >= 0, used[np.maximum(hit, 0)], -1)  # output vertex -> input vertex (n: on the box, -1: new)
    if (g[Fu] >= n).any():  # a point the box cut made is inside: the rim did not hold
        return None
    fresh = np.flatnonzero((g < 0) & (np.bincount(Fu.ravel(), minlength=len(Vu)) > 0))
    g[fresh] = n + np.arange(len(fresh))
    Fg = g[Fu]
    total = n + len(fresh)
    same, kept = faces_in_each_other(Fg, F[R], total)  # every index >= 0 here
    added = Fg[~same]
    removed = R[~kept]
    if len(added) == 0 and len(removed) == 0:
        return None
    if not np.array_equal(_boundary(F[removed]), _boundary(added)):
        return None
    return np.vstack([V, Vu[fresh]]), removed, added, gain, filled


def _union(parts: list) -> tuple[m3.Manifold | None, int]:
    """manifold3d's union; cavities it closes (negative shells) are filled; None unless it
    is a valid solid.  (solid, cavities filled)."""
    out = m3.Manifold.batch_boolean(parts, m3.OpType.Add)
    if out.status() != m3.Error.NoError:
        return None, 0
    shells = out.decompose()
    vols = np.array([p.volume() for p in shells])
    filled = int((vols < 0).sum())
    if filled:
        out = m3.Manifold.batch_boolean([p for p, vo in zip(shells, vols) if vo > 0], m3.OpType.Add)
        if out.status() != m3.Error.NoError:
            return None, 0
    return out, filled


def unite_whole(V: np.ndarray, F: np.ndarray, slab: m3.Manifold):
    """The union of the whole solid and a slab (the fallback of :func:`unite_locally`):
    (vertices, faces, volume added, cavities filled) or None unless one solid, bigger."""
    solid = to_manifold64(V, F)
    out, filled = _union([solid, slab])
    if out is None or len(out.decompose()) != 1 or out.volume() <= solid.volume():
        return None
    Vn, Fn = from_manifold64(out)
    return Vn, Fn, out.volume() - solid.volume(), filled
