#!/usr/bin/env python3
"""Soak benchmark: a queue of N customers (default 50; 10% broken, at least one of each broken kind)
processed twice with ``wrinkleproc nightly --cores 2``.

    python benchmarks/bench_soak.py                      # 50 customers, sample-resolution scans (long)
    python benchmarks/bench_soak.py --scan low --fast    # low-resolution scans, coarse carving (minutes)

The customers are the three sample heads (samples/make_samples.py) with varied orders (printer,
height or scale, base), varied stroke subsets and wrinkle depths/widths.  The broken ones rotate
through all seven kinds (so a queue has at least seven broken folders): truncated photo, zero-byte
scan, A > B, NaN landmark literal, a checksum mismatch, a symlink leading out of the folder, a folder
name with a space.

Prints a table: wall time, throughput of *built* customers (every stage ran: ok, warn or
unprintable; rejected and skipped folders are not counted), peak memory (whole process tree,
sampled; and the largest single job), statuses; and checks that every broken folder is rejected
and no good one is, that the second run does no work (phase 1 "Nothing to be done", no
summary.json rewritten) and that the queue is byte-identical after both runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "samples"))

from wrinkleproc.fileio import folder_fingerprint as snapshot  # noqa: E402
from wrinkleproc.fileio import sha256_file  # noqa: E402

SAMPLES = ("alice-frontal", "bruno-turned", "chen-close")
PRINTERS = ("sandstone_color", "mjf_pa12", "sla_resin")
BROKEN = ("truncated-photo", "zero-byte-scan", "a-greater-than-b", "nan-landmark", "checksum-mismatch",
          "symlink-outside", "bad name")
BUILT = ("ok", "warn", "unprintable")  # every stage ran and an STL exists


def low_res_scans(tmp: Path) -> dict[str, Path]:
    """The sample heads at low resolution (same shape, same units and format as the sample)."""
    import make_samples

    out = {}
    for spec in make_samples.CUSTOMERS:
        p = dataclasses.replace(spec["head"], n_theta=96, n_face_rows=80, n_dome_rows=24)
        path = tmp / spec["id"] / spec["scan"]
        path.parent.mkdir(parents=True)
        make_samples.write_scan(p, path, spec["units"])  # geometry only: the low-res scan replaces the sample's
        out[spec["id"]] = path
    return out


def manifest(folder: Path) -> None:
    files = {p.name: sha256_file(p) for p in sorted(folder.iterdir()) if p.is_file() and p.name != "READY"}
    (folder / "READY").write_text(json.dumps({"files": files}))


def make_queue(queue: Path, n: int, broken_frac: float, scans: dict[str, Path] | None, seed: int = 7) -> dict:
    rng = np.random.default_rng(seed)
    # every broken kind at least once (when the queue is long enough), else the fraction asked for
    n_broken = min(n, max(int(round(n * broken_frac)), len(BROKEN) if broken_frac > 0 else 0))
    broken_at = set(np.linspace(0, n - 1, n_broken).round().astype(int)) if n_broken else set()
    kinds = {}
    for i in range(n):
        src = REPO / "samples" / "queue" / SAMPLES[i % 3]
        kind = BROKEN[len(kinds) % len(BROKEN)] if i in broken_at else None
        cid = f"soak-{i:03d}" if kind != "bad name" else f"soak {i:03d}"
        f = queue / cid
        shutil.copytree(src, f)
        if scans:
            for p in f.glob("scan.*"):
                p.unlink()
            shutil.copyfile(scans[src.name], f / scans[src.name].name)
        order = {"printer": PRINTERS[int(rng.integers(3))], "base": ["flat", "plinth", "none"][int(rng.integers(3))],
                 "reference": f"SO-{5000 + i}"}
        if src.name == "chen-close":
            order["scan_units"] = "cm"
        if rng.random() < 0.5:
            order["height_mm"] = float(rng.choice([80, 100, 140, 180]))
        else:
            order["scale"] = float(rng.choice([0.3, 0.4, 0.5]))
        (f / "order.yaml").write_text("".join(f"{k}: {v}\n" for k, v in order.items()))
        strokes = json.loads((f / "strokes.json").read_text())
        keep = [w for w in strokes["wrinkles"] if rng.random() < 0.6] or strokes["wrinkles"][:1]
        for w in keep:
            w["depth_mm"] = round(float(rng.uniform(0.2, 0.9)), 2)
            w["width_mm"] = round(float(rng.uniform(0.8, 2.5)), 2)
        strokes["wrinkles"] = keep
        (f / "strokes.json").write_text(json.dumps(strokes, indent=1))
        manifest(f)
        if kind == "truncated-photo":
            (f / "photo.jpg").write_bytes((f / "photo.jpg").read_bytes()[:4000])
            manifest(f)
        elif kind == "zero-byte-scan":
            next(f.glob("scan.*")).write_bytes(b"")
            manifest(f)
        elif kind == "a-greater-than-b":
            strokes["wrinkles"][0].update(A=30, B=0)
            (f / "strokes.json").write_text(json.dumps(strokes))
            manifest(f)
        elif kind == "nan-landmark":
            (f / "landmarks.json").write_text((f / "landmarks.json").read_text().replace("[", "[NaN, ", 1))
            manifest(f)
        elif kind == "checksum-mismatch":
            (f / "strokes.json").write_text((f / "strokes.json").read_text() + "\n")
        elif kind == "symlink-outside":
            (f / "photo.jpg").unlink()
            os.symlink(src / "photo.jpg", f / "photo.jpg")
            manifest(f)
        if kind:
            kinds[cid] = kind
    return kinds


class TreeMemory(threading.Thread):
    """Peak resident memory of a process and all its descendants, sampled every ``dt`` s."""

    def __init__(self, pid: int, dt: float = 0.5):
        super().__init__(daemon=True)
        self.pid, self.dt, self.peak_total, self.peak_single, self.stop = pid, dt, 0, 0, False

    def run(self):
        import psutil

        try:
            root = psutil.Process(self.pid)
        except psutil.NoSuchProcess:
            return
        while not self.stop:
            total = 0
            try:
                procs = [root, *root.children(recursive=True)]
            except psutil.NoSuchProcess:
                break
            for p in procs:
                try:
                    rss = p.memory_info().rss
                except (psutil.NoSuchProcess, psutil.AccessDenied):
                    continue
                total += rss
                self.peak_single = max(self.peak_single, rss)
            self.peak_total = max(self.peak_total, total)
            time.sleep(self.dt)


def nightly(root: Path, cfg: Path, cores: int) -> dict:
    t0 = time.time()
    p = subprocess.Popen([sys.executable, "-m", "wrinkleproc", "nightly", "--cores", str(cores), "--config", str(cfg),
                          "--workdir", str(root)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    mon = TreeMemory(p.pid)
    mon.start()
    out, _ = p.communicate()
    mon.stop = True
    mon.join()
    wall = time.time() - t0
    batch = sorted((root / "results" / "batches").iterdir())[-1]
    return {"rc": p.returncode, "out": out, "wall_s": wall, "peak_tree_mb": mon.peak_total / 1e6,
            "peak_job_mb": mon.peak_single / 1e6, "log": (batch / "nightly.log").read_text(),
            "summary": json.loads((batch / "summary.json").read_text())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--broken-frac", type=float, default=0.1)
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--scan", choices=("sample", "low"), default="sample",
                    help="sample: the sample scans (110-130k triangles); low: the same heads at ~20k triangles")
    ap.add_argument("--fast", action="store_true", help="coarse carving (k 2, floor 0.5 mm): less work per customer")
    ap.add_argument("--root", help="work folder (default: a new temporary folder, removed unless --keep)")
    ap.add_argument("--keep", action="store_true")
    a = ap.parse_args()

    root = Path(a.root) if a.root else Path(tempfile.mkdtemp(prefix="wrinkleproc-soak-"))
    root.mkdir(parents=True, exist_ok=True)
    queue = root / "queue"
    scans = low_res_scans(root / "lowres") if a.scan == "low" else None
    kinds = make_queue(queue, a.n, a.broken_frac, scans)
    before = snapshot(queue)
    cfg = root / "config.yaml"
    cfg.write_text(f"queue: {queue}\nresults: {root / 'results'}\n" +
                   ("carving:\n  k: 2\n  floor_mm: 0.5\n" if a.fast else ""))
    print(f"queue: {a.n} customers ({len(kinds)} broken: {', '.join(sorted(set(kinds.values())))}), "
          f"scans: {a.scan}, carving: {'coarse' if a.fast else 'config'}, cores {a.cores}, in {root}", flush=True)

    runs = []
    for label in ("first", "second"):
        r = nightly(root, cfg, a.cores)
        r["label"] = label
        runs.append(r)
        print(f"{label} run: exit {r['rc']}, {r['wall_s']:.0f} s", flush=True)
    first, second = runs
    stamps_ok = True
    # the second run: phase 1 had nothing to do, and no customer's summary.json is newer than the first run's end
    # one Snakemake call per part ('+ snakemake ...'; an --unlock first only after a killed run):
    # phase 1 is the one with --keep-going
    parts = re.split(r"^\+ ", second["log"], flags=re.M)
    phase1 = next((p for p in parts if "--keep-going" in p.split("\n", 1)[0]), second["log"])
    nothing = "Nothing to be done" in phase1
    jobs2 = [int(x) for x in re.findall(r"^(?:build|validate)\s+(\d+)$", phase1, flags=re.M)]
    t_first_end = time.time() - second["wall_s"]
    for s in (root / "results").glob("*/summary.json"):
        if s.stat().st_mtime > t_first_end:
            stamps_ok = False
    counts = first["summary"]["counts"]
    rows = {c["customer"]: c for c in first["summary"]["customers"]}
    built_first = sorted(c for c, r in rows.items() if r["status"] in BUILT and (root / "results" / c / "figurine.stl").exists())
    broken_ok = {c: rows.get(c, {}).get("status") for c in kinds}
    broken_missed = {c: st for c, st in broken_ok.items() if st != "rejected"}
    good_rejected = sorted(c for c, r in rows.items() if c not in kinds and r["status"] not in BUILT)
    kinds_made = sorted(set(kinds.values()))
    print()
    print("| run | wall (s) | customers built | built per hour | folders | peak memory, process tree (MB) "
          "| largest job (MB) | exit |")
    print("|---|---|---|---|---|---|---|---|")
    for r in runs:
        built = len(built_first) if r is first else 0  # the second run builds nothing (checked below)
        thr = f"{3600 * built / r['wall_s']:.0f}" if built else "—"
        print(f"| {r['label']} | {r['wall_s']:.0f} | {built} | {thr} | {len(r['summary']['customers'])} "
              f"| {r['peak_tree_mb']:.0f} | {r['peak_job_mb']:.0f} | {r['rc']} |")
    print()
    print("built per hour counts customers whose every stage ran (ok, warn, unprintable, with an STL); "
          "rejected and skipped folders cost time but are not counted")
    print("statuses (first run): " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    print(f"broken kinds made: {len(kinds_made)} of {len(BROKEN)} ({', '.join(kinds_made)})")
    print(f"broken folders rejected: {len(kinds) - len(broken_missed)} of {len(kinds)}"
          + (f"; NOT rejected: {broken_missed}" if broken_missed else ""))
    print(f"good folders not built: {good_rejected or 'none'}")
    print(f"second run does no work: phase 1 'Nothing to be done' = {nothing}, jobs {jobs2 or 0}, "
          f"no summary.json rewritten = {stamps_ok}")
    same = snapshot(queue) == before
    print(f"queue byte-identical after both runs: {same}")
    if not a.keep and not a.root:
        shutil.rmtree(root, ignore_errors=True)
    ok = nothing and stamps_ok and same and not broken_missed and not good_rejected
    ok = ok and (len(kinds_made) == len(BROKEN) or a.n < len(BROKEN) or a.broken_frac == 0)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
