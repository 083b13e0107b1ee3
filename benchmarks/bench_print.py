"""Benchmark: repair + layout + inspection on a real head at ≈250k and ≈1M triangles.

Usage: python benchmarks/bench_print.py [--sizes 250000 1000000] [--repeat 3] [--mesh PATH]

The head (../shared/data/meshes/hrtf_head.ply, 65,736 triangles) is subdivided 1:4 until
it reaches each size, and also cut open at the neck (lowest 8 % of its height) as real scans are (the
full repair path: holes, neck cap, flat base by trim_by_plane). Each of the two heads goes through
repair -> layout -> inspection. Prints, per size and stage, the median wall time and the peak
resident memory above the stage's starting RSS (sampled every 5 ms; includes native memory of
manifold3d, pymeshlab and embree), and one total per head (the sum of its three stages' medians).
Targets: total ≤ 5 s at 250k, ≤ 15 s at 1M, for both heads.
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
    over = False
    for n in args.sizes:
        head = head_at(n, args.mesh)
        z = head.triangles_center[:, 2]
        open_head = trimesh.Trimesh(head.vertices, head.faces[z > z.min() + 0.08 * np.ptp(z)], process=False)
        target = 5.0 if n <= 500_000 else 15.0
        for tag, mesh, up in (("closed", head, None), ("open", open_head, (0, 0, 1))):
            times = {"repair": [], "layout": [], "inspect": []}
            mems = {"repair": [], "layout": [], "inspect": []}
            for _ in range(args.repeat):
                with PeakRSS() as pk:
                    t = time.perf_counter()
                    solid, rep = repair.repair_mesh(mesh, up=up)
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
            total = sum(statistics.median(times[k]) for k in times)
            for k in times:
                rows.append((len(mesh.faces), tag, k, statistics.median(times[k]), max(mems[k])))
            rows.append((len(mesh.faces), tag, "total", total, float("nan")))
            over |= total > target
            print(f"# {len(mesh.faces)} triangles, {tag} head: total {total:.2f} s (target {target:.0f} s) "
                  f"{'OK' if total <= target else 'OVER'}; verdict {ins.verdict}", file=sys.stderr)
    print(f"{'triangles':>10} {'head':>7} {'stage':>8} {'median s':>9} {'peak MB':>8}")
    for n, tag, k, t, m in rows:
        print(f"{n:>10} {tag:>7} {k:>8} {t:>9.2f} {m:>8.0f}")
    print("closed: the real head as it is; open: the same head cut open at the neck (the full repair path); "
          "total = repair + layout + inspect of that head (medians)")
    if over:
        print("over target (note the load average: timings on a shared machine)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
