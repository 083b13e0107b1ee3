"""Thin-wall thickening (issue 12, docs/printing.md "Thin-wall thickening").

Ears, nostril wings, eyelid folds and strands of hair print thinner than a process's
minimum wall at figurine scale.  This stage makes every such region at least
``min_wall_mm (1 + margin)`` thick at print scale and leaves the rest of the surface
exactly as it was (same float64 vertices, same faces).

How (library operations where they exist):

1. **Where.**  Wall thickness per face by one inward ray (``inspect.face_thickness``, the
   inspection's own rule: the stage fixes what the inspection would fail; its rays are cast
   in an :class:`embree.ScaledScene` built from the arrays with trimesh's transform, so each reads
   what ``face_thickness`` reads, bit for bit).  On large meshes
   the rays are cast from an area-uniform sample of faces first (a probe every
   ``probe_area_mm2`` of print surface), then from every face near a thin probe.  Thin
   regions smaller than the inspection's ``ignore_area_mm2`` are sharp-edge artefacts and
   are left alone, as the inspection ignores them.
2. **What to add.**  The wall's mid-surface (each thin face moved half its thickness
   inward, sampled densely) grown by half the target thickness: a slab exactly
   ``target`` thick around the mid-surface, so a thin wall grows equally on both sides.
   It is a distance field on a voxel grid per region (scipy's exact Euclidean distance
   transform to the nearest mid-surface sample), turned into a closed surface by
   scikit-image's marching cubes, as the hollowing in layout does.
3. **Union.**  manifold3d's exact boolean union of the solid and the slabs (in double
   precision, ``Mesh64``): where the slab is inside the solid nothing changes, where it
   sticks out it replaces the thin wall.  Cavities a slab might close are filled (negative
   shells dropped); the result is proven (one shell, NoError, volume up).  Each slab is
   united with the patch of the solid in a box around it (:mod:`wrinkleproc.boxunion`),
   the whole solid only where the patch cannot be used.

Speed (issue 12, acceptance 5; docs/printing.md "Speed of the print-preparation stages"):
whole-mesh passes are written so that numpy does not fall into its slow paths on (m, 3)
arrays (masks and reductions column by column, one take per splice), and the ray scene is
handed to Embree without a copy element by element: the same answers as before, bit for bit.

Thickening runs **before carving** (and before the relief gain, whose wall limit needs the
final walls): it must never smooth a groove away, and carving keeps a closed solid closed.
Core: :func:`thicken` (arrays) and :func:`thicken_mesh` (trimesh).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import manifold3d as m3
import numpy as np
import scipy.sparse as sp
import trimesh
from scipy import ndimage
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from skimage import measure

from wrinkleproc import layout
from wrinkleproc.config import section, switch
from wrinkleproc.boxunion import edge_scale, unite_locally, unite_whole
from wrinkleproc.inspect import ray_scene, thickness_rays
from wrinkleproc.meshops import (any_of, argsort_ints, compact, face_components, face_normals_areas, faces_in,
                                 signed_volumes, submesh, to_manifold64, union_ints, unique_ints)
from wrinkleproc.proximity import in_box, match_rows


def _defaults() -> dict:
    """The ``thicken`` section of config/config.yaml (the one home of its defaults), with the
    inspection's artefact area ``print.thin_ignore_area_mm2``."""
    return {**section(None, "thicken"), "ignore_area_mm2": float(section(None, "print")["thin_ignore_area_mm2"])}


def thicken_settings(cfg: dict | None, order_value=None) -> dict:
    """The ``thicken`` section of a configuration (defaults from config.yaml); ``print.thin_ignore_area_mm2``
    is the inspection's artefact area (one home) and an order's ``thicken:`` overrides mode."""
    out = {**section(cfg, "thicken"), "ignore_area_mm2": float(section(cfg, "print")["thin_ignore_area_mm2"])}
    if order_value is not None:
        out["mode"] = order_value
    out["mode"] = parse_mode(out["mode"])
    return out


