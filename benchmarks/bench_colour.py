#!/usr/bin/env python3
"""Benchmark of the colour stage (issue 19: <= 3 s for a 1M-triangle head).

    python benchmarks/bench_colour.py [--triangles 1000000] [--repeat 3]

A synthetic head (wrinkleproc.synthetic) at about the given triangle count serves as the
scan and, scaled and moved by a scan_to_print matrix, as the final mesh; its photo is
rendered from a known camera (900 x 1200, lit like the samples' photos).  Cases: the scan
as a binary PLY with vertex colours (scan source, the photo projected too for the ΔE check)
and without colour (photo + fill); with --texture also a textured OBJ.  Each run is the
pipeline's stage_colour: colour the final mesh, write figurine.3mf (the scan file's own colour
is read once, with the scan, at validation: its extra cost there is a column).  Table of
medians: the parts (nearest scan point, photo projection with ray-cast occlusion and seam
smoothing, colour_mesh, the 3MF writer) and the stage's wall time and CPU time.  Timings are measured on a shared machine; the load average is printed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wrinkleproc import colour, meshio  # noqa: E402
from wrinkleproc.camera import orbit_camera  # noqa: E402
from wrinkleproc.config import load_config, section  # noqa: E402
from wrinkleproc.render import render, vertex_colour_fn  # noqa: E402
from wrinkleproc.synthetic import HeadParams, head_mesh, vertex_colours  # noqa: E402

sys.path.insert(0, str(ROOT / "samples"))
from make_samples import write_scan  # noqa: E402  (the samples' scan writer: OBJ + MTL + PNG)


def params_for(triangles: int) -> HeadParams:
    """Grid sizes giving about ``triangles`` (2 per grid cell; rows = neck + face + dome)."""
    k = np.sqrt(triangles / (2 * 240 * 246))
    return HeadParams(n_theta=int(240 * k), n_face_rows=int(180 * k), n_dome_rows=int(46 * k), n_neck_rows=int(20 * k))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--triangles", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--texture", action="store_true", help="also a textured OBJ scan (its parse: ~4 s per load)")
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
    tmp = Path(tempfile.mkdtemp(prefix="bench_colour_"))
    coloured, plain = tmp / "scan.ply", tmp / "plain.ply"
    scan.export(plain, encoding="binary")
    painted = trimesh.Trimesh(scan.vertices, scan.faces, process=False)
    painted.visual = trimesh.visual.ColorVisuals(painted, vertex_colors=np.column_stack(
        [np.round(rgb * 255).astype(np.uint8), np.full(len(rgb), 255, np.uint8)]))
    painted.export(coloured, encoding="binary")
    cases = {"scan vertex colours (+ photo for ΔE)": coloured, "no scan colour (photo + fill)": plain}
    if args.texture:
        textured = tmp / "scan.obj"
        write_scan(p, textured, "mm", "texture", texture_size=(2048, 2048))
        cases["scan texture, OBJ (+ photo for ΔE)"] = textured
    rows = []
    for name, path in cases.items():
        runs, cpu, reads, writes, walls = [], [], [], [], []
        for _ in range(max(1, args.repeat)):
            # validation reads the scan's colour with the scan (meshio.load_scan): its cost there
            t = time.perf_counter()
            meshio.load_scan(path, colour=False)
            t_plain = time.perf_counter() - t
            t = time.perf_counter()
            _, got = meshio.load_scan(path, colour=True)
            reads.append(time.perf_counter() - t - t_plain)
            sc = None if got is None else (got[0], np.round(got[1] * 255).astype(np.uint8), got[2])
            # the pipeline's stage_colour: colour the final mesh, write figurine.3mf
            w0, c0 = time.perf_counter(), time.process_time()
            if sc is not None:
                sc = (sc[0], sc[1] / 255.0, sc[2])
            res = colour.colour_mesh(final, M, scan_colour=sc, photo=photo, alignment=al, occluder=scan,
                                     settings=settings)
            t = time.perf_counter()
            out = colour.write_colour(final, res.colors, tmp, "3mf")
            writes.append(time.perf_counter() - t)
            walls.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
            runs.append(res.timings_s)
        med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
        de = res.photo_delta_e
        rows.append([name, len(final.faces), float(np.median(reads)), med["nearest"], med["photo"], med["total"],
                     float(np.median(writes)), float(np.median(walls)), float(np.median(cpu)), out.stat().st_size / 1e6,
                     ", ".join(f"{k} {100 * v:.0f}%" for k, v in res.shares.items() if v),
                     f"{de['median_balanced']:.1f} / {de['median_chroma']:.1f}" if de else "–"])
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"\ncolour stage at {len(final.faces):,} triangles as the pipeline runs it, s (median of {args.repeat})\n")
    header = ["case", "triangles", "validation: + colour read", "nearest", "photo (rays + seam)", "colour_mesh", "3MF write",
              "stage (colour + write)", "stage CPU s (all threads)", "3MF MB", "shares",
              "ΔE00 photo vs scan (balanced / chroma)"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in r) + " |")
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
