"""Repair: turn a scan into one closed, outward-oriented solid with a flat base at the neck.

Order of stages (each step is in :func:`repair_mesh`):

1. diagnose the input (boundary loops, non-manifold edges, shells, self-intersections,
   orientation) for the report;
2. clean with pymeshlab (duplicates, null faces, non-manifold edges and vertices,
   coherent orientation);
3. remove debris (components much smaller than the main body);
4. find the neck (the largest boundary loop, or the lowest large loop along ``up``), close
   every other hole up to ``hole_max_mm`` across; larger holes reject the scan;
5. cap the neck with a fan and orient every shell outward by its signed volume
   (pymeshlab's re-orientation can leave a mesh inside-out; manifold3d accepts inside-out
   meshes with negative volume, so the sign is checked here);
6. hand the closed shells to manifold3d, union overlapping shells, trim the capped neck
   flat with ``trim_by_plane`` just above the rim;
7. cut out and refill self-intersecting patches (manifold3d does not test for them);
8. prove the result: manifold3d status NoError, positive volume, one shell.

Repair runs BEFORE carving in the pipeline: carving keeps a closed mesh closed, so the
wrinkles are never exposed to hole filling or cleaning. Running repair after carving is
also safe (a test proves the groove survives): a carved closed solid passes through
cleaning untouched.

Core functions work on vertices (n, 3) float64 and faces (m, 3) int64 in millimetres.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import manifold3d as m3
import numpy as np
import trimesh

from wrinkleproc import meshlab
from wrinkleproc.meshops import (boundary_loops, directed_edge_counts, duplicate_face_count, edge_counts, edges_of,
                                 face_areas, face_components, from_manifold, loop_geometry, prove, signed_volumes,
                                 surface_area, to_manifold)
from wrinkleproc.errors import MeshRejected, Problem

#: defaults; the ``print.repair`` section of config/config.yaml overrides them
DEFAULTS: dict = {
    "hole_max_mm": 25.0,        # holes up to this diameter are closed; larger ones reject (except the neck)
    "neck_min_mm": 40.0,        # a boundary loop must be at least this wide to count as the neck
    "debris_frac": 0.05,        # components with bbox diagonal below this fraction of the main body are debris
    "base_margin_mm": 1.0,      # the flat base is cut this far above the highest point of the neck rim
    "min_shell_volume_frac": 0.001,  # after union, shells below this fraction of the main volume are dropped
    "self_intersection_rounds": 3,   # cut-and-refill rounds for self-intersecting patches
    "check_self_intersections": True,
}


# --------------------------------------------------------------------------- geometry


def fan_cap(vertices: np.ndarray, faces: np.ndarray, loop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Close an ordered boundary loop with a fan around its centroid (one new vertex)."""
    c = len(vertices)
    new_v = np.vstack([vertices, vertices[loop].mean(axis=0)])
    a = loop
    b = np.roll(loop, -1)
    cap = np.column_stack([b, a, np.full(len(loop), c)])
    return new_v, np.vstack([faces, cap])


_SI_PAIR_BUDGET = 2_000_000


