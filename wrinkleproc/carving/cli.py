"""``wrinkleproc carve SCAN STROKES3D OUT_MESH``: carve a mesh outside the pipeline."""

from __future__ import annotations

import argparse
from pathlib import Path

import trimesh

from wrinkleproc.carving.carve import carve_mesh
from wrinkleproc.carving.line import TARGETS
from wrinkleproc.carving.strokes import load_strokes3d
from wrinkleproc.config import load_config, section
from wrinkleproc.errors import InputError, Problem, WrinkleprocError, report_problems
from wrinkleproc.fileio import atomic_path, write_json
from wrinkleproc.folder import customer_id


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scan", help="input mesh in scan units (mm unless strokes3d.json gives mm_per_unit)")
    p.add_argument("strokes3d", help="strokes3d.json written by the projection stage")
    p.add_argument("out_mesh", help="carved mesh to write (PLY)")
    p.add_argument("--k", type=float, default=None, help="refine until edges are <= W(l')/k (config carving.k, 8)")
    p.add_argument("--floor-mm", type=float, default=None, help="never refine below this edge length (0.02 mm)")
    p.add_argument("--target", choices=list(TARGETS), default=None,
                   help="refinement target (config carving.target, graded): graded = sqrt(W w0)/k near the "
                        "line growing where |S| is flat; width = W(l')/k everywhere in the region (the "
                        "method's literal rule); error = sqrt(W w0)/k everywhere")
    p.add_argument("--json", dest="json_out", default=None, help="write per-wrinkle statistics here")
    p.add_argument("--config", default=None, help="configuration file (default config/config.yaml)")


def run(args) -> int:
    scan = Path(args.scan)
    customer = customer_id(scan.resolve().parent)
    try:
        cfg = load_config(args.config)
        ccfg = section(cfg, "carving")
        k = args.k if args.k is not None else float(ccfg["k"])
        floor = args.floor_mm if args.floor_mm is not None else float(ccfg["floor_mm"])
        target = args.target or str(ccfg["target"])
        wrinkles = load_strokes3d(args.strokes3d, section(cfg, "wrinkle_defaults"), customer=customer)
        if not scan.exists():
            raise InputError(Problem(customer, scan.name, "the scan file does not exist.",
                                     "check the path (or run the repair stage first).", "missing-file"))
        try:
            mesh = trimesh.load(str(scan), force="mesh", process=False)
        except Exception as exc:  # noqa: BLE001 - any reader failure is the file's fault
            raise InputError(Problem(customer, scan.name, f"cannot be read as a mesh ({exc}).",
                                     "export the scan again as PLY, OBJ or STL.", "bad-mesh")) from None
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise InputError(Problem(customer, scan.name, "contains no triangles.",
                                     "export the scan again as a triangle mesh.", "bad-mesh"))
        out, res = carve_mesh(mesh, wrinkles, k=k, floor_mm=floor, target=target)
        with atomic_path(args.out_mesh) as tmp:
            out.export(str(tmp), file_type="ply")
        if args.json_out:
            write_json(args.json_out, res.to_json())
    except WrinkleprocError as exc:
        return report_problems(exc)
    print(f"carved {len(wrinkles)} wrinkle(s): {res.triangles_in} -> {res.triangles_out} triangles "
          f"in {res.seconds:.2f} s; wrote {args.out_mesh}")
    for w in res.wrinkles:
        print(f"  {w.id}: L={w.length_mm:.1f} mm, deepest {w.deepest_mm:.3f} mm ({w.deepest_pct_of_d0:.0f}% of d0), "
              f"net volume {w.net_volume_mm3:+.3f} mm3, +{w.triangles_added} triangles")
    return 0
