"""The repair passes in order (:func:`repair_mesh`), each in its own module."""

from __future__ import annotations

import time

import manifold3d as m3
import numpy as np
import trimesh

from wrinkleproc import meshlab
from wrinkleproc.budget import alongside
from wrinkleproc.meshops import (boundary_loops, directed_edge_counts, edge_counts, from_manifold, prove, submesh,
                                 surface_area, to_manifold, unique_ints, unit_vector)
from wrinkleproc.repair import close, fix
from wrinkleproc.repair.compare import Kept, compare_to_input
from wrinkleproc.repair.diagnose import diagnose, self_intersecting_faces
from wrinkleproc.repair.relief_back import back_plane, close_back, facing, skirt
from wrinkleproc.repair.result import UNCHANGED, RepairReport, reject, settings_with
from wrinkleproc.repair.units import robust_extent


def repair_mesh(
    mesh: trimesh.Trimesh,
    *,
    customer: str = "",
    file: str = "scan",
    up: np.ndarray | None = None,
    forward: np.ndarray | None = None,
    relief_back: bool = False,
    relief_depth_mm: float | None = None,
    settings: dict | None = None,
) -> tuple[trimesh.Trimesh, RepairReport]:
    """Repair a scan (mm) into one closed, outward-oriented solid with a flat base at the neck.

    mesh : the scan, vertices welded by position (see :func:`wrinkleproc.meshio.load_mesh`)
    up   : optional (3,) unit vector of the head's up direction in scan coordinates; without
           it the neck is the largest boundary loop and "up" points from it into the body.
    relief_back : print a relief (``base: relief``): a face-only scan is closed behind its
           rim by straight walls and a flat back perpendicular to ``forward`` (the direction
           the face looks; without it, the rim's normal towards the face); False: a
           face-only scan is refused.  (Not the wrinkle gain, :mod:`wrinkleproc.relief`.)
    relief_depth_mm : the back this far behind the frontmost point (cutting what lies
           behind); None: ``relief_depth_mm`` of the settings, and when that is None too,
           just behind the rim (:func:`back_plane`).
    Returns (solid as ``trimesh.Trimesh(process=False)``, :class:`RepairReport`).
    The result is compared with the input (:func:`compare_to_input`): a result keeping less
    than the configured shares of the input's surface, points or size is refused
    (``lost-surface``), never returned.
    Raises :class:`MeshRejected` naming what is wrong in shop language.
    """
    t0 = time.perf_counter()
    s = settings_with(settings)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) == 0 or len(v) < 3:
        raise reject(customer, file, "the scan holds no surface (no triangles).", "rescan or re-export the scan.", "empty-mesh")
    if not np.isfinite(v).all():
        raise reject(customer, file, "the scan has vertices with invalid (NaN/infinite) coordinates.",
                     "re-export the scan from the scanner software.", "bad-coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise reject(customer, file, "the scan's triangles refer to points that do not exist.",
                     "re-export the scan from the scanner software.", "bad-coordinates")
    used = v[unique_ints(f)]
    extent = float(np.ptp(used, axis=0).max())
    if not extent > 0:
        raise reject(customer, file, "all points of the scan lie on one spot: it has no size.",
                     "re-export the scan from the scanner software.", "no-surface")
    body = robust_extent(used)  # stray far-away pieces are debris, removed below
    if body > s["max_extent"] or float(np.abs(used).max()) > 1e6 * s["max_extent"]:
        raise reject(customer, file, f"the scan is {body:.3g} units across (points up to {np.abs(used).max():.3g} "
                     "units from the origin): far beyond any scanned person in millimetres.",
                     "re-export the scan in millimetres (check the scanner software's unit and scale).", "bad-coordinates")
    try:
        depth = relief_depth_mm if relief_depth_mm is not None else s["relief_depth_mm"]
        solid, rep, keep_side = _repair(v, f, customer, file, up, forward, relief_back, depth, s)
    except meshlab.MeshLabError as exc:
        raise reject(customer, file, f"the scan's surface is too broken to repair: pymeshlab's {exc.filter} refused it "
                     f"({exc.reason}).", "rescan the person, or export the scanner's closed ('watertight') model.",
                     "repair-failed") from None
    if rep.actions == [UNCHANGED]:  # the input itself, proven: nothing can have been lost
        kept = Kept(1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0)
    else:
        kept = compare_to_input(v, f, solid.vertices, solid.faces, tol_frac=s["keep_tol_frac"], keep_side=keep_side)
    rep.kept = kept.to_json()
    short = kept.shortfalls(s)
    if short:
        hint = ""
        if extent < 50.0:
            hint = (f" The scan is only {extent:.3g} units across: if it is not in millimetres, give its units "
                    "(order.yaml `scan_units`, or `wrinkleproc repair --units`).")
        raise reject(customer, file, "repair would return only a fragment of the scan: the result keeps "
                     + "; ".join(short) + "." + hint,
                     "check the scan's units, or rescan the person as one closed surface.", "lost-surface")
    rep.seconds = time.perf_counter() - t0
    return solid, rep


