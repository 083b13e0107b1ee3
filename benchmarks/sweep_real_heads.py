#!/usr/bin/env python3
"""The real heads of ../shared/data as customers, through `wrinkleproc process`, on every printer.

    python benchmarks/sweep_real_heads.py [--heads hrtf,nefertiti] [--printers sandstone_color,mjf_pa12]
                                          [--height 100] [--auto] [--keep DIR]

Each head of tests/fixtures/suggest/real_heads.json (the mesh, its units, forward and up axes and
hand-placed landmarks) becomes a customer folder: the scan in mm, a photo rendered from a known
frontal camera (with its EXIF focal), landmarks.json (the fixture's points and their projections;
``--auto``: none, the automatic landmarks), and nine strokes drawn relative to the projected
landmarks as an operator would (three forehead lines, two crow's feet fanning out of each eye
corner, two nasolabial folds).  order.yaml: the printer, ``--height`` mm, a flat base (closed
heads; face-only scans: ``base: relief``).  One `wrinkleproc process --no-report` per head and
printer, in its own process.  Prints one row each: status, the checks that did not pass (the
wrinkle-detail warnings counted apart), wrinkles visible, measured / planned printed depth on the
STL (min-max), the wrinkles whose gain was given back for a fold, seconds.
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

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
FIXTURE = ROOT / "tests" / "fixtures" / "suggest" / "real_heads.json"
PRINTERS = ("sandstone_color", "mjf_pa12", "sla_resin", "polyjet_color", "fdm_pla")
NAMES = ("exocanthion_r", "exocanthion_l", "endocanthion_r", "endocanthion_l", "pronasale", "alare_r", "alare_l",
         "subnasale", "cheilion_r", "cheilion_l", "labrale_superius", "labrale_inferius", "pogonion")


def strokes_from(P: dict) -> list[dict]:
    """Nine strokes (photo px) placed relative to the projected landmarks ``P`` (name -> (2,))."""
    eye = float(np.linalg.norm(P["exocanthion_l"] - P["exocanthion_r"]))
    mid_eyes = 0.5 * (P["exocanthion_l"] + P["exocanthion_r"])
    gl = P.get("glabella", mid_eyes + np.array([0.0, -0.25 * eye]))

    def line(a, b, n=8):
        return [[float(x) for x in a + (b - a) * t] for t in np.linspace(0, 1, n)]

    up = np.array([0.0, -1.0])
    out = []
    for i, (h, half, d, w) in enumerate(((0.25, 0.35, 0.5, 1.4), (0.42, 0.32, 0.4, 1.2), (0.58, 0.28, 0.35, 1.1))):
        m = gl + up * h * eye
        out.append({"id": f"forehead-{i + 1}", "points": line(m - [half * eye, 0], m + [half * eye, 0]),
                    "depth_mm": d, "width_mm": w, "A": 20, "B": 80})
    for side in ("r", "l"):
        ex = P[f"exocanthion_{side}"]
        o = np.sign(ex[0] - gl[0])
        a = ex + [o * 0.05 * eye, 0]
        for j, dy in enumerate((-0.08, 0.08)):  # two crow's feet out of one point, as they fan out
            out.append({"id": f"crowsfeet-{side}-{j + 1}", "points": line(a, a + [o * 0.12 * eye, dy * eye], 5),
                        "depth_mm": 0.3, "width_mm": 0.8, "A": 0, "B": 30})
    for side in ("r", "l"):
        al, ch = P[f"alare_{side}"], P[f"cheilion_{side}"]
        o = np.sign(al[0] - gl[0])
        out.append({"id": f"nasolabial-{side}", "points": line(al + [o * 0.06 * eye, 0.02 * eye],
                                                               ch + [o * 0.08 * eye, 0.02 * eye], 6),
                    "depth_mm": 0.7, "width_mm": 2.2, "alpha": 0.4, "A": 10, "B": 70,
                    "bulge": "right" if side == "r" else "left"})
    return out


def make_customer(folder: Path, name: str, spec: dict, printer: str, height: float, auto: bool) -> None:
    import trimesh
    from PIL import Image

    sys.path.insert(0, str(ROOT / "samples"))
    from make_samples import camera_exif

    from wrinkleproc.camera import orbit_camera
    from wrinkleproc.fileio import sha256_file
    from wrinkleproc.render import render

    mesh = trimesh.load(SHARED / spec["mesh"], force="mesh", process=False)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    k = float(spec["mm_per_unit"])
    mesh.apply_scale(k)
    L = {n: np.asarray(p, dtype=np.float64) * k for n, p in spec["landmarks"].items()}
    centre = 0.5 * (L["exocanthion_r"] + L["exocanthion_l"])
    cam = orbit_camera(centre, 600.0, 5.0, 10.0, front=spec["forward"], up=spec["up"], focal_px=2400.0,
                       width=960, height=1200)
    img = render(mesh, cam, raking=0.4, background=(214, 219, 226)).image
    names = [n for n in (*NAMES, "glabella") if n in L]
    P = dict(zip(names, cam.project(np.array([L[n] for n in names]))))
    folder.mkdir(parents=True)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=92, exif=camera_exif(cam))
    (folder / "photo.jpg").write_bytes(buf.getvalue())
    mesh.export(folder / "scan.ply", encoding="binary")
    if not auto:
        marks = [n for n in NAMES if n in L]
        (folder / "landmarks.json").write_text(json.dumps({"photo": {n: P[n].round(2).tolist() for n in marks},
                                                           "scan": {n: L[n].tolist() for n in marks}}))
    (folder / "strokes.json").write_text(json.dumps({"wrinkles": strokes_from(P)}))
    base = "flat" if mesh.is_watertight or name == "demosthenes" else "relief"  # a bust with a neck hole: flat
    (folder / "order.yaml").write_text(f"printer: {printer}\nheight_mm: {height:g}\nbase: {base}\nscan_units: mm\n")
    (folder / "READY").write_text(json.dumps({"files": {p.name: sha256_file(p) for p in sorted(folder.iterdir())}}))


def row(name: str, printer: str, out: Path, rc: int, seconds: float) -> str:
    p = out / "summary.json"
    if not p.exists():
        return f"| {name} | {printer} | exit {rc}, no summary | | | | | {seconds:.0f} |"
    s = json.loads(p.read_text())
    ws = s.get("wrinkles", [])
    detail = sum(1 for c in s.get("checks", []) if c["name"].startswith("wrinkle_detail") and c["status"] != "pass")
    other = [f"{c['name']} {c['status']}" for c in s.get("checks", [])
             if c["status"] != "pass" and not c["name"].startswith("wrinkle_detail")]
    ratio = [w["measured_depth_mm"] / w["printed_depth_mm"] for w in ws
             if w.get("measured_depth_mm") and w.get("printed_depth_mm")]
    folds = [w["id"] for w in ws if w.get("gain_limited_by") == "fold"]
    why = "; ".join(s.get("reasons", []))[:160] if s.get("status") == "rejected" else ""
    return (f"| {name} | {printer} | {s.get('status')}{(': ' + why) if why else ''} | {', '.join(other) or '-'} "
            f"({detail} wrinkle-detail warnings) | {sum(bool(w.get('visible')) for w in ws)}/{len(ws)} | "
            + (f"{min(ratio):.3f}-{max(ratio):.3f}" if ratio else "-")
            + f" | {', '.join(folds) or '-'} | {seconds:.0f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--heads", default=None, help="comma-separated (default: every head of the fixture)")
    ap.add_argument("--printers", default=",".join(PRINTERS))
    ap.add_argument("--height", type=float, default=100.0)
    ap.add_argument("--auto", action="store_true", help="no landmarks.json: the automatic landmarks")
    ap.add_argument("--keep", type=Path, default=None, help="build the folders and results here (kept)")
    args = ap.parse_args(argv)
    if not FIXTURE.exists() or not SHARED.exists():
        print("skipped: ../shared/data or the head fixture not found")
        return 0
    spec = json.loads(FIXTURE.read_text())["heads"]
    heads = args.heads.split(",") if args.heads else list(spec)
    work = args.keep or Path(tempfile.mkdtemp(prefix="sweep-heads-"))
    print(f"| head | printer | status | other checks not passed | visible | measured / planned depth | "
          f"gain given back (fold) | s |\n|---|---|---|---|---|---|---|---|", flush=True)
    try:
        for name in heads:
            for printer in args.printers.split(","):
                folder, out = work / "queue" / f"{name}-{printer}", work / "results" / f"{name}-{printer}"
                shutil.rmtree(folder, ignore_errors=True)
                shutil.rmtree(out, ignore_errors=True)
                make_customer(folder, name, spec[name], printer, args.height, args.auto)
                t = time.perf_counter()
                rc = subprocess.run([sys.executable, "-m", "wrinkleproc", "process", str(folder), "--out", str(out),
                                     "--no-report"], capture_output=True, text=True, cwd=ROOT).returncode
                print(row(name, printer, out, rc, time.perf_counter() - t), flush=True)
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
