"""Benchmark: the self-intersection test (repair.self_intersecting_faces) against the brute-force truth.

Usage:
    python benchmarks/bench_selfintersect.py [--mesh PATH ...] [--spike] [--repeat 3] [--truth-max 60000]

For every mesh (default: all of ../shared/data/meshes and ../shared/data/defective) prints
the faces, the median time of the test over ``--repeat`` runs, the faces it flags, and —
for meshes up to ``--truth-max`` faces — the brute-force truth (every pair of faces with
overlapping bounding boxes tested exactly in float64, the same pair test as the real one):
faces the test missed and faces it flagged that the truth does not.  ``--spike`` adds, for
each mesh, a copy with a long thin box planted through its middle (a planted intersection).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

from wrinkleproc.repair import self_intersecting_faces
from wrinkleproc.repair.diagnose import _box_pairs, _crossing_pairs, contact_tolerance

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def truth(v: np.ndarray, f: np.ndarray, chunk: int = 2000) -> np.ndarray:
    """Every face pair with overlapping boxes tested exactly (quadratic: small meshes only)."""
    out = np.zeros(len(f), dtype=bool)
    every = np.arange(len(f))
    for i in range(0, len(f), chunk):
        a, b = _box_pairs(v, f, every[i:i + chunk], every)
        ha, hb = _crossing_pairs(v, f, a, b, contact_tolerance(v, f))
        out[ha] = True
        out[hb] = True
    return out


def spiked(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ext = np.ptp(v, axis=0)
    box = trimesh.creation.box(extents=[0.03 * ext.max(), 0.03 * ext.max(), 1.5 * ext.max()])
    box.apply_translation(np.median(v, axis=0))
    return np.vstack([v, box.vertices]), np.vstack([f, np.asarray(box.faces) + len(v)])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mesh", nargs="*", type=Path)
    ap.add_argument("--spike", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--truth-max", type=int, default=60000)
    args = ap.parse_args(argv)
    paths = args.mesh or sorted(p for d in ("meshes", "defective") for p in (SHARED / d).glob("*")
                                if p.suffix.lower() in {".ply", ".obj", ".stl", ".off"})
    if not paths:
        print(f"no meshes: pass --mesh or provide {SHARED}", file=sys.stderr)
        return 2
    print(f"| mesh | faces | time (median of {args.repeat}) | flagged | truth | missed | extra |")
    print("|---|---|---|---|---|---|---|")
    for p in paths:
        m = trimesh.load(p, force="mesh", process=False)
        cases = [(p.name, np.asarray(m.vertices, float), np.asarray(m.faces, np.int64))]
        if args.spike:
            cases.append((p.name + " + spike", *spiked(cases[0][1], cases[0][2])))
        for name, v, f in cases:
            if len(f) == 0:
                continue
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                got = self_intersecting_faces(v, f)
                times.append(time.perf_counter() - t0)
            row = f"| {name} | {len(f)} | {statistics.median(times):.2f} s | {int(got.sum())} |"
            if len(f) <= args.truth_max:
                tr = truth(v, f)
                row += f" {int(tr.sum())} | {int((tr & ~got).sum())} | {int((got & ~tr).sum())} |"
            else:
                row += " – | – | – |"
            print(row, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