def _crossings(v: np.ndarray, f: np.ndarray) -> int:
    """How many faces cross another (:func:`self_intersecting_faces`): a child's result."""
    return int(self_intersecting_faces(v, f).sum())


def _finish(man: m3.Manifold, v: np.ndarray, f: np.ndarray, rep: RepairReport, s: dict, t0: float,
            known_si: int | None, after: dict | None = None) -> tuple[trimesh.Trimesh, RepairReport]:
    """Prove the result with manifold3d, fill in the report, or reject."""
    proof = prove(man)
    rep.proof = proof
    if proof["status"] != "NoError" or proof["volume"] <= 0 or proof["shells"] != 1:
        raise reject(rep.customer, rep.file, f"repair could not produce one closed solid (manifold3d {proof['status']}, "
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


def _repair(v: np.ndarray, f: np.ndarray, customer: str, file: str, up, forward, relief_back: bool,
            relief_depth_mm: float | None, s: dict) -> tuple[trimesh.Trimesh, RepairReport, list]:
    """The repair passes; returns (solid, report, the planar cuts made on purpose)."""
    t0 = time.perf_counter()
    before = diagnose(v, f, self_intersections=False)
    topo_clean = (before["watertight"] and before["winding_consistent"] and before["shells"] == 1
                  and not before["duplicate_faces"] and not before["degenerate_faces"]
                  and (before["signed_volume"] or 0) > 0)
    man = None
    if topo_clean and not relief_back:  # only a clean solid can skip repair: its manifold3d solid is
        if s["check_self_intersections"]:  # built while a child process runs the crossing test
            # (manifold3d's constructor holds the GIL: a thread would wait; 1.6-1.9 s at 1.4M faces)
            with alongside("repair", customer, file, _crossings, v, f) as crossing:
                man = to_manifold(v, f)
                before["self_intersecting_faces"] = crossing.result()
        else:
            man = to_manifold(v, f)
    elif topo_clean and s["check_self_intersections"]:
        before["self_intersecting_faces"] = int(self_intersecting_faces(v, f).sum())
    rep = RepairReport(customer, file, before=before)
    b = rep.before
    keep_side: list = []
    if man is not None and not b["self_intersecting_faces"]:
        if man.status() == m3.Error.NoError and len(man.decompose()) == 1:
            rep.actions.append(UNCHANGED)
            v, f = from_manifold(man)
            return (*_finish(man, v, f, rep, s, t0, b["self_intersecting_faces"], after=dict(b)), keep_side)

    # 2. clean: dangling faces at non-manifold edges first (fins, faces spanning the scan),
    # then pymeshlab (duplicates, null faces, the remaining non-manifold edges and vertices)
    v, f, n_dangling = fix.drop_dangling_faces(v, f)
    if n_dangling:
        rep.actions.append(f"removed {n_dangling} stray triangle(s) hanging off non-manifold edges")
    nm = int((edge_counts(f)[1] > 2).sum()) if len(f) else 0
    v, f = meshlab.clean(v, f, non_manifold_edges=nm > 0, reorient=not b["winding_consistent"] or n_dangling > 0)
    rep.actions.append("cleaned (duplicates, null faces, non-manifold edges/vertices, coherent winding)")
    if len(f) == 0:
        raise reject(customer, file, "nothing is left of the scan after removing broken triangles.",
                     "rescan; the file holds no usable surface.", "no-surface")

    # 3. debris, and parts far from the person (they would stretch every uniform grid below:
    # pymeshlab's hole filling and self-intersection tests): open ones are stray data,
    # closed ones a second body
    v, f, n_debris = fix.remove_debris(v, f, s["debris_frac"])
    rep.debris_removed = n_debris
    if n_debris:
        rep.actions.append(f"removed {n_debris} small loose part(s) (debris)")
    extent = float(np.ptp(v, axis=0).max())
    if extent > s["max_extent"]:
        raise reject(customer, file, f"the scan is {extent:.3g} units across: it holds parts far away from the person "
                     "(stray data or a unit error in the export).",
                     "re-export the scan in millimetres and remove stray parts in the scanner software.",
                     "bad-coordinates")
    far, far_closed, keep = fix.far_parts(v, f)
    if far_closed is not None:
        raise reject(customer, file, f"the scan holds a second closed part {far_closed:.3g} units away from the "
                     "person (another object), not joined to it.",
                     "send a scan of one person as one piece: remove the other part in the scanner software.",
                     "separate-bodies")
    if far:
        v, f = submesh(v, f, keep)
        rep.actions.append(f"removed {far} open stray part(s) far away from the person")

    # 4. openings: neck, face-only rim (refused without a relief back), holes
    up_vec = None if up is None else unit_vector(up)
    op = close.openings(v, f, up_vec, relief_back, s, customer, file)
    neck = close.neck_of(v, op, up_vec)
    if neck is not None:
        up_vec = neck["up"]
    back = None
    if relief_back:
        e = v[f[:, [1, 2, 0]]] - v[f]
        scan_edge = float(np.quantile(np.linalg.norm(e, axis=2), 0.99))  # the scan's own (long) edge length
        fwd = facing(v, op.cycles, op.g, op.rim, forward, up_vec)
        back = back_plane(v, op.rim_loop, fwd, relief_depth_mm, s)
        if op.rim is not None:
            v, f = skirt(v, f, op.rim_loop, fwd, back["back_offset"])
            rep.actions.append(f"closed the face-only scan behind its rim ({op.g['size'][op.rim]:.0f} mm across)")
    v, f, fan_fallback = close.fill(v, f, op, neck, s)
    rep.holes_closed = len(op.holes)
    if op.holes:
        rep.actions.append(f"closed {len(op.holes)} small hole(s)")
    v, f, healed = fix.heal_topology(v, f)
    if healed:
        rep.actions.append(f"cut out and refilled {healed} triangle(s) around edges that could not be oriented")
    if boundary_loops(f):
        # an open part that cannot be closed: drop it if it is small, reject otherwise
        area_before = surface_area(v, f)
        v, f = meshlab.clean(v, f)
        v, f, _ = fix.drop_open_components(v, f)
        if len(f) == 0 or surface_area(v, f) < 0.5 * area_before:  # never hand back a fragment as the head
            raise reject(customer, file, "the scan's surface has openings that cannot be closed "
                         "(or it is a loose set of surfaces that do not enclose a volume).",
                         "rescan the person as one closed surface (or export the scanner's 'watertight' model).",
                         "not-closable")

    # 5. orientation: coherent winding (patches and caps included), then sign by signed volume
    dcounts, _ = directed_edge_counts(f)
    if (dcounts > 1).any():  # caps and patches disagree with their neighbours
        v, f = meshlab.reorient(v, f)
    v, f, flipped, _ = fix.orient_outward(v, f)
    rep.shells_flipped = flipped
    if flipped:
        rep.actions.append(f"turned {flipped} inside-out shell(s) outward (signed volume)")
    if len(f) == 0:
        raise reject(customer, file, "the scan's surfaces enclose no volume (flat or paper-thin parts only).",
                     "rescan the person as one closed surface.", "no-volume")

    # 6. manifold3d: union of shells, flat base at the neck, flat back of a relief
    man = to_manifold(v, f)
    if man.status() != m3.Error.NoError:
        raise reject(customer, file, f"the scan could not be made into a closed surface (manifold3d: {man.status().name}).",
                     "rescan, or export the scanner's closed ('watertight') model.", "not-manifold")
    man = fix.union_shells(man)
    if neck is not None:
        margin = min(s["base_margin_mm"], 0.02 * float(np.ptp(v @ neck["up"])))
        offset = neck["rim_top"] + margin
        man = man.trim_by_plane(tuple(map(float, neck["up"])), float(offset))
        neck["base_offset"] = float(offset)
        keep_side.append((neck["up"], float(offset)))
        rep.actions.append(f"capped the neck ({neck['diameter']:.1f} mm across) and cut a flat base {margin:.2f} mm above its rim")
        rep.neck = neck
    if back is not None:
        man = close_back(man, back, s, scan_edge)
        keep_side.append((back["normal"], back["back_offset"] + back["plate_mm"]))
        rep.actions.append(f"cut a flat back {back['depth_mm']:.0f} mm behind the frontmost point, on a "
                           f"{back['plate_mm']:.1f} mm plate (relief)")
        rep.relief_back = back
    v, f = from_manifold(man)

    # 7. self-intersections (within a shell; unions between shells removed the others)
    last_si = None
    if (s["check_self_intersections"] and b["self_intersecting_faces"] == 0 and not fan_fallback and not healed
            and back is None):
        # nothing crossed before; pymeshlab's hole patches refuse self-intersection, the neck
        # fan is cut away with the trim, and manifold3d's booleans create no crossings
        last_si = 0
    elif s["check_self_intersections"]:
        man, v, f, removed, last_si = fix.remove_self_intersections(man, v, f, s)
        rep.self_intersections_removed = removed
        if removed:
            rep.actions.append(f"cut out and refilled {removed} self-intersecting triangle(s)")

    # 8. keep one body, prove
    parts = man.decompose() if man.status() == m3.Error.NoError else []
    if len(parts) > 1:
        vols = np.array([p.volume() for p in parts])
        main = int(np.argmax(vols))
        significant = vols >= s["min_shell_volume_frac"] * vols[main] * 10
        if significant.sum() > 1:
            raise reject(
                customer, file,
                f"the scan consists of {int(significant.sum())} separate bodies (not joined into one solid).",
                "send a scan of one person as one piece, or join the parts in the scanner software.",
                "separate-bodies",
            )
        rep.actions.append(f"dropped {len(parts) - 1} tiny separate piece(s)")
        man = parts[main]
        v, f = from_manifold(man)
        last_si = None
    return (*_finish(man, v, f, rep, s, t0, last_si), keep_side)
