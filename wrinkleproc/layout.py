"""Print layout: face forward, base on z = 0, centred, scaled, with a base and optional hollowing.

Print coordinates (millimetres): +z is the head's up, the face looks towards -y (the front
of the build plate in slicers), x completes a right-handed frame; the part is centred on
x = y = 0 and stands on z = 0. The 4×4 ``scan_to_print`` matrix maps scan coordinates to
print coordinates (rotation, uniform scale, translation; the base cut and the hollowing
change the geometry, not the coordinates), so later stages can carry strokes and
wrinkle polylines into print space.

Core: :func:`layout_for_print` on a closed solid (the output of repair or carving).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import manifold3d as m3
import numpy as np
import trimesh
from scipy import ndimage
from skimage import measure

from wrinkleproc.config import section
from wrinkleproc.embree import intersector
from wrinkleproc.meshops import (
    closed_oriented,
    cut_by_plane,
    face_cross,
    from_manifold,
    from_manifold64,
    signed_volumes,
    submesh,
    to_manifold,
    to_manifold64,
)


def layout_settings(cfg: dict | None) -> dict:
    """The ``print`` section of the configuration (defaults from config/config.yaml)."""
    return section(cfg, "print")


class LayoutError(ValueError):
    """Layout parameters that make no print (zero height, negative scale, unknown base)."""


@dataclass
class LayoutResult:
    """Where the part ended up. ``scan_to_print`` is a 4×4 nested list (row-major)."""

    scale: float
    scan_to_print: list
    height_mm: float
    extents_mm: list
    base: str
    volume_mm3: float
    triangles: int
    up: list
    forward: list
    hollow: dict | None = None
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return asdict(self)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0:
        raise LayoutError("direction vector is zero or not finite")
    return v / n


def infer_up(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Up (3,) of a solid with a flat base: minus the normal of the largest planar region
    (faces whose normals agree to < 1°). Falls back to the scan's +z when no planar region
    covers 1% of the surface."""
    cr = face_cross(vertices, faces)
    area = np.linalg.norm(cr, axis=1)
    ok = area > 0
    n = cr[ok] / area[ok, None]
    b = np.round(n * 60).astype(np.int64) + 64  # bins of ~1°, each in [4, 124]
    key = (b[:, 0] << 16) | (b[:, 1] << 8) | b[:, 2]
    uniq, inv = np.unique(key, return_inverse=True)
    tot = np.bincount(inv.reshape(-1), weights=area[ok])
    best = int(np.argmax(tot))
    if tot[best] < 0.01 * area.sum():
        return np.array([0.0, 0.0, 1.0])
    sel = inv.reshape(-1) == best
    normal = (n[sel] * area[ok][sel, None]).sum(axis=0)
    return -_unit(normal)


#: the photo's up beyond UPRIGHT_DEG from the face's mouth-to-eyes direction, or within
#: ALONG_EYES_DEG of the eye line: the photo was not taken upright, and the head's own axis is
#: used (:func:`head_frame`)
UPRIGHT_DEG, ALONG_EYES_DEG = 45.0, 30.0


def head_frame(landmarks_mm: dict, camera_up=None) -> tuple[np.ndarray, np.ndarray] | None:
    """(up, forward) unit vectors of the head in scan coordinates, from the scan landmarks.

    left = exocanthion_l - exocanthion_r (the most reliable pair); up = the photo's up
    direction (``camera_up``, from the alignment: portraits are taken upright) made
    orthogonal to left, or without it the direction from the mouth to the eyes (tilted
    back by the face's profile, ~10-15 degrees); forward = left x up (x left, y up,
    z forward is right-handed).  The photo's up is not taken when it is more than
    :data:`UPRIGHT_DEG` from the mouth-to-eyes direction or within :data:`ALONG_EYES_DEG` of the
    eye line: the photo was not upright (a landscape shot whose EXIF orientation was lost laid
    the figurine on its side, 75 x 117 mm instead of 57 x 71 at 100 mm).  None without both
    outer eye corners.
    """
    s = {k: np.asarray(v, float) for k, v in landmarks_mm.items()}
    if "exocanthion_r" not in s or "exocanthion_l" not in s:
        return None
    left = s["exocanthion_l"] - s["exocanthion_r"]
    left /= np.linalg.norm(left)

    def across(v):  # orthogonal to left, unit; None when (nearly) along it
        v = np.asarray(v, float) - np.dot(v, left) * left
        n = float(np.linalg.norm(v))
        return v / n if n > 1e-9 else None

    low = [s[n] for n in ("cheilion_r", "cheilion_l", "labrale_superius", "labrale_inferius", "subnasale",
                          "pogonion") if n in s]
    anatomical = across(0.5 * (s["exocanthion_l"] + s["exocanthion_r"]) - np.mean(low, axis=0)) if low else None
    up = None
    if camera_up is not None:
        cam = np.asarray(camera_up, float) / max(float(np.linalg.norm(camera_up)), 1e-300)
        up = across(cam) if abs(float(np.dot(cam, left))) < np.cos(np.radians(ALONG_EYES_DEG)) else None
        if up is not None and anatomical is not None and np.dot(up, anatomical) < np.cos(np.radians(UPRIGHT_DEG)):
            up = None
    up = up if up is not None else anatomical
    if up is None:
        return None
    return up, np.cross(left, up)


