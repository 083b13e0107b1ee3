"""Benchmark: fuzzed scans through repair (and optionally carve, layout, inspect).

Usage:
    python benchmarks/bench_fuzz.py --n 1000 [--seed 0] [--full N] [--budget 90] [--mesh PATH]
    python benchmarks/bench_fuzz.py --shared          # repair time of every mesh in ../shared/data
    python benchmarks/bench_fuzz.py --overhead        # cost of running a stage through wrinkleproc.budget

Each example is a random plan of 1–4 mutations (tests/meshfuzz.py: holes, flips, duplicates,
degenerate faces, jitter, extra shells, far offsets, cm units, scale, non-manifold faces,
dropped faces; 3 % of plans add a degenerate extreme) of the synthetic head (≈ 18k
triangles, or --mesh).  Each runs through ``repair_mesh`` in a child process under the
stage budget (wrinkleproc.budget, as in the pipeline).  Outcomes:

  repaired     one solid (manifold3d NoError, one shell) keeping >= min_area_kept of the input
  refused:X    a MeshRejected Problem with code X (a reason and a fix)
  fragment     returned as repaired but keeping less than min_area_kept (must be 0)
  crashed      any other exception, or the child died (must be 0)
  over budget  the child was killed at the budget (must be 0)

``--full N`` runs the first N repaired examples on through carving one wrinkle, layout and
inspection (each under its budget).  Prints the outcome table, the slowest cases (with the
plan and seed to reproduce: ``meshfuzz.mutate(small_head(), plan, seed)``) and the peak
resident memory of the children (ru_maxrss of the waited-for children) and of this process.
"""

from __future__ import annotations

import argparse
import collections
import os
import resource
import statistics
import sys
import time
import traceback
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

import meshfuzz  # noqa: E402
from wrinkleproc import inspect, layout, meshio, repair  # noqa: E402
from wrinkleproc.budget import Budget, OverBudget, StageCrashed  # noqa: E402
from wrinkleproc.carving import Wrinkle3D, carve_mesh  # noqa: E402
from wrinkleproc.config import load_printers, section  # noqa: E402
from wrinkleproc.errors import MeshRejected  # noqa: E402
from wrinkleproc.meshops import prove  # noqa: E402


def one(mesh: trimesh.Trimesh, plan: list, seed: int, budget: float) -> tuple[str, float, object]:
    v, f = meshfuzz.mutate(mesh, plan, seed)
    t0 = time.perf_counter()
    try:
        solid, rep = Budget("repair", budget, "fuzz", "scan").run(
            repair.repair_mesh, trimesh.Trimesh(v, f, process=False), customer="fuzz", file="scan")
    except OverBudget:
        return "over budget", time.perf_counter() - t0, None
    except MeshRejected as exc:
        return f"refused:{exc.problems[0].code}", time.perf_counter() - t0, None
    except (StageCrashed, Exception) as exc:  # counted, with the traceback printed
        tb = getattr(exc, "child_traceback", "") or traceback.format_exc()
        print(f"CRASH plan={plan} seed={seed}: {type(exc).__name__}: {exc}\n{tb}", file=sys.stderr)
        return "crashed", time.perf_counter() - t0, None
    dt = time.perf_counter() - t0
    proof = prove(solid.vertices, solid.faces)
    if proof["status"] != "NoError" or proof["shells"] != 1 or rep.kept["area"] < section(None, "print.repair")["min_area_kept"]:
        return "fragment", dt, None
    return "repaired", dt, solid


def full_chain(solid: trimesh.Trimesh, budget: float, prof: dict) -> tuple[str, float]:
    """Carve one wrinkle across the front, lay out, inspect; returns (outcome, seconds)."""
    t0 = time.perf_counter()
    try:
        v = np.asarray(solid.vertices)
        ext = float(np.ptp(v, axis=0).max())
        p = v[np.argmax(v[:, 2])] - [0.0, 0.05 * ext, 0.02 * ext]
        raw = p + np.outer(np.linspace(-0.08, 0.08, 5) * ext, [1.0, 0.0, 0.0])
        pts, _, _ = trimesh.proximity.closest_point(solid, raw)
        w = Wrinkle3D("fuzz-1", pts, depth_mm=0.004 * ext, width_mm=0.012 * ext)
        carved, _ = Budget("carve", budget).run(carve_mesh, solid, [w], k=6.0, floor_mm=0.002 * ext)
        printed, _ = layout.layout_for_print(carved, height_mm=80.0, base="flat")
        rep = Budget("inspect", budget).run(inspect.inspect_mesh, printed, prof, printer="sandstone_color")
        ok = rep.check("watertight").status == "pass" and rep.check("shells").status == "pass"
        return ("printed" if ok else "not printable"), time.perf_counter() - t0
    except OverBudget:
        return "over budget", time.perf_counter() - t0
    except Exception as exc:
        print(f"CRASH in the print stages: {type(exc).__name__}: {exc}\n"
              f"{getattr(exc, 'child_traceback', '') or traceback.format_exc()}", file=sys.stderr)
        return "crashed", time.perf_counter() - t0


def peak_mb() -> tuple[float, float]:
    """Peak RSS (MB) of the largest waited-for child and of this process."""
    return (resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0,
            resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)


