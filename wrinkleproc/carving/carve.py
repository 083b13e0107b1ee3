"""Carving (method.md §3-§5): the work set, refinement, border closure and displacement.

:func:`carve` ``(vertices (n,3) float64, faces (m,3) int64, wrinkles) -> CarveResult`` runs
the passes in order:

1. **work set** (:func:`select_work`): only input faces the influence regions can touch,
   plus rings of neighbours; the work set's outer edges are frozen, and when refinement
   needs one of them the work set grows and refinement restarts;
2. **refine** (:mod:`.refine`) until every emitted edge meets the local target;
3. **emit** (:mod:`.emit`): the case table closes hanging midpoints, crack-free;
4. **displace** every work vertex by the combined cross-sections along the smooth
   normal of the original surface: ``min_i min(S_i, 0) + max_i max(S_i, 0)``;
5. **statistics** per wrinkle (region area, depth reached, net volume, triangles added).
"""

from __future__ import annotations

import time

import numpy as np
import trimesh

from wrinkleproc import shape
from wrinkleproc.carving.emit import emit
from wrinkleproc.carving.line import DEFAULT_TARGET, TARGETS, WrinkleLine
from wrinkleproc.carving.refine import GrowWorkSet, VertexStore, initial_cells, refine
from wrinkleproc.carving.result import CarveResult, WrinkleStats
from wrinkleproc.carving.strokes import Wrinkle3D
from wrinkleproc.meshops import any_of, edge_key, face_areas, union_ints, unique_ints, vertex_mark, vertex_normals


class Incidence:
    """Vertex -> face incidence (CSR) of the input mesh."""

    def __init__(self, faces: np.ndarray, n: int):
        flat = faces.ravel()
        self.order = np.argsort(flat) // 3  # order within a vertex is irrelevant (faces_of uniques)
        self.count = np.bincount(flat, minlength=n)
        self.ptr = np.r_[0, np.cumsum(self.count)]

    def faces_of(self, verts: np.ndarray) -> np.ndarray:
        verts = np.asarray(verts, dtype=np.int64)
        lens = self.count[verts]
        tot = int(lens.sum())
        if tot == 0:
            return np.zeros(0, np.int64)
        starts = np.repeat(self.ptr[verts] - (np.cumsum(lens) - lens), lens)
        return unique_ints(self.order[starts + np.arange(tot)])


def select_work(V, F, lines, inc: Incidence, rings: int, face_maxedge, big_thresh):
    """Input faces the regions may touch (plus ``rings`` rings of neighbours)."""
    sel = []
    big = np.flatnonzero(face_maxedge > big_thresh)
    # one pass over all vertices with the union of the lines' boxes, then per line on the subset
    gm = max(ln.r_max for ln in lines) + big_thresh
    lo = np.min([ln.lo for ln in lines], axis=0) - gm
    hi = np.max([ln.hi for ln in lines], axis=0) + gm
    cand = np.flatnonzero((V[:, 0] >= lo[0]) & (V[:, 0] <= hi[0]) & (V[:, 1] >= lo[1]) & (V[:, 1] <= hi[1])
                          & (V[:, 2] >= lo[2]) & (V[:, 2] <= hi[2]))
    Vc = V[cand]
    for ln in lines:
        margin = ln.r_max + big_thresh
        box = cand[ln.near_box(Vc, margin)]
        if len(box):
            dist = ln.project(V[box], margin)[0]
            cv = box[np.isfinite(dist)]
            if len(cv):
                sel.append(inc.faces_of(cv))
        if len(big):
            cen = V[F[big]].mean(axis=1)
            R = np.linalg.norm(V[F[big]] - cen[:, None], axis=2).max(axis=1)
            dist = ln.project(cen, ln.r_max + R.max())[0]
            hit = np.isfinite(dist) & (dist - R <= ln.r_max)
            sel.append(big[hit])
    if not sel:
        return np.zeros(0, np.int64)
    cur = unique_ints(np.concatenate(sel))
    for _ in range(rings):
        grown = union_ints(cur, inc.faces_of(unique_ints(F[cur])))
        if len(grown) == len(cur):
            break
        cur = grown
    return cur


