#!/usr/bin/env python3
"""Benchmark of the colour stage (issue 19: <= 3 s for a 1M-triangle head).

    python benchmarks/bench_colour.py [--triangles 1000000] [--repeat 3]

A synthetic head (wrinkleproc.synthetic) at about the given triangle count serves as the
scan and, scaled and moved by a scan_to_print matrix, as the final mesh; its photo is
rendered from a known camera (900 x 1200, lit like the samples' photos).  Cases: the scan
with vertex colours (scan source, the photo projected too for the ΔE check) and the scan
without colour (photo + fill).  Table of medians: the colour stage's parts (nearest scan
point, photo projection with ray-cast occlusion and seam smoothing, total) and the 3MF
writer.  Timings are measured on a shared machine; the load average is printed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import types
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wrinkleproc import colour  # noqa: E402
from wrinkleproc.camera import orbit_camera  # noqa: E402
from wrinkleproc.config import load_config, section  # noqa: E402
from wrinkleproc.render import render, vertex_colour_fn  # noqa: E402
from wrinkleproc.synthetic import HeadParams, head_mesh, vertex_colours  # noqa: E402


def params_for(triangles: int) -> HeadParams:
    """Grid sizes giving about ``triangles`` (2 per grid cell; rows = neck + face + dome)."""
    k = np.sqrt(triangles / (2 * 240 * 246))
    return HeadParams(n_theta=int(240 * k), n_face_rows=int(180 * k), n_dome_rows=int(46 * k), n_neck_rows=int(20 * k))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--triangles", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} on {os.cpu_count()} cores")
    p = params_for(args.triangles)
    scan = head_mesh(p)
    rgb = vertex_colours(p)
    M = np.diag([0.33, 0.33, 0.33, 1.0])
    M[:3, 3] = [0.0, 0.0, 61.0]
    final = trimesh.Trimesh(np.asarray(scan.vertices) @ M[:3, :3].T + M[:3, 3], scan.faces, process=False)
    cam = orbit_camera(np.array([0.0, -28.0, 0.0]), 700.0, 10.0, 3.0, focal_px=2200.0, width=900, height=1200)
    photo = render(scan, cam, raking=0.35, colors=vertex_colour_fn(scan, rgb)).image
    al = types.SimpleNamespace(camera=cam, project=cam.project, rays=cam.rays, image_size=(cam.width, cam.height), names=[],
                               photo_points=np.zeros((0, 2)))
    settings = section(load_config(), "colour")
    scan.ray  # noqa: B018 - the Embree scene is built once per mesh in the pipeline too (shared with inspect)
    cases = {"scan vertex colours (+ photo for ΔE)": (np.asarray(scan.vertices), rgb, "vertex"),
             "no scan colour (photo + fill)": None}
    rows = []
    for name, sc in cases.items():
        runs, cpu = [], []
        for _ in range(max(1, args.repeat)):
            c0 = time.process_time()
            res = colour.colour_mesh(final, M, scan_colour=sc, photo=photo, alignment=al, occluder=scan,
                                     settings=settings)
            cpu.append(time.process_time() - c0)
            runs.append(res.timings_s)
        t = time.perf_counter()
        data = colour.export_3mf(final, res.colors)
        t_3mf = time.perf_counter() - t
        med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
        de = res.photo_delta_e
        rows.append([name, len(final.faces), med["nearest"], med["photo"], med["total"], float(np.median(cpu)), t_3mf, len(data) / 1e6,
                     ", ".join(f"{k} {100 * v:.0f}%" for k, v in res.shares.items() if v),
                     f"{de['median_balanced']:.1f} / {de['median_chroma']:.1f}" if de else "–"])
    print(f"\ncolour stage at {len(final.faces):,} triangles, s (median of {args.repeat})\n")
    header = ["case", "triangles", "nearest", "photo (rays + seam)", "stage total", "stage CPU s (all threads)", "3MF write", "3MF MB", "shares",
              "ΔE00 photo vs scan (balanced / chroma)"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in r) + " |")
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
