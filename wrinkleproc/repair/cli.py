"""``wrinkleproc repair IN OUT``: exit 0 repaired, 2 refused (errors.EXIT_CODES), 1 internal error."""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from pathlib import Path

import numpy as np
import trimesh

from wrinkleproc import meshio
from wrinkleproc.budget import Budget, budget_seconds
from wrinkleproc.config import load_config
from wrinkleproc.errors import EXIT_CODES, EXIT_INTERNAL, Problem, WrinkleprocError
from wrinkleproc.fileio import write_json
from wrinkleproc.repair.result import repair_settings
from wrinkleproc.repair.stage import repair_mesh
from wrinkleproc.repair.units import UNITS_MM, size_problem


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="scan mesh (STL, PLY, OBJ, OFF, GLB)")
    parser.add_argument("output", help="repaired solid in millimetres (.stl binary or .ply)")
    parser.add_argument("--units", choices=sorted(UNITS_MM), help="units of the input (default: mm, refused when "
                        "its size says otherwise)")
    parser.add_argument("--json", metavar="REPORT", help="write the repair report as JSON")
    parser.add_argument("--customer", default="", help="customer id for messages (default: the input's folder name)")
    parser.add_argument("--up", type=float, nargs=3, metavar=("X", "Y", "Z"), help="head up direction in scan coordinates")
    parser.add_argument("--forward", type=float, nargs=3, metavar=("X", "Y", "Z"),
                        help="direction the face looks (for --relief-back; default: from the face-only rim)")
    parser.add_argument("--relief-back", type=float, nargs="?", const=0.0, metavar="DEPTH_MM",
                        help="print a relief (order.yaml base: relief): close a face-only scan with a flat back "
                             "(DEPTH_MM behind the frontmost point; default print.repair.relief_depth_mm, else "
                             "through the widest cross-section behind the scan's rim)")
    parser.add_argument("--config", help="configuration file (default config/config.yaml)")


def run(args: argparse.Namespace) -> int:
    """``wrinkleproc repair``: exit 0 repaired, 2 refused (reasons on stderr), 1 internal error
    (``errors.EXIT_CODES``)."""
    name = Path(args.input).name
    # customer folders are named by customer id: default to the input's folder name
    args.customer = args.customer or Path(args.input).resolve().parent.name

    def refuse(problems: list[Problem]) -> int:
        for p in problems:
            print(f"rejected: {p.line()}", file=sys.stderr)
        if args.json:
            write_json(args.json, {"status": "rejected", "problems": [p.to_json() for p in problems]})
        return EXIT_CODES["rejected"]

    try:
        cfg = load_config(args.config)
        settings = repair_settings(cfg)
        mesh = meshio.load_mesh(args.input)
        size = size_problem(mesh.vertices, mesh.faces, args.units, customer=args.customer, file=name)
        if size is not None and size.severity == "error":
            return refuse([size])
        if size is not None:
            print(size.line(), file=sys.stderr)
        if args.units:
            mesh = trimesh.Trimesh(np.asarray(mesh.vertices) * UNITS_MM[args.units], mesh.faces, process=False)
        budget = Budget("repair", budget_seconds("repair", len(mesh.faces), cfg), args.customer, name)
        solid, rep = budget.run(repair_mesh, mesh, customer=args.customer, file=name, up=args.up, forward=args.forward,
                                relief_back=args.relief_back is not None, relief_depth_mm=args.relief_back or None,
                                settings=settings)
    except meshio.MeshFileError as exc:
        return refuse([exc.problem(args.customer)])
    except WrinkleprocError as exc:
        return refuse(exc.problems)
    except Exception as exc:  # noqa: BLE001  # a bug, not bad input: one line for the operator, the traceback on request
        print(f"internal error while repairing {name} ({type(exc).__name__}: {exc}); report it to the developers"
              + ("" if os.environ.get("WRINKLEPROC_DEBUG") else " (WRINKLEPROC_DEBUG=1 shows the traceback)."),
              file=sys.stderr)
        if os.environ.get("WRINKLEPROC_DEBUG"):
            traceback.print_exc()
            print(getattr(exc, "child_traceback", ""), file=sys.stderr)
        return EXIT_INTERNAL
    out = Path(args.output)
    (meshio.save_ply if out.suffix.lower() == ".ply" else meshio.save_stl)(solid, out)
    if args.json:
        write_json(args.json, {"status": "ok", **rep.to_json(), "size_warning": size.to_json() if size else None})
    print(f"repaired {name}: {len(solid.faces)} triangles, volume {rep.proof['volume']:.1f} mm^3 -> {out}")
    for a in rep.actions:
        print(f"  - {a}")
    for w in rep.warnings:
        print(f"  [warning] {w}")
    return EXIT_CODES["ok"]
