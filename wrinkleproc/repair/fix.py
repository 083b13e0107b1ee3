"""Cleaning passes: stray faces at non-manifold edges, debris, far-away parts, orientation
conflicts, open leftovers, inside-out shells, overlapping shells, self-intersections.

Each pass is a small function over arrays (vertices (n,3) float64, faces (m,3) int64)
returning the new arrays and what it removed; :mod:`wrinkleproc.repair.stage` runs them in
order.
"""

from __future__ import annotations

import manifold3d as m3
import numpy as np

from wrinkleproc import meshlab
from wrinkleproc.meshops import (component_boxes, directed_edge_counts, edge_counts, face_areas, face_components,
                                 from_manifold, signed_volumes, submesh, to_manifold)
from wrinkleproc.repair.compare import compare_to_input, person_weights
from wrinkleproc.repair.diagnose import self_intersecting_faces


def drop_dangling_faces(v: np.ndarray, f: np.ndarray, rounds: int = 3) -> tuple[np.ndarray, np.ndarray, int]:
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


def bad_faces(f: np.ndarray) -> np.ndarray:
    """Mask (m,) of faces touching an edge that is open, non-manifold, or traversed the same
    way by both of its faces (orientation conflict)."""
    ec = edge_counts(f)
    _, counts, inv = ec
    dcounts, dinv = directed_edge_counts(f, ec)
    bad_edge = (counts[inv] != 2) | (dcounts[dinv] > 1)
    return bad_edge.reshape(-1, 3).any(axis=1)


def heal_topology(v: np.ndarray, f: np.ndarray, rounds: int = 3) -> tuple[np.ndarray, np.ndarray, int]:
    """Cut out faces around orientation conflicts and non-manifold edges, refill, re-orient.

    A scan whose winding cannot be made coherent (a locally non-orientable patch) gives
    edges walked the same way by both faces; removing a ring of faces there and refilling
    the hole makes it orientable. Returns (v, f, faces removed in total)."""
    total = 0
    for _ in range(rounds):
        bad = bad_faces(f)
        if not bad.any():
            break
        total += int(bad.sum())
        v, f = meshlab.remove_faces_and_close(v, f, bad, max_edges=max(1000, 8 * int(bad.sum())))
        v, f = meshlab.reorient(v, f)
    return v, f, total


def remove_debris(v: np.ndarray, f: np.ndarray, frac: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Drop components whose bounding-box diagonal is below ``frac`` × the main part's
    (:func:`main_part`: a junk component of a few triangles spanning far away has the
    largest box and the largest area, and measured against it the head itself looked like
    debris)."""
    lab = face_components(f, len(v))
    k = lab.max() + 1
    if k == 1:
        return v, f, 0
    lo, hi = component_boxes(v, f, lab, k)
    diag = np.linalg.norm(hi - lo, axis=1)
    main = main_part(v, f, lab, k)
    keep = diag >= frac * diag[main]
    v2, f2 = submesh(v, f, keep[lab])
    return v2, f2, int((~keep).sum())


def main_part(v: np.ndarray, f: np.ndarray, lab: np.ndarray, k: int) -> int:
    """The person: the component of largest :func:`~wrinkleproc.repair.compare.person_weights`."""
    return int(np.argmax(np.bincount(lab, weights=person_weights(face_areas(v, f)), minlength=k)))


def far_parts(v: np.ndarray, f: np.ndarray) -> tuple[int, float | None, np.ndarray]:
    """Loose parts farther than the main part's (:func:`main_part`) bounding-box diagonal from
    its box: (how many, the distance to the nearest closed one or None, face mask keeping
    everything but the open far ones)."""
    lab = face_components(f, len(v))
    k = int(lab.max()) + 1
    keep = np.ones(len(f), dtype=bool)
    if k == 1:
        return 0, None, keep
    lo, hi = component_boxes(v, f, lab, k)
    main = main_part(v, f, lab, k)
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


def drop_open_components(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Remove every component that still has a boundary or non-manifold edge."""
    if len(f) == 0:
        return v, f, 0
    lab = face_components(f, len(v))
    _, counts, inv = edge_counts(f)
    bad_face = (counts[inv] != 2).reshape(-1, 3).any(axis=1)
    bad_comp = np.zeros(lab.max() + 1, dtype=bool)
    bad_comp[lab[bad_face]] = True
    v2, f2 = submesh(v, f, ~bad_comp[lab])
    return v2, f2, int(bad_comp.sum())


def orient_outward(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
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
        v, f = submesh(v, f, ~flat[lab])
    return v, f, int(flip.sum()), int(flat.sum())


def union_shells(man: m3.Manifold) -> m3.Manifold:
    """Union of a manifold's shells (overlapping closed shells become one solid)."""
    parts = man.decompose()
    if len(parts) <= 1:
        return man
    return m3.Manifold.batch_boolean(parts, m3.OpType.Add)


def remove_self_intersections(man: m3.Manifold, v: np.ndarray, f: np.ndarray, s: dict
                              ) -> tuple[m3.Manifold, np.ndarray, np.ndarray, int, int | None]:
    """Cut out self-intersecting faces and refill (pymeshlab), up to
    ``self_intersection_rounds`` rounds; a round is undone when it splits the body or
    would cut away real surface (:func:`~wrinkleproc.repair.compare.compare_to_input`).
    Returns (solid, v, f, faces removed, crossings left at the last test or None)."""
    removed, last = 0, None
    n_cur = len(man.decompose())
    for _ in range(int(s["self_intersection_rounds"])):
        bad = self_intersecting_faces(v, f)
        last = int(bad.sum())
        if not bad.any():
            break
        v2, f2 = meshlab.remove_faces_and_close(v, f, bad, max_edges=max(1000, int(bad.sum()) * 6))
        v2, f2, _ = drop_open_components(*meshlab.clean(v2, f2))
        v2, f2, _, _ = orient_outward(v2, f2)
        man2 = to_manifold(v2, f2)
        if man2.status() != m3.Error.NoError or man2.is_empty():
            break
        man2 = union_shells(man2)
        n2 = len(man2.decompose())
        if n2 > n_cur:
            break  # cutting split the body (two lobes fused into one shell): keep the solid
        v3, f3 = from_manifold(man2)
        step = compare_to_input(v, f, v3, f3, tol_frac=s["keep_tol_frac"], samples=5000)
        if step.shortfalls(s):
            break  # refilling would cut away real surface (large triangles around the crossing): keep the solid
        removed += int(bad.sum())
        man, n_cur, last = man2, n2, None
        v, f = from_manifold(man)
    return man, v, f, removed, last
