"""Benchmark: repair + layout + inspection on a real head at ≈250k and ≈1M triangles.

Usage: python benchmarks/bench_print.py [--sizes 250000 1000000] [--repeat 3] [--mesh PATH]

The head (../shared/data/meshes/hrtf_head.ply, 65,736 triangles) is subdivided 1:4 until
it reaches each size. Also times repair of the same head cut open at the neck (the full repair path: holes,
neck cap, flat base by trim_by_plane). Prints, per size and stage, the median wall time and the peak
resident memory above the stage's starting RSS (sampled every 5 ms; includes native
memory of manifold3d, pymeshlab and embree). Targets: total ≤ 5 s at 250k, ≤ 15 s at 1M.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from wrinkleproc import inspect, layout, meshio, repair  # noqa: E402
from wrinkleproc.config import load_printers  # noqa: E402

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE


class PeakRSS:
    """Context manager sampling RSS in a thread; ``.peak_mb`` above the starting RSS."""

    def __enter__(self):
        self.start = rss()
        self.peak = self.start
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, rss())
            time.sleep(0.005)

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, rss())
        self.peak_mb = (self.peak - self.start) / 1e6


def head_at(n_target: int, path: Path) -> trimesh.Trimesh:
    m = meshio.load_mesh(path)
    v, f = m.vertices, m.faces
    while len(f) * 4 <= n_target * 1.3:
        v, f = trimesh.remesh.subdivide(v, f)
    return trimesh.Trimesh(v, f, process=False)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[250_000, 1_000_000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--mesh", type=Path, default=REPO.parent / "shared" / "data" / "meshes" / "hrtf_head.ply")
    ap.add_argument("--printer", default="sandstone_color")
    args = ap.parse_args()
    if not args.mesh.exists():
        print(f"needs {args.mesh}", file=sys.stderr)
        return 2
    prof = load_printers()[args.printer]
    rows = []
    for n in args.sizes:
        head = head_at(n, args.mesh)
        times = {"repair": [], "layout": [], "inspect": []}
        mems = {"repair": [], "layout": [], "inspect": []}
        for _ in range(args.repeat):
            with PeakRSS() as pk:
                t = time.perf_counter()
                solid, rep = repair.repair_mesh(head)
                times["repair"].append(time.perf_counter() - t)
            mems["repair"].append(pk.peak_mb)
            with PeakRSS() as pk:
                t = time.perf_counter()
                out, res = layout.layout_for_print(solid, height_mm=100.0, base="flat", up=(0, 0, 1))
                times["layout"].append(time.perf_counter() - t)
            mems["layout"].append(pk.peak_mb)
            with PeakRSS() as pk:
                t = time.perf_counter()
                ins = inspect.inspect_mesh(out, prof, printer=args.printer)
                times["inspect"].append(time.perf_counter() - t)
            mems["inspect"].append(pk.peak_mb)
        # the same head cut open at the neck (lowest 8% of its height): the full repair path
        z = head.triangles_center[:, 2]
        open_head = trimesh.Trimesh(head.vertices, head.faces[z > z.min() + 0.08 * np.ptp(z)], process=False)
        times["repair_open"], mems["repair_open"] = [], []
        for _ in range(args.repeat):
            with PeakRSS() as pk:
                t = time.perf_counter()
                repair.repair_mesh(open_head, up=(0, 0, 1))
                times["repair_open"].append(time.perf_counter() - t)
            mems["repair_open"].append(pk.peak_mb)
        total = sum(statistics.median(times[k]) for k in ("repair", "layout", "inspect"))
        for k in times:
            rows.append((len(head.faces), k, statistics.median(times[k]), max(mems[k])))
        rows.append((len(head.faces), "total", total, float("nan")))  # repair (closed) + layout + inspect
        target = 5.0 if n <= 500_000 else 15.0
        print(f"# {len(head.faces)} triangles: total {total:.2f} s (target {target:.0f} s) "
              f"{'OK' if total <= target else 'OVER'}; verdict {ins.verdict}", file=sys.stderr)
    print(f"{'triangles':>10} {'stage':>12} {'median s':>9} {'peak MB':>8}")
    for n, k, t, m in rows:
        print(f"{n:>10} {k:>12} {t:>9.2f} {m:>8.0f}")
    print("total = repair + layout + inspect of the closed head; repair_open = repair of the head cut open at the neck")
    return 0


if __name__ == "__main__":
    sys.exit(main())