def carve(vertices: np.ndarray, faces: np.ndarray, wrinkles: list[Wrinkle3D], k: float = 8.0,
          floor_mm: float = 0.02, target: str = DEFAULT_TARGET) -> CarveResult:
    """Carve ``wrinkles`` into the mesh.

    vertices : (n, 3) float64 scan coordinates; faces : (m, 3) int64, consistently
    oriented (outward normals for a closed solid).  Refines until every emitted edge in a
    region is at most the local target h(P), never below ``floor_mm`` (mm on the face):
    ``target="graded"`` (default) h = sqrt(W(l') w0)/k for |u| = 2l/W <= 2, growing where
    the profile is flat (same sampling error as at |u| = 2); ``"width"`` h = W(l')/k
    everywhere in the region (method.md §4 literally); ``"error"`` h = sqrt(W(l') w0)/k
    everywhere.  See docs/carving.md.
    Returns a :class:`CarveResult`; a closed manifold input gives a closed manifold output.
    """
    t0 = time.perf_counter()
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise ValueError("vertices must be (n, 3) and faces (m, 3)")
    if len(F) and (F.min() < 0 or F.max() >= len(V)):
        raise ValueError("faces index outside the vertex array")
    if not k > 0:
        raise ValueError("k must be > 0")
    if target not in TARGETS:
        raise ValueError(f"target must be one of {TARGETS}")
    wrinkles = list(wrinkles)
    mpu = wrinkles[0].mm_per_unit if wrinkles else 1.0
    floor = float(floor_mm) / mpu
    lines = [WrinkleLine(w) for w in wrinkles]
    nV0, nF0 = len(V), len(F)
    stats = [WrinkleStats(w.id, ln.L * mpu, w.depth_mm, w.width_mm, w.alpha, w.A, w.B, w.bulge, w.profile)
             for w, ln in zip(wrinkles, lines)]
    res = CarveResult(V, F, stats, nF0, nF0, k=float(k), floor_mm=float(floor_mm), target=target)
    if not lines or nF0 == 0:
        res.vertices, res.faces = V.copy(), F.copy()
        res.seconds = time.perf_counter() - t0
        return res

    inc = Incidence(F, nV0)
    # one pass over the whole mesh: longest edge (work-set selection) and total area
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    e3 = e2 - e1
    face_maxedge = np.sqrt(np.maximum(np.maximum(np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e2, e2)),
                                      np.einsum("ij,ij->i", e3, e3)))
    cx = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    cy = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    cz = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    total_area = 0.5 * float(np.sqrt(cx * cx + cy * cy + cz * cz).sum())
    del e1, e2, e3, cx, cy, cz
    big_thresh = float(np.partition(face_maxedge, int(0.99 * (nF0 - 1)))[int(0.99 * (nF0 - 1))]) \
        if nF0 > 100 else float(face_maxedge.max())

    rings = 2
    while True:
        work = select_work(V, F, lines, inc, rings, face_maxedge, big_thresh)
        if len(work) == 0:
            res.seconds = time.perf_counter() - t0
            return res
        whole = len(work) == nF0
        # normals over the work set and its outer ring (exact for every work vertex)
        wv = unique_ints(F[work])
        ring = inc.faces_of(wv)
        normals = vertex_normals(V, F[ring], nV0)
        # frozen edges: work edges shared with a face outside the work set
        frozen = np.zeros(0, np.int64)
        if not whole:
            outside = np.setdiff1d(ring, work, assume_unique=True)
            if len(outside):
                fo = F[outside]
                ko = unique_ints(edge_key(fo, np.roll(fo, -1, axis=1)))
                fw = F[work]
                kw = edge_key(fw, np.roll(fw, -1, axis=1)).ravel()
                frozen = np.intersect1d(unique_ints(kw), ko, assume_unique=True)
        store = VertexStore(V, normals, spare=8 * len(work))
        try:
            state = refine(initial_cells(F[work], frozen), store, lines, k, floor, target)
            break
        except GrowWorkSet:
            if whole:
                raise
            rings = rings + 3 if rings < 8 else 10**9
            continue

    tris, own = emit(state, store)
    Vall, Nall = store.arrays()
    # untouched input faces stay as they are (same order); everything else is new
    one_tri = np.bincount(own, minlength=len(state.cells)) == 1
    unchanged = state.is_orig[own] & one_tri[own]
    changed_work = np.ones(len(work), bool)
    changed_work[state.root[own[unchanged]]] = False
    keep_face = np.ones(nF0, bool)
    keep_face[work[changed_work]] = False
    new_tris = tris[~unchanged]
    F_out = np.concatenate([F[keep_face], new_tris])

    # displacement of every vertex of the work set
    # a mark, not np.unique's sort (the same sorted indices)
    work_verts = np.flatnonzero(vertex_mark(F[work], len(Vall)) | vertex_mark(new_tris, len(Vall)))
    P = Vall[work_verts]
    Nw = Nall[work_verts]
    disp, per = combine([ln.height(P, Nw, with_depth=True) for ln in lines], len(P))
    V_out = Vall.copy()
    V_out[work_verts] = P + disp[:, None] * Nw

    # vertex areas (on the refined, undisplaced surface) for volumes and region areas
    loc = np.full(len(Vall), -1, np.int64)
    loc[work_verts] = np.arange(len(work_verts))
    vA = np.zeros(len(work_verts))
    outf = np.concatenate([F[work][~changed_work], new_tris])
    oarea = face_areas(Vall, outf)
    for j in range(3):
        vA += np.bincount(loc[outf[:, j]], oarea / 3.0, minlength=len(work_verts))

    # attribute each changed input face (and the triangles that replace it) to the nearest wrinkle
    changed_idx = np.flatnonzero(changed_work)
    best = nearest_line(lines, V[F[work[changed_idx]]].mean(axis=1))
    any_inside = np.zeros(len(P), bool)
    mpu3 = mpu ** 3
    for i, (ln, (S, inside), st) in enumerate(zip(lines, per, stats)):
        any_inside |= inside
        st.region_area_mm2 = float(vA[inside].sum() * mpu * mpu)
        st.vertices_moved = int(np.count_nonzero(inside & (S != 0)))
        if inside.any():
            st.deepest_mm = float(max(0.0, -disp[inside].min()) * mpu)
        st.deepest_pct_of_d0 = 100.0 * st.deepest_mm / st.depth_mm if st.depth_mm > 0 else 0.0
        st.net_volume_mm3 = float((S * vA).sum() * mpu3)
        st.net_volume_analytic_mm3 = shape.net_volume(ln.L, ln.d0, ln.w0, ln.w.alpha, ln.w.A, ln.w.B,
                                                      ln.w.profile, ln.w.bulge) * mpu3
    owner_of_work = np.full(len(work), -1, np.int64)
    owner_of_work[changed_idx] = best
    new_owner = owner_of_work[state.root[own[~unchanged]]]
    cn = np.bincount(new_owner, minlength=len(lines))
    co = np.bincount(best, minlength=len(lines))
    # every face with a displaced corner, the work set's unrefined faces too (their corners move)
    moved = np.zeros(len(Vall), bool)
    moved[work_verts] = True
    near = np.flatnonzero(any_of(moved, F_out))
    turned = near[folded_faces(Vall, V_out, F_out[near])]
    folded = np.bincount(nearest_line(lines, Vall[F_out[turned]].mean(axis=1)), minlength=len(lines))
    for i, st in enumerate(stats):
        st.triangles_added = int(cn[i] - co[i])
        st.folded_faces = int(folded[i])

    res.vertices = V_out
    res.faces = F_out
    res.triangles_out = len(F_out)
    res.vertices_added = len(V_out) - nV0
    res.refine_passes = state.passes
    res.work_faces = len(work)
    res.work_rings = rings
    res.region_share = float(vA[any_inside].sum() / total_area) if total_area > 0 else 0.0
    res.volume_change_mm3 = float((disp * vA).sum() * mpu3)
    res.max_displacement_mm = float(np.abs(disp).max() * mpu) if len(disp) else 0.0
    res.seconds = time.perf_counter() - t0
    return res