def fuzz(args) -> None:
    mesh = meshio.load_mesh(args.mesh) if args.mesh else meshfuzz.small_head()
    rng = np.random.default_rng(args.seed)
    outcomes: collections.Counter = collections.Counter()
    times: list = []
    kept: list = []
    t_all = time.perf_counter()
    for i in range(args.n):
        plan = meshfuzz.random_plan(rng)
        seed = int(rng.integers(1 << 31))
        out, dt, solid = one(mesh, plan, seed, args.budget)
        outcomes[out] += 1
        times.append((dt, out, plan, seed))
        if solid is not None and len(kept) < args.full:
            kept.append(solid)
        if (i + 1) % 50 == 0:
            print(f"  {i + 1}/{args.n} ({time.perf_counter() - t_all:.0f} s) {dict(outcomes)}", file=sys.stderr, flush=True)
    load = os.getloadavg()
    print(f"\n## bench_fuzz: {args.n} fuzzed scans of a {len(mesh.faces):,}-triangle head, seed {args.seed}, "
          f"repair budget {args.budget:.0f} s, load average {load[0]:.1f} / {load[1]:.1f} (shared machine)\n")
    print("| outcome | count |\n|---|---|")
    for k in sorted(outcomes, key=lambda k: (k.startswith("refused"), k)):
        print(f"| {k} | {outcomes[k]} |")
    d = [t[0] for t in times]
    print(f"\nrepair time: median {statistics.median(d):.2f} s, 90th percentile {np.quantile(d, 0.9):.2f} s, "
          f"max {max(d):.2f} s, total {sum(d):.0f} s")
    print("\nslowest cases:\n\n| s | outcome | seed | plan |\n|---|---|---|---|")
    for dt, out, plan, seed in sorted(times, key=lambda t: -t[0])[:8]:
        print(f"| {dt:.2f} | {out} | {seed} | {', '.join(f'{n} {s:.2f}' for n, s in plan)} |")
    if kept:
        prof = load_printers()["sandstone_color"]
        chain = collections.Counter()
        ct = []
        for solid in kept:
            out, dt = full_chain(solid, args.budget, prof)
            chain[out] += 1
            ct.append(dt)
        print(f"\ncarve + layout + inspect of {len(kept)} repaired ones: {dict(chain)}; "
              f"median {statistics.median(ct):.2f} s, max {max(ct):.2f} s")
    child, me = peak_mb()
    print(f"\npeak memory: {child:.0f} MB (largest stage child), {me:.0f} MB (this process)")


def shared(args) -> None:
    data = REPO.parent / "shared" / "data"
    files = sorted((data / "defective").glob("*")) + sorted(p for p in (data / "meshes").glob("*")
                                                          if p.suffix in (".ply", ".obj"))
    load = os.getloadavg()
    print(f"## repair of every mesh in ../shared/data (median of {args.repeat}), load average {load[0]:.1f}\n")
    print("| mesh | triangles | outcome | wall s | CPU s |\n|---|---|---|---|---|")
    rows = []
    for p in files:
        mesh = meshio.load_mesh(p)
        ts, cs, out = [], [], ""
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                repair.repair_mesh(mesh, file=p.name)
                out = "repaired"
            except MeshRejected as exc:
                out = f"refused: {exc.problems[0].code}"
            ts.append(time.perf_counter() - t0)
            cs.append(time.process_time() - c0)
        rows.append((statistics.median(cs), statistics.median(ts), p.name, len(mesh.faces), out))
        print(f"| {p.name} | {len(mesh.faces):,} | {out} | {statistics.median(ts):.2f} | {statistics.median(cs):.2f} |",
              flush=True)
    print(f"\nslowest (CPU; wall is the machine's load): "
          f"{', '.join(f'{n} {c:.2f} s CPU ({t:.2f} s wall)' for c, t, n, _, _ in sorted(rows, reverse=True)[:3])}; "
          f"load average at the end {os.getloadavg()[0]:.1f}")


def overhead(args) -> None:
    """The cost of a budget: the same repair in-process and through a forked child."""
    head = meshio.load_mesh(REPO.parent / "shared" / "data" / "meshes" / "hrtf_head.ply")
    v, f = np.asarray(head.vertices), np.asarray(head.faces)
    while len(f) < 1_000_000:  # 1:4 midpoint subdivision up to >= 1M triangles
        v, f = trimesh.remesh.subdivide(v, f)
    mesh = trimesh.Trimesh(v, f, process=False)
    load = os.getloadavg()
    rows = {"in-process": [], "budget (fork)": []}
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        repair.repair_mesh(mesh)
        rows["in-process"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        Budget("repair", 600.0).run(repair.repair_mesh, mesh)
        rows["budget (fork)"].append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    for _ in range(args.repeat):
        Budget("noop", 60.0).run(len, f)
    noop = (time.perf_counter() - t0) / args.repeat
    print(f"## budget overhead, repair of a closed head of {len(f):,} triangles, median of {args.repeat}, "
          f"load average {load[0]:.1f}\n\n| how | s |\n|---|---|")
    for k, ts in rows.items():
        print(f"| {k} | {statistics.median(ts):.2f} |")
    print(f"| fork + return of nothing | {noop:.3f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=100, help="fuzzed examples")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=float, default=90.0, help="seconds per stage (the default repair budget)")
    ap.add_argument("--full", type=int, default=0, help="carve, lay out and inspect this many repaired examples")
    ap.add_argument("--mesh", help="fuzz this mesh instead of the synthetic head")
    ap.add_argument("--shared", action="store_true", help="time repair on every mesh in ../shared/data")
    ap.add_argument("--overhead", action="store_true", help="measure the budget mechanism at 1M triangles")
    ap.add_argument("--repeat", type=int, default=3, help="repeats for --shared / --overhead")
    args = ap.parse_args()
    if args.shared:
        shared(args)
    elif args.overhead:
        overhead(args)
    else:
        fuzz(args)


if __name__ == "__main__":
    main()
