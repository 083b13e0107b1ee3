"""Printability inspection of a mesh (print coordinates, mm) against a printer profile.

Every check yields ``{name, status, value, limit, message}`` with status pass / warn / fail;
the verdict is the worst status. Checks: watertight, manifold3d status, volume > 0,
shell count, sealed voids, self-intersections, minimum wall thickness (one inward ray per
face; thin readings over less than ``ignore_area_mm2`` are sharp-edge artefacts and are
ignored), engraved detail per wrinkle (stats and outward/sideways rays on the mesh), build
volume in any axis order, triangle count, file size, overhang area and stability
(warnings only).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import manifold3d as m3
import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull

from wrinkleproc import meshio
from wrinkleproc.config import load_config, load_printers
from wrinkleproc.embree import ScaledScene, intersector
from wrinkleproc.errors import EXIT_OK, EXIT_REJECTED, EXIT_UNPRINTABLE
from wrinkleproc.fileio import atomic_path, to_jsonable
from wrinkleproc.meshops import argsort_ints, edge_counts, submesh, to_manifold
from wrinkleproc.proximity import changed_faces, faces_near_lines, in_box
from wrinkleproc.repair import self_intersecting_faces_near

IGNORE_AREA_MM2 = 1.0
_ORDER = {"pass": 0, "warn": 1, "fail": 2}

# the checks' names (summary.json "checks"[].name; the report and the batch read them)
WATERTIGHT, MANIFOLD, VOLUME, SHELLS = "watertight", "manifold3d_status", "volume", "shells"
SEALED_VOIDS, SELF_INTERSECTIONS, MIN_WALL = "sealed_voids", "self_intersections", "min_wall_thickness"
WRINKLE_DETAIL = "wrinkle_detail:"  # + the wrinkle's id
BUILD_VOLUME, TRIANGLES, FILE_SIZE = "build_volume", "triangles", "file_size"
OVERHANG, STABILITY = "overhang", "stability"

#: a closed piece of less volume than this (mm³: a 0.01 mm cube, below every printer's resolution) is a
#: flat sliver of the surface, not a part or a void (the shells and sealed-voids checks)
PART_MIN_MM3 = 1e-6


@dataclass(frozen=True)
class Check:
    """One printability check: status pass / warn / fail, the measured value against the
    limit, and a sentence for the operator."""

    name: str
    status: str
    value: Any
    limit: Any
    message: str

    @property
    def failed(self) -> bool:
        return self.status == "fail"

    @property
    def warned(self) -> bool:
        return self.status == "warn"

    def to_json(self) -> dict:
        return {"name": self.name, "status": self.status, "value": self.value, "limit": self.limit,
                "message": self.message}


@dataclass
class InspectionReport:
    """Result of :func:`inspect_mesh`. ``thickness`` (m,) is the wall thickness per face in
    mm (NaN where the inward ray found no opposite wall), for a heat map."""

    printer: str
    checks: list[Check]
    verdict: str
    thickness: np.ndarray = field(repr=False)
    wrinkles: list[dict] = field(default_factory=list)

    def check(self, name: str) -> Check:
        return next(c for c in self.checks if c.name == name)

    def to_json(self) -> dict:
        t = self.thickness[np.isfinite(self.thickness)]
        return {
            "printer": self.printer,
            "verdict": self.verdict,
            "checks": [c.to_json() for c in self.checks],
            "wrinkles": self.wrinkles,
            "thickness_summary": {
                "faces": int(len(self.thickness)),
                "measured": int(len(t)),
                "min_mm": float(t.min()) if len(t) else None,
                "p01_mm": float(np.percentile(t, 1)) if len(t) else None,
                "median_mm": float(np.median(t)) if len(t) else None,
            },
        }


def _check(name: str, status: str, value, limit, message: str) -> Check:
    return Check(name, status, value, limit, message)


def ray_scene(V: np.ndarray, F: np.ndarray, normals: np.ndarray, centres: np.ndarray,
              rays: ScaledScene | None = None) -> dict:
    """A mesh's Embree scene for :func:`thickness_rays`, in trimesh's own transform
    (``trimesh.ray.ray_pyembree``: the vertices less their minimum, times 100 / the diagonal
    of the used vertices' box, in float32): ``rays``, the mesh's :class:`embree.ScaledScene`
    when it has one (``embree.intersector(mesh)._scene``: that transform), else one built from
    the arrays as they are (no ``trimesh.Trimesh``, its (m, 3, 3) caches or embreex's element
    copy: thickening's meshes).  ``normals``, ``centres``: per face (unit normals; the corners'
    mean, as trimesh's ``triangles_center``)."""
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True
    Vu = V[used]
    ext = np.array([np.ptp(Vu[:, j]) for j in range(3)]) if len(Vu) else np.zeros(3)  # by columns (see layout)
    diag = float((ext**2).sum() ** 0.5)  # trimesh's ``mesh.scale``
    diag = diag if diag >= trimesh.tol.zero else 1.0
    rays = rays if rays is not None else ScaledScene(V, F, 100.0 / diag)
    return {"scene": rays.scene, "origin": rays.origin, "k": rays.scale, "diag": diag, "V": V, "F": F,
            "normals": normals, "centres": centres}


def thickness_rays(rs: dict, faces: np.ndarray | None = None, min_facing: float = 0.3) -> np.ndarray:
    """Wall thickness (m,) per face of a :func:`ray_scene`: distance from the face centroid
    along the inward normal to the first surface hit, NaN where no ray was cast, nothing was
    hit or the exit face does not look back along the ray (see :func:`face_thickness`).  Ray
    for ray the arithmetic of trimesh's ``intersects_location`` with one hit (Embree's face,
    then the float64 plane intersection; tests/test_printprep.py), without its bookkeeping."""
    normals, centres = rs["normals"], rs["centres"]
    m = len(rs["F"])
    idx = np.arange(m) if faces is None else np.asarray(faces, dtype=np.int64)
    origins = centres[idx] - normals[idx] * (1e-4 * rs["diag"])
    dirs = trimesh.util.unitize(np.array(-normals[idx], dtype=np.float64))
    hit = rs["scene"].first_hit(((origins - rs["origin"]) * rs["k"]).astype(np.float32), dirs.astype(np.float32))
    ray = np.flatnonzero(hit != -1)
    tri = hit[ray]
    locs, valid = trimesh.intersections.planes_lines(plane_origins=rs["V"][rs["F"][tri, 0]], plane_normals=normals[tri],
                                                     line_origins=origins[ray], line_directions=dirs[ray])
    ray, tri = ray[valid], tri[valid]
    out = np.full(m, np.nan)
    if len(ray):
        src = idx[ray]
        ok = np.einsum("ij,ij->i", normals[tri], -normals[src]) >= min_facing
        out[src[ok]] = np.linalg.norm(locs[ok] - centres[src[ok]], axis=1)
    return out


def face_thickness(mesh: trimesh.Trimesh, *, min_facing: float = 0.3, faces: np.ndarray | None = None) -> np.ndarray:
    """Wall thickness (m,) per face: distance from the face centroid along the inward normal
    to the first surface hit (NaN when nothing is hit, e.g. an open mesh).

    A reading counts only when the exit face looks back along the ray (its outward normal
    within ~72 degrees of the ray, ``min_facing`` = cos): a wall has two roughly parallel
    sides, while a ray leaving through a face nearly parallel to it is a corner (e.g. where
    a wall meets the flat base at a slight undercut), not a thin wall.
    ``faces`` (indices) casts rays from those faces only (the others stay NaN).  The rays go
    into the mesh's own Embree scene (``embree.intersector``: built once, shared with the
    previews) through :func:`thickness_rays`.
    """
    v, f = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    rs = ray_scene(v, f, np.asarray(mesh.face_normals), np.asarray(mesh.triangles_center),
                   rays=intersector(mesh)._scene)
    return thickness_rays(rs, faces, min_facing)


def thin_regions(mesh: trimesh.Trimesh, thickness: np.ndarray, limit: float,
                 edges: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Connected regions of faces thinner than ``limit``: (label per face, -1 if not thin;
    area per region (k,) mm²).  Faces are joined across an edge that exactly two faces share
    (trimesh's ``face_adjacency``).  ``edges``: ``edge_counts(faces)``'s (counts, inverse) when
    the caller has them; then only the thin faces' edges are looked at (trimesh's adjacency of
    the whole mesh: 0.26 s at 384k faces)."""
    thin = np.isfinite(thickness) & (thickness < limit)
    labels = np.full(len(thickness), -1, dtype=np.int64)
    idx = np.flatnonzero(thin)
    if len(idx) == 0:
        return labels, np.zeros(0)
    if edges is None:
        adj = mesh.face_adjacency
        a = adj[thin[adj[:, 0]] & thin[adj[:, 1]]]
    else:
        counts, inv = edges
        pos = (3 * idx[:, None] + np.arange(3)).ravel()  # the thin faces' edges (edges_of is face-major)
        pos = pos[counts[inv[pos]] == 2]
        e = inv[pos]
        o = argsort_ints(e)
        e, face = e[o], pos[o] // 3
        pair = np.flatnonzero(e[1:] == e[:-1])  # an edge both of whose faces are thin
        a = np.column_stack([face[pair], face[pair + 1]])
    n = len(thickness)
    g = sp.coo_matrix((np.ones(len(a)), (a[:, 0], a[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    _, sub = np.unique(lab[idx], return_inverse=True)
    labels[idx] = sub
    areas = np.bincount(sub, weights=mesh.area_faces[idx])
    return labels, areas


def significant_thin(mesh: trimesh.Trimesh, thickness: np.ndarray, limit: float, ignore_area: float,
                     edges: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Faces thinner than ``limit`` in a region (:func:`thin_regions`) of at least ``ignore_area``
    mm², and those in a smaller one (sharp-edge artefacts, ignored): two (m,) bool."""
    labels, areas = thin_regions(mesh, thickness, limit, edges=edges)
    thin = labels >= 0
    big = np.zeros(len(thickness), dtype=bool)
    big[thin] = areas[labels[thin]] >= ignore_area
    return big, thin & ~big


def _heights(mesh: trimesh.Trimesh, origins: np.ndarray, dirs: np.ndarray, lift: float) -> np.ndarray:
    """``lift`` less the distance to the first hit of each ray (NaN for a miss): heights of a
    surface along rays cast from ``lift`` above it (:func:`measure_groove`)."""
    locs, ridx, _ = intersector(mesh).intersects_location(origins, dirs, multiple_hits=False)
    h = np.full(len(origins), np.nan)
    h[ridx] = lift - np.linalg.norm(locs - origins[ridx], axis=1)
    return h


def measure_groove(mesh: trimesh.Trimesh, points3d: np.ndarray, width_mm: float,
                   reference: trimesh.Trimesh | None = None, plateau: tuple[float, float] = (20.0, 80.0)) -> dict:
    """Depth and width of an engraved groove along a polyline (print mm), measured on the mesh.

    At 9 points on the middle two thirds of the DAF's full-depth plateau (``plateau``: the
    wrinkle's A and B, per cent of its length; 30-70 % for the default 20 / 80, 5-25 % for a
    crow's foot at 0 / 30, deepest at the eye): the
    skin normal ``n`` is the area-weighted mean face normal within 2 W (the groove's own
    normals cancel), ``b`` the direction across the line. Rays cast from outside along
    ``-n`` at 121 offsets across the line (±3 W) give the cross-section profile.  The skin
    it is measured from: with ``reference`` (the surface before carving, same coordinates),
    the same rays' hits on it, so the profile is the carved displacement itself; without, a
    quadratic fitted to the outer samples (|offset| ≥ 2.5 W, beyond the influence region),
    which a neighbouring groove within reach of them biases (alice's forehead lines, a few
    millimetres apart, read a third shallower; beside a groove 1.6 W away, 1.7 x too deep).
    depth = deepest point below the skin, width = distance between the profile's crossings of
    the skin level (the CSCF's zero crossings, W).  Returns {depth_mm, width_mm, relief_mm
    (bottom to bulge top), samples} (medians)."""
    p = np.asarray(points3d, dtype=np.float64)
    empty = {"depth_mm": None, "width_mm": None, "relief_mm": None, "samples": 0}
    if len(p) < 2:
        return empty
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.r_[0, np.cumsum(seg)]
    L = s[-1]
    if L <= 0:
        return empty
    a, b = (float(np.clip(x, 0.0, 100.0)) / 100.0 for x in plateau)
    a, b = min(a, b), max(a, b)
    ts = np.linspace((a + (b - a) / 6.0) * L, (b - (b - a) / 6.0) * L, 9)
    q = np.column_stack([np.interp(ts, s, p[:, i]) for i in range(3)])
    tang = np.column_stack([np.interp(ts + 1e-3 * L, s, p[:, i]) - np.interp(ts - 1e-3 * L, s, p[:, i]) for i in range(3)])
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    W = float(width_mm)
    # the faces around the 9 points only (their box, by columns), each point's ball by distances to
    # those (a few thousand faces: cheaper than a KD-tree over them, and no tree over the mesh at all)
    centres = np.asarray(mesh.triangles_center)
    near = np.flatnonzero(in_box(centres, q.min(axis=0) - 2.0 * W, q.max(axis=0) + 2.0 * W))
    centres = centres[near]
    fn = np.asarray(mesh.face_normals)[near] * np.asarray(mesh.area_faces)[near, None]
    n = np.array([fn[((centres - x) ** 2).sum(axis=1) <= 4.0 * W * W].sum(axis=0) for x in q])  # 9 points, not faces
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    b = np.cross(tang, n)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    offs = np.linspace(-3.0 * W, 3.0 * W, 121)
    lift = 3.0 * W + 1.0
    origins = (q[:, None, :] + offs[None, :, None] * b[:, None, :] + lift * n[:, None, :]).reshape(-1, 3)
    dirs = np.repeat(-n, len(offs), axis=0)
    h = _heights(mesh, origins, dirs, lift).reshape(len(q), len(offs))
    skin = None if reference is None else _heights(reference, origins, dirs, lift).reshape(len(q), len(offs))
    outer = np.abs(offs) >= 2.5 * W
    depths, widths, reliefs = [], [], []
    for k, hi in enumerate(h):  # 9 profiles
        if skin is not None:
            r = hi - skin[k]  # height above the surface before carving
            if not np.isfinite(r[np.abs(offs) <= W]).all():
                continue
        else:
            ok = outer & np.isfinite(hi)
            if ok.sum() < 6 or not np.isfinite(hi[np.abs(offs) <= W]).all():
                continue
            c2, c1, c0 = np.polyfit(offs[ok], hi[ok], 2)
            r = hi - (c0 + c1 * offs + c2 * offs**2)  # height above the surrounding skin
        ic = int(np.nanargmin(np.where(np.abs(offs) <= 0.5 * W, r, np.nan)))
        depths.append(-r[ic])
        reliefs.append(np.nanmax(r) - r[ic])
        # skin-level crossings left and right of the bottom (linear interpolation); the skin level
        # within a thousandth of the depth: on a side without a bulge the profile meets the skin and
        # stays on it, where float noise a few 1e-7 mm below it moved the crossing out by samples
        level = -1e-3 * depths[-1]
        left = np.flatnonzero((r[:ic] >= level))
        right = np.flatnonzero((r[ic:] >= level))
        if depths[-1] > 0 and len(left) and len(right):  # no groove (a flat profile): no width either
            i0, i1 = left[-1], ic + right[0]
            x0 = offs[i0] + (offs[i0 + 1] - offs[i0]) * r[i0] / (r[i0] - r[i0 + 1])
            x1 = offs[i1 - 1] + (offs[i1] - offs[i1 - 1]) * r[i1 - 1] / (r[i1 - 1] - r[i1])
            widths.append(x1 - x0)
    if not depths:
        return empty
    return {
        "depth_mm": float(np.median(depths)),
        "width_mm": float(np.median(widths)) if widths else None,
        "relief_mm": float(np.median(reliefs)),
        "samples": len(depths),
    }


def self_intersecting_faces_since(vertices: np.ndarray, faces: np.ndarray, proven: tuple | None, *,
                                  rays=None, verified: np.ndarray | None = None, edges: tuple | None = None
                                  ) -> np.ndarray:
    """Mask (m,) of self-intersecting faces of a mesh, given ``proven``: (vertices, faces) of
    an earlier state in the same coordinates that had none (the repaired solid), or None;
    and ``verified``: (m,) faces of this mesh already proven to cross nothing (a decimation's
    new faces, tested against every face that could touch them), or None.

    A pair of faces that both stand unchanged since that state cannot cross, nor can a pair
    with a verified face, so only the pairs with a changed, unverified face are tested: the
    faces moved, added or re-triangulated since (by geometry: :func:`proximity.changed_faces`;
    the tolerance is float32 rounding, as the layout passes through manifold3d's float32
    mesh) against the faces near them (:func:`repair.self_intersecting_faces_near`).  Same
    answer as the full test (tests/test_inspect.py).  The full test runs when the faces to
    test and their neighbours are most of the mesh (carving's refinement often makes most of
    them new): it is then cheaper than finding the faces near them.  ``rays``: the mesh's Embree
    intersector, and ``edges``, its :func:`meshops.edge_counts`, shared by the full test
    (:func:`repair.self_intersecting_faces`)."""
    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    todo = np.ones(len(f), dtype=bool) if verified is None else ~np.asarray(verified, dtype=bool)
    if proven is not None and todo.any():  # of the unverified faces, those changed since
        tol = 8.0 * float(np.finfo(np.float32).eps) * max(float(np.abs(v).max(initial=0.0)), 1.0)
        todo[todo] = changed_faces(v, f[todo], proven[0], proven[1], tol)
    if not todo.any():
        return np.zeros(len(f), dtype=bool)
    return self_intersecting_faces_near(v, f, todo, rays=rays, edges=edges)[0]


def crossings_at_wrinkles(vertices: np.ndarray, crossing: np.ndarray, wrinkles: list[dict]) -> list[tuple[dict, int]]:
    """(wrinkle, how many of the ``crossing`` faces (k, 3) lie in its region) for each wrinkle
    of the inspection's items that has some, most first: the faces with a vertex within its
    ``radius_mm`` (the carving's influence radius; twice the width without it) of its
    ``points3d`` (:func:`proximity.faces_near_lines`)."""
    out = []
    if len(crossing) == 0:
        return out
    vc, fc = submesh(vertices, crossing, slice(None))  # their own vertices: not the whole mesh's per wrinkle
    for w in wrinkles:
        pts = w.get("points3d")
        if pts is None or len(pts) < 2:
            continue
        r = float(w.get("radius_mm") or 2.0 * float(w["width_mm"]))
        n = int(faces_near_lines(vc, fc, [(np.asarray(pts, dtype=np.float64), r)], 0.0).sum())
        if n:
            out.append((w, n))
    return sorted(out, key=lambda x: -x[1])


def crossing_message(n_si: int, at: list[tuple[dict, int]]) -> str:
    """The crossing check's sentence: the wrinkles whose grooves hold crossing faces (the carving
    pushed the surface through itself there: the stroke is the operator's to change), else repair.
    A wrinkle item's ``folded_faces`` (the carving's count of its triangles turned over) says
    the groove is deeper than the surface is round there: only a shallower stroke helps."""
    if not at:
        return f"{n_si} triangles intersect others: run repair"

    def one(w: dict, n: int) -> str:
        folds = int(w.get("folded_faces") or 0)
        return (f"{w['id']} ({n}; carved {float(w['depth_mm']):.2f} mm deep, {float(w['width_mm']):.2f} mm wide"
                + (f"; {folds} triangles turned over" if folds else "") + ")")

    named = ", ".join(one(w, n) for w, n in at)
    rest = n_si - sum(n for _, n in at)
    if any(int(w.get("folded_faces") or 0) for w, _ in at):
        advice = ("the groove is deeper than the surface is round there and folds it over; draw the wrinkle "
                  "shallower or off that curve (strokes.json), or print larger (less gain)")
    else:
        advice = ("the groove pushes the surface through itself there; draw the wrinkle shallower or narrower "
                  "(strokes.json) or print larger (less gain)")
    return f"{n_si} triangles intersect others, at wrinkle(s) {named}" + (
        f" and {rest} elsewhere" if rest > 0 else "") + ": " + advice


def inspect_mesh(
    mesh: trimesh.Trimesh,
    profile: dict,
    *,
    printer: str = "printer",
    wrinkles: list[dict] | None = None,
    stl_path: str | Path | None = None,
    ignore_area_mm2: float = IGNORE_AREA_MM2,
    self_intersections: bool = True,
    proven: tuple | None = None,
    verified: np.ndarray | None = None,
    reference: trimesh.Trimesh | None = None,
    edges: tuple | None = None,
) -> InspectionReport:
    """Check a mesh (print coordinates, mm, standing on z = 0) against a printer profile.

    wrinkles : items {id, depth_mm, width_mm (printed), optional points3d (k, 3) print coords,
               optional A, B (the DAF's plateau, per cent of the length; default 20, 80),
               optional radius_mm (the carving's influence radius, printed: names a wrinkle whose
               groove crosses the surface)}
    stl_path : the STL that will be sent (for the file-size check; estimated otherwise)
    proven : (vertices, faces) of an earlier state, same coordinates, free of self-intersections
             (the repaired solid): only what changed since is tested (:func:`self_intersecting_faces_since`)
    verified : (m,) bool, faces of this mesh already proven to cross nothing (a decimation's new faces)
    reference : the surface before carving, same coordinates: the grooves are measured from it
             (:func:`measure_groove`; without it, from a fit of the skin beside each groove)
    edges : the mesh's :func:`meshops.edge_counts` when the caller has them (a decimation's)
    Returns an :class:`InspectionReport`.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    checks: list[Check] = []

    edges = edge_counts(f) if edges is None else edges
    _, counts, edge_inv = edges
    bad_edges = int((counts != 2).sum())
    checks.append(_check(WATERTIGHT, "pass" if bad_edges == 0 else "fail", bad_edges, 0,
                         "every edge joins exactly two triangles" if bad_edges == 0
                         else f"{bad_edges} open or non-manifold edge(s): run repair"))
    man = to_manifold(v, f)
    status = man.status()
    ok = status == m3.Error.NoError
    checks.append(_check(MANIFOLD, "pass" if ok else "fail", status.name, "NoError",
                         "manifold3d accepts the solid" if ok else "manifold3d rejects the mesh: run repair"))
    vol = float(man.volume()) if ok else float(mesh.volume) if mesh.is_watertight else 0.0
    checks.append(_check(VOLUME, "pass" if vol > 0 else "fail", vol, "> 0",
                         f"{vol:.0f} mm³" if vol > 0 else "no positive volume (inside-out or open): run repair"))
    parts = man.decompose() if ok else []
    vols = np.array([p.volume() for p in parts]) if parts else np.zeros(0)
    # parts below PART_MIN_MM3 are flat slivers, not parts: a zero-thickness pocket at a base cut
    # (4 triangles, 9e-24 mm³ on Demosthenes at 100 mm) made a one-part bust "2 separate parts"
    n_shells = int((vols > PART_MIN_MM3).sum())
    # a sealed void is a shell with negative volume (manifold3d decompose keeps its orientation)
    n_voids = int((vols < -PART_MIN_MM3).sum())
    slivers = len(vols) - n_shells - n_voids
    flat = f" (and {slivers} flat sliver(s) of no volume, which print as nothing)" if slivers else ""
    checks.append(_check(SHELLS, "pass" if n_shells == 1 else "fail", n_shells, 1,
                         ("one part" if n_shells == 1 else f"{n_shells} separate parts: print would come out in pieces")
                         + flat))
    voids_ok = bool((profile.get("hollow") or {}).get("sealed_voids_ok", False))
    checks.append(_check(SEALED_VOIDS, "pass" if n_voids == 0 or voids_ok else "fail", n_voids, 0,
                         "no sealed cavities" if n_voids == 0 else f"{n_voids} sealed cavit(y/ies): trapped powder/resin; add escape holes"))
    if self_intersections:
        crossing = self_intersecting_faces_since(v, f, proven, rays=intersector(mesh), verified=verified, edges=edges)
        n_si = int(crossing.sum())
        checks.append(_check(SELF_INTERSECTIONS, "pass" if n_si == 0 else "fail", n_si, 0,
                             "no triangles cross each other" if n_si == 0
                             else crossing_message(n_si, crossings_at_wrinkles(v, f[crossing], wrinkles or []))))

    # wall thickness
    thickness = face_thickness(mesh)
    min_wall = float(profile["min_wall_mm"])
    warn_wall = float(profile.get("warn_wall_mm") or min_wall)
    in_sig, speck = significant_thin(mesh, thickness, warn_wall, ignore_area_mm2, edges=(counts, edge_inv))
    # the same rule one level down: inside a fragile region, a spot below the minimum smaller than
    # the artefact area is an artefact too (one face reading 0.23 mm among 0.55 mm readings, on the
    # land between two fanned crow's feet of Nefertiti at 100 mm on MJF)
    in_fail, speck_fail = significant_thin(mesh, thickness, min_wall, ignore_area_mm2, edges=(counts, edge_inv))
    counted = ~speck & ~speck_fail & np.isfinite(thickness)  # drop ignored specks
    tmin = float(thickness[counted].min()) if counted.any() else None
    thin_fail_area = float(mesh.area_faces[in_fail].sum())
    thin_warn_area = float(mesh.area_faces[in_sig].sum())
    if tmin is None:
        st, msg = "fail", "no wall could be measured (open mesh?)"
    elif thin_fail_area > 0:
        st, msg = "fail", f"{thin_fail_area:.1f} mm² of wall thinner than {min_wall} mm (thinnest {tmin:.2f} mm): scale up or thicken"
    elif thin_warn_area > 0:
        st, msg = "warn", f"{thin_warn_area:.1f} mm² of wall below {warn_wall} mm (thinnest {tmin:.2f} mm): fragile"
    else:
        st, msg = "pass", f"thinnest wall {tmin:.2f} mm (thin spots under {ignore_area_mm2} mm² ignored)"
    checks.append(_check(MIN_WALL, st, tmin, min_wall, msg))

    # wrinkles
    wrinkle_rows = []
    dmin = float(profile.get("min_engraved_depth_mm") or 0)
    wmin = float(profile.get("min_engraved_width_mm") or 0)
    for w in wrinkles or []:
        row = {"id": w.get("id"), "depth_mm": float(w["depth_mm"]), "width_mm": float(w["width_mm"])}
        if w.get("points3d") is not None and len(w["points3d"]) >= 2:
            meas = measure_groove(mesh, np.asarray(w["points3d"]), row["width_mm"], reference=reference,
                                  plateau=(float(w.get("A", 20.0)), float(w.get("B", 80.0))))
            row.update({"measured_depth_mm": meas["depth_mm"], "measured_width_mm": meas["width_mm"],
                        "measured_relief_mm": meas["relief_mm"]})
        # the stats decide; the measurement can only overrule them when it clearly disagrees
        # (below 80 % of the minimum: carving or meshing lost the furrow)
        md, mw = row.get("measured_depth_mm"), row.get("measured_width_mm")
        shallow = row["depth_mm"] < dmin or (md is not None and md < 0.8 * dmin)
        narrow = row["width_mm"] < wmin or (mw is not None and mw < 0.8 * wmin)
        row["visible"] = not (shallow or narrow)
        wrinkle_rows.append(row)
        why = []
        if shallow:
            why.append(f"{min(row['depth_mm'], md if md is not None else np.inf):.2f} mm deep < {dmin} mm")
        if narrow:
            why.append(f"{min(row['width_mm'], mw if mw is not None else np.inf):.2f} mm wide < {wmin} mm")
        meas_txt = ""
        if row.get("measured_depth_mm") is not None:
            mw = row.get("measured_width_mm")
            meas_txt = f" (measured {row['measured_depth_mm']:.2f} mm deep" + (f", {mw:.2f} mm wide)" if mw else ")")
        checks.append(_check(
            f"{WRINKLE_DETAIL}{row['id']}", "pass" if row["visible"] else "warn",
            {"depth_mm": row["depth_mm"], "width_mm": row["width_mm"]}, {"depth_mm": dmin, "width_mm": wmin},
            (f"wrinkle {row['id']} shows{meas_txt}" if row["visible"]
             else f"wrinkle {row['id']} will not show: {', '.join(why)}{meas_txt}; print larger or deepen"),
        ))

    # build volume, triangles, file size
    ext = np.sort(np.ptp(v, axis=0))
    env = np.sort(np.asarray(profile["build_volume_mm"], dtype=np.float64))
    fits = bool((ext <= env).all())
    checks.append(_check(BUILD_VOLUME, "pass" if fits else "fail", np.ptp(v, axis=0).round(2).tolist(),
                         list(map(float, profile["build_volume_mm"])),
                         "fits the build volume" if fits else "larger than the printer's build volume in every orientation: print smaller"))
    max_tri = int(profile.get("max_triangles", 1_000_000))
    checks.append(_check(TRIANGLES, "pass" if len(f) <= max_tri else "fail", int(len(f)), max_tri,
                         f"{len(f)} triangles" if len(f) <= max_tri else "too many triangles for upload: decimate"))
    size_mb = (Path(stl_path).stat().st_size if stl_path else 84 + 50 * len(f)) / 1e6
    max_mb = float(profile.get("max_file_mb", 64))
    checks.append(_check(FILE_SIZE, "pass" if size_mb <= max_mb else "fail", round(size_mb, 2), max_mb,
                         f"{size_mb:.1f} MB binary STL" + ("" if stl_path else " (estimated)")))

    # overhang
    fn = np.asarray(mesh.face_normals)
    area = np.asarray(mesh.area_faces)
    lim = profile.get("max_overhang_deg")
    base = (mesh.triangles[:, :, 2].max(axis=1) <= v[:, 2].min() + 0.05)
    if lim is None:
        checks.append(_check(OVERHANG, "pass", 0.0, None, "process supports overhangs (powder or gel)"))
    else:
        # downward faces steeper than the limit from vertical: angle to -z below 90 - lim
        cos_thr = np.cos(np.radians(90.0 - float(lim)))
        over = (-fn[:, 2] > cos_thr) & ~base
        oa = float(area[over].sum())
        checks.append(_check(OVERHANG, "warn" if oa > 0.01 * area.sum() else "pass", round(oa, 1), float(lim),
                             f"{oa:.0f} mm² ({100 * oa / area.sum():.1f}%) overhang beyond {lim}° from vertical: needs supports"))

    # stability: centre of mass over the base contact polygon
    checks.append(_stability(mesh, base))

    verdict = max((c.status for c in checks), key=_ORDER.get, default="pass")
    return InspectionReport(printer, checks, verdict, thickness, wrinkle_rows)


def centre_of_mass(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Centre of mass (3,) of a closed solid of uniform density (signed tetrahedra)."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    vol = np.einsum("ij,ij->i", a, np.cross(b, c))
    tot = vol.sum()
    if tot == 0:
        return vertices.mean(axis=0)
    return ((a + b + c) * vol[:, None]).sum(axis=0) / (4.0 * tot)


def _stability(mesh: trimesh.Trimesh, base_faces: np.ndarray) -> Check:
    """Is the centre of mass over the convex hull of the base contact points?"""

    pts = np.unique(np.asarray(mesh.vertices)[np.asarray(mesh.faces)[base_faces]].reshape(-1, 3)[:, :2], axis=0)
    com = centre_of_mass(np.asarray(mesh.vertices), np.asarray(mesh.faces))[:2]
    if len(pts) < 3:
        return _check(STABILITY, "warn", None, "centre of mass over the base", "no flat base contact found: the part may tip over")
    try:
        hull = ConvexHull(pts)
        inside = bool((hull.equations[:, :2] @ com + hull.equations[:, 2] <= 1e-9).all())
    except Exception:  # collinear contact points
        inside = False
    return _check(STABILITY, "pass" if inside else "warn", com.round(2).tolist(), "inside the base",
                  "centre of mass over the base" if inside else "centre of mass outside the base: the figurine may tip over; use a plinth")


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mesh", help="mesh in print coordinates (mm), e.g. the figurine STL")
    parser.add_argument("--printer", default=None, help="printer profile name from config/printers.yaml")
    parser.add_argument("--scale", type=float, default=None, help="scale the mesh by S before checking")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--thickness", metavar="NPY", help="save the per-face thickness array (.npy) for a heat map")
    parser.add_argument("--config", help="configuration file (default config/config.yaml)")


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    printers = load_printers()
    name = args.printer or cfg.get("printer", "sandstone_color")
    if name not in printers:
        print(f"unknown printer '{name}'; known: {', '.join(printers)}", file=sys.stderr)
        return EXIT_REJECTED
    try:
        mesh = meshio.load_mesh(args.mesh)
    except meshio.MeshFileError as exc:
        print(f"rejected: {exc}", file=sys.stderr)
        return EXIT_REJECTED
    if args.scale:
        mesh = trimesh.Trimesh(mesh.vertices * float(args.scale), mesh.faces, process=False)
    ignore = float((cfg.get("print") or {}).get("thin_ignore_area_mm2", IGNORE_AREA_MM2))
    rep = inspect_mesh(mesh, printers[name], printer=name, stl_path=None if args.scale else args.mesh,
                       ignore_area_mm2=ignore)
    if args.thickness:
        with atomic_path(args.thickness) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, rep.thickness)
    if args.json:
        print(json.dumps(to_jsonable(rep.to_json()), indent=2))
    else:
        print(f"{Path(args.mesh).name} on {name}: {rep.verdict.upper()}")
        for c in rep.checks:
            print(f"  {c.status:4s}  {c.name:24s} {c.message}")
    return EXIT_UNPRINTABLE if rep.verdict == "fail" else EXIT_OK