def frame(up: np.ndarray, forward: np.ndarray | None) -> np.ndarray:
    """Rotation (3, 3) taking scan vectors to print axes: rows are print x, y, z in scan
    coordinates (z = up, -y = forward)."""
    z = _unit(up)
    if forward is None:
        cands = [np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])]
        forward = next(c for c in cands if abs(np.dot(c, z)) < 0.9)
    fwd = np.asarray(forward, dtype=np.float64)
    fwd = fwd - np.dot(fwd, z) * z
    y = -_unit(fwd)
    x = np.cross(y, z)
    return np.vstack([x, y, z])


def layout_for_print(
    mesh: trimesh.Trimesh,
    *,
    height_mm: float | None = None,
    scale: float | None = None,
    base: str = "flat",
    hollow: bool = False,
    profile: dict | None = None,
    up: np.ndarray | None = None,
    forward: np.ndarray | None = None,
    settings: dict | None = None,
) -> tuple[trimesh.Trimesh, LayoutResult]:
    """Place a closed solid (scan coordinates, mm) for printing.

    height_mm : total printed height (including a plinth); ignored when ``scale`` is given
    scale     : scan-to-print scale factor (e.g. 0.25 for 1:4, from order.yaml)
    base      : "none" (as is), "flat" (cut a flat bottom unless already flat), "plinth"
                (flat cut united with a cylinder, manifold3d) or "relief" (a solid that repair
                closed with a flat back: stands like "flat", the back is the mounting face)
    hollow    : hollow the part, walls at the profile's hollow wall (or min wall), with the
                profile's escape holes through the base
    up, forward : (3,) unit vectors in scan coordinates (head up, direction the face looks)
    Returns (solid in print coordinates, :class:`LayoutResult`).
    """
    s = {**section(None, "print"), **(settings or {})}
    if base not in ("none", "flat", "plinth", "relief"):
        raise LayoutError(f"unknown base '{base}': use none, flat, plinth or relief")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    notes: list[str] = []
    up_vec = _unit(up) if up is not None else infer_up(v, f)
    rot = frame(up_vec, forward)
    vr = v @ rot.T
    ext = np.ptp(vr, axis=0)
    k = _scale(vr, f, ext, height_mm, scale, base, s)
    vr = vr * k
    centre = 0.5 * (vr.min(axis=0) + vr.max(axis=0))
    t = np.array([-centre[0], -centre[1], -vr[:, 2].min()])
    vp = vr + t
    cut = base in ("flat", "plinth", "relief") and not _flat_bottom(vp, f, s)
    # nothing for manifold3d to do (already flat, no plinth, no hollowing): the float32 positions it
    # would store, the same triangles, without building and reading back a solid (1M: ~3 s)
    vo = vp.astype(np.float32).astype(np.float64)
    volume = float(signed_volumes(vo, f)[0]) if np.isfinite(vo).all() else 0.0
    if not (cut or base == "plinth" or hollow) and volume > 0 and closed_oriented(f):
        fo, hollow_info = f, None
        if base == "relief":
            notes.append(RELIEF_NOTE)
    else:
        _, vo, fo, volume, hollow_info = _manifold_layout(vp, f, cut, base, hollow, profile, s, notes)
    shift = np.array([0.0, 0.0, -vo[:, 2].min()])
    lo, hi = vo.min(axis=0), vo.max(axis=0)
    shift[:2] = -0.5 * (lo[:2] + hi[:2])
    vo = vo + shift
    t = t + shift
    mat = np.eye(4)
    mat[:3, :3] = k * rot
    mat[:3, 3] = t
    res = LayoutResult(
        scale=float(k),
        scan_to_print=mat.tolist(),
        height_mm=float(np.ptp(vo[:, 2])),
        extents_mm=np.ptp(vo, axis=0).tolist(),
        base=base,
        volume_mm3=volume,
        triangles=int(len(fo)),
        up=up_vec.tolist(),
        forward=(-rot[1]).tolist(),
        hollow=hollow_info,
        notes=notes,
    )
    return trimesh.Trimesh(vo, fo, process=False), res