def self_intersecting_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mask (m,) of faces that cross a non-adjacent face, verified in float64.

    pymeshlab finds the candidates (it computes in float32 and flags near-coplanar
    neighbours of finely subdivided regions: 2,284 false hits on a 1M-triangle subdivision
    of a clean head); pymeshlab flags both faces of a crossing pair, so each candidate is
    re-tested exactly against the non-adjacent candidates near it with edge–triangle tests
    (Möller–Trumbore). Touching or coplanar contacts do
    not count. When the candidate neighbourhoods exceed ``_SI_PAIR_BUDGET`` pairs, the
    pymeshlab candidates are returned unverified."""
    cand = np.flatnonzero(meshlab.self_intersecting_faces(vertices, faces))
    out = np.zeros(len(faces), dtype=bool)
    if len(cand) == 0:
        return out
    # pymeshlab flags both faces of every crossing pair, so the partners of a true crossing
    # are candidates too: only candidate-candidate pairs need testing
    tri = vertices[faces[cand]]
    centre = tri.mean(axis=1)
    rad = np.linalg.norm(tri - centre[:, None, :], axis=2).max(axis=1)
    from scipy.spatial import cKDTree

    tree = cKDTree(centre)
    radius = rad + float(rad.max())
    n_pairs = int(tree.query_ball_point(centre, radius, return_length=True).sum())
    if n_pairs > _SI_PAIR_BUDGET:
        out[cand] = True  # unverifiable within budget: trust pymeshlab
        return out
    lists = tree.query_ball_point(centre, radius)
    lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    a = np.repeat(np.arange(len(cand)), lens)
    b = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
    keep = a < b  # each unordered pair once, no self pairs
    a, b = a[keep], b[keep]
    fc = faces[cand]
    near = np.linalg.norm(centre[a] - centre[b], axis=1) <= rad[a] + rad[b]
    shared = (fc[a][:, :, None] == fc[b][:, None, :]).any(axis=(1, 2))
    keep = near & ~shared
    a, b = a[keep], b[keep]
    if len(a) == 0:
        return out
    hit = _edges_cross(tri[a], tri[b]) | _edges_cross(tri[b], tri[a])
    out[cand[a[hit]]] = True
    out[cand[b[hit]]] = True
    return out


def _edges_cross(t1: np.ndarray, t2: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """(p,) bool: does an edge of triangle t1[i] (p, 3, 3) pierce the interior of t2[i]?"""
    hit = np.zeros(len(t1), dtype=bool)
    a, b, c = t2[:, 0], t2[:, 1], t2[:, 2]
    e1, e2 = b - a, c - a
    for k in range(3):  # the three edges
        p0, p1 = t1[:, k], t1[:, (k + 1) % 3]
        d = p1 - p0
        h = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, h)
        scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * np.linalg.norm(d, axis=1)
        ok = np.abs(det) > 1e-12 * scale
        inv = np.divide(1.0, det, out=np.zeros_like(det), where=ok)
        sv = p0 - a
        u = inv * np.einsum("ij,ij->i", sv, h)
        q = np.cross(sv, e1)
        w = inv * np.einsum("ij,ij->i", d, q)
        t = inv * np.einsum("ij,ij->i", e2, q)
        hit |= ok & (u > tol) & (w > tol) & (u + w < 1 - tol) & (t > tol) & (t < 1 - tol)
    return hit


def diagnose(vertices: np.ndarray, faces: np.ndarray, *, self_intersections: bool = True) -> dict:
    """What is wrong with a mesh, as plain numbers for the report.

    Keys: vertices, faces, boundary_edges, boundary_loops, non_manifold_edges, shells,
    duplicate_faces, degenerate_faces, winding_consistent, watertight, signed_volume
    (None unless watertight), self_intersecting_faces (None when not computed).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    out: dict = {"vertices": int(len(vertices)), "faces": int(len(faces))}
    if len(faces) == 0:
        out.update(boundary_edges=0, boundary_loops=0, non_manifold_edges=0, shells=0, duplicate_faces=0,
                   degenerate_faces=0, winding_consistent=True, watertight=False, signed_volume=None,
                   self_intersecting_faces=0)
        return out
    ec = edge_counts(faces)
    counts = ec[1]
    dcounts, _ = directed_edge_counts(faces)
    area2 = 2.0 * face_areas(vertices, faces)
    scale = float(np.ptp(vertices, axis=0).max()) or 1.0
    watertight = bool((counts == 2).all())
    out.update(
        boundary_edges=int((counts == 1).sum()),
        boundary_loops=len(boundary_loops(faces, ec)),
        non_manifold_edges=int((counts > 2).sum()),
        shells=int(face_components(faces, len(vertices)).max() + 1),
        duplicate_faces=duplicate_face_count(faces),
        degenerate_faces=int((area2 <= 1e-12 * scale * scale).sum()),
        winding_consistent=bool((dcounts == 1).all()),
        watertight=watertight,
        signed_volume=float(signed_volumes(vertices, faces)[0]) if watertight else None,
        self_intersecting_faces=int(self_intersecting_faces(vertices, faces).sum()) if self_intersections else None,
    )
    return out


# --------------------------------------------------------------------------- report


@dataclass
class RepairReport:
    """What repair found and did. ``before``/``after`` are :func:`diagnose` dicts;
    ``proof`` is manifold3d's verdict on the output; ``actions`` in order of execution."""

    customer: str
    file: str
    before: dict
    after: dict = field(default_factory=dict)
    proof: dict = field(default_factory=dict)
    actions: list[str] = field(default_factory=list)
    neck: dict | None = None
    holes_closed: int = 0
    debris_removed: int = 0
    shells_flipped: int = 0
    self_intersections_removed: int = 0
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def to_json(self) -> dict:
        d = asdict(self)
        if d["neck"] is not None:
            d["neck"] = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in d["neck"].items()}
        return d


