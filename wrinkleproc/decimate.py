"""Triangle and file budget: decimation that leaves the carved wrinkles untouched (issue 12).

Print services cap uploads (Shapeways: 1,000,000 triangles, 64 MB); a 1M-triangle scan
comes out of carving at ~1.1M.  This stage brings the final mesh (print coordinates, after
layout: plinth and hollowing counted) under ``max_triangles`` and the STL size under
``max_file_mb`` of the printer profile, with a ``margin`` below both.

* **Protected.**  Every face with a vertex within a wrinkle's influence region (its
  radius at the carved width, plus a margin of two local edge lengths) is locked: the
  wrinkles are exactly as carved.
* **How.**  meshoptimizer's simplifier (``meshopt_simplify``: edge collapse under a
  quadric error, ``LockBorder`` keeps the edges shared with the protected faces fixed) on
  the unprotected faces.  It only collapses vertices onto existing ones, so every
  remaining vertex keeps its exact position, and its error bound is absolute.
  pymeshlab's quadric edge collapse with "selected faces only" does the same job but took
  12-19 s for 150k collapses on a 1M head here (meshopt: ~1 s).
* **Measured and enforced.**  The symmetric Hausdorff distance between the surfaces before
  and after, from samples where they can differ (every removed vertex against the new
  faces, every new face centroid against the old ones; exact point-triangle distances, the
  maximum exact).  meshopt's error is a quadric estimate, not this distance (a 1M head:
  0.107 mm measured at a 0.05 mm bound), so it is given ``deviation_frac`` (0.5) x the
  printer's layer height, and where the measured deviation exceeds the layer height (the
  printer's resolution; pymeshlab's denser sampling reads up to a quarter more, tests) the
  vertices are kept and the patch simplified again (in up to ``DEVIATION_ROUNDS`` rounds);
  every distance that reads above the layer height is exact (refined), so a bound alone
  never locks a vertex.  The limit is hard (the service refuses the upload): where the
  simplifier's bound holds the mesh above it while the measured deviation is below the
  layer height, the bound is raised once to ``RAISED_FRAC`` (0.9) x the layer height and
  the locking goes on from there.
* **Proven.**  The result must be closed and consistently oriented (every edge twice, once
  each way) and no new face may cross another (the exact test on the new faces and every
  face that could touch them, on the mesh returned: its Embree scene then serves the
  inspection and the report); where not, the vertices there are locked and their tiles
  simplified again (the free surface is simplified in tiles: a grid of about one cube per
  60k faces, at most 16 cubes, over its box; each with its border locked, so that a redo
  stays local: redoing the whole patch folded elsewhere every time on a 1M head); the tiles
  assembled, no edge may have more than its two faces (two tiles can join the same two
  vertices of their common border); after ``ROUNDS`` rounds the undecimated mesh is kept and
  the result says so.
  The faces proven here (``verified``) are not tested again by the inspection, which proves
  the final mesh with manifold3d.

Core: :func:`decimate` (arrays) and :func:`decimate_mesh` (trimesh).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields

import meshoptimizer
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from wrinkleproc.config import section, switch
from wrinkleproc.embree import intersector
from wrinkleproc.layout import apply_transform
from wrinkleproc.meshops import (compact, edge_counts, edge_key, edges_of, faces_in, faces_in_each_other,
                                 key_vertices, keys_in, union_ints, unique_ints, vertex_mark)
from wrinkleproc.proximity import faces_near_lines, point_triangle_distance
from wrinkleproc.repair import self_intersecting_faces_near

STL_HEADER, STL_PER_FACE = 84, 50  # binary STL: 80-byte header + count, 50 bytes a facet


def decimate_settings(cfg: dict | None) -> dict:
    out = section(cfg, "decimate")
    out["mode"] = parse_mode(out["mode"])
    return out


def parse_mode(value) -> str:
    return switch(value, "decimate")


def triangle_limit(profile: dict) -> int:
    """The profile's binding triangle limit: ``max_triangles`` or what fits ``max_file_mb``
    as a binary STL (inspect's file-size rule, 1 MB = 10^6 bytes)."""
    by_tri = int(profile.get("max_triangles", 1_000_000))
    by_size = int((float(profile.get("max_file_mb", 64)) * 1e6 - STL_HEADER) // STL_PER_FACE)
    return min(by_tri, by_size)


@dataclass
class DecimateResult:
    """What decimation did (print mm)."""

    mode: str
    limit: int                       # the profile's binding triangle limit
    budget: int                      # aimed at (limit x (1 - margin))
    triangles_in: int
    triangles_out: int
    protected_faces: int = 0
    max_deviation_mm: float = 0.0    # the bound given to the simplifier
    resolution_mm: float = 0.0       # the printer's layer height: the measured deviation is held below it
    hausdorff_mm: float | None = None       # symmetric Hausdorff distance, before vs after
    hausdorff_mean_mm: float | None = None
    changed: bool = False
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)
    #: crossing faces the last check found by the exact test on the new faces and every face that
    #: could touch them (repair.self_intersecting_faces_near; None: not run)
    self_intersecting_faces: int | None = None
    #: (triangles_out,) bool: faces of the result proven to cross no face (the new ones; all of them
    #: when the last check ran on the whole mesh and found none): the inspection need not test
    #: them again; None when nothing changed.  Not in the JSON.
    verified: np.ndarray | None = field(default=None, repr=False)
    #: the result as a trimesh (its Embree scene built by the last check); None when nothing changed.
    #: Not in the JSON.
    mesh: trimesh.Trimesh | None = field(default=None, repr=False)
    #: the result's meshops.edge_counts (its closure check's, shared with the crossing test and then
    #: the inspection's); None when nothing changed.  Not in the JSON.
    edges: tuple | None = field(default=None, repr=False)

    def summary(self) -> str:
        if not self.changed:
            return ""
        h = f", deviation {self.hausdorff_mm:.3f} mm" if self.hausdorff_mm is not None else ""
        return f"{_m(self.triangles_in)} to {_m(self.triangles_out)} triangles{h}"

    def to_json(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("verified", "mesh", "edges")}


def _m(n: int) -> str:
    return f"{n / 1e6:.2f}M" if n >= 100_000 else f"{n:,}"


def _surface_distance(P: np.ndarray, V: np.ndarray, F: np.ndarray, k: int = 4,
                      limit: int = 4096, above: float = np.inf) -> tuple[np.ndarray, bool]:
    """(n,) distance from points P to the triangles F of V.  Every point gets the exact
    distance to the ``k`` triangles with the nearest centroids (an upper bound); then, from
    the largest bound down, points are measured exactly against every triangle that can be
    closer (a triangle whose centroid lies within the bound + its own centroid-to-corner
    radius: the triangles are binned by that radius, one KD-tree a doubling of it, so that a
    plinth's or a cut's few huge faces do not widen the search around every point) until the
    largest exact value exceeds every remaining bound: the maximum is exact, the other values
    are upper bounds (after ``limit`` refined points the maximum is an upper bound too: the
    flag returned says whether it is exact).  Every point whose bound exceeds ``above`` is
    refined, past ``limit`` too: a value above it is then exact (the caller locks those points;
    a 4.2M head's tile had 17k bounds over the layer height, most of them not)."""
    if len(P) == 0 or len(F) == 0:
        return np.zeros(len(P)), True
    tri = V[F]
    cen = tri.mean(axis=1)
    rad = np.linalg.norm(tri - cen[:, None, :], axis=2).max(axis=1)
    k = min(k, len(F))
    tree = cKDTree(cen, balanced_tree=False, compact_nodes=False)
    _, j = tree.query(P, k=k, workers=2)
    j = j.reshape(len(P), k)
    best = np.full(len(P), np.inf)
    rows = np.arange(len(P))
    for c in range(k):  # k candidates, vectorised over the points
        _closer(best, P, V, F, rows, j[:, c], unique=True)
    r0 = max(float(np.median(rad)), 1e-12)
    level = np.floor(np.log2(np.maximum(rad, r0) / r0)).astype(np.int64)
    # radius <= 2x the median (most faces): the tree above (it also returns some larger faces:
    # measured too, harmlessly); the larger ones a tree per doubling
    bins = [(np.arange(len(F)), tree, float(rad[level == 0].max()))]
    for lv in np.unique(level[level > 0]):
        members = np.flatnonzero(level == lv)
        bins.append((members, cKDTree(cen[members]), float(rad[members].max())))
    order = np.argsort(-best)
    exact_max, exact = 0.0, False
    for b in range(0, len(P), 256):  # batches of the largest bounds, each vectorised
        idx = order[b:b + 256]
        if best[idx[0]] <= exact_max:
            exact = True
            break
        if b >= limit and best[idx[0]] <= above:
            break
        pi, fi = [], []
        for members, tree, r in bins:
            lists = tree.query_ball_point(P[idx], best[idx] + r)
            n = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(idx))
            pi.append(np.repeat(idx, n))
            fi.append(members[np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])])
        _closer(best, P, V, F, np.concatenate(pi), np.concatenate(fi))
        exact_max = max(exact_max, float(best[idx].max()))
    else:  # every point refined
        exact = True
    return best, exact