def _scale(vr: np.ndarray, f: np.ndarray, ext: np.ndarray, height_mm, scale, base: str, s: dict) -> float:
    """The scan-to-print scale (one rule for layout and for the stages that need it first)."""
    plinth_h = s["plinth_height_mm"] - s["plinth_overlap_mm"] if base == "plinth" else 0.0
    if scale is not None:
        k = float(scale)
        if not np.isfinite(k) or k <= 0:
            raise LayoutError(f"scale must be a positive number, got {scale}")
        return k
    target = float(height_mm if height_mm is not None else s["height_mm"])
    if not np.isfinite(target) or target <= plinth_h:
        raise LayoutError(f"height_mm must be larger than the plinth ({plinth_h} mm), got {height_mm}")
    cut = 0.0 if base == "none" or _flat_bottom(vr, f, s) else s["flat_cut_frac"] * ext[2]
    return (target - plinth_h) / (ext[2] - cut)


def print_scale(mesh: trimesh.Trimesh, *, height_mm: float | None = None, scale: float | None = None,
                base: str = "flat", up: np.ndarray | None = None, settings: dict | None = None) -> float:
    """The scale :func:`layout_for_print` will use for this solid (the relief gain and the
    thickening need it before carving).  Only ``up`` matters (the height is along it)."""
    s = {**section(None, "print"), **(settings or {})}
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    rot = frame(_unit(up) if up is not None else infer_up(v, f), None)
    vr = v @ rot.T
    return _scale(vr, f, _ptp_columns(vr), height_mm, scale, base, s)


def cut_flat_base(mesh: trimesh.Trimesh, *, base: str = "flat", up: np.ndarray | None = None,
                  settings: dict | None = None) -> tuple[trimesh.Trimesh, str | None]:
    """The flat-base cut of :func:`layout_for_print`, done in scan coordinates ahead of it, so
    that thickening sees the walls as they will be printed (a cut through a round bottom
    leaves a thin rim); layout then finds the bottom flat and cuts nothing more.  The scale
    is unchanged: layout's height rule already excludes the cut.  Returns (solid, note or None)."""
    s = {**section(None, "print"), **(settings or {})}
    if base not in ("flat", "plinth", "relief"):  # a relief stands like "flat" (its back is the mounting face)
        return mesh, None
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    z = _unit(up) if up is not None else infer_up(v, f)
    rot = frame(z, None)
    vr = v @ rot.T
    if _flat_bottom(vr, f, s):
        return mesh, None
    h = vr[:, 2]
    offset = float(h.min() + s["flat_cut_frac"] * np.ptp(h))
    # a local cut (only the faces across the plane change; 0.2 s at 1M) rather than manifold3d's
    # trim_by_plane, which rebuilds the whole solid (~5 s at 1M); the trim if the cut is not closed
    vo, fo, _ = cut_by_plane(v, f, z, offset)
    vo, fo = submesh(vo, fo, slice(None))
    if not closed_oriented(fo):
        vo, fo = from_manifold64(to_manifold64(v, f).trim_by_plane(tuple(float(x) for x in z), offset))
    return trimesh.Trimesh(vo, fo, process=False), f"cut a flat base {offset - h.min():.2f} scan mm above the lowest point"


def apply_transform(points: np.ndarray, scan_to_print) -> np.ndarray:
    """Map (n, 3) scan points to print coordinates with a 4×4 matrix (nested list or array)."""
    m = np.asarray(scan_to_print, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]


def mesh_in_print(mesh: trimesh.Trimesh, scan_to_print) -> trimesh.Trimesh:
    """A scan-coordinate mesh in print coordinates (:func:`apply_transform`; its faces as they are)."""
    return trimesh.Trimesh(apply_transform(mesh.vertices, scan_to_print), mesh.faces, process=False)


RELIEF_NOTE = "printed as a relief: the flat back (towards +y) is the mounting face"