def nearest_line(lines: list[WrinkleLine], points: np.ndarray) -> np.ndarray:
    """(k,) index of the wrinkle nearest each point, in units of its influence radius (the first
    on a tie): whose a changed or a folded face is."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    return np.argmin([ln.project(points, np.inf)[0] / ln.r_max for ln in lines], axis=0)


def combine(heights: list[tuple[np.ndarray, np.ndarray, np.ndarray]], n: int
            ) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """The displacement (n,) of points in the regions of several wrinkles, from each one's
    (S_i, inside_i, D_i) (:meth:`WrinkleLine.height` ``with_depth``), and their (S_i, inside_i):
    ``S = N + P (1 - r)`` with N = min_i min(S_i, 0) (the deepest furrow), P = max_i max(S_i, 0)
    (the highest bulge) and r = max_i (-min(S_i, 0) / D_i) in [0, 1], how far into a furrow the
    point lies (1 on its centre line).  A bulge fades out across a neighbour's furrow, so each
    furrow keeps its full depth below the skin: crow's feet fanning out of one point lost up to
    a fifth of their printed depth where one's bulge lay in the other's furrow under
    ``N + P`` (docs/carving.md).  One wrinkle alone: r = 0 wherever its S > 0, so S = S_i.
    Every term is continuous, so there are no steps, and S stays within the deepest furrow and
    the highest bulge, so there are no spikes."""
    neg, pos, r = np.zeros(n), np.zeros(n), np.zeros(n)
    for S, _, D in heights:
        furrow = np.minimum(S, 0.0)
        neg = np.minimum(neg, furrow)
        pos = np.maximum(pos, np.maximum(S, 0.0))
        np.maximum(r, np.divide(-furrow, D, out=np.zeros(n), where=D > 0), out=r)
    return neg + pos * (1.0 - np.minimum(r, 1.0)), [(S, inside) for S, inside, _ in heights]


def folded_faces(before: np.ndarray, after: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) bool: faces the displacement turned over (their normal after it points against
    their normal before it, both of non-zero length).  A groove deeper than the surface's
    radius of curvature at its scale (an ear's rims and folds, a nostril's wing) folds the
    surface onto itself: the fold's triangles turn over, and the carved surface crosses
    itself there (the bench head's groove over an ear: all 20,475 crossing pairs between two
    displaced faces, 91 % of them within five rings of each other)."""
    def normals(V):
        a, b, c = V[faces[:, 0]], V[faces[:, 1]], V[faces[:, 2]]
        return np.cross(b - a, c - a)
    n0, n1 = normals(before), normals(after)
    dot = np.einsum("ij,ij->i", n0, n1)
    size = np.sqrt(np.einsum("ij,ij->i", n0, n0) * np.einsum("ij,ij->i", n1, n1))
    return (size > 0) & (dot < -1e-9 * size)


def carve_mesh(mesh, wrinkles, **kw):
    """Carve a trimesh; returns (new trimesh.Trimesh built with process=False, CarveResult)."""

    res = carve(np.asarray(mesh.vertices), np.asarray(mesh.faces), wrinkles, **kw)
    return trimesh.Trimesh(res.vertices, res.faces, process=False), res
