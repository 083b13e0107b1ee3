"""Never less than given: a repair result compared with its input (:func:`compare_to_input`).

Surface, vertices and size kept within a relative tolerance (any units), and the one-sided
Hausdorff distance; below the configured shares the result is refused (``lost-surface``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from wrinkleproc.meshops import face_areas, face_components, unique_ints


@dataclass
class Kept:
    """How much of its input a repair result keeps (:func:`compare_to_input`).

    area, vertices : share of the input's surface (area-weighted samples, duplicate faces
                     once) and of its vertices lying within ``tolerance`` of the result or
                     inside it (enclosed inner shells such as eyeballs are not lost)
    bbox           : smallest ratio of the result's extent to the extent of the input's main
                     part (largest area; central 98 % of it) over its main axes (those
                     > 5 % of the largest): removed debris and stray shells do not count
    hausdorff      : largest distance from an input sample to the result (one-sided,
                     scan units); ``hausdorff_p99`` the 99th percentile
    tolerance      : the distance that counts as kept, ``keep_tol_frac`` × the diagonal of
                     the input's main part (relative, so it holds in any units)
    """

    area: float
    vertices: float
    bbox: float
    hausdorff: float
    hausdorff_p99: float
    tolerance: float
    samples: int
    grown: float = 1.0  # largest ratio of the result's extent to the main part's (main axes)

    def to_json(self) -> dict:
        return asdict(self)

    def shortfalls(self, s: dict) -> list[str]:
        """What falls short of the configured shares, in words (empty: the result keeps enough)."""
        out = []
        if self.grown > MAX_GROWN:
            out.append(f"a solid {self.grown:.3g} times the size of the person in the scan along one axis (it is "
                       "mostly something else: a stray part enclosing the person)")
        if self.area < s["min_area_kept"]:
            out.append(f"{100 * self.area:.0f} % of the scan's surface (at least {100 * s['min_area_kept']:.0f} % required)")
        if self.vertices < s["min_vertices_kept"]:
            out.append(f"{100 * self.vertices:.0f} % of its points (at least {100 * s['min_vertices_kept']:.0f} %)")
        if self.bbox < s["min_bbox_kept"]:
            out.append(f"{100 * self.bbox:.0f} % of its size along one axis (at least {100 * s['min_bbox_kept']:.0f} %)")
        return out


def compare_to_input(v_in: np.ndarray, f_in: np.ndarray, v_out: np.ndarray, f_out: np.ndarray, *,
                     tol_frac: float = 0.005, samples: int = 20_000, keep_side: list | None = None,
                     seed: int = 0) -> Kept:
    """Compare a repair result with its input: how much of the input's surface, vertices and
    size the result keeps, and the one-sided Hausdorff distance input → result.

    The input is sampled (``samples`` area-weighted points — a face's weight capped at 10×
    the 99th-percentile face area, duplicate faces counted once — plus up to ``samples`` of
    its vertices); the result is covered by a point cloud (its
    vertices and random points on faces larger than (tolerance/2)²) and a KD-tree gives
    each input sample's distance to it (an upper bound of the distance to the surface, by
    at most the cloud spacing); samples farther away count as kept when they lie inside
    the result (embree ray test), since a solid that encloses them has lost nothing
    visible.  The result must be a closed solid.  ``keep_side`` = [(normal (3,), offset), ...] restricts the
    comparison to the input on the kept side (p·normal ≥ offset) of deliberate planar cuts
    (the neck's flat base, a relief's back).  pymeshlab's Hausdorff filter is not used: it
    took 80 s on a 1.3M-triangle sphere with half its surface missing (its grid search
    widens around every far sample), exactly the case this must catch.
    """
    v_in = np.asarray(v_in, dtype=np.float64)
    fi = _unique_faces(np.asarray(f_in, dtype=np.int64))
    area = face_areas(v_in, fi)
    good = np.isfinite(area) & (area > 0)
    if not good.any() or len(f_out) == 0:
        lost = 0.0 if good.any() else 1.0
        return Kept(lost, lost, lost, float("inf") if good.any() else 0.0, 0.0, 0.0, 0)
    rng = np.random.default_rng(seed)
    idx = np.flatnonzero(good)
    # area-weighted, each face's weight capped at 10x the 99th percentile face: stray
    # triangles spanning 10^5 mm (which repair removes) would otherwise be "the surface"
    cap = 10.0 * float(np.quantile(area[idx], 0.99))
    w = np.minimum(area[idx], cap)
    pick = idx[rng.choice(len(idx), size=samples, p=w / w.sum())]
    r1, r2 = rng.random((2, samples))
    over = r1 + r2 > 1
    r1[over], r2[over] = 1 - r1[over], 1 - r2[over]
    tri = v_in[fi[pick]]
    pts = tri[:, 0] + r1[:, None] * (tri[:, 1] - tri[:, 0]) + r2[:, None] * (tri[:, 2] - tri[:, 0])
    verts = v_in[unique_ints(fi[good])]
    if len(verts) > samples:
        verts = verts[rng.choice(len(verts), samples, replace=False)]
    # the size to keep is the main part's (largest area): debris and stray shells that repair
    # removes on purpose do not count towards it, a piece of the main part does
    # (parts as joined by ordinary faces: a huge stray triangle does not make far junk "main")
    ordinary = good & (area <= cap)
    lab = np.full(len(fi), -1, dtype=np.int64)
    lab[ordinary] = face_components(fi[ordinary], len(v_in))
    w_person = person_weights(area)
    main_label = int(np.argmax(np.bincount(lab[ordinary], weights=w_person[ordinary]))) if ordinary.any() else -1
    in_main = lab[pick] == main_label
    main_pts = v_in[unique_ints(fi[lab == main_label])] if main_label >= 0 else np.zeros((0, 3))
    for normal, offset in keep_side or []:
        n = np.asarray(normal, dtype=np.float64)
        side = pts @ n >= offset
        pts, in_main = pts[side], in_main[side]
        verts = verts[verts @ n >= offset]
        main_pts = main_pts[main_pts @ n >= offset]
    if len(pts) == 0:
        return Kept(1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0)
    # the main part's own points (area samples can all land on a huge stray part)
    ref = main_pts if len(main_pts) >= 10 else (pts[in_main] if in_main.sum() >= 10 else pts)
    lo, hi = np.quantile(ref, [0.01, 0.99], axis=0)
    ext_in = hi - lo
    tol = tol_frac * float(np.linalg.norm(ext_in))
    v_out = np.asarray(v_out, dtype=np.float64)
    cloud = _surface_cloud(v_out, np.asarray(f_out, dtype=np.int64), tol / 2, rng)
    bound = max(10.0 * tol, float(np.linalg.norm(ext_in)))
    d_pts = _distances(cloud, pts, bound, rng)
    d_v = _distances(cloud, verts, bound, rng) if len(verts) else np.zeros(0)
    # input inside the result is kept too (eyeballs, inner shells, a second layer: the
    # union encloses them); a fragment does not enclose what it lost
    # — unless the result is much larger than the input's main part: a result that is
    # something else (a stray sphere enclosing the head) does not keep what it encloses
    out_mesh = trimesh.Trimesh(v_out, f_out, process=False)
    kept_p = d_pts <= tol
    kept_v = d_v <= tol
    ext_out = np.ptp(v_out, axis=0)
    main = ext_in > 0.05 * ext_in.max()
    grown = float(np.max(ext_out[main] / ext_in[main])) if main.any() else 1.0
    encloses = grown <= MAX_GROWN
    if encloses and (~kept_p).any():
        kept_p[~kept_p] = out_mesh.contains(pts[~kept_p])
    if encloses and (~kept_v).any():
        kept_v[~kept_v] = out_mesh.contains(verts[~kept_v])
    bbox = float(np.min(np.minimum(ext_out[main] / ext_in[main], 1.0))) if main.any() else 1.0
    return Kept(area=float(kept_p.mean()), vertices=float(kept_v.mean()) if len(kept_v) else 1.0,
                bbox=bbox, hausdorff=float(d_pts.max()), hausdorff_p99=float(np.quantile(d_pts, 0.99)),
                tolerance=tol, samples=int(len(pts)), grown=grown)


#: a result larger than this many times the input's main part along a main axis is not the
#: person (a stray shell enclosing the head swallowed it in the union): refused, and what it
#: encloses is not counted as kept
MAX_GROWN = 1.5


def person_weights(area: np.ndarray) -> np.ndarray:
    """Face weights that pick the person among a scan's parts (the part of largest weight):
    each face's area capped at 10× the 90th percentile.  By plain area a few stray triangles
    spanning 10⁵ mm outweigh a head, and so did a 320-face sphere 10⁴ head sizes across
    with a cap at 10× the 99th percentile (the head became its debris, or its union with the
    sphere was the sphere, and the comparison measured against the sphere: the fuzzer's
    slowest case).  The one rule for repair's debris and far parts and for the comparison."""
    area = np.where(np.isfinite(area), area, 0.0)
    return np.minimum(area, 10.0 * float(np.quantile(area, 0.9))) if len(area) else area


