"""Carving benchmark: local adaptive refinement vs refining the whole mesh (issue 9).

    python benchmarks/bench_carving.py [--sizes 250000 1000000] [--repeat 3] [--k 8]
                                       [--floor-mm 0.02] [--target graded|width|error]

Real head (../shared/data/meshes/hrtf_head.ply, mm, 65,736 triangles) refined uniformly
(midpoint 1->4, trimesh.remesh.subdivide) to 263k and 1.05M triangles; 10 wrinkles of
realistic size (width 1-2 mm, depth 0.2-0.6 mm, 11-73 mm long: glabella lines ~11 mm, crow's
feet ~21 mm, cheek folds ~37 mm, forehead lines 40-73 mm; the run prints the measured lengths)
on forehead, glabella, crow's feet, cheeks.  For each size: median wall time of ``carve``
(arrays in memory, no file I/O), peak memory of one run (tracemalloc: Python/numpy
allocations), the peak RSS of a fresh process that builds the refined mesh and carves it
once, beside that of one that only builds the mesh (each size in its own process; VmHWM, which
starts afresh at exec, unlike wait4's ru_maxrss, which keeps the benchmark's own peak from
before the exec), triangles added, and the triangles a global
refinement to the same edge length
(the finest core target, min w0 / k) would add: counted exactly for trimesh's
``subdivide_to_size`` rule (each face split 1->4 until its longest edge is <= the target,
so a face with longest edge e becomes 4^ceil(log2(e / h)) faces) without building it (at
0.125 mm that mesh has 10^7-10^8 triangles, beyond this machine's share).  Also prints the
wrinkles' share of the surface beside the ratio.  Takes 1-3 minutes.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from wrinkleproc.carving import Wrinkle3D, carve  # noqa: E402

HEAD = REPO.parent / "shared" / "data" / "meshes" / "hrtf_head.ply"


def _front(mesh, y, z):
    loc, _, _ = mesh.ray.intersects_location(np.array([[300.0, y, z]]), np.array([[-1.0, 0, 0]]),
                                             multiple_hits=False)
    return loc[0]


def _on_surface(mesh, pts, step=1.0):
    pts = np.asarray(pts, float)
    s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    t = np.linspace(0, s[-1], int(s[-1] / step) + 2)
    dense = np.column_stack([np.interp(t, s, pts[:, j]) for j in range(3)])
    for _ in range(3):
        dense = trimesh.proximity.closest_point(mesh, dense)[0]
    return dense


def wrinkles(head):
    """10 wrinkles (the head faces +x, z up): forehead lines, glabella, crow's feet, cheeks."""
    spec = [  # (id, [(y, z), ...], depth, width, A, B)
        ("forehead_1", [(-30, 72), (0, 74), (30, 72)], 0.4, 1.5, 20, 80),
        ("forehead_2", [(-35, 63), (-10, 65), (15, 65), (35, 62)], 0.6, 2.0, 20, 80),
        ("forehead_3", [(-28, 54), (0, 56), (28, 54)], 0.5, 1.8, 30, 70),
        ("forehead_4", [(-20, 46), (0, 47), (20, 46)], 0.3, 1.2, 20, 80),
        ("glabella_r", [(-6, 40), (-8, 30)], 0.3, 1.0, 0, 100),
        ("glabella_l", [(6, 40), (8, 30)], 0.3, 1.0, 0, 100),
        ("crows_r", [(-41, 22), (-48, 20), (-55, 16)], 0.3, 1.0, 0, 30),
        ("crows_l", [(41, 22), (48, 20), (55, 16)], 0.3, 1.0, 0, 30),
        ("cheek_r", [(-20, -5), (-26, -25), (-28, -40)], 0.5, 2.0, 20, 80),
        ("cheek_l", [(20, -5), (26, -25), (28, -40)], 0.2, 1.0, 20, 80),
    ]
    out = []
    for wid, yz, d, w, a, b in spec:
        pts = _on_surface(head, [_front(head, y, z) for y, z in yz])
        out.append(Wrinkle3D(wid, pts, depth_mm=d, width_mm=w, A=a, B=b))
    return out  # short ones stay short: a glabella frown line is about 1 cm on a real face