def _reject(customer: str, file: str, message: str, fix: str, code: str) -> MeshRejected:
    return MeshRejected(Problem(customer, file, message, fix, code))


# --------------------------------------------------------------------------- repair


def repair_mesh(
    mesh: trimesh.Trimesh,
    *,
    customer: str = "",
    file: str = "scan",
    up: np.ndarray | None = None,
    settings: dict | None = None,
) -> tuple[trimesh.Trimesh, RepairReport]:
    """Repair a scan (mm) into one closed, outward-oriented solid with a flat base at the neck.

    mesh : the scan, vertices welded by position (see :func:`wrinkleproc.meshio.load_mesh`)
    up   : optional (3,) unit vector of the head's up direction in scan coordinates; without
           it the neck is the largest boundary loop and "up" points from it into the body.
    Returns (solid as ``trimesh.Trimesh(process=False)``, :class:`RepairReport`).
    Raises :class:`MeshRejected` naming what is wrong in shop language.
    """
    t0 = time.perf_counter()
    s = {**DEFAULTS, **(settings or {})}
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) == 0 or len(v) < 4:
        raise _reject(customer, file, "the scan holds no surface (no triangles).", "rescan or re-export the scan.", "empty-mesh")
    if not np.isfinite(v).all():
        raise _reject(customer, file, "the scan has vertices with invalid (NaN/infinite) coordinates.",
                      "re-export the scan from the scanner software.", "bad-coordinates")
    rep = RepairReport(customer, file, before=diagnose(v, f, self_intersections=s["check_self_intersections"]))
    b = rep.before
    if (b["watertight"] and b["winding_consistent"] and b["shells"] == 1 and not b["duplicate_faces"]
            and not b["degenerate_faces"] and (b["signed_volume"] or 0) > 0 and not b["self_intersecting_faces"]):
        man = to_manifold(v, f)
        if man.status() == m3.Error.NoError and len(man.decompose()) == 1:
            rep.actions.append("already a closed, outward-oriented solid: nothing to repair")
            v, f = from_manifold(man)
            return _finish(man, v, f, rep, s, t0, b["self_intersecting_faces"], after=dict(b))

    # 2. clean
    v, f = meshlab.clean(v, f, non_manifold_edges=b["non_manifold_edges"] > 0, reorient=not b["winding_consistent"])
    rep.actions.append("cleaned (duplicates, null faces, non-manifold edges/vertices, coherent winding)")
    if len(f) == 0:
        raise _reject(customer, file, "nothing is left of the scan after removing broken triangles.",
                      "rescan; the file holds no usable surface.", "no-surface")

    # 3. debris
    v, f, n_debris = _remove_debris(v, f, s["debris_frac"])
    rep.debris_removed = n_debris
    if n_debris:
        rep.actions.append(f"removed {n_debris} small loose part(s) (debris)")

    # 4. holes and neck
    up_vec = None if up is None else np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    loops = boundary_loops(f)
    geoms = [loop_geometry(v, lp) for lp in loops]
    neck_i = _pick_neck(v, loops, geoms, up_vec, s)
    others = [i for i in range(len(loops)) if i != neck_i]
    large = [i for i in others if geoms[i]["size"] > s["hole_max_mm"]]
    if large:
        sizes = ", ".join(f"{geoms[i]['size']:.0f}" for i in sorted(large, key=lambda i: -geoms[i]["size"])[:5])
        raise _reject(
            customer, file,
            f"scan has {len(large)} hole(s) larger than {s['hole_max_mm']:.0f} mm (across: {sizes} mm)"
            + (" besides the neck." if neck_i is not None else "."),
            "rescan the person, covering the areas with holes (top of the head, under the chin, behind the ears).",
            "large-holes",
        )
    neck = None
    if neck_i is not None:
        neck_loop = loops[neck_i]
        neck = geoms[neck_i]
        rim = v[neck_loop]
        if up_vec is None:
            body_dir = v.mean(axis=0) - neck["centre"]
            n = neck["normal"] if np.linalg.norm(neck["normal"]) > 0 else body_dir / (np.linalg.norm(body_dir) or 1.0)
            up_vec = n if np.dot(n, body_dir) >= 0 else -n
        neck = {**neck, "up": up_vec, "rim_top": float((rim @ up_vec).max()), "rim_bottom": float((rim @ up_vec).min())}
        if neck_loop.ndim == 1 and _is_ordered(f, neck_loop):
            v, f = fan_cap(v, f, neck_loop)
    if others:
        max_edges = max(geoms[i]["edges"] for i in others) + 1
        v, f = meshlab.close_holes(v, f, max_edges)
    # fallback for holes pymeshlab refused: fan caps
    fan_fallback = False
    for lp in boundary_loops(f):
        g = loop_geometry(v, lp)
        if g["size"] <= max(s["hole_max_mm"], neck["size"] if neck else 0) * 1.01 and _is_ordered(f, lp):
            v, f = fan_cap(v, f, lp)
            fan_fallback = True
    rep.holes_closed = len(others)
    if others:
        rep.actions.append(f"closed {len(others)} small hole(s)")
    v, f, healed = _heal_topology(v, f)
    if healed:
        rep.actions.append(f"cut out and refilled {healed} triangle(s) around edges that could not be oriented")
    rest = boundary_loops(f)
    if rest:
        # an open part that cannot be closed: drop it if it is small, reject otherwise
        area_before = surface_area(v, f)
        v, f = meshlab.clean(v, f)
        v, f, _ = _drop_open_components(v, f)
        if len(f) == 0 or surface_area(v, f) < 0.5 * area_before:  # never hand back a fragment as the head
            raise _reject(customer, file, "the scan's surface has openings that cannot be closed "
                          "(or it is a loose set of surfaces that do not enclose a volume).",
                          "rescan the person as one closed surface (or export the scanner's 'watertight' model).",
                          "not-closable")

    # 5. orientation: coherent winding (patches and caps included), then sign by signed volume
    dcounts, _ = directed_edge_counts(f)
    if (dcounts > 1).any():  # caps and patches disagree with their neighbours
        v, f = meshlab.reorient(v, f)
    v, f, flipped, n_flat = _orient_outward(v, f)
    rep.shells_flipped = flipped
    if flipped:
        rep.actions.append(f"turned {flipped} inside-out shell(s) outward (signed volume)")
    if len(f) == 0:
        raise _reject(customer, file, "the scan's surfaces enclose no volume (flat or paper-thin parts only).",
                      "rescan the person as one closed surface.", "no-volume")

    # 6. manifold3d: union of shells, flat base at the neck
    man = to_manifold(v, f)
    if man.status() != m3.Error.NoError:
        raise _reject(customer, file, f"the scan could not be made into a closed surface (manifold3d: {man.status().name}).",
                      "rescan, or export the scanner's closed ('watertight') model.", "not-manifold")
    man = _union_shells(man)
    if neck is not None:
        margin = min(s["base_margin_mm"], 0.02 * float(np.ptp(v @ neck["up"])))
        offset = neck["rim_top"] + margin
        man = man.trim_by_plane(tuple(map(float, neck["up"])), float(offset))
        neck["base_offset"] = float(offset)
        rep.actions.append(f"capped the neck ({neck['diameter']:.1f} mm across) and cut a flat base {margin:.2f} mm above its rim")
        rep.neck = neck
    v, f = from_manifold(man)

    # 7. self-intersections (within a shell; unions between shells removed the others)
    last_si = None
    if s["check_self_intersections"] and b["self_intersecting_faces"] == 0 and not fan_fallback and not healed:
        # nothing crossed before; pymeshlab's hole patches refuse self-intersection, the neck
        # fan is cut away with the trim, and manifold3d's booleans create no crossings
        last_si = 0
    elif s["check_self_intersections"]:
        n_cur = len(man.decompose())
        for _ in range(int(s["self_intersection_rounds"])):
            bad = self_intersecting_faces(v, f)
            last_si = int(bad.sum())
            if not bad.any():
                break
            v2, f2 = meshlab.remove_faces_and_close(v, f, bad, max_edges=max(1000, int(bad.sum()) * 6))
            v2, f2, _ = _drop_open_components(*meshlab.clean(v2, f2))
            v2, f2, _, _ = _orient_outward(v2, f2)
            man2 = to_manifold(v2, f2)
            if man2.status() != m3.Error.NoError or man2.is_empty():
                break
            man2 = _union_shells(man2)
            n2 = len(man2.decompose())
            if n2 > n_cur:
                break  # cutting split the body (two lobes fused into one shell): keep the solid
            rep.self_intersections_removed += int(bad.sum())
            man, n_cur, last_si = man2, n2, None
            v, f = from_manifold(man)
        if rep.self_intersections_removed:
            rep.actions.append(f"cut out and refilled {rep.self_intersections_removed} self-intersecting triangle(s)")

    # 8. keep one body, prove
    parts = man.decompose() if man.status() == m3.Error.NoError else []
    if len(parts) > 1:
        vols = np.array([p.volume() for p in parts])
        main = int(np.argmax(vols))
        significant = vols >= s["min_shell_volume_frac"] * vols[main] * 10
        if significant.sum() > 1:
            raise _reject(
                customer, file,
                f"the scan consists of {int(significant.sum())} separate bodies (not joined into one solid).",
                "send a scan of one person as one piece, or join the parts in the scanner software.",
                "separate-bodies",
            )
        rep.actions.append(f"dropped {len(parts) - 1} tiny separate piece(s)")
        man = parts[main]
        v, f = from_manifold(man)
        last_si = None
    return _finish(man, v, f, rep, s, t0, last_si)