def parse_mode(value) -> str:
    return switch(value, "thicken")


@dataclass
class ThickenResult:
    """What thickening did.  Lengths, areas and volumes in **print** mm (scan mm x scale)."""

    mode: str
    scale: float
    min_wall_mm: float
    target_mm: float
    changed: bool = False
    thin_area_mm2: float = 0.0        # surface thinner than min_wall before (significant regions)
    thinnest_mm: float | None = None  # thinnest significant wall before
    regions: int = 0                  # regions thickened
    thickened_area_mm2: float = 0.0   # original surface replaced by the slabs
    added_volume_mm3: float = 0.0
    pitch_mm: float | None = None     # voxel size used (print mm; the coarsest if several)
    rays: int = 0
    triangles_in: int = 0
    triangles_out: int = 0
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)
    thickness_before: np.ndarray | None = field(default=None, repr=False)  # (m_in,) print mm, NaN unmeasured
    kept_faces: np.ndarray | None = field(default=None, repr=False)  # (m_in,) bool: face is in the output
    mesh_before: trimesh.Trimesh | None = field(default=None, repr=False)  # the input (for the "before" heat map)

    def summary(self) -> str:
        if not self.changed:
            return ""
        return (f"thin walls thickened to {self.target_mm:.2f} mm over {self.thickened_area_mm2:.0f} mm² "
                f"(+{self.added_volume_mm3:.0f} mm³)")

    def to_json(self) -> dict:
        return {k: getattr(self, k) for k in (
            "mode", "scale", "min_wall_mm", "target_mm", "changed", "thin_area_mm2", "thinnest_mm", "regions",
            "thickened_area_mm2", "added_volume_mm3", "pitch_mm", "rays", "triangles_in", "triangles_out",
            "seconds", "notes")}


def _lo(P: np.ndarray) -> np.ndarray:
    """``P.min(axis=0)`` of an (n, k) array, column by column (numpy reduces the long axis
    of a C-ordered (n, 3) array 6-10x slower; min and max are exact, so the same values)."""
    return np.array([P[:, j].min() for j in range(P.shape[1])])


def _hi(P: np.ndarray) -> np.ndarray:
    """``P.max(axis=0)``, column by column (see :func:`_lo`)."""
    return np.array([P[:, j].max() for j in range(P.shape[1])])


def _thickness(rs: dict, areas: np.ndarray, scale: float, limit: float,
               st: dict) -> tuple[np.ndarray, int, np.ndarray]:
    """Thickness per face (scan mm, NaN = not measured or ray escaped); rays cast; faces measured.

    Meshes above ``probe_above`` faces: rays from an area-uniform sample of faces first (a
    probe per ``probe_area_mm2`` of print surface), then from every face in the grid cells
    around a probe under 1.5 x ``limit``, then, as long as new faces read under ``limit``,
    from the cells around those (a flood over the thin regions and a band around them,
    never the whole head).  One ray scene (``rs``, :func:`inspect.ray_scene`) serves every call."""
    m = len(rs["F"])
    if m <= int(st["probe_above"]):
        return thickness_rays(rs), m, np.ones(m, dtype=bool)
    probe_area = float(st["probe_area_mm2"]) / scale**2  # scan mm² per probe
    rng = np.random.default_rng(0)
    probes = np.flatnonzero(rng.random(m) < np.minimum(1.0, areas / probe_area))
    t = thickness_rays(rs, probes)
    rays = len(probes)
    seeds = probes[np.isfinite(t[probes]) & (t[probes] < 1.5 * limit)]
    measured = np.zeros(m, dtype=bool)
    measured[probes] = True
    if len(seeds) == 0:
        return t, rays, measured
    centres = rs["centres"]
    grid = _grid(centres, 2.0 * math.sqrt(probe_area))  # a cell spans two probe spacings
    while len(seeds):  # a few rounds: each grows the measured band by a cell all round
        near = _grid_near(grid, centres[seeds])
        near = near[~measured[near]]
        if len(near) == 0:
            break
        t[near] = thickness_rays(rs, near)[near]
        measured[near] = True
        rays += len(near)
        seeds = near[np.isfinite(t[near]) & (t[near] < limit)]
    return t, rays, measured


