"""The relief back (``order.yaml: base: relief``): a face-only scan closed behind its rim
by straight walls and one flat back, on a plate with square edges — the mounting face.

Not the relief *gain* (wrinkle exaggeration, :mod:`wrinkleproc.relief`): this module only
closes the scan; the wrinkles are carved as usual afterwards.
"""

from __future__ import annotations

import manifold3d as m3
import numpy as np

from wrinkleproc.meshops import edges_of, face_normals, from_manifold, open_edges, to_manifold, unique_ints, unit_vector
from wrinkleproc.repair.close import fan_caps


def facing(v: np.ndarray, cycles: list, g: dict, rim_i: int | None, forward, up) -> np.ndarray:
    """The direction a relief's face looks: ``forward`` made perpendicular to ``up``, or the
    face-only rim's normal pointing from the rim towards the face."""
    if forward is not None:
        fwd = unit_vector(forward)
        if up is not None:
            fwd = unit_vector(fwd - np.dot(fwd, up) * up)
        return fwd
    if rim_i is not None:
        n = g["normal"][rim_i]
        return n if np.dot(v.mean(axis=0) - g["centre"][rim_i], n) >= 0 else -n
    return np.array([0.0, 0.0, 1.0])


def back_plane(v: np.ndarray, rim: np.ndarray | None, fwd: np.ndarray, depth: float | None, s: dict) -> dict:
    """Where a relief's flat back goes (plane ``p·fwd = back_offset``): ``depth`` behind the
    frontmost point when given; otherwise (auto) the walls are built down to
    ``relief_back_mm`` behind the face-only rim's deepest point (or, without a rim, to the
    back of the scan) and the back is then placed through the widest cross-section
    (:func:`widest_section`): a back crossing receding sides leaves knife-thin edges where
    it meets them at an angle, and walls leaving a rim behind the widest point make a step."""
    h = v @ fwd
    front = float(h.max())
    if depth is not None:
        back = front - float(depth)
    elif rim is not None:
        back = float(h[rim].min()) - float(s["relief_back_mm"])
    else:
        back = float(h.min())
    return {"front": front, "back_offset": back, "depth_mm": front - back, "normal": fwd, "auto": depth is None}


def skirt(v: np.ndarray, f: np.ndarray, rim: np.ndarray, fwd: np.ndarray,
                  back: float) -> tuple[np.ndarray, np.ndarray]:
    """Close a face-only scan behind its rim: walls straight back (along −fwd) from the rim
    to a plane a little behind the back (and behind the rim), capped there with a fan; the
    caller cuts the flat back with ``trim_by_plane`` at ``back``, so the cap and the walls'
    far ends are cut away and the back is one exact plane."""
    h = v @ fwd
    beyond = min(back, float(h[rim].min())) - max(1.0, 0.02 * float(np.ptp(h)))
    n = len(v)
    proj = v[rim] + (beyond - h[rim])[:, None] * fwd[None, :]
    a = rim
    b = np.roll(rim, -1)
    a2 = n + np.arange(len(rim))
    b2 = np.roll(a2, -1)
    walls = np.vstack([np.column_stack([b, a, a2]), np.column_stack([b, a2, b2])])
    return fan_caps(np.vstack([v, proj]), np.vstack([f, walls]), [a2])


def widest_section(man: m3.Manifold, fwd: np.ndarray, lo: float, hi: float, n: int = 40) -> float:
    """Offset along ``fwd`` in [lo, hi] where the solid's cross-section is largest (there
    the sides run parallel to ``fwd``, so they meet a back at that offset square)."""
    z = unit_vector(fwd)
    x = unit_vector(np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0]))
    rot = man.transform(np.column_stack([np.vstack([x, np.cross(z, x), z]), np.zeros(3)]).tolist())
    best = lo
    for _ in range(2):  # a coarse scan, then a fine one around its maximum
        offsets = np.linspace(lo, hi, n + 2)[1:-1]
        areas = np.array([rot.slice(float(t)).area() for t in offsets])  # n slices, not per vertex
        if not (areas > 0).any():
            return best
        i = int(np.argmax(areas))
        best = float(offsets[i])
        step = offsets[1] - offsets[0]
        lo, hi = best - step, best + step
    return best


def cut_back(man: m3.Manifold, fwd: np.ndarray, back: float, plate: float) -> tuple[m3.Manifold, float]:
    """Cut everything behind the plane ``p·fwd = back`` (manifold3d ``trim_by_plane``: one
    exact planar back) and push that back ``plate`` further back, with walls straight along
    ``fwd`` from its outline: the relief stands on a plate whose edges are square, instead
    of thinning out to nothing where the face meets the back at an angle.  Built on the
    arrays (no boolean: a union with a coplanar slab left crossing slivers).  Returns
    (solid, plate thickness used)."""
    fwd = unit_vector(fwd)
    man = man.trim_by_plane(tuple(map(float, fwd)), float(back))
    if plate <= 0:
        return man, 0.0
    v, f = from_manifold(man)
    h = v @ fwd
    tol = 1e-5 * float(np.ptp(v, axis=0).max())
    on = np.abs(h - back) <= tol
    nrm = face_normals(v, f)
    back_faces = on[f].all(axis=1) & (nrm @ fwd < -0.999)
    if not back_faces.any():
        return man, 0.0
    bf = f[back_faces]
    rim = edges_of(bf)[open_edges(bf)]  # directed outline edges a -> b of the back region
    moved = unique_ints(bf)
    new_index = np.full(len(v), -1, dtype=np.int64)
    new_index[moved] = len(v) + np.arange(len(moved))
    v2 = np.vstack([v, v[moved] - float(plate) * fwd])
    a, b_ = rim[:, 0], rim[:, 1]
    a2, b2 = new_index[a], new_index[b_]
    walls = np.vstack([np.column_stack([a, b_, b2]), np.column_stack([a, b2, a2])])
    f2 = np.vstack([f[~back_faces], new_index[bf], walls])
    out = to_manifold(v2, f2)
    if out.status() != m3.Error.NoError or out.volume() <= man.volume():
        return man, 0.0  # the outline was not one clean region: keep the plain cut
    return out, float(plate)


def close_back(man: m3.Manifold, back: dict, s: dict, edge_mm: float) -> m3.Manifold:
    """The flat back of a relief on the closed solid: with an automatic depth, through the
    widest cross-section (the sides meet it square: no knife edges where a back crosses
    receding sides, no step where walls leave a receding rim); cut there, on a plate of
    ``relief_plate_mm`` (:func:`cut_back`), the long slivers of the cut and the walls split
    to ``edge_mm`` (carving refines whole triangles next to a wrinkle: a 170 mm sliver
    became 68k faces).  Updates ``back`` (back_offset = the plate's back, depth_mm,
    plate_mm)."""
    if back["auto"]:
        back["back_offset"] = widest_section(man, back["normal"], back["back_offset"], back["front"])
        back["depth_mm"] = back["front"] - back["back_offset"]
    man, plate = cut_back(man, back["normal"], back["back_offset"], s["relief_plate_mm"])
    man = man.refine_to_length(edge_mm)
    back["plate_mm"] = plate
    back["depth_mm"] = float(back["depth_mm"] + plate)
    back["back_offset"] = float(back["back_offset"] - plate)
    return man