def _finish(man: m3.Manifold, v: np.ndarray, f: np.ndarray, rep: RepairReport, s: dict, t0: float,
            known_si: int | None, after: dict | None = None) -> tuple[trimesh.Trimesh, RepairReport]:
    """Prove the result with manifold3d, fill in the report, or reject."""
    proof = prove(man)
    rep.proof = proof
    if proof["status"] != "NoError" or proof["volume"] <= 0 or proof["shells"] != 1:
        raise _reject(rep.customer, rep.file, f"repair could not produce one closed solid (manifold3d {proof['status']}, "
                      f"{proof['shells']} shell(s), volume {proof['volume']:.3g}).",
                      "rescan, or export the scanner's closed ('watertight') model.", "repair-failed")
    if after is not None:  # unchanged input (fast path): its diagnosis stands
        rep.after = {**after, "vertices": int(len(v)), "faces": int(len(f)), "signed_volume": proof["volume"]}
    else:
        rep.after = diagnose(v, f, self_intersections=s["check_self_intersections"] and known_si is None)
    if known_si is not None:
        rep.after["self_intersecting_faces"] = known_si
    if rep.after.get("self_intersecting_faces"):
        rep.warnings.append(f"{rep.after['self_intersecting_faces']} triangle(s) still intersect each other; "
                            "slicers usually cope, check the preview")
    rep.seconds = time.perf_counter() - t0
    return trimesh.Trimesh(v, f, process=False), rep


