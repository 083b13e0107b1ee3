"""Benchmark: Embree rays on one thread or two (wrinkleproc.embree.Scene's choice).

Usage: python benchmarks/bench_rays.py [--size 400000] [--repeat 3] [--mesh PATH]

Each packet of 16 rays is one ctypes call, and each call hands the GIL over: a second thread
pays only when a ray costs more than waking the other thread does.  ``Scene.cast_uv`` times
its first rays on the calling thread and casts the rest on two threads only when they took
``_TWO_THREADS_US`` or more a ray.  This prints, per kind of ray, the median time a ray on
one thread, on two, and as the scene chooses (which should be the faster of the two), on a
head (the sample alice-frontal's scan, subdivided to about ``--size`` triangles; or --mesh):

* primary   -- a report preview's camera rays (coherent, most miss or stop at the face);
* thickness -- one inward ray per face in the mesh's order (inspection's wall thickness);
* edges     -- along every edge, cut off at its end (the self-intersection test);
* random    -- random origins and directions inside the head's box.

The hits are compared too: the same faces and distances whichever way they were cast.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_print import head_at  # noqa: E402

from wrinkleproc import embree, previews  # noqa: E402
from wrinkleproc.meshops import edges_of, face_normals_areas  # noqa: E402


def ray_kinds(mesh) -> dict:
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    rng = np.random.default_rng(0)
    cam = previews._view(mesh, 0.0, 960, 1240)
    ys, xs = np.mgrid[0:cam.height, 0:cam.width]
    o, d = cam.rays(np.column_stack([xs.ravel(), ys.ravel()]).astype(float))
    kinds = {"primary": (o, d, None)}
    n = face_normals_areas(v, f)[0]
    c = v[f].mean(axis=1)
    kinds["thickness"] = (c - n * 1e-3, -n, None)
    e = np.unique(np.sort(edges_of(f), axis=1), axis=0)
    a, b = v[e[:, 0]], v[e[:, 1]]
    L = np.linalg.norm(b - a, axis=1)
    ok = L > 0
    kinds["edges"] = (a[ok], (b - a)[ok] / L[ok, None], L[ok])
    k = len(f)
    dr = rng.normal(size=(k, 3))
    kinds["random"] = (rng.uniform(v.min(0), v.max(0), (k, 3)), dr / np.linalg.norm(dr, axis=1)[:, None], None)
    return kinds


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=400_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--mesh", type=Path, default=REPO / "samples" / "queue" / "alice-frontal" / "scan.ply")
    args = ap.parse_args()
    mesh = head_at(args.size, args.mesh)
    rays = embree.ScaledScene(np.asarray(mesh.vertices), np.asarray(mesh.faces), 1.0)
    scene = rays.scene
    print(f"# {args.mesh.name}: {len(mesh.faces):,} triangles; load average {os.getloadavg()[0]:.1f}; "
          f"two threads above {embree._TWO_THREADS_US} us a ray (timed on the first {embree._PROBE_RAYS:,})")
    print(f"{'rays':>10} {'count':>10} {'1 thread us':>12} {'2 threads us':>13} {'chosen us':>10} {'2 / 1':>6} "
          f"{'chosen / best':>14} {'same hits':>10}")
    threads, cut = embree._THREADS, embree._TWO_THREADS_US
    try:
        for name, (o, d, far) in ray_kinds(mesh).items():
            O = ((o - rays.origin) * rays.scale).astype(np.float32)
            D = d.astype(np.float32)
            F = None if far is None else (far * rays.scale).astype(np.float32)
            times: dict[str, list[float]] = {"one": [], "two": [], "chosen": []}
            answers = {}
            for _ in range(args.repeat):
                for how, (th, us) in {"one": (1, cut), "two": (2, 0.0), "chosen": (threads, cut)}.items():
                    embree._THREADS, embree._TWO_THREADS_US = th, us
                    t = time.perf_counter()
                    answers[how] = scene.cast(O, D, F)
                    times[how].append((time.perf_counter() - t) / len(O) * 1e6)
            med = {k: statistics.median(x) for k, x in times.items()}
            same = all(np.array_equal(answers["one"][i], answers[k][i]) for k in ("two", "chosen") for i in (0, 1))
            print(f"{name:>10} {len(O):>10,} {med['one']:>12.3f} {med['two']:>13.3f} {med['chosen']:>10.3f} "
                  f"{med['two'] / med['one']:>6.2f} {med['chosen'] / min(med['one'], med['two']):>14.2f} {str(same):>10}")
    finally:
        embree._THREADS, embree._TWO_THREADS_US = threads, cut
    return 0


if __name__ == "__main__":
    sys.exit(main())