def refined_head(target: int):
    head = trimesh.load(HEAD, process=False)
    V, F = np.asarray(head.vertices), np.asarray(head.faces)
    while len(F) * 4 <= target * 1.5:
        V, F = trimesh.remesh.subdivide(V, F)
    return trimesh.Trimesh(V, F, process=False)


def child_peak_rss_mb(size: int, args, carve_too: bool) -> float:
    """Peak RSS (MB) of a fresh process that builds the ``size`` mesh (and carves it once when ``carve_too``)."""
    cmd = [sys.executable, __file__, "--child", str(size), "--k", str(args.k), "--floor-mm", str(args.floor_mm),
           "--target", args.target] + (["--child-carve"] if carve_too else [])
    r = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"child for {size} failed (exit {r.returncode})")
    return json.loads(r.stdout)["vmhwm_kib"] / 1024


def child(args) -> int:
    mesh = refined_head(args.child)
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    added = 0
    if args.child_carve:
        ws = wrinkles(trimesh.load(HEAD, process=False))
        added = carve(V, F, ws, k=args.k, floor_mm=args.floor_mm, target=args.target).triangles_added
    hwm = int(re.search(r"VmHWM:\s+(\d+) kB", Path("/proc/self/status").read_text()).group(1))
    print(json.dumps({"faces": len(F), "added": added, "vmhwm_kib": hwm}))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[250_000, 1_000_000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--k", type=float, default=8.0)
    ap.add_argument("--floor-mm", type=float, default=0.02)
    ap.add_argument("--target", default="graded", choices=["graded", "width", "error"])
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)  # internal: one size in a fresh process
    ap.add_argument("--child-carve", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if not HEAD.exists():
        print(f"needs {HEAD}", file=sys.stderr)
        return 2
    if args.child:
        return child(args)
    base = trimesh.load(HEAD, process=False)
    ws = wrinkles(base)
    lengths = [float(np.linalg.norm(np.diff(w.points, axis=0), axis=1).sum()) for w in ws]
    print(f"10 wrinkles: length {min(lengths):.0f}-{max(lengths):.0f} mm, width "
          f"{min(w.width_mm for w in ws)}-{max(w.width_mm for w in ws)} mm, depth "
          f"{min(w.depth_mm for w in ws)}-{max(w.depth_mm for w in ws)} mm; k={args.k}, "
          f"floor={args.floor_mm} mm, target={args.target}")
    rows = []
    for size in args.sizes:
        mesh = refined_head(size)
        V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        times = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            res = carve(V, F, ws, k=args.k, floor_mm=args.floor_mm, target=args.target)
            times.append(time.perf_counter() - t)
        tracemalloc.start()
        carve(V, F, ws, k=args.k, floor_mm=args.floor_mm, target=args.target)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        rss_mesh = child_peak_rss_mb(size, args, carve_too=False)
        rss = child_peak_rss_mb(size, args, carve_too=True)
        # global refinement to the same edge length (trimesh subdivide_to_size rule, counted)
        h = min(w.width_mm for w in ws) / args.k
        tri = V[F]
        emax = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
        levels = np.maximum(0, np.ceil(np.log2(emax / h))).astype(np.int64)
        global_add = int((4 ** levels).sum()) - len(F)
        rows.append((len(F), float(np.median(times)), min(times), max(times), peak / 2**20, rss_mesh, rss,
                     res.triangles_added, global_add, res.triangles_added / global_add, res.region_share,
                     res.refine_passes, res.work_faces))
    print()
    print("| input tris | carve s (median) | min-max s | peak MB (tracemalloc) | peak RSS MB, mesh only "
          "| peak RSS MB, mesh + carve | tris added | global refine adds | ratio | region share | passes | work faces |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]:,} | {r[1]:.2f} | {r[2]:.2f}-{r[3]:.2f} | {r[4]:.0f} | {r[5]:.0f} | {r[6]:.0f} | {r[7]:,} "
              f"| {r[8]:,} | {100 * r[9]:.2f}% | {100 * r[10]:.2f}% | {r[11]} | {r[12]:,} |")
    print("\npeak RSS: each size in its own fresh process (VmHWM); 'mesh + carve' minus 'mesh only' is what carving "
          "adds on top of holding the input")
    return 0


if __name__ == "__main__":
    sys.exit(main())