def _closer(best: np.ndarray, P: np.ndarray, V: np.ndarray, F: np.ndarray, pi: np.ndarray, fi: np.ndarray,
            chunk: int = 500_000, unique: bool = False) -> None:
    """best[pi] lowered to the exact distance from P[pi] to the triangles F[fi], in place, in
    chunks of pairs (the distance's temporaries are ~25 floats a pair: 1.4 GB at 5M pairs).
    ``unique``: no point repeats in ``pi`` (a plain minimum instead of ``np.minimum.at``)."""
    for i in range(0, len(pi), chunk):
        p, tri = pi[i:i + chunk], F[fi[i:i + chunk]]
        d = point_triangle_distance(P[p], V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]])
        if unique:
            best[p] = np.minimum(best[p], d)
        else:
            np.minimum.at(best, p, d)


def _deviations(V: np.ndarray, old: np.ndarray, new: np.ndarray, gone: np.ndarray,
                above: float = np.inf) -> tuple[np.ndarray, np.ndarray, bool]:
    """The two sides of the symmetric Hausdorff distance between two surfaces on the same
    vertices V that differ only in patches: ``old`` (k, 3) faces replaced by ``new`` (j, 3)
    faces tiling the same holes.  Old -> new: every removed vertex against the new faces
    (len(gone),); new -> old: every new face centroid against the old faces (j,) (the kept
    vertices lie on both surfaces, so these samples carry the deviation; a closest point just
    outside a patch only makes the figure larger).  Their maximum is exact when the flag
    returned is, and so is every value above ``above`` (:func:`_surface_distance`)."""
    if len(old) == 0 or len(new) == 0:
        return np.zeros(len(gone)), np.zeros(len(new)), True
    with ThreadPoolExecutor(2) as pool:  # numpy and the KD-trees release the GIL: the two directions at once
        a = pool.submit(_surface_distance, V[gone], V, new, above=above)
        d_b, ex_b = _surface_distance(V[new].mean(axis=1), V, old, above=above)
        d_a, ex_a = a.result()
    return d_a, d_b, ex_a and ex_b