def _manifold_layout(vp: np.ndarray, f: np.ndarray, cut: bool, base: str, hollow: bool, profile: dict | None,
                     s: dict, notes: list[str]) -> tuple:
    """The solid through manifold3d: checked, cut flat (``cut``), plinth added, hollowed.
    Returns (manifold, vertices, faces, volume mm³, hollow info or None); notes appended."""
    man = to_manifold(vp, f)
    if man.status() != m3.Error.NoError or man.volume() <= 0:
        raise LayoutError(f"layout needs a closed, outward-oriented solid (manifold3d {man.status().name}, "
                          f"volume {man.volume():.3g}): run repair first")
    if cut:
        zcut = s["flat_cut_frac"] * float(np.ptp(vp[:, 2]))
        man = man.trim_by_plane((0.0, 0.0, 1.0), zcut)
        notes.append(f"cut a flat base {zcut:.2f} mm above the lowest point")
    if base == "relief":
        notes.append(RELIEF_NOTE)
    if base == "plinth":
        man = _add_plinth(man, s)
        notes.append(f"plinth {s['plinth_height_mm']:.1f} mm high")
    hollow_info = None
    if hollow:  # after the plinth, so the escape holes go through it
        man, hollow_info = _hollow(man, profile or {}, s)
        notes.append(hollow_info["note"])
    vo, fo = from_manifold(man)
    return man, vo, fo, float(man.volume()), hollow_info


def _ptp_columns(v: np.ndarray) -> np.ndarray:
    """``np.ptp(v, axis=0)`` column by column (the same values; numpy reduces the long axis
    of a C-ordered (n, 3) array several times slower)."""
    return np.array([np.ptp(v[:, j]) for j in range(v.shape[1])])


def _flat_bottom(v: np.ndarray, f: np.ndarray, s: dict) -> bool:
    """True when faces facing straight down at the lowest z cover enough of the footprint."""
    zmin = v[:, 2].min()
    tol = 1e-4 * float(np.ptp(v[:, 2]) or 1.0)
    # only the faces with every corner at the lowest z can count: their normals and areas
    # alone (a few faces instead of every face of a scan; the same sum)
    low = v[:, 2] <= zmin + tol
    f = f[low[f[:, 0]] & low[f[:, 1]] & low[f[:, 2]]]
    cr = face_cross(v, f)
    area = 0.5 * np.linalg.norm(cr, axis=1)
    nz = np.divide(cr[:, 2], 2 * area, out=np.zeros(len(f)), where=area > 0)
    ext = _ptp_columns(v)
    return bool(area[nz < -0.9998].sum() >= s["flat_min_area_frac"] * ext[0] * ext[1])


def _add_plinth(man: m3.Manifold, s: dict) -> m3.Manifold:
    """Union with a cylinder under the base footprint (the figurine sinks in by the overlap)."""
    v, f = from_manifold(man)
    zmin = v[:, 2].min()
    foot = v[v[:, 2] <= zmin + 0.5]
    centre = 0.5 * (foot[:, :2].min(axis=0) + foot[:, :2].max(axis=0))
    radius = float(np.linalg.norm(foot[:, :2] - centre, axis=1).max()) + s["plinth_margin_mm"]
    h = s["plinth_height_mm"]
    ov = s["plinth_overlap_mm"]
    cyl = m3.Manifold.cylinder(h, radius, radius, 128).translate((float(centre[0]), float(centre[1]), float(zmin + ov - h)))
    return man + cyl


def _column_occupancy(man: m3.Manifold, pitch: float) -> tuple[np.ndarray, np.ndarray]:
    """Inside mask (nx, ny, nz) of a solid on a voxel grid and the grid origin (3,), by
    casting one ray per (x, y) column along +z and filling between entry/exit pairs."""
    v, f = from_manifold(man)
    lo = v.min(axis=0) - 2 * pitch
    hi = v.max(axis=0) + 2 * pitch
    shape = np.ceil((hi - lo) / pitch).astype(int) + 1
    xs = lo[0] + pitch * np.arange(shape[0])
    ys = lo[1] + pitch * np.arange(shape[1])
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    # tiny irrational offset keeps rays off edges and vertices
    origins = np.column_stack([gx.ravel() + 1.3e-4 * pitch, gy.ravel() + 0.7e-4 * pitch, np.full(gx.size, lo[2] - pitch)])
    dirs = np.tile([0.0, 0.0, 1.0], (len(origins), 1))
    tm = trimesh.Trimesh(v, f, process=False)
    locs, ray_idx, _ = intersector(tm).intersects_location(origins, dirs, multiple_hits=True)
    occ = np.zeros(shape, dtype=bool)
    if len(locs) == 0:
        return occ, lo
    order = np.lexsort((locs[:, 2], ray_idx))
    ray_idx = ray_idx[order]
    zs = locs[order, 2]
    # pair consecutive hits within each ray: (1st, 2nd), (3rd, 4th), ...
    first = np.r_[True, ray_idx[1:] != ray_idx[:-1]]
    rank = np.arange(len(zs)) - np.maximum.accumulate(np.where(first, np.arange(len(zs)), 0))
    enter = (rank % 2 == 0)
    nxt_same = np.r_[ray_idx[1:] == ray_idx[:-1], False]
    enter &= nxt_same
    e_idx = np.flatnonzero(enter)
    rays = ray_idx[e_idx]
    z0 = np.ceil((zs[e_idx] - lo[2]) / pitch).astype(int)
    z1 = np.floor((zs[e_idx + 1] - lo[2]) / pitch).astype(int)
    # fill intervals with a difference array along z
    ix, iy = np.unravel_index(rays, shape[:2])
    diff = np.zeros((shape[0], shape[1], shape[2] + 1), dtype=np.int32)
    good = z1 >= z0
    np.add.at(diff, (ix[good], iy[good], np.clip(z0[good], 0, shape[2])), 1)
    np.add.at(diff, (ix[good], iy[good], np.clip(z1[good] + 1, 0, shape[2])), -1)
    occ = np.cumsum(diff, axis=2)[:, :, : shape[2]] > 0
    return occ, lo


