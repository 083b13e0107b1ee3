"""Benchmark: the three print-preparation stages on a real head at ~1M triangles (issue 12).

Usage: python benchmarks/bench_printprep.py [--size 1000000] [--repeat 3] [--printer sandstone_color]

The head (../shared/data/meshes/hrtf_head.ply, 65,736 triangles, a real closed head with
ears) is subdivided 1:4 to ~1.05M triangles, repaired (fast path) and prepared as the
pipeline does at the default order (100 mm, flat base):

* thicken -- the base cut ahead of layout (``layout.cut_flat_base``), then thin walls (the ears on
  sandstone) grown (``thicken.thicken``: its own time is printed too);
* relief  -- the gains of nine wrinkles (forehead, crow's feet, nasolabial-like lines laid
  on the face side of the head), with the wall limit measured by rays;
* decimate -- after carving those wrinkles and the layout (not timed here: carving has
  its own benchmark), the final mesh brought under the profile's 1M-triangle limit with
  the wrinkle regions locked, and the Hausdorff distance measured.

Prints, per stage, the median wall time, the median CPU time of this process and the peak
resident memory above the stage's start (sampled every 5 ms), and the load average: the
machine is shared, so wall times vary with the other jobs; CPU time is the steadier
figure.  Target (issue 12): each stage under 3 s on a 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_print import PeakRSS, head_at  # noqa: E402

from wrinkleproc import decimate, layout, relief, repair, thicken  # noqa: E402
from wrinkleproc.carving import Wrinkle3D, carve_mesh  # noqa: E402
from wrinkleproc.config import load_printers  # noqa: E402


def wrinkles_on(mesh: trimesh.Trimesh, up: np.ndarray) -> list[Wrinkle3D]:
    """Nine lines on the side of the head that faces -y (drawn as straight segments, moved
    onto the surface by rays along +y): 3 forehead lines, 4 crow's feet, 2 folds."""
    v = np.asarray(mesh.vertices)
    lo, hi = v.min(axis=0), v.max(axis=0)
    c = 0.5 * (lo + hi)
    H = hi[2] - lo[2]
    spec = [  # (x0, z0, x1, z1) as fractions of the width / height around the centre, depth, width
        (-0.25, 0.28, 0.25, 0.28, 0.5, 1.4), (-0.22, 0.24, 0.22, 0.24, 0.4, 1.2), (-0.18, 0.20, 0.18, 0.20, 0.3, 1.0),
        (0.30, 0.12, 0.38, 0.15, 0.35, 0.9), (0.30, 0.09, 0.38, 0.08, 0.35, 0.9),
        (-0.30, 0.12, -0.38, 0.15, 0.35, 0.9), (-0.30, 0.09, -0.38, 0.08, 0.35, 0.9),
        (0.10, -0.02, 0.17, -0.14, 0.8, 2.4), (-0.10, -0.02, -0.17, -0.14, 0.8, 2.4)]
    W = hi[0] - lo[0]
    out = []
    for i, (x0, z0, x1, z1, d, w) in enumerate(spec):
        t = np.linspace(0, 1, 40)[:, None]
        xz = np.column_stack([c[0] + W * (x0 + (x1 - x0) * t[:, 0]), c[2] + H * (z0 + (z1 - z0) * t[:, 0])])
        origins = np.column_stack([xz[:, 0], np.full(len(xz), lo[1] - 10), xz[:, 1]])
        locs, ridx, _ = mesh.ray.intersects_location(origins, np.tile([0.0, 1.0, 0.0], (len(xz), 1)), multiple_hits=False)
        if len(ridx) < 10:
            continue
        pts = locs[np.argsort(ridx)]
        out.append(Wrinkle3D(f"w{i}", pts, depth_mm=d, width_mm=w))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--printer", default="sandstone_color")
    ap.add_argument("--mesh", type=Path, default=REPO.parent / "shared" / "data" / "meshes" / "hrtf_head.ply")
    args = ap.parse_args()
    if not args.mesh.exists():
        print(f"needs {args.mesh}", file=sys.stderr)
        return 2
    prof = load_printers()[args.printer]
    up = np.array([0.0, 0.0, 1.0])
    head = head_at(args.size, args.mesh)
    solid, _ = repair.repair_mesh(head, up=up)
    order = {"height_mm": 100.0, "scale": None, "base": "flat"}
    rows: dict[str, list] = {k: [] for k in ("thicken", "relief", "decimate")}
    info: dict[str, object] = {}
    for _ in range(args.repeat):
        with PeakRSS() as pk:
            t, c = time.perf_counter(), time.process_time()
            thick, tres = thicken.for_order(solid, order, prof, {}, up)
            rows["thicken"].append((time.perf_counter() - t, time.process_time() - c, pk))
        ws = wrinkles_on(thick, up)
        with PeakRSS() as pk:
            t, c = time.perf_counter(), time.process_time()
            rres = relief.for_order(thick, ws, order, prof, {}, up)
            rows["relief"].append((time.perf_counter() - t, time.process_time() - c, pk))
        if "carved" not in info:  # carve + layout once (not a stage of this benchmark)
            carved, cres = carve_mesh(thick, rres.apply(ws), floor_mm=0.02)
            printed, lay = layout.layout_for_print(carved, height_mm=100.0, base="flat", profile=prof, up=up)
            info.update(carved=len(carved.faces), printed=printed, lay=lay)
        with PeakRSS() as pk:
            t, c = time.perf_counter(), time.process_time()
            dec, dres = decimate.for_print(info["printed"], rres.apply(ws), info["lay"], prof, {})
            rows["decimate"].append((time.perf_counter() - t, time.process_time() - c, pk))
    print(f"# head: {len(head.faces):,} triangles; load average {os.getloadavg()[0]:.1f} (shared machine)")
    print(f"# thicken: {tres.regions} region(s), {tres.thin_area_mm2:.0f} mm² thin before, +{tres.added_volume_mm3:.0f} mm³,"
          f" {tres.triangles_in:,} -> {tres.triangles_out:,} triangles, {tres.rays:,} rays, {tres.seconds:.2f} s in"
          f" thicken.thicken (the rest of the stage is layout's base cut and scale); {'; '.join(tres.notes)}")
    lo, hi = rres.gain_range()
    print(f"# relief: {len(rres.wrinkles)} wrinkles, gains x{lo:.2f}-{hi:.2f}")
    print(f"# carved {info['carved']:,} -> printed {len(info['printed'].faces):,} -> decimated {dres.triangles_out:,} "
          f"(budget {dres.budget:,}), Hausdorff {dres.hausdorff_mm:.4f} mm (held below the layer, {dres.resolution_mm} mm; the simplifier given {dres.max_deviation_mm} mm), "
          f"{dres.protected_faces:,} faces locked; {'; '.join(dres.notes)}")
    print(f"{'stage':>10} {'median s':>9} {'cpu s':>7} {'peak MB':>8}")
    for k, r in rows.items():
        print(f"{k:>10} {statistics.median(x[0] for x in r):>9.2f} {statistics.median(x[1] for x in r):>7.2f} "
              f"{max(x[2].peak_mb for x in r):>8.0f}")
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
