#!/usr/bin/env python3
"""End-to-end benchmark of `wrinkleproc process` and of the nightly batch (issue 5).

    python benchmarks/bench_pipeline.py                 # samples + a real head at ~1M triangles
    python benchmarks/bench_pipeline.py --skip-real     # samples only
    python benchmarks/bench_pipeline.py --batch         # also the batch's customers/hour at --cores 2
    python benchmarks/bench_pipeline.py --skip-real --batch --customers alice-frontal   # a quick check

Each customer runs in its own process (as a Snakemake job does); wall time, peak RSS and the
share of each stage are printed as a table.  The real head is ../shared/data/meshes/hrtf_head.ply
(midpoint-subdivided to ~1M triangles) with a photo rendered from a known camera, the
hand-placed landmarks of tests/fixtures/alignment and forehead, crow's-feet and nasolabial
strokes placed relative to them.  Targets (issue 14): a sample customer <= 8 s, the 1M head <= 10x its
I/O floor (load the scan + write an STL, measured in the same run), peak RSS <= 1.5 GB; quote --repeat 3.
"""

from __future__ import annotations

import argparse
import io
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"


def real_head_customer(root: Path, target_tris: int) -> Path:
    import trimesh
    from PIL import Image

    from wrinkleproc.camera import orbit_camera
    from wrinkleproc.fileio import sha256_file
    from wrinkleproc.render import render

    fx = json.loads((REPO / "tests" / "fixtures" / "alignment" / "hrtf_head_landmarks.json").read_text())
    mesh = trimesh.load(SHARED / "meshes" / "hrtf_head.ply", process=False)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    while len(f) * 4 <= target_tris * 1.3:
        v, f = trimesh.remesh.subdivide(v, f)
    mesh = trimesh.Trimesh(v, f, process=False)
    c = mesh.bounds.mean(axis=0)
    cam = orbit_camera(c, 600.0, 8.0, 0.0, front=[1, 0, 0], up=[0, 0, 1], focal_px=2400.0, width=960, height=1200)
    img = render(mesh, cam, raking=0.4, background=(214, 219, 226)).image
    folder = root / f"hrtf-{len(f) // 1000}k"
    folder.mkdir(parents=True)
    buf = io.BytesIO()
    sys.path.insert(0, str(REPO / "samples"))
    from make_samples import camera_exif

    Image.fromarray(img).save(buf, format="JPEG", quality=92, exif=camera_exif(cam))
    (folder / "photo.jpg").write_bytes(buf.getvalue())
    mesh.export(folder / "scan.ply", encoding="binary")
    scan = {k: v for k, v in fx["scan"].items()}
    names = list(scan)
    px = cam.project(np.array([scan[n] for n in names]))
    rng = np.random.default_rng(0)
    photo = {n: (p + rng.normal(0, 1.0, 2)).round(2).tolist() for n, p in zip(names, px)}
    (folder / "landmarks.json").write_text(json.dumps({"photo": photo, "scan": scan}))
    sys.path.insert(0, str(REPO / "benchmarks"))
    from sweep_real_heads import strokes_from  # the same nine strokes as the real-head sweep

    strokes = strokes_from({n: np.asarray(p) for n, p in photo.items()})
    (folder / "strokes.json").write_text(json.dumps({"wrinkles": strokes}))
    (folder / "order.yaml").write_text("printer: mjf_pa12\nheight_mm: 150\nbase: flat\n")
    (folder / "READY").write_text(json.dumps({"files": {p.name: sha256_file(p) for p in sorted(folder.iterdir())}}))
    return folder


# `wrinkleproc process` in a fresh interpreter that writes its own peak RSS (VmHWM) to a file on exit. VmHWM
# starts afresh at exec; wait4's ru_maxrss does not (it keeps this benchmark's peak from before the exec, which
# is over 1 GB once the real head's customer has been built).
PROCESS_WITH_PEAK = r"""
import re, sys
from wrinkleproc.cli import main
try:
    rc = main(["process", *sys.argv[2:]])
finally:
    hwm = re.search(r"VmHWM:\s+(\d+) kB", open("/proc/self/status").read()).group(1)
    open(sys.argv[1], "w").write(hwm)
sys.exit(rc)
"""


# Issue 14's floor: load the customer's scan with trimesh and write it as a binary STL, in a fresh
# interpreter like the customer's own process (imports counted: the pipeline pays them too).
IO_FLOOR = r"""
import sys, time
t0 = time.perf_counter()
import trimesh
m = trimesh.load(sys.argv[1], force="mesh", process=False)
m.export(sys.argv[2])
print(time.perf_counter() - t0)
"""