def _hollow(man: m3.Manifold, profile: dict, s: dict) -> tuple[m3.Manifold, dict]:
    """Hollow a solid: voxel distance transform → marching-cubes inner surface at the wall
    thickness → manifold3d difference, then drill the profile's escape holes from the base.

    Walls come out about pitch/3 thin at the voxel level, so the level is biased by pitch/3.
    """

    rules = profile.get("hollow") or {}
    if rules and not rules.get("allowed", True):
        return man, {"wall_mm": 0.0, "removed_mm3": 0.0, "escape_holes": 0,
                     "note": f"not hollowed: {profile.get('label', 'this printer')} does not allow hollow parts"}
    wall = float(rules.get("wall_mm") or profile.get("min_wall_mm") or 2.0)
    pitch = float(s["hollow_pitch_mm"])
    occ, lo = _column_occupancy(man, pitch)
    dist = ndimage.distance_transform_edt(occ) * pitch
    level = wall + pitch / 3.0
    if dist.max() <= level + pitch:
        return man, {"wall_mm": wall, "removed_mm3": 0.0, "escape_holes": 0, "note": "not hollowed: the part is thinner than two walls"}
    verts, tris, _, _ = measure.marching_cubes(dist, level=level)
    verts = verts * pitch + lo
    inner = to_manifold(verts, tris[:, ::-1].astype(np.int64))
    if inner.status() != m3.Error.NoError:
        inner = to_manifold(verts, tris.astype(np.int64))
    if inner.volume() < 0:
        inner = to_manifold(verts, tris[:, ::-1].astype(np.int64))
    if inner.status() != m3.Error.NoError or inner.is_empty():
        return man, {"wall_mm": wall, "removed_mm3": 0.0, "escape_holes": 0, "note": "not hollowed: inner surface failed"}
    inner = inner.decompose()
    inner = max(inner, key=lambda p: p.volume())  # one cavity: the largest
    before = man.volume()
    out = man - inner
    n_holes = int(rules.get("escape_holes", 0) or 0)
    d_hole = float(rules.get("escape_hole_mm", 0) or 0)
    holes_made = 0
    if n_holes and d_hole > 0:
        iv, _ = from_manifold(inner)
        zb = iv[:, 2].min()
        bottom = iv[iv[:, 2] <= zb + max(2.0, d_hole)]
        c = bottom[:, :2].mean(axis=0)
        span = np.ptp(bottom[:, 0]) if len(bottom) else 0.0
        xs = [0.0] if n_holes == 1 else np.linspace(-0.25 * span, 0.25 * span, n_holes)
        z_floor = float(man.bounding_box()[2]) - 1.0  # start below the solid's lowest point
        for dx in xs:
            p = np.array([c[0] + dx, c[1]])
            # snap to the nearest bottom point of the cavity so the hole reaches it
            q = bottom[np.argmin(np.linalg.norm(bottom[:, :2] - p, axis=1)), :2]
            top = zb + d_hole + 1.0
            cyl = m3.Manifold.cylinder(top - z_floor, d_hole / 2, d_hole / 2, 48).translate((float(q[0]), float(q[1]), z_floor))
            out = out - cyl
            holes_made += 1
    info = {"wall_mm": wall, "pitch_mm": pitch, "removed_mm3": float(before - out.volume()),
            "escape_holes": holes_made, "escape_hole_mm": d_hole,
            "note": f"hollowed with {wall:.1f} mm walls, {holes_made} escape hole(s) of {d_hole:.1f} mm"}
    return out, info
