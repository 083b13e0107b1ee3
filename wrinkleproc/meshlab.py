"""Every pymeshlab call of wrinkleproc, in one place.

pymeshlab renames filters between releases, so the version is pinned
(``PYMESHLAB_VERSION``) and every filter name used appears only in this module.
Functions take and return plain arrays: vertices (n, 3) float64, faces (m, 3) int64.

Preconditions: every function accepts any triangle array (duplicates, degenerate and
non-manifold faces included) and establishes what its filters need itself —
``meshing_close_holes`` needs manifold edges, so :func:`close_holes` and
:func:`remove_faces_and_close` repair non-manifold edges first in the same mesh set.  A
filter that still refuses raises :class:`MeshLabError` naming the filter and its reason
(never ``pymeshlab.PyMeshLabException``), which repair turns into a refusal the operator
can act on.  Cost: ``compute_selection_by_self_intersections_per_face`` and the
self-intersection test of ``meshing_close_holes`` use a uniform grid over the bounding
box, quadratic when a few far-away or huge faces stretch it (wrinkleproc.repair guards
the first; repair removes such faces before closing holes).
"""

from __future__ import annotations

import numpy as np
import pymeshlab

PYMESHLAB_VERSION = "2025.7.post1"


class MeshLabError(RuntimeError):
    """A pymeshlab filter refused the mesh: ``filter`` is its name, ``reason`` its message."""

    def __init__(self, filter_name: str, reason: str):
        self.filter = filter_name
        self.reason = " ".join(str(reason).split())
        super().__init__(f"pymeshlab {filter_name}: {self.reason}")


def _apply(ms: pymeshlab.MeshSet, name: str, **kw):
    """``ms.<name>(**kw)`` with pymeshlab's exception turned into :class:`MeshLabError`."""
    try:
        return getattr(ms, name)(**kw)
    except pymeshlab.PyMeshLabException as exc:
        raise MeshLabError(name, str(exc).replace("Failed to apply filter: " + name, "")) from None


def _meshset(vertices: np.ndarray, faces: np.ndarray) -> pymeshlab.MeshSet:
    ms = pymeshlab.MeshSet()
    ms.add_mesh(
        pymeshlab.Mesh(
            vertex_matrix=np.ascontiguousarray(vertices, dtype=np.float64),
            face_matrix=np.ascontiguousarray(faces, dtype=np.int32),
        )
    )
    return ms


def _arrays(ms: pymeshlab.MeshSet) -> tuple[np.ndarray, np.ndarray]:
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix(), dtype=np.float64), np.asarray(m.face_matrix(), dtype=np.int64)