def _grid(points: np.ndarray, cell: float) -> dict:
    """Points bucketed in cubic cells of side ``cell`` (one sort): for :func:`_grid_near`."""
    ijk = np.floor(points / cell).astype(np.int64)
    lo = _lo(ijk) - 1
    ijk -= lo
    dims = _hi(ijk) + 2
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = argsort_ints(key)
    uk, start, count = np.unique(key[order], return_index=True, return_counts=True)
    return {"cell": cell, "lo": lo, "dims": dims, "order": order, "keys": uk, "start": start, "count": count}


def _unique_cells(ijk: np.ndarray) -> np.ndarray:
    """``np.unique(ijk, axis=0)`` of integer cell indices (k, 3) by one int64 key per row (the
    same rows in the same lexicographic order, without sorting rows as records)."""
    if len(ijk) == 0:
        return ijk.reshape(0, 3)
    lo = _lo(ijk)
    span = _hi(ijk) - lo + 1
    r = ijk - lo
    u = unique_ints((r[:, 0] * span[1] + r[:, 1]) * span[2] + r[:, 2])
    ij, k = np.divmod(u, span[2])
    i, j = np.divmod(ij, span[1])
    return np.column_stack([i, j, k]) + lo


def _centres(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m, 3) face centres: ``V[F].mean(axis=1)`` (trimesh's ``triangles_center``) bit for
    bit, the same sum in the same order, without the (m, 3, 3) gather (and ``np.take``:
    twice as fast as fancy indexing for rows)."""
    return (np.take(V, F[:, 0], axis=0) + np.take(V, F[:, 1], axis=0) + np.take(V, F[:, 2], axis=0)) / 3.0


_NEIGHBOURS = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T


def _grid_near(g: dict, pts: np.ndarray, reach: int = 1) -> np.ndarray:
    """Indices of the grid's points in the cells within ``reach`` cells of each of ``pts``'
    cells (all points within ``reach`` cells of them, and some up to ``reach + 1`` away)."""
    dims = g["dims"]
    ijk = _unique_cells(np.floor(pts / g["cell"]).astype(np.int64) - g["lo"])
    r = np.arange(-reach, reach + 1)
    offs = _NEIGHBOURS if reach == 1 else np.array(np.meshgrid(r, r, r, indexing="ij")).reshape(3, -1).T
    nb = (ijk[:, None, :] + offs[None, :, :]).reshape(-1, 3)
    nb = nb[np.all((nb >= 0) & (nb < dims), axis=1)]
    q = unique_ints((nb[:, 0] * dims[1] + nb[:, 1]) * dims[2] + nb[:, 2])
    pos = np.minimum(np.searchsorted(g["keys"], q), len(g["keys"]) - 1)
    pos = pos[g["keys"][pos] == q]
    cnt = g["count"][pos]
    first = np.repeat(g["start"][pos] - (np.cumsum(cnt) - cnt), cnt)
    return np.sort(g["order"][first + np.arange(int(cnt.sum()))])


def _mid_samples(v: np.ndarray, f: np.ndarray, normals: np.ndarray, t: np.ndarray, spacing: float) -> np.ndarray:
    """Points of the walls' mid-surface: each face sampled on a barycentric grid fine enough
    for ``spacing``, moved half its thickness inward.  (k, 3)."""
    tri = v[f]
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    n = np.clip(np.ceil(edge / spacing).astype(np.int64), 1, 64)
    out = []
    for k in np.unique(n):  # a handful of subdivision levels, not faces
        sel = np.flatnonzero(n == k)
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        ok = (i + j) <= k
        b = np.column_stack([i[ok], j[ok]]).astype(np.float64) / k  # barycentric (u, w)
        a0, a1, a2 = tri[sel, 0], tri[sel, 1], tri[sel, 2]
        p = (a0[:, None, :] * (1 - b[:, 0] - b[:, 1])[None, :, None] + a1[:, None, :] * b[:, 0][None, :, None]
             + a2[:, None, :] * b[:, 1][None, :, None])
        p -= (normals[sel] * (0.5 * t[sel])[:, None])[:, None, :]
        out.append(p.reshape(-1, 3))
    return np.vstack(out) if out else np.zeros((0, 3))


def _slab(samples: np.ndarray, radius: float, pitch: float, max_voxels: int) -> tuple[m3.Manifold | None, float]:
    """Closed solid {x : dist(x, samples) <= radius} by EDT + marching cubes; (solid, pitch)."""
    pad = radius + 3.0 * pitch
    lo = _lo(samples) - pad
    hi = _hi(samples) + pad
    ext = hi - lo
    while np.prod(np.ceil(ext / pitch) + 1) > max_voxels:
        pitch *= 1.25
    shape = (np.ceil(ext / pitch).astype(np.int64) + 1)
    ijk = np.rint((samples - lo) / pitch).astype(np.int64)
    seed_of = np.full(tuple(shape), -1, dtype=np.int64)
    seed_of[tuple(ijk.T)] = np.arange(len(samples))  # one representative sample per seed voxel
    idx = ndimage.distance_transform_edt(seed_of < 0, return_distances=False, return_indices=True)
    nearest = seed_of[idx[0], idx[1], idx[2]]  # nearest seed voxel's sample, per voxel
    del idx
    off = samples - lo
    d2 = np.zeros(tuple(shape))
    for ax in range(3):  # exact distance to that sample, one axis at a time (no (N, 3) arrays)
        c = pitch * np.arange(shape[ax], dtype=np.float64).reshape([-1 if i == ax else 1 for i in range(3)])
        d2 += (c - off[nearest, ax]) ** 2
    del nearest
    dist = np.sqrt(d2) - radius
    del d2
    # the nearest seed voxel's sample is not always the nearest sample: exact distances in
    # the band where the surface is extracted (a KD-tree over the samples)
    band = np.flatnonzero(np.abs(dist.ravel()) < 2.0 * pitch)
    if len(band):
        pts = lo + pitch * np.column_stack(np.unravel_index(band, tuple(shape)))
        # an unbalanced tree queries these dense sheets of samples ~3x faster (same answers); the
        # points are queried on every core (each answer on its own: the same); the search is bounded
        # by radius + 2 pitch, which the distance to the nearest seed's sample (never nearer than
        # the nearest sample) does not exceed in the band: pruned sooner, the same nearest
        bound = (radius + 2.0 * pitch) * (1.0 + 1e-9)
        exact, _ = cKDTree(samples, balanced_tree=False, compact_nodes=False).query(
            pts, workers=-1, distance_upper_bound=bound)
        dist.ravel()[band] = np.where(np.isfinite(exact), exact - radius, dist.ravel()[band])
    if dist.min() >= 0:
        return None, pitch
    verts, tris, _, _ = measure.marching_cubes(dist, level=0.0, spacing=(pitch, pitch, pitch))
    verts = verts + lo
    tris = tris.astype(np.int64)
    if signed_volumes(verts, tris)[0] < 0:  # outward normals for manifold3d
        tris = tris[:, ::-1]
    man = to_manifold64(verts, tris)
    if man.status() != m3.Error.NoError or man.volume() <= 0:
        return None, pitch
    return man, pitch


def _groups(V: np.ndarray, F: np.ndarray, fix: np.ndarray, pad: float) -> list[np.ndarray]:
    """The faces to fix in groups that get one grid each: connected regions whose padded
    bounding boxes overlap are merged (two ears stay apart, a crumpled rim is one grid)."""
    lab = face_components(F[fix], len(V))
    k = int(lab.max()) + 1
    pts = V[F[fix]].reshape(-1, 3)
    rl = np.repeat(lab, 3)
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    np.minimum.at(lo, rl, pts)
    np.maximum.at(hi, rl, pts)
    lo -= pad
    hi += pad
    over = np.all((lo[:, None, :] <= hi[None, :, :]) & (hi[:, None, :] >= lo[None, :, :]), axis=2)  # k x k, k small
    _, comp = connected_components(sp.csr_matrix(over), directed=False)
    g = comp[lab]
    return [fix[g == i] for i in range(int(comp.max()) + 1)]


def _near(centres: np.ndarray, seeds: np.ndarray, radius: float) -> np.ndarray:
    """Indices of the centres within ``radius`` of any seed point (box prefilter + KD-tree)."""
    if len(seeds) == 0:
        return np.zeros(0, dtype=np.int64)
    cell = 0.5 * radius  # thin the seeds to one per cell (the radius grows by the cell's diagonal)
    seeds = _unique_cells(np.floor(seeds / cell).astype(np.int64)).astype(np.float64) * cell + 0.5 * cell
    radius = radius + cell * math.sqrt(3.0)
    lo = _lo(seeds) - radius
    hi = _hi(seeds) + radius
    box = np.flatnonzero(in_box(centres, lo, hi))
    d, _ = cKDTree(seeds).query(centres[box], distance_upper_bound=radius, workers=-1)
    return box[np.isfinite(d)]


def _faces_to_fix(V, F, areas, t, s, target, min_wall, warn_wall, ignore_area):
    """Faces below the target inside the inspection's significant regions (connected faces
    below max(target, warn_wall) covering >= ignore_area print mm²); thin area; thinnest."""
    limit_s = max(target, warn_wall) / s
    below = np.flatnonzero(np.isfinite(t) & (t < limit_s))
    if len(below) == 0:
        return below, 0.0, None
    lab = face_components(F[below], len(V))
    reg_area = np.bincount(lab, weights=areas[below]) * s * s
    significant = below[reg_area[lab] >= ignore_area]
    fix = significant[t[significant] < target / s]
    # a thin speck next to a thickened region is part of it once the slab joins them (the
    # inspection would then count it): fix the specks within reach of the regions too
    specks = below[(reg_area[lab] < ignore_area) & (t[below] < target / s)]
    if len(specks) and len(fix):
        cen = _centres(V, F[specks])
        fix = union_ints(fix, specks[_near(cen, _centres(V, F[fix]), 2.0 * limit_s)])
    thin = significant[t[significant] < min_wall / s]
    thinnest = float(t[significant].min() * s) if len(significant) else None
    return fix, float(areas[thin].sum() * s * s), thinnest


def thicken(vertices: np.ndarray, faces: np.ndarray, *, scale: float, profile: dict,
            settings: dict | None = None, up: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, ThickenResult]:
    """Thicken the thin walls of a closed solid (scan mm) printed at ``scale`` on ``profile``.

    Returns (vertices (n', 3) float64, faces (m', 3) int64, :class:`ThickenResult`).  With
    nothing thin (or ``mode`` off) the input arrays are returned as they are.  Outside the
    thickened regions every face and vertex of the input is in the output unchanged.
    ``up`` (the head's up, scan coordinates): slabs are trimmed at the lowest point along it,
    so that thickening never adds material under the base.
    Up to ``passes`` rounds: a later round measures only around the slabs just added (where
    a slab meets the old surface at a shallow angle it can leave a sliver thinner than the
    target) and thickens what is still thin there.
    Each slab is united with the part of the solid in a box around it (:func:`unite_locally`),
    and that patch is replaced in the arrays: the rest of the mesh is never rebuilt.
    """
    t0 = time.perf_counter()
    st = {**_defaults(), **(settings or {})}
    mode = parse_mode(st["mode"])
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    s = float(scale)
    min_wall = float(profile["min_wall_mm"])
    warn_wall = float(profile.get("warn_wall_mm") or min_wall)
    target = min_wall * (1.0 + float(st["margin"]))
    res = ThickenResult(mode, s, min_wall, target, triangles_in=len(F), triangles_out=len(F))
    res.kept_faces = np.ones(len(F), dtype=bool)
    if mode == "off" or len(F) == 0:
        res.seconds = time.perf_counter() - t0
        return V, F, res
    target_s = target / s
    limit_s = max(target, warn_wall) / s
    pitch0 = target_s * float(st["pitch_frac"])
    V0, F0 = V, F
    floor = None
    if up is not None:
        upv = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
        floor = (tuple(float(x) for x in upv), float((V @ upv).min()))
    normals, areas = face_normals_areas(V, F)  # the first round's; later ones per face set (row by row: the same)
    areas0 = areas
    centres = _centres(V, F)
    orig = np.arange(len(F))  # per face: its index in the input, -1 for a new face
    rebuilt = False  # a round fell back to a whole-solid boolean (faces renumbered)
    new_faces = None  # faces added by the previous pass (None: first pass, measure everywhere)
    added_volume = 0.0
    for rnd in range(int(st["passes"])):
        if new_faces is None:
            t, rays, measured = _thickness(ray_scene(V, F, normals, centres), areas, s, limit_s, st)
            res.thickness_before = t * s
            known = np.where(measured, t, np.inf)  # the probes vouch for the faces not measured
        else:
            # around the new slabs only: the new faces, and the faces within 2 limit_s of them
            # that last read thin or nothing (a union only adds material, so a face that read
            # thick before still is); rays cast into the faces nearby only (a thickness above
            # limit_s does not matter, so a scene limit_s around suffices)
            nc = centres[new_faces]
            # all that can matter
            box = np.flatnonzero(in_box(centres, _lo(nc) - 5.0 * limit_s, _hi(nc) + 5.0 * limit_s))
            near = box[_near(centres[box], nc, 2.0 * limit_s)]
            around = union_ints(new_faces, near[~(known[near] >= limit_s)])
            local = box[_grid_near(_grid(centres[box], limit_s), centres[around])]  # all within limit_s, and some more
            lv, lf = submesh(V, F, local)  # compact: the ray scene copies every vertex it is given
            lt = thickness_rays(ray_scene(lv, lf, face_normals_areas(V, F[local])[0], centres[local]),
                                 np.searchsorted(local, around))
            t = np.full(len(F), np.nan)
            t[local] = lt
            t[t >= limit_s] = np.inf  # beyond the local scene's reach: thick enough
            known[around] = t[around]
            rays = len(around)
        res.rays += rays
        # later rounds measure only around the slabs, so the regions they see are cut short:
        # there every reading below the printer's minimum counts (the slabs are smooth, not sharp
        # edges), and only those: a slab is the target thick, so its rims read a little below
        # the target, and fixing those too never ended (Demosthenes at 100 mm: 79 faces to fix,
        # then 905, 2,078, ... 60,572, every pass, 16k -> 266k triangles; now 7 passes, 130k)
        fix, thin_area, thinnest = _faces_to_fix(V, F, areas, t, s, target if rnd == 0 else min_wall, min_wall,
                                                 warn_wall, float(st["ignore_area_mm2"]) if rnd == 0 else 0.0)
        if rnd == 0:
            res.thin_area_mm2, res.thinnest_mm = thin_area, thinnest
        if len(fix):
            # grow by two rings of measured faces below the region threshold: where the wall
            # is already thicker the slab stays inside it, and the slab meets the surface at a
            # gentler angle (fewer slivers for a later round; a sliver is a face or two)
            cand = np.flatnonzero(np.isfinite(t) & (t < limit_s))
            grow = np.zeros(len(V), dtype=bool)
            grow[F[fix].ravel()] = True
            for _ in range(2):
                ring = cand[any_of(grow, F[cand])]
                grow[F[ring].ravel()] = True
            fix = cand[any_of(grow, F[cand])]
        if len(fix) == 0:
            if rnd == 0:
                res.notes.append("no wall thinner than the target")
            break
        slabs, pitches = [], []
        for g in _groups(V, F, fix, 0.5 * target_s + 3 * pitch0):  # one grid per group (ears, nose, ...)
            slab, pitch = _slab(_mid_samples(V, F[g], face_normals_areas(V, F[g])[0], t[g], 0.5 * pitch0),
                                0.5 * target_s, pitch0, int(st["max_voxels"]))
            if slab is not None and floor is not None:
                slab = slab.trim_by_plane(*floor)
            if slab is not None and not slab.is_empty():
                slabs.append((slab, pitch))
                pitches.append(pitch)
        if not slabs:
            res.notes.append("thin regions found but no slab could be built")
            break
        if rnd == 0:
            res.regions = len(slabs)
        res.pitch_mm = float(max(max(pitches) * s, res.pitch_mm or 0.0))
        if max(pitches) > pitch0 * 1.01:
            res.notes.append(f"a large region used a {max(pitches) * s:.2f} mm grid (limit {int(st['max_voxels'])} voxels)")
        is_new = np.zeros(len(F), dtype=bool)
        V_pass, F_pass, whole = V, F, False  # the solid this pass starts from
        failed = False
        filled_round = 0
        for slab, pitch in slabs:
            step = None
            for k in (1.0, 2.0):  # a wider box once if the patch's rim was touched
                step = unite_locally(V, F, areas, slab, k * (2.0 * pitch + 3.0 * edge_scale(V, F, areas, slab)))
                if step is not None:
                    break
            if step is None:  # the whole solid, as manifold3d sees it (slower, always right)
                step = unite_whole(V, F, slab)
                if step is None:
                    failed = True
                    break
                Vn, Fn, gain, filled = step
                is_new = np.zeros(len(Fn), dtype=bool)  # found after the pass, against its starting solid
                whole = True
                V, F = Vn, Fn
                areas = face_normals_areas(V, F)[1]
                centres = _centres(V, F)
                orig = np.full(len(F), -1)
                known = np.full(len(F), np.nan)
                rebuilt = True
            else:
                Vn, removed, added, gain, filled = step
                keep = np.ones(len(F), dtype=bool)
                keep[removed] = False
                keep = np.flatnonzero(keep)
                a_add = face_normals_areas(Vn, added)[1]
                V, F = Vn, _splice(F, keep, added)
                areas = _splice(areas, keep, a_add)
                centres = _splice(centres, keep, _centres(Vn, added))
                orig = _splice(orig, keep, np.full(len(added), -1))
                known = _splice(known, keep, np.full(len(added), np.nan))
                is_new = _splice(is_new, keep, np.ones(len(added), dtype=bool))
            added_volume += gain
            filled_round += filled
            res.changed = True
        if filled_round:
            res.notes.append(f"filled {filled_round} cavit(y/ies) closed by thickening")
        if failed:
            res.notes.append(f"thickening round {rnd + 1} gave no single solid: kept the walls as they were before it")
            break
        if whole:
            # a whole-solid boolean renumbers everything and re-triangulates old vertices too: new is
            # every face not in the solid this pass started from (by vertex positions); a face made of
            # old vertices only was never measured again (Demosthenes at 100 mm: seven such faces of
            # 0.17-1.8 mm walls left, and the print failed the wall check)
            at = match_rows(V_pass, V)[F]
            is_new = (at < 0).any(axis=1) | ~faces_in(np.maximum(at, 0), F_pass, len(V_pass))
        new_faces = np.flatnonzero(is_new)
    else:
        res.notes.append(f"after {int(st['passes'])} passes the last slabs were not measured again")
    if res.changed:
        # a cavity a slab closed beyond its box is a second shell the patch could not see:
        # one look at the whole mesh's components (cheaper than one whole-solid boolean)
        lab = face_components(F, len(V))
        if lab.max() > 0:
            vols = signed_volumes(V, F, lab)
            if (vols < 0).any():
                res.notes.append(f"filled {int((vols < 0).sum())} cavit(y/ies) closed by thickening")
                added_volume -= float(vols[vols < 0].sum())
                keep = vols[lab] > 0
                F, orig = F[keep], orig[keep]
            if (vols > 0).sum() > 1:
                res.notes.append(f"the thickened solid has {int((vols > 0).sum())} shells")
        if rebuilt:
            res.kept_faces = _kept_faces(V0, F0, V, F)
        else:
            res.kept_faces = np.zeros(len(F0), dtype=bool)
            res.kept_faces[orig[orig >= 0]] = True
        res.thickened_area_mm2 = float(areas0[~res.kept_faces].sum() * s * s)
        res.added_volume_mm3 = float(added_volume * s**3)
        res.triangles_out = len(F)
        used, Fc = compact(F, len(V))
        if len(used) < len(V):  # the replaced faces' vertices
            V, F = V[used], Fc
    res.seconds = time.perf_counter() - t0
    return V, F, res


def _splice(a: np.ndarray, keep: np.ndarray, tail: np.ndarray) -> np.ndarray:
    """``np.concatenate([a[keep], tail])`` (``keep``: sorted row indices) in one allocation
    (a take into place: a third of the time of a mask and a stack at 1M rows)."""
    out = np.empty((len(keep) + len(tail),) + a.shape[1:], dtype=np.result_type(a, tail))
    np.take(a, keep, axis=0, out=out[:len(keep)])
    out[len(keep):] = tail
    return out


def _kept_faces(V: np.ndarray, F: np.ndarray, Vo: np.ndarray, Fo: np.ndarray) -> np.ndarray:
    """(m,) bool: input face present in the output with the same three vertex positions
    (manifold3d's Mesh64 keeps untouched vertices bit-exact)."""
    return faces_in(F, match_rows(V, Vo)[Fo], len(V))


def thicken_mesh(mesh: trimesh.Trimesh, **kw) -> tuple[trimesh.Trimesh, ThickenResult]:
    """:func:`thicken` on a trimesh; returns (trimesh built with process=False, result)."""
    v, f, res = thicken(np.asarray(mesh.vertices), np.asarray(mesh.faces), **kw)
    if not res.changed:
        return mesh, res
    return trimesh.Trimesh(v, f, process=False), res


def for_order(solid: trimesh.Trimesh, order: dict, profile: dict, config: dict | None,
              up: np.ndarray | None) -> tuple[trimesh.Trimesh, ThickenResult]:
    """The pipeline's thickening step: the order's base cut done ahead of layout (so the
    walls are measured as they will print), the print scale layout will use, then
    :func:`thicken`.  ``order``: height_mm, scale, base, thicken (auto / off / None)."""
    st = thicken_settings(config, order.get("thicken"))
    pcfg = (config or {}).get("print") or {}
    if st["mode"] == "off":  # today's behaviour: the solid as repaired
        s = layout.print_scale(solid, height_mm=order.get("height_mm"), scale=order.get("scale"),
                               base=order.get("base", "flat"), up=up, settings=pcfg)
        res = ThickenResult("off", s, float(profile["min_wall_mm"]),
                            float(profile["min_wall_mm"]) * (1 + float(st["margin"])),
                            triangles_in=len(solid.faces), triangles_out=len(solid.faces))
        return solid, res
    cut, note = layout.cut_flat_base(solid, base=order.get("base", "flat"), up=up, settings=pcfg)
    s = layout.print_scale(cut, height_mm=order.get("height_mm"), scale=order.get("scale"),
                           base=order.get("base", "flat"), up=up, settings=pcfg)
    v, f, res = thicken(np.asarray(cut.vertices), np.asarray(cut.faces), scale=s, profile=profile, settings=st, up=up)
    if note:
        res.notes.insert(0, note + " (ahead of layout, so that thin rims at the base are seen)")
    res.mesh_before = cut
    return (trimesh.Trimesh(v, f, process=False) if res.changed else cut), res
