"""Wrinkle carving (method.md §3-§5): influence region, adaptive subdivision, displacement.

Core (pure functions on arrays):

* :func:`carve` ``(vertices (n,3) float64, faces (m,3) int64, wrinkles) -> CarveResult``
* :func:`carve_mesh` ``(trimesh.Trimesh, wrinkles, **kw) -> (trimesh.Trimesh, CarveResult)``

One module per step, in the order data flows:

==============  ============================================================================
``strokes``     :class:`Wrinkle3D`, :func:`load_strokes3d` (strokes3d.json, defaults from config)
``line``        :class:`WrinkleLine`: one wrinkle's polyline, shape functions, local target
``refine``      the immutable :class:`Cells` record and the mark / refine passes
``emit``        the border closure case table (cells -> triangles)
``carve``       work set, the passes in order, displacement, statistics
``result``      :class:`CarveResult`, :class:`WrinkleStats`
``cli``         ``wrinkleproc carve``
==============  ============================================================================

How it works (details and the reasons in docs/carving.md):

1. **Local work mesh.**  Only original faces that the influence regions can touch
   (plus two rings of neighbours) are copied into a work set of *cells*; the rest of the
   mesh is never looked at again, so the work scales with the wrinkles' share of the
   surface.  The work set's outer edges are frozen (never split); if the refinement ever
   needs to split one, the work set grows and the refinement restarts.
2. **Refinement (paper §2.2.4).**  A cell (triangle or quad) with an emitted edge (its
   sides, a quad's shorter diagonal) longer than the local target h(P) at that edge is
   split the paper's way: a triangle into 3 quads through its centroid and edge
   midpoints, a quad into 4 quads.  h is ``carving.target`` (default ``graded``:
   sqrt(W(l') w0)/k for |u| = 2l/W <= 2, growing outside while the sampling error stays
   below the core's; ``width``: W(l')/k; ``error``: sqrt(W w0)/k), never below the floor.
   Between passes the mesh may hold hanging midpoints; the closure keeps it 1-irregular
   (a cell next to a split half-edge of its own edge is split too; a triangle with >= 2
   or a quad with >= 3 split edges is split for quality) and only visits cells sharing a
   vertex with a newly split edge.  Repeated until no cell is marked.
3. **Border closure (case table, emitted as triangles).**  A cell with no hanging
   midpoint is emitted as itself (quad: two triangles over its shorter diagonal); with one,
   as a fan from that midpoint (the paper's transition split ABC + E on BC -> ABE, AEC);
   with two or more, as a fan around its centroid.  Every case is crack-free.
4. **Displacement (§5).**  Every vertex inside a region moves by S along the smooth
   normal of the original surface (area-weighted at original vertices, averaged for new
   vertices).  Overlapping wrinkles combine as ``min_i min(S_i, 0) + max_i max(S_i, 0)``:
   the deepest furrow and the highest bulge win, and a furrow cuts into another
   wrinkle's bulge; both terms are continuous, so crossings have neither spikes (no
   double depth) nor steps.
"""


from wrinkleproc.carving.carve import carve, carve_mesh
from wrinkleproc.carving.cli import add_arguments, run
from wrinkleproc.carving.line import DEFAULT_TARGET, TARGETS, WrinkleLine
from wrinkleproc.carving.result import CarveResult, WrinkleStats
from wrinkleproc.carving.strokes import DEFAULTS, Wrinkle3D, load_strokes3d
from wrinkleproc.meshops import vertex_normals

__all__ = ["CarveResult", "DEFAULTS", "DEFAULT_TARGET", "TARGETS", "Wrinkle3D", "WrinkleLine", "WrinkleStats",
           "add_arguments", "carve", "carve_mesh", "load_strokes3d", "run", "vertex_normals"]