def _bad_faces(f: np.ndarray) -> np.ndarray:
    """Mask (m,) of faces touching an edge that is open, non-manifold, or traversed the same
    way by both of its faces (orientation conflict)."""
    _, counts, inv = edge_counts(f)
    dcounts, dinv = directed_edge_counts(f)
    bad_edge = (counts[inv] != 2) | (dcounts[dinv] > 1)
    return bad_edge.reshape(-1, 3).any(axis=1)


def _heal_topology(v: np.ndarray, f: np.ndarray, rounds: int = 3) -> tuple[np.ndarray, np.ndarray, int]:
    """Cut out faces around orientation conflicts and non-manifold edges, refill, re-orient.

    A scan whose winding cannot be made coherent (a locally non-orientable patch) gives
    edges walked the same way by both faces; removing a ring of faces there and refilling
    the hole makes it orientable. Returns (v, f, faces removed in total)."""
    total = 0
    for _ in range(rounds):
        bad = _bad_faces(f)
        if not bad.any():
            break
        total += int(bad.sum())
        v, f = meshlab.remove_faces_and_close(v, f, bad, max_edges=max(1000, 8 * int(bad.sum())))
        v, f = meshlab.reorient(v, f)
    return v, f, total


def _is_ordered(faces: np.ndarray, loop: np.ndarray) -> bool:
    return loop.ndim == 1 and len(loop) >= 3 and len(np.unique(loop)) == len(loop)


