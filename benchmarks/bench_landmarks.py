#!/usr/bin/env python3
"""Benchmark of the automatic landmarks (issue 13) on real heads and the sample heads.

    python benchmarks/bench_landmarks.py [--quick] [--repeat N] [--refine midline,canthi,...]

Tables (medians; timings measured on a shared machine, the load average is printed):

1. time per customer: model load, photo detection, scan detection (front search, views),
   dense alignment;
2. scan landmarks against independent truth: the ICT mean head's Multi-PIE vertices
   (ict_landmarks_multipie68.json; alare / pogonion have other definitions there and are
   left out), hrtf_head.ply's hand-placed points (tests/fixtures/alignment), the samples'
   synthetic truth (samples/truth);
3. photo landmarks on renders from known cameras (yaw 0/20/35 degrees, focal W and 3W), the
   truth being the truth points projected: error in % of the eye distance, median over names,
   of the photo detector's points and of the scan's landmarks through the dense alignment
   (real heads; the full run adds the samples at yaw 0/20);
4. strokes without landmarks.json: both sides automatic, dense alignment; distance (mm) of
   the stroke points from where the true camera puts them, yaw 0/15/25, with and without EXIF.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wrinkleproc import autolandmarks as al  # noqa: E402
from wrinkleproc import facemesh  # noqa: E402
from wrinkleproc.camera import orbit_camera  # noqa: E402
from wrinkleproc.landmarks import MULTIPIE68, RECOMMENDED  # noqa: E402
from wrinkleproc.projection import front_hits, project_points, resample_polyline  # noqa: E402
from wrinkleproc.render import render  # noqa: E402

SHARED = ROOT.parent / "shared" / "data" / "meshes"
if not SHARED.exists():
    SHARED = Path("/work/shared/data/meshes")
W = 640
EYE_PX = 260.0


def load(path: Path, scale: float = 1.0) -> trimesh.Trimesh:
    m = trimesh.load(path, force="mesh", process=False)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    if scale != 1.0:
        m.apply_scale(scale)
    return m


def heads() -> dict:
    out = {}
    if (SHARED / "ict_generic_neutral_mesh.obj").exists():
        lm = json.loads((SHARED / "ict_landmarks_multipie68.json").read_text())
        truth = {n: np.array(lm["xyz"][i]) * 10.0 for n, i in MULTIPIE68.items()
                 if n not in ("alare_r", "alare_l", "pogonion", "nasion")}
        out["ict (Multi-PIE)"] = (load(SHARED / "ict_generic_neutral_mesh.obj", 10.0), truth, (0, 0, 1), (0, 1, 0))
    if (SHARED / "hrtf_head.ply").exists():
        doc = json.loads((ROOT / "tests" / "fixtures" / "alignment" / "hrtf_head_landmarks.json").read_text())
        truth = {n: np.array(doc["scan"][n]) for n in RECOMMENDED}
        out["hrtf (hand)"] = (load(SHARED / "hrtf_head.ply"), truth, (1, 0, 0), (0, 0, 1))
    return out


def samples() -> dict:
    out = {}
    for t in sorted((ROOT / "samples" / "truth").glob("*.json")):
        doc = json.loads(t.read_text())
        folder = ROOT / "samples" / "queue" / doc["customer"]
        scan = next(f for f in sorted(folder.glob("scan.*")) if f.suffix in (".ply", ".obj", ".stl", ".glb"))
        out[f"sample {doc['customer']}"] = (load(scan, doc["mm_per_unit"]),
                                            {n: np.array(v) for n, v in doc["landmarks_mm"].items()
                                             if n in al.PHOTO_INDEX}, (0, 0, 1), (0, 1, 0))
    return out


def camera(X, front, up, yaw, f_mul):
    f = f_mul * W
    return orbit_camera(X.mean(0), f * 95.0 / EYE_PX, yaw, front=front, up=up, focal_px=f, width=W, height=W)


def photo_case(mesh, X, truth: dict, front, up, yaw: float, f_mul: float, fm):
    """A photo of the head rendered from a known camera, the detector run on it, and the truth
    points as that camera sees them: (camera, photo landmarks, {name: px})."""
    cam = camera(X, front, up, yaw, f_mul)
    ph = al.detect_photo(render(mesh, cam, supersample=2).image, fm=fm)
    return cam, ph, dict(zip(truth, cam.project(X)))


def table(title: str, header: list[str], rows: list[list]) -> None:
    print(f"\n{title}\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in r) + " |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the ICT head and one sample only, fewer cases")
    ap.add_argument("--repeat", type=int, default=3, help="timing repeats (median)")
    ap.add_argument("--samples", action="store_true", help="the sample heads only (tables 1 and 2)")
    ap.add_argument("--refine", help="the scan refinements to run, comma-separated (config autolandmarks.refine; "
                    "default: config/config.yaml's)")
    args = ap.parse_args()
    config = {"autolandmarks": {"refine": [r for r in args.refine.split(",") if r]}} if args.refine is not None else None
    if config:
        print("refine:", ", ".join(config["autolandmarks"]["refine"]) or "none")
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} on {os.cpu_count()} cores")
    t = time.perf_counter()
    fm = facemesh.FaceMesh()
    t_load = time.perf_counter() - t
    cases = samples() if args.samples else {**heads(), **samples()}
    if args.quick:
        cases = {k: v for i, (k, v) in enumerate(cases.items()) if k.startswith("ict") or k == "sample alice-frontal"}

    timing_rows, scan_rows, scan_res = [], [], {}
    for name, (mesh, truth, front, up) in cases.items():
        X = np.array(list(truth.values()))
        img = render(mesh, camera(X, front, up, 0, 1), supersample=2).image
        tp, ts, tf, ta, cpu = [], [], [], [], []
        for _ in range(max(1, args.repeat)):
            c0 = time.process_time()
            t = time.perf_counter()
            photo = al.detect_photo(img, fm=fm)
            tp.append(time.perf_counter() - t)
            t = time.perf_counter()
            scan = al.detect_scan(mesh, fm=fm, config=config)
            ts.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c0)
            tf.append(scan.info.get("front_search_s", float("nan")))
            t = time.perf_counter()
            if photo.points and scan.points:
                al.align_automatic(photo, scan, (W, W), check=False, mesh=mesh, fm=fm)
            ta.append(time.perf_counter() - t)
        scan_res[name] = scan
        timing_rows.append([name, len(mesh.faces), float(np.median(tp)), float(np.median(tf)),
                            float(np.median(ts)), float(np.median(tp) + np.median(ts)), float(np.median(cpu)),
                            float(np.median(ta))])
        err = {n: float(np.linalg.norm(scan.points[n] - truth[n])) for n in truth if n in scan.points}
        groups = {"exo": ("exocanthion_r", "exocanthion_l"), "endo": ("endocanthion_r", "endocanthion_l"),
                  "prn": ("pronasale",), "al": ("alare_r", "alare_l"), "sn": ("subnasale",),
                  "ch": ("cheilion_r", "cheilion_l"), "ls/li": ("labrale_superius", "labrale_inferius"),
                  "pg": ("pogonion",)}
        row = [name, "yes" if scan.trusted else "no: " + ",".join(p.code.replace("auto-landmarks-", "")
                                                                 for p in scan.problems)]
        for g in groups.values():
            v = [err[n] for n in g if n in err]
            row.append(float(np.mean(v)) if v else "–")
        scan_rows.append(row)
    table(f"1. time per customer, s (median of {args.repeat}; model load {t_load:.2f} s once per process)",
          ["head", "triangles", "photo", "scan: front search", "scan: total", "detection total (wall)",
           "detection CPU s (all threads)", "dense alignment"],
          timing_rows)
    table("2. scan landmarks: mean error per group, mm (issue 13: 2 mm for exo, endo, prn, ch, ls/li; 3 mm for "
          "al, sn, pg)", ["head", "trusted", "exo", "endo", "prn", "al", "sn", "ch", "ls/li", "pg"], scan_rows)

    photo_rows, stroke_rows = [], []
    real = {k: v for k, v in cases.items() if not k.startswith("sample")}
    # photo table: the real heads, and (full run) the samples at yaw 0 / 20
    photo_cases = cases if not args.quick else real
    for name, (mesh, truth, front, up) in photo_cases.items():
        X = np.array(list(truth.values()))
        for yaw in ((0, 20) if args.quick or name.startswith("sample") else (0, 20, 35)):
            for f_mul in (1, 3):
                cam, ph, P = photo_case(mesh, X, truth, front, up, yaw, f_mul, fm)
                eye = np.linalg.norm(P["exocanthion_l"] - P["exocanthion_r"])
                e = [100 * np.linalg.norm(ph.points[n] - P[n]) / eye for n in truth if n in ph.points]
                row = [name, yaw, f"{f_mul}W", float(np.median(e)), float(np.max(e))]
                for exif in (True, False):  # the scan's landmarks through the dense alignment
                    res = al.align_automatic(ph, scan_res[name], (W, W), focal_px=cam.focal_px if exif else None,
                                             focal_source="exif", check=False, mesh=mesh, fm=fm)
                    proj = al.photo_from_scan(scan_res[name], res, (W, W))
                    row.append(float(np.median([100 * np.linalg.norm(np.array(proj[n]) - P[n]) / eye
                                                for n in truth if n in proj])))
                photo_rows.append(row)
    for name, (mesh, truth, front, up) in real.items():
        X = np.array(list(truth.values()))
        scan = scan_res[name]
        for yaw in ((0, 25) if args.quick else (0, 15, 25)):
            for f_mul in (1, 3):
                cam, ph, P = photo_case(mesh, X, truth, front, up, yaw, f_mul, fm)
                ed = np.linalg.norm(P["exocanthion_l"] - P["exocanthion_r"])
                mid = 0.5 * (P["endocanthion_r"] + P["endocanthion_l"])
                strokes = [np.array([[P["exocanthion_r"][0], mid[1] - 0.35 * ed], [mid[0], mid[1] - 0.4 * ed],
                                     [P["exocanthion_l"][0], mid[1] - 0.35 * ed]]),
                           np.array([P["exocanthion_l"] + [0.05 * ed, 0], P["exocanthion_l"] + [0.2 * ed, 0.1 * ed]]),
                           np.array([P["cheilion_r"] + [-0.1 * ed, -0.25 * ed], P["cheilion_r"] + [-0.08 * ed, 0]])]
                px = np.vstack([resample_polyline(s, 1.0) for s in strokes])
                o, d = cam.rays(px)
                ft, pt = front_hits(mesh, o, d)
                for exif in (True, False):
                    res = al.align_automatic(ph, scan, (W, W), focal_px=cam.focal_px if exif else None,
                                             focal_source="exif", check=False, mesh=mesh, fm=fm)
                    fe, pe = project_points(mesh, res, px)
                    ok = (ft >= 0) & (fe >= 0)
                    err = np.linalg.norm(pe[ok] - pt[ok], axis=1)
                    stroke_rows.append([name, yaw, f"{f_mul}W", "yes" if exif else "no",
                                        f"{res.focal_px:.0f}" if res.focal_px else "–",
                                        float(np.median(err)), float(np.percentile(err, 95))])
    table("3. photo landmarks on renders from known cameras: error in % of the eye distance (issue 13: median "
          "over names within 2 %); the photo detector's own points, and the scan's landmarks through the dense "
          "alignment (what landmarks.auto.json gives without landmarks.json)",
          ["head", "yaw", "focal", "detector median %", "detector max %", "from scan, EXIF: median %",
           "from scan, no EXIF: median %"], photo_rows)
    table("4. strokes without landmarks.json (issue 13: median within 0.5 mm)",
          ["head", "yaw", "focal", "EXIF", "focal used px", "median mm", "p95 mm"], stroke_rows)
    if stroke_rows:
        print(f"\npooled median of the per-case medians: {np.median([r[5] for r in stroke_rows]):.2f} mm")


if __name__ == "__main__":
    main()