def io_floor(folder: Path, out: Path) -> float:
    """Wall seconds to load the scan and save an STL (the issue's I/O floor), process start included."""
    from wrinkleproc.folder import find_inputs

    scan = find_inputs(folder)["scan"]
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", IO_FLOOR, str(scan), str(out / "floor.stl")], check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def run_one(folder: Path, out: Path) -> dict:
    t0 = time.perf_counter()
    peak = out.parent / f"{out.name}.vmhwm"
    out.parent.mkdir(parents=True, exist_ok=True)
    rc = subprocess.run([sys.executable, "-c", PROCESS_WITH_PEAK, str(peak), str(folder), "--out", str(out)],
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
    wall = time.perf_counter() - t0
    s = json.loads((out / "summary.json").read_text())
    return {"customer": folder.name, "status": s["status"], "exit": rc, "wall_s": wall,
            "peak_mb": int(peak.read_text()) / 1024, "timings": s["timings_s"],
            "triangles_out": (s.get("mesh") or {}).get("triangles"),
            "triangles_in": (s.get("carving") or {}).get("triangles_in")}


def table(rows: list[dict]) -> None:
    stages = ["validate", "align", "repair", "thicken", "relief", "carve", "layout", "decimate", "inspect", "suggest",
              "report"]
    print(f"{'customer':<16}{'status':<8}{'exit':>5}{'tris in':>10}{'tris out':>10}{'floor s':>8}{'wall s':>8}"
          f"{'ratio':>7}{'peak MB':>9}  " + " ".join(f"{s[:8]:>8}" for s in stages))
    for r in rows:
        secs = " ".join(f"{r['timings'].get(s, 0):8.1f}" for s in stages)
        print(f"{r['customer']:<16}{r['status']:<8}{r['exit']:>5}{r['triangles_in'] or 0:>10,}{r['triangles_out'] or 0:>10,}"
              f"{r['floor_s']:>8.2f}{r['wall_s']:>8.1f}{r['wall_s'] / r['floor_s']:>7.1f}{r['peak_mb']:>9.0f}  {secs}")


BUILT = ("ok", "warn", "unprintable")  # every stage ran (an STL exists)


def main() -> int:
    from wrinkleproc.pipeline import EXIT_CODES

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-real", action="store_true")
    ap.add_argument("--real-triangles", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=1, help="runs per customer (median reported)")
    ap.add_argument("--batch", action="store_true", help="also time a nightly run of the sample queue at --cores 2")
    ap.add_argument("--customers", nargs="+", metavar="NAME", help="only these sample customers (default: all three)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-pipeline-"))
    folders = sorted(p for p in (REPO / "samples" / "queue").iterdir() if not args.customers or p.name in args.customers)
    if not args.skip_real:
        if SHARED.is_dir():
            folders.append(real_head_customer(tmp / "real", args.real_triangles))
        else:
            print(f"(skipping the real head: {SHARED} not present)")
    rows = []
    for folder in folders:
        runs = [run_one(folder, tmp / "out" / f"{folder.name}-{i}") for i in range(args.repeat)]
        floors = [io_floor(folder, tmp / "floor" / f"{folder.name}-{i}") for i in range(args.repeat)]
        med = sorted(runs, key=lambda r: r["wall_s"])[len(runs) // 2]
        med["floor_s"] = float(np.median(floors))
        rows.append(med)
        print(f"  {folder.name}: {med['status']} in {med['wall_s']:.1f} s", flush=True)
    print()
    table(rows)
    print(f"\n(medians of {args.repeat} run(s); floor: load the scan and write an STL with trimesh in a fresh process;"
          " ratio = wall / floor (issue 14: <= 10); peak MB: the customer process's maximum RSS; stage columns:"
          " seconds from summary.json; `uptime` at the end: " + open("/proc/loadavg").read().split()[0] + ")")
    problems = [f"{r['customer']}: status {r['status']}, exit {r['exit']}" for r in rows
                if r["status"] not in BUILT or r["exit"] != EXIT_CODES[r["status"]]]
    if problems:
        print("NOT a timing of finished customers: " + "; ".join(problems))
    if args.batch:
        root = tmp / "batch"
        queue = root / "queue"
        for f in folders:
            if f.parent == REPO / "samples" / "queue":
                shutil.copytree(f, queue / f.name)
        cfg = root / "config.yaml"
        cfg.write_text(f"queue: {queue}\nresults: {root / 'results'}\n")
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "wrinkleproc", "nightly", "--cores", "2", "--config", str(cfg),
                            "--workdir", str(root)], capture_output=True, text=True)
        dt = time.perf_counter() - t0
        batches = sorted((root / "results" / "batches").iterdir()) if (root / "results" / "batches").is_dir() else []
        data = json.loads((batches[-1] / "summary.json").read_text()) if batches else {"customers": []}
        status = {c["customer"]: c["status"] for c in data["customers"]}
        built = [c for c, st in status.items() if st in BUILT and (root / "results" / c / "figurine.stl").exists()]
        print(f"\nnightly batch at --cores 2: exit {r.returncode}, {dt:.0f} s; statuses: "
              + ", ".join(f"{c} {st}" for c, st in status.items()))
        if built:
            print(f"{len(built)} customers built (every stage ran) -> {3600 * len(built) / dt:.0f} customers/hour")
        expected_rc = 1 if any(st in ("rejected", "unprintable", "error") for st in status.values()) else 0
        if r.returncode != expected_rc or len(built) != len(status) or not status:
            problems.append(f"batch: exit {r.returncode}, built {len(built)} of {len(status)}")
            print("NOT a timing of a finished batch: " + problems[-1] + "\n" + (r.stdout + r.stderr)[-2000:])
    shutil.rmtree(tmp, ignore_errors=True)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