def _distances(cloud: np.ndarray, q: np.ndarray, bound: float, rng: np.random.Generator,
               coarse: int = 4096) -> np.ndarray:
    """Distance of each query point to the nearest cloud point.  A KD-tree query for a point
    far from the whole cloud prunes nothing and visits every node (3,000 samples on removed
    stray parts 10⁴ sizes away took 66 s against a 200k-point cloud, the fuzzer's over-budget
    case): the tree is searched within ``bound`` only, and points beyond it are measured
    against ``coarse`` cloud points (exact enough for a distance larger than ``bound``)."""
    d = cKDTree(cloud).query(q, distance_upper_bound=bound)[0]
    far = ~np.isfinite(d)
    if far.any():
        sub = cloud if len(cloud) <= coarse else cloud[rng.choice(len(cloud), coarse, replace=False)]
        d[far] = cKDTree(sub).query(q[far])[0]
    return d


def _unique_faces(f: np.ndarray) -> np.ndarray:
    """Faces with duplicates (same vertex set, any winding) removed."""
    if len(f) < 2:
        return f
    srt = np.sort(f, axis=1)
    order = np.lexsort((srt[:, 2], srt[:, 1], srt[:, 0]))
    s = srt[order]
    first = np.r_[True, (s[1:] != s[:-1]).any(axis=1)]
    return f[order[first]]


def _surface_cloud(v: np.ndarray, f: np.ndarray, spacing: float, rng: np.random.Generator,
                   max_points: int = 500_000) -> np.ndarray:
    """Points covering a surface: its vertices, plus ⌈area / spacing²⌉ random points on
    every face larger than spacing² (spacing grown until at most ``max_points``)."""
    area = face_areas(v, f)
    area = np.where(np.isfinite(area), area, 0.0)
    spacing = max(spacing, 1e-300)
    while True:
        k = np.where(area > spacing ** 2, np.ceil(area / spacing ** 2), 0).astype(np.int64)
        if k.sum() <= max_points:
            break
        spacing *= 1.5
    if k.sum() == 0:
        return v
    fid = np.repeat(np.arange(len(f)), k)
    r1, r2 = rng.random((2, len(fid)))
    over = r1 + r2 > 1
    r1[over], r2[over] = 1 - r1[over], 1 - r2[over]
    tri = v[f[fid]]
    pts = tri[:, 0] + r1[:, None] * (tri[:, 1] - tri[:, 0]) + r2[:, None] * (tri[:, 2] - tri[:, 0])
    return np.vstack([v, pts])