def clean(vertices: np.ndarray, faces: np.ndarray, *, non_manifold_edges: bool = True,
          reorient: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Remove duplicate vertices and faces, null faces, repair non-manifold edges (by
    removing faces) then vertices (by splitting), drop unreferenced vertices and orient
    faces coherently per component.

    ``non_manifold_edges`` / ``reorient`` = False skip those filters when the caller's
    diagnosis shows there is nothing to do (they dominate the cost on clean scans).
    Orientation is only made *consistent*; whether a component is inside-out is decided by
    the caller from its signed volume (``re_orient`` once left a whole mesh inside-out).
    Returns (vertices (n', 3), faces (m', 3)).
    """
    if len(faces) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    ms = _meshset(vertices, faces)
    _apply(ms, "meshing_remove_duplicate_vertices")
    _apply(ms, "meshing_remove_duplicate_faces")
    _apply(ms, "meshing_remove_null_faces")
    _apply(ms, "meshing_remove_unreferenced_vertices")
    # Non-manifold edges: method 0 removes the smallest faces until the edge is manifold.
    if non_manifold_edges:
        _apply(ms, "meshing_repair_non_manifold_edges", method=0)
    _apply(ms, "meshing_repair_non_manifold_vertices", vertdispratio=0.0)
    _apply(ms, "meshing_remove_unreferenced_vertices")
    if reorient and ms.current_mesh().face_number() > 0:
        _apply(ms, "meshing_re_orient_faces_coherently")
    return _arrays(ms)


def reorient(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Make face winding coherent per component (the inside-out sign is left to the caller)."""
    if len(faces) == 0:
        return vertices, faces
    ms = _meshset(vertices, faces)
    _apply(ms, "meshing_re_orient_faces_coherently")
    return _arrays(ms)


def close_holes(vertices: np.ndarray, faces: np.ndarray, max_edges: int) -> tuple[np.ndarray, np.ndarray]:
    """Close every hole bounded by at most ``max_edges`` boundary edges.

    pymeshlab counts edges, not millimetres: the caller chooses ``max_edges`` from the
    loops it wants closed. Patches that would self-intersect are refused by pymeshlab
    (those holes stay open; the caller re-checks). Returns (vertices, faces).
    """
    ms = _meshset(vertices, faces)
    _close_holes(ms, max_edges)
    return _arrays(ms)


def _close_holes(ms: pymeshlab.MeshSet, max_edges: int) -> None:
    """``meshing_close_holes`` with its precondition established: it refuses meshes with
    non-manifold edges ("filter requires edge manifoldness"), so those are repaired first
    (faces removed) and non-manifold vertices split."""
    _apply(ms, "meshing_remove_duplicate_faces")
    _apply(ms, "meshing_remove_null_faces")
    _apply(ms, "meshing_repair_non_manifold_edges", method=0)
    _apply(ms, "meshing_repair_non_manifold_vertices", vertdispratio=0.0)
    _apply(ms, "meshing_remove_unreferenced_vertices")
    if ms.current_mesh().face_number() == 0:
        return
    _apply(ms, "meshing_close_holes", maxholesize=int(max_edges), selfintersection=True, refinehole=False)


def remove_faces_and_close(
    vertices: np.ndarray, faces: np.ndarray, remove: np.ndarray, max_edges: int, dilate: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Delete the faces flagged in ``remove`` (m,) bool (grown by ``dilate`` rings), clean
    the result and close the holes left behind (up to ``max_edges`` edges each).

    Used to cut self-intersecting patches out of a closed shell and refill them.
    """
    ms = _meshset(vertices, faces)
    m = ms.current_mesh()
    sel = np.asarray(remove, dtype=bool)
    if not sel.any():
        return _arrays(ms)
    # pymeshlab has no setter for selection arrays in every release: use a face quality
    # scalar and select by it.
    _apply(ms, "set_selection_none")
    q = sel.astype(np.float64)
    m_new = pymeshlab.Mesh(
        vertex_matrix=m.vertex_matrix(), face_matrix=m.face_matrix(), f_scalar_array=q
    )
    ms = pymeshlab.MeshSet()
    ms.add_mesh(m_new)
    _apply(ms, "compute_selection_by_condition_per_face", condselect="fq > 0.5")
    for _ in range(int(dilate)):
        _apply(ms, "apply_selection_dilatation")
    _apply(ms, "meshing_remove_selected_faces")
    _apply(ms, "meshing_remove_unreferenced_vertices")
    _close_holes(ms, max_edges)
    return _arrays(ms)


def hausdorff(v_sampled: np.ndarray, f_sampled: np.ndarray, v_target: np.ndarray, f_target: np.ndarray) -> dict:
    """One-sided Hausdorff distance from a surface (sampled at its vertices and on its faces)
    to another: {max, mean, RMS, n_samples} (pymeshlab ``get_hausdorff_distance``)."""
    if len(f_sampled) == 0 or len(f_target) == 0:
        return {"max": 0.0, "mean": 0.0, "RMS": 0.0, "n_samples": 0}
    ms = _meshset(*_compact(v_sampled, f_sampled))
    ms.add_mesh(pymeshlab.Mesh(*[np.ascontiguousarray(a) for a in _compact(v_target, f_target, np.int32)]))
    r = ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, samplevert=True, sampleface=True,
                                  samplenum=int(2 * len(f_sampled)), maxdist=pymeshlab.PercentageValue(100))
    return {"max": float(r["max"]), "mean": float(r["mean"]), "RMS": float(r["RMS"]), "n_samples": int(r["n_samples"])}


def _compact(vertices: np.ndarray, faces: np.ndarray, dtype=np.int64) -> tuple[np.ndarray, np.ndarray]:
    """The vertices a face subset uses, re-indexed."""
    used, inv = np.unique(np.asarray(faces), return_inverse=True)
    return np.asarray(vertices, dtype=np.float64)[used], inv.reshape(-1, 3).astype(dtype)