def _edge_faults(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(directed edges used more than once, directed edges without their reverse) of a face set,
    as keys: both empty for a closed, consistently oriented mesh."""
    d = edges_of(faces)
    k = edge_key(d[:, 0], d[:, 1], directed=True)
    ks = np.sort(k)  # one sort for both: an edge is open when its reverse is not among the keys
    lone = ~keys_in(edge_key(d[:, 1], d[:, 0], directed=True), ks, among_sorted=True)
    return ks[1:][ks[1:] == ks[:-1]], unique_ints(k[lone])


def _fault_vertices(keys: np.ndarray) -> np.ndarray:
    return unique_ints(np.concatenate(key_vertices(keys))) if len(keys) else np.zeros(0, dtype=np.int64)


def _patch_faults(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Vertices where the faces ``new``, replacing ``old`` in a closed, consistently oriented
    mesh, would break it: a directed edge used twice among the new faces, or a patch
    boundary edge (a directed edge without its reverse) that is not the old one's."""
    dup, b_new = _edge_faults(new)
    _, b_old = _edge_faults(old)
    return _fault_vertices(np.concatenate([dup, np.setxor1d(b_new, b_old)]))


def _closure_faults(faces: np.ndarray, counts: tuple | None = None) -> np.ndarray:
    """Vertices of the edges of a mesh not used by exactly two faces, once each way (none in a
    closed, consistently oriented mesh; an edge from a vertex to itself is a fault too).
    ``counts``: :func:`meshops.edge_counts` of ``faces`` when the caller has it (the crossing
    test that follows shares it): no sort of its own (0.6 s at 1M faces)."""
    edges, n, inv = edge_counts(faces) if counts is None else counts
    d = edges_of(faces)
    forward = np.bincount(inv[d[:, 0] < d[:, 1]], minlength=len(edges))
    bad = (n != 2) | (forward != 1)
    return unique_ints(edges[bad].ravel()) if bad.any() else np.zeros(0, dtype=np.int64)


def decimate(vertices: np.ndarray, faces: np.ndarray, profile: dict, *, protect: np.ndarray | None = None,
             settings: dict | None = None, reserve: int = 0) -> tuple[np.ndarray, np.ndarray, DecimateResult]:
    """Bring a closed solid (print mm) under the profile's triangle and file-size limits.

    protect : (m,) bool, faces never touched (see :func:`for_print`: the faces near the wrinkles)
    reserve : triangles a later stage will add (kept free in the budget)
    Returns (vertices, faces, :class:`DecimateResult`); the input arrays unchanged when
    nothing is needed (or mode off) and when decimation could not be proven.
    """
    t0 = time.perf_counter()
    st = {**section(None, "decimate"), **(settings or {})}
    mode = parse_mode(st["mode"])
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    limit = triangle_limit(profile)
    budget = int(limit * (1.0 - float(st["margin"]))) - int(reserve)
    layer = float(profile.get("layer_mm") or 0.1)  # the printer's resolution: the deviation held below it
    tol = float(st["deviation_frac"]) * layer       # the simplifier's bound (its error is an estimate)
    res = DecimateResult(mode, limit, budget, len(F), len(F), max_deviation_mm=tol, resolution_mm=layer)
    if mode == "off" or len(F) <= limit - reserve:
        if mode != "off":
            res.notes.append("within the limits: nothing to do")
        res.seconds = time.perf_counter() - t0
        return V, F, res
    prot = np.zeros(len(F), dtype=bool) if protect is None else np.asarray(protect, dtype=bool)
    res.protected_faces = int(prot.sum())
    free = np.flatnonzero(~prot)
    remove = len(F) - budget  # triangles to take out
    if budget - res.protected_faces <= 0:
        res.notes.append(f"the wrinkle regions alone ({res.protected_faces} triangles) exceed the budget")
        res.seconds = time.perf_counter() - t0
        return V, F, res
    # the free surface in tiles (a grid of about len(free) / TILE_FACES cubes, at most TILES, over
    # its box), each simplified on its own with its border locked, so a tile's changes stay inside
    # it: its folds, its deviation and its new faces are checked apart and kept while it is not
    # simplified again, and where a round finds a fault only the tiles holding it are (simplifying
    # the whole patch again folded elsewhere: a 1M head still folded after 4 rounds).  The tiles
    # farthest from the protected faces first (~3x the triangles to remove: less work, the face
    # left alone); all of them if that is not enough.
    pos = np.float32(V)
    tile = _tiles(V[F[free]].mean(axis=1), max(1, min(TILES, len(free) // TILE_FACES)))
    n_tiles = int(tile.max()) + 1
    members = [free[tile == t] for t in range(n_tiles)]
    centre = V[F[prot].ravel()].mean(axis=0) if prot.any() else V[F[free].ravel()].mean(axis=0)
    t_far = np.bincount(tile, np.linalg.norm(V[F[free, 0]] - centre, axis=1), n_tiles) / np.maximum(
        np.bincount(tile, minlength=n_tiles), 1)
    by_far = np.argsort(-t_far)
    t_size = np.bincount(tile, minlength=n_tiles)[by_far]
    first = by_far[: int(np.searchsorted(np.cumsum(t_size), 3 * remove)) + 1] if prot.any() else by_far
    active = np.zeros(n_tiles, dtype=bool)
    active[first] = True
    excluded = np.zeros(len(F), dtype=bool)
    err = tol  # the simplifier's bound: raised once when it holds the mesh above the limit
    locked_for_deviation = 0  # rounds that locked vertices over the layer height
    tiles: dict[int, _Tile] = {}
    redo = set(np.flatnonzero(active).tolist())
    clean = np.zeros((0, 3), dtype=np.int64)  # faces a crossing test found crossing nothing
    si = covered = None
    for attempt in range(ROUNDS):  # meshopt's topology guard is local: where it folded, lock and redo there
        for widen in (False, True):
            if widen:  # not enough from the far tiles: all of them
                if active.all() or len(F) - sum(tiles[t].removed for t in np.flatnonzero(active)) <= budget:
                    break
                redo |= set(np.flatnonzero(~active).tolist())
                active[:] = True
            share = remove / max(int(active[tile].sum()), 1)
            # each tile its share of the removal (its locked faces counted); the tiles are
            with ThreadPoolExecutor(2) as pool:  # independent, meshopt and numpy release the GIL: two at once
                running = {t: pool.submit(_Tile.simplify, V, F, pos, members[t], excluded, share * len(members[t]),
                                          err, layer) for t in sorted(redo)}
                tiles.update({t: job.result() for t, job in running.items()})
            redo = set()
        on = [tiles[t] for t in np.flatnonzero(active)]
        patch = np.concatenate([x.faces for x in on])
        rest = np.ones(len(F), dtype=bool)
        rest[patch] = False
        F1 = np.concatenate([F[rest]] + [x.kept for x in on])
        is_new = np.concatenate([np.zeros(int(rest.sum()), dtype=bool)] + [x.is_new for x in on])
        # closed and consistently oriented: in each tile the new faces tile exactly the holes the
        # old ones leave; the deviation below the layer height (meshopt's error is a quadric
        # estimate, not the distance: docs/printing.md; enforced in DEVIATION_ROUNDS rounds)
        faults = unique_ints(np.concatenate([x.folds for x in on]))
        over = unique_ints(np.concatenate([x.over for x in on]))
        what = "folded the surface"
        if len(over) and locked_for_deviation < DEVIATION_ROUNDS:
            # locked where it was exceeded, the bound left as it is: a lower bound for the whole tile
            # costs triangles everywhere, and once it binds the limit is missed (a wavy sphere: 49,314
            # triangles against the limit 49,152, and still 0.111 mm after the rounds)
            locked_for_deviation += 1
            what = (f"{what} or moved the surface more than the layer height ({layer:.3f} mm)" if len(faults)
                    else f"moved the surface more than the layer height ({layer:.3f} mm)")
            faults = union_ints(faults, over)
        if len(faults) == 0:
            # two tiles can each join the same two vertices of their common locked border (an edge
            # then has four faces: a 4.2M head brought to 1M had six); their tiles are redone.  On
            # the mesh to be returned (its vertices renumbered in order: the same edges), its edge
            # counts then serve the crossing test
            used, F1c = compact(F1, len(V))
            counts = edge_counts(F1c)
            faults, what = used[_closure_faults(F1c, counts)], "joined two tiles' border vertices from both sides"
        if len(faults) == 0:
            # a collapse can also push a patch through the surface nearby (a thin ear, a base
            # rim): new faces crossing another face are faults too (the exact test on the new
            # faces not proven in an earlier round and every face that could touch them, on the
            # mesh to be returned: its Embree scene serves the inspection and the report)
            mesh = trimesh.Trimesh(V[used], F1c, process=False)
            # a face proven in an earlier round stays proven: its pairs with the faces of then were
            # tested, and those with every face new since are tested when that face is
            prev = faces_in(F1, clean, len(V))
            todo = is_new & ~prev
            si, covered = self_intersecting_faces_near(mesh.vertices, mesh.faces, todo, rays=intersector(mesh),
                                                         edges=counts)
            res.self_intersecting_faces = int(si.sum())
            ok = covered & ~si  # a full test proves every face, the old ones too
            clean = np.concatenate([clean, F1[ok & ~prev]])
            covered = ok | prev  # proven now or in an earlier round
            crossing = np.flatnonzero(is_new & si)
            faults, what = unique_ints(F1[crossing]), "pushed a face through another"
        if len(faults) == 0:
            dev = max(x.deviation for x in on)
            if len(F1) > limit and err < RAISED_FRAC * layer and dev < layer and attempt < ROUNDS - 1:
                # the printer's limit is hard and the layer height is the deviation that matters: the
                # simplifier held the mesh above the limit at its bound while the measured deviation
                # leaves room, so every active tile goes again with the raised bound (the measured
                # deviation is still held below the layer height by locking)
                res.notes.append(f"round {attempt + 1}: {len(F1)} triangles, over the limit {limit}, at the "
                                 f"simplifier's bound {err:.3f} mm (measured {dev:.3f} mm): bound raised to "
                                 f"{RAISED_FRAC * layer:.3f} mm")
                err = RAISED_FRAC * layer
                redo = set(np.flatnonzero(active).tolist())
                continue
            break
        res.notes.append(f"round {attempt + 1}: {len(faults)} vertices where the simplifier {what}: locked")
        bad = np.zeros(len(V), dtype=bool)
        bad[faults] = True
        for _ in range(3):  # three rings around the fault stay as they were
            ring = bad[F].any(axis=1)
            bad[F[ring].ravel()] = True
        excluded |= bad[F].any(axis=1)
        redo = set(unique_ints(tile[bad[F[free]].any(axis=1)]).tolist()) & set(np.flatnonzero(active).tolist())
    else:
        res.self_intersecting_faces = None  # that of a mesh not returned
        res.notes.append(f"after {ROUNDS} rounds the simplifier still {what}: kept the original")
        res.seconds = time.perf_counter() - t0
        return V, F, res
    if len(F1) > budget:
        res.notes.append(f"held at the deviation bound {err:.3f} mm: {len(F1)} triangles (budget {budget})")
    res.max_deviation_mm = err
    res.hausdorff_mm = max(x.deviation for x in on)
    n_samples = sum(x.samples for x in on)
    res.hausdorff_mean_mm = sum(x.deviation_sum for x in on) / n_samples if n_samples else 0.0
    if res.hausdorff_mm > layer:
        res.notes.append(f"deviation {res.hausdorff_mm:.3f} mm above the layer height {layer:.3f} mm after "
                         f"{locked_for_deviation} rounds of locking where it was exceeded")
    if not all(x.exact for x in on):
        res.notes.append("deviation: an upper bound (the exact refinement stopped after 4,096 points in a tile)")
    res.mesh, res.verified, res.edges = mesh, covered, counts
    V1, F1 = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    res.triangles_out = len(F1)
    res.changed = True
    res.seconds = time.perf_counter() - t0
    return V1, F1, res


@dataclass
class _Tile:
    """One tile's simplification (see :func:`decimate`): the input faces it worked on, the faces
    it kept, which of those are new, and its checks -- folds (vertices where its new faces do
    not tile its holes) and the deviation (removed vertices against its new faces, new face
    centroids against its replaced ones: an upper bound of the distance to the whole surface,
    as the tile's border is locked) with the vertices over the layer height."""

    faces: np.ndarray
    kept: np.ndarray
    is_new: np.ndarray
    folds: np.ndarray
    over: np.ndarray
    deviation: float
    deviation_sum: float
    samples: int
    exact: bool

    @property
    def removed(self) -> int:
        return len(self.faces) - len(self.kept)

    @classmethod
    def simplify(cls, V: np.ndarray, F: np.ndarray, pos: np.ndarray, members: np.ndarray, excluded: np.ndarray,
                 quota: float, err: float, layer: float) -> "_Tile":
        faces = members[~excluded[members]]
        src = F[faces]
        kept = _simplify(src, pos, int(round(len(faces) - quota)), err)
        kept_in, src_in = faces_in_each_other(kept, src, len(V))
        is_new, old = ~kept_in, src[~src_in]
        new = kept[is_new]
        gone = np.flatnonzero(vertex_mark(src, len(V)) & ~vertex_mark(kept, len(V)))
        d_gone, d_new, exact = _deviations(V, old, new, gone, above=layer)  # the points over the layer: exact
        d = np.concatenate([d_gone, d_new])
        over = np.concatenate([gone[d_gone > layer], new[d_new > layer].ravel()])
        return cls(faces, kept, is_new, _patch_faults(old, new), over, float(d.max(initial=0.0)), float(d.sum()),
                   len(d), exact)


#: lock-and-redo rounds before the undecimated mesh is kept; the deviation is enforced in DEVIATION_ROUNDS
#: of them (the rounds that lock vertices over the layer height: a wavy sphere took four, locking a few
#: vertices each); the others lock folds, joined borders and crossings, a few vertices each (a 4.2M head
#: brought to 1M was proven in its fifth round)
ROUNDS, DEVIATION_ROUNDS = 10, 5

#: the simplifier's bound (x the layer height) when ``deviation_frac``'s holds the mesh above the limit
RAISED_FRAC = 0.9

#: at most this many cells of the grid the free surface is simplified in, of about TILE_FACES faces
#: each at least (a tile's locked border is ~2 % of its faces at 60k; see :func:`decimate`)
TILES, TILE_FACES = 16, 60_000


def _tiles(points: np.ndarray, n: int = TILES) -> np.ndarray:
    """(k,) tile of each point: cells of a grid over the points' bounding box, about ``n`` of
    them (cubes of the box's volume / n), numbered 0.. over the occupied ones."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    ext = np.maximum(hi - lo, 1e-12)
    side = float(np.prod(ext) / n) ** (1.0 / 3.0)
    dims = np.maximum(1, np.ceil(ext / side)).astype(np.int64)
    cell = np.minimum(((points - lo) / side).astype(np.int64), dims - 1)
    _, label = np.unique((cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2], return_inverse=True)
    return label.reshape(-1)


def _simplify(faces: np.ndarray, pos: np.ndarray, target: int, err: float) -> np.ndarray:
    """meshopt's simplifier on ``faces`` (k, 3) of the float32 positions ``pos``, its border
    locked, the error absolute: the faces it keeps (j, 3) int64."""
    sub = np.ascontiguousarray(faces.astype(np.uint32).ravel())
    if len(sub) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    dest = np.zeros_like(sub)
    # Sparse: the work is over the tile's vertices, not all of ``pos`` (a tile of 268k faces of a
    # 4.2M mesh: 0.53 -> 0.18 s); the error stays absolute
    n = meshoptimizer.simplify(dest, sub, pos, target_index_count=3 * max(0, target), target_error=err,
                               options=meshoptimizer.SIMPLIFY_LOCK_BORDER | meshoptimizer.SIMPLIFY_ERROR_ABSOLUTE
                               | meshoptimizer.SIMPLIFY_SPARSE)
    return dest[:n].reshape(-1, 3).astype(np.int64)


def decimate_mesh(mesh: trimesh.Trimesh, profile: dict, **kw) -> tuple[trimesh.Trimesh, DecimateResult]:
    """:func:`decimate` on a trimesh; returns (trimesh built with process=False, result)."""
    _, _, res = decimate(np.asarray(mesh.vertices), np.asarray(mesh.faces), profile, **kw)
    return (res.mesh if res.changed else mesh), res


def for_print(printed: trimesh.Trimesh, wrinkles: list, lay, profile: dict,
              config: dict | None) -> tuple[trimesh.Trimesh, DecimateResult]:
    """The pipeline's budget step on the laid-out mesh: the carved wrinkles (their
    polylines taken to print coordinates, their influence radius at the carved width) are
    protected, then :func:`decimate`."""
    st = decimate_settings(config)
    v, f = np.asarray(printed.vertices), np.asarray(printed.faces)
    prot = None
    if st["mode"] != "off" and len(f) > triangle_limit(profile):
        k = float(lay.scale)
        lines = [(apply_transform(w.points, lay.scan_to_print), w.reach_mm(k)) for w in wrinkles]
        prot = faces_near_lines(v, f, lines, float(st["protect_edges"]))
    return decimate_mesh(printed, profile, protect=prot, settings=st)
