"""Repair: turn a scan into one closed, outward-oriented solid with a flat base at the neck
(or, with ``base: relief``, a flat back behind a face-only scan).

Core (pure functions on arrays, millimetres):

* :func:`repair_mesh` ``(trimesh.Trimesh, **kw) -> (trimesh.Trimesh, RepairReport)``,
  raises :class:`~wrinkleproc.errors.MeshRejected` naming what is wrong in shop language.

One module per pass, in the order data flows, one home per rule:

===============  ===========================================================================
``diagnose``     what is wrong (report numbers); the exact self-intersection test
``fix``          cleaning passes: stray faces at non-manifold edges, debris, far parts,
                 orientation conflicts, open leftovers, inside-out shells, shell union,
                 self-intersection cut-and-refill
``close``        openings: neck, face-only rim, holes (refusals ``face-only``, ``large-holes``)
``relief_back``  ``base: relief``: walls and a flat back closing a face-only scan (not the
                 wrinkle *gain* of :mod:`wrinkleproc.relief`)
``compare``      never less than given: the result against its input (``lost-surface``)
``units``        is the size a head's in the given units
``result``       :class:`RepairReport`, settings (``print.repair``), refusals
``stage``        :func:`repair_mesh`: the passes in order, the proof
``cli``          ``wrinkleproc repair`` (exit 0 repaired, 2 refused, 1 internal error)
===============  ===========================================================================

Order of the passes (:mod:`wrinkleproc.repair.stage`):

1. diagnose the input (boundary loops, non-manifold edges, shells, orientation); a clean,
   proven solid is returned unchanged (fast path);
2. clean: stray faces at non-manifold edges, then pymeshlab (duplicates, null faces,
   non-manifold edges and vertices, coherent orientation);
3. remove debris and open parts far from the person (they stretch every uniform grid);
4. openings: the neck (the largest boundary loop, or the lowest large loop along ``up``),
   a face-only rim (refused unless ``base: relief``), every other hole up to
   ``hole_max_mm`` closed; larger holes reject the scan;
5. cap the neck with a fan and orient every shell outward by its signed volume
   (pymeshlab's re-orientation can leave a mesh inside-out; manifold3d accepts inside-out
   meshes with negative volume, so the sign is checked here);
6. manifold3d: union overlapping shells, trim the capped neck flat with ``trim_by_plane``
   just above the rim; a relief's flat back;
7. cut out and refill self-intersecting patches (manifold3d does not test for them);
8. prove the result (manifold3d NoError, positive volume, one shell) and compare it with
   the input: a fragment is refused, never returned.

Repair runs BEFORE carving in the pipeline: carving keeps a closed mesh closed, so the
wrinkles are never exposed to hole filling or cleaning. Running repair after carving is
also safe (a test proves the groove survives): a carved closed solid passes through
cleaning untouched.
"""

from wrinkleproc.meshops import prove
from wrinkleproc.repair.cli import add_arguments, run
from wrinkleproc.repair.close import face_only_rim, fan_caps
from wrinkleproc.repair.compare import Kept, compare_to_input
from wrinkleproc.repair.diagnose import diagnose, self_intersecting_faces, self_intersecting_faces_near
from wrinkleproc.repair.result import RepairReport, repair_settings
from wrinkleproc.repair.stage import repair_mesh
from wrinkleproc.repair.units import HEAD_SIZE_MM, UNITS_MM, size_problem

__all__ = ["HEAD_SIZE_MM", "UNITS_MM", "Kept", "RepairReport", "add_arguments", "compare_to_input", "diagnose",
           "face_only_rim", "fan_caps", "prove", "repair_mesh", "repair_settings", "run", "self_intersecting_faces",
           "self_intersecting_faces_near",
           "size_problem"]