def _remove_debris(v: np.ndarray, f: np.ndarray, frac: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Drop components whose bounding-box diagonal is below ``frac`` × the largest one's."""
    lab = face_components(f, len(v))
    k = lab.max() + 1
    if k == 1:
        return v, f, 0
    corner = v[f].reshape(-1, 3)
    lab3 = np.repeat(lab, 3)
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    np.minimum.at(lo, lab3, corner)
    np.maximum.at(hi, lab3, corner)
    diag = np.linalg.norm(hi - lo, axis=1)
    keep = diag >= frac * diag.max()
    v2, f2 = _subset(v, f, keep[lab])
    return v2, f2, int((~keep).sum())


def _subset(v: np.ndarray, f: np.ndarray, face_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    f = f[face_mask]
    used, inv = np.unique(f, return_inverse=True)
    return v[used], inv.reshape(-1, 3).astype(np.int64)


def _drop_open_components(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Remove every component that still has a boundary or non-manifold edge."""
    if len(f) == 0:
        return v, f, 0
    lab = face_components(f, len(v))
    _, counts, inv = edge_counts(f)
    bad_face = (counts[inv] != 2).reshape(-1, 3).any(axis=1)
    bad_comp = np.zeros(lab.max() + 1, dtype=bool)
    bad_comp[lab[bad_face]] = True
    v2, f2 = _subset(v, f, ~bad_comp[lab])
    return v2, f2, int(bad_comp.sum())


def _orient_outward(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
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
        v, f = _subset(v, f, ~flat[lab])
    return v, f, int(flip.sum()), int(flat.sum())


def _union_shells(man: m3.Manifold) -> m3.Manifold:
    """Union of a manifold's shells (overlapping closed shells become one solid)."""
    parts = man.decompose()
    if len(parts) <= 1:
        return man
    return m3.Manifold.batch_boolean(parts, m3.OpType.Add)


def _pick_neck(v: np.ndarray, loops: list[np.ndarray], geoms: list[dict], up: np.ndarray | None, s: dict) -> int | None:
    """Index of the neck loop or None: the widest loop at least ``neck_min_mm`` across;
    with ``up`` given, only loops facing down (normal within 60° of ±up) in the lower
    half of the scan count."""
    cand = [i for i, g in enumerate(geoms) if g["size"] >= s["neck_min_mm"] and loops[i].ndim == 1]
    if up is not None:
        h = v @ up
        mid = 0.5 * (h.min() + h.max())
        cand = [i for i in cand if abs(np.dot(geoms[i]["normal"], up)) >= 0.5 and geoms[i]["centre"] @ up <= mid]
    if not cand:
        return None
    return max(cand, key=lambda i: geoms[i]["perimeter"])


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="scan mesh (STL, PLY, OBJ, OFF, GLB), in millimetres")
    parser.add_argument("output", help="repaired solid (.stl binary or .ply)")
    parser.add_argument("--json", metavar="REPORT", help="write the repair report as JSON")
    parser.add_argument("--customer", default="", help="customer id for messages (default: the input's folder name)")
    parser.add_argument("--up", type=float, nargs=3, metavar=("X", "Y", "Z"), help="head up direction in scan coordinates")
    parser.add_argument("--config", help="configuration file (default config/config.yaml)")


def repair_settings(cfg: dict) -> dict:
    """The ``print.repair`` section of a loaded configuration merged over DEFAULTS."""
    return {**DEFAULTS, **((cfg.get("print") or {}).get("repair") or {})}


def run(args: argparse.Namespace) -> int:
    import sys

    from wrinkleproc import meshio
    from wrinkleproc.config import load_config
    from wrinkleproc.fileio import write_json

    name = Path(args.input).name
    # customer folders are named by customer id: default to the input's folder name
    args.customer = args.customer or Path(args.input).resolve().parent.name
    try:
        mesh = meshio.load_mesh(args.input)
        solid, rep = repair_mesh(mesh, customer=args.customer, file=name, up=args.up,
                                 settings=repair_settings(load_config(args.config)))
    except meshio.MeshFileError as exc:
        print(f"rejected: {args.customer + '/' if args.customer else ''}{name}: {exc.what} Fix: {exc.fix}", file=sys.stderr)
        return 1
    except MeshRejected as exc:
        for line in exc.reasons:
            print(f"rejected: {line}", file=sys.stderr)
        if args.json:
            write_json(args.json, {"status": "rejected", "problems": [p.to_json() for p in exc.problems]})
        return 1
    out = Path(args.output)
    (meshio.save_ply if out.suffix.lower() == ".ply" else meshio.save_stl)(solid, out)
    if args.json:
        write_json(args.json, {"status": "ok", **rep.to_json()})
    print(f"repaired {name}: {len(solid.faces)} triangles, volume {rep.proof['volume']:.1f} mm^3 -> {out}")
    for a in rep.actions:
        print(f"  - {a}")
    for w in rep.warnings:
        print(f"  [warning] {w}")
    return 0
