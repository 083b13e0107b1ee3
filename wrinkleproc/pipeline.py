"""Every stage for one customer (``wrinkleproc process``; the Snakemake build job calls it too).

    validate -> align + project -> repair -> carve -> layout -> export STL -> inspect
             -> previews -> report.html / report.pdf -> summary.json (written last)

Repair comes before carving: the wrinkles are carved into a closed solid (carving keeps a
closed mesh closed), so no later repair can smooth a groove away.  ``summary.json`` is the
job's completion marker: it is written last, atomically, whatever the outcome; every
other file is written atomically too, so a killed run leaves no truncated output under a
final name.  Statuses and exit codes: ok / warn -> 0, rejected -> 2, unprintable -> 3,
error -> 1.
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import shutil
import sys
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wrinkleproc.errors import WrinkleprocError

EXIT_CODES = {"ok": 0, "warn": 0, "rejected": 2, "unprintable": 3, "error": 1}
#: files a build writes into the customer's result folder (cleaned before a rebuild)
OUTPUTS = ("figurine.stl", "report.html", "report.pdf", "summary.json", "alignment.json", "strokes3d.json",
           "carved.ply", "overlay.png", "inspection.json", "thickness.npy", "previews")

log = logging.getLogger("wrinkleproc")


def versions() -> dict:
    """Software versions for the summary and the batch header."""
    import importlib.metadata as md

    out = {"wrinkleproc": None, "python": platform.python_version()}
    for pkg in ("wrinkleproc", "numpy", "scipy", "trimesh", "manifold3d", "pymeshlab", "opencv-contrib-python-headless",
                "embreex", "snakemake"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


@dataclass
class Timer:
    timings: dict = field(default_factory=dict)
    current: str = ""

    @contextmanager
    def __call__(self, name: str):
        self.current = name
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = round(self.timings.get(name, 0.0) + time.perf_counter() - t0, 3)


def head_frame(landmarks_mm: dict, camera_up=None) -> tuple[np.ndarray, np.ndarray] | None:
    """(up, forward) unit vectors of the head in scan coordinates.

    left = exocanthion_l - exocanthion_r (the most reliable pair); up = the photo's up
    direction (``camera_up``, from the alignment: portraits are taken upright) made
    orthogonal to left, or without it the direction from the mouth to the eyes (tilted
    back by the face's profile, ~10-15 degrees); forward = left x up (x left, y up,
    z forward is right-handed).
    """
    s = {k: np.asarray(v, float) for k, v in landmarks_mm.items()}
    if "exocanthion_r" not in s or "exocanthion_l" not in s:
        return None
    left = s["exocanthion_l"] - s["exocanthion_r"]
    left /= np.linalg.norm(left)
    if camera_up is not None:
        up = np.asarray(camera_up, float).copy()
    else:
        low = [s[n] for n in ("cheilion_r", "cheilion_l", "labrale_superius", "labrale_inferius", "subnasale",
                              "pogonion") if n in s]
        if not low:
            return None
        up = 0.5 * (s["exocanthion_l"] + s["exocanthion_r"]) - np.mean(low, axis=0)
    up -= np.dot(up, left) * left
    if np.linalg.norm(up) < 1e-9:
        return None
    up /= np.linalg.norm(up)
    fwd = np.cross(left, up)
    return up, fwd


def _clean(out_dir: Path) -> None:
    for name in OUTPUTS:
        p = out_dir / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    for p in out_dir.glob(".tmp-*"):  # half-written files a killed run left (never read: not final names)
        if p.is_file():
            p.unlink()


def process_customer(customer_dir: str | Path, out_dir: str | Path, *, config: dict | None = None,
                     printer: str | None = None, render_previews: bool = True) -> dict:
    """Run every stage for one customer folder; write the outputs into ``out_dir``.

    Never raises for bad input: the returned (and written) summary says ``rejected`` with
    operator-facing reasons.  Internal errors give status ``error`` with the traceback in
    the log.  Returns the summary dict (see README, "Outputs").
    """
    from wrinkleproc.config import load_config, load_printers

    config = config if config is not None else load_config()
    customer_dir, out_dir = Path(customer_dir), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _clean(out_dir)
    timer = Timer()
    summary: dict = {
        "customer": customer_dir.name, "status": "error", "reasons": [], "warnings": [],
        "printer": None, "order": {}, "alignment": None, "wrinkles": [], "mesh": None, "checks": [],
        "verdict": None, "scan_to_print": None, "timings_s": timer.timings, "versions": versions(),
        "outputs": {}, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    ctx: dict = {}
    try:
        _run_stages(customer_dir, out_dir, config, printer, timer, summary, ctx, load_printers)
    except WrinkleprocError as exc:
        summary["status"] = exc.status
        summary["reasons"] = exc.reasons
        summary["failed_stage"] = timer.current
        log.info("%s: %s at %s: %s", customer_dir.name, exc.status, timer.current, "; ".join(exc.reasons))
    except Exception as exc:  # a bug, not bad input: keep the batch going, keep the traceback
        summary["status"] = "error"
        summary["failed_stage"] = timer.current
        summary["reasons"] = [f"internal error in the {timer.current} stage ({type(exc).__name__}: {exc}); "
                              "the log has the details: report it to the developers."]
        log.error("%s: internal error in %s\n%s", customer_dir.name, timer.current, traceback.format_exc())
    if render_previews:
        try:
            with timer("report"):
                from wrinkleproc.report import write_reports

                write_reports(out_dir, summary, ctx, config)
        except Exception as exc:
            log.error("%s: report failed\n%s", customer_dir.name, traceback.format_exc())
            summary["warnings"].append(f"the report could not be completed ({type(exc).__name__}: {exc}).")
            if summary["status"] in ("ok", "warn"):
                summary["status"] = "error"
                summary["reasons"].append("internal error while writing the report; see the log.")
    summary["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    summary["outputs"] = {p.name: p.name for p in sorted(out_dir.iterdir()) if not p.name.startswith(".tmp-")}
    summary["outputs"]["summary.json"] = "summary.json"
    from wrinkleproc.fileio import to_jsonable, write_json

    write_json(out_dir / "summary.json", to_jsonable(summary))
    return summary


def _run_stages(customer_dir, out_dir, config, printer, timer, summary, ctx, load_printers) -> None:
    from wrinkleproc import meshio
    from wrinkleproc.alignment import align_customer
    from wrinkleproc.budget import Budget, budget_seconds
    from wrinkleproc.carving import carve_mesh, load_strokes3d
    from wrinkleproc.errors import InputError, Problem
    from wrinkleproc.inspect import inspect_mesh
    from wrinkleproc.layout import LayoutError, apply_transform, layout_for_print
    from wrinkleproc.repair import repair_mesh, repair_settings
    from wrinkleproc.validate import load_customer

    cid = customer_dir.name
    with timer("validate"):
        cust = load_customer(customer_dir, config, keep_mesh=True)
    ctx["customer"] = cust
    summary["warnings"] += [p.line() for p in cust.warnings if p.code != "waiting"]
    printers = load_printers()
    name = printer or cust.order.get("printer") or config.get("printer")
    if name not in printers:
        raise InputError(Problem(cid, "order.yaml", f"printer '{name}' is not a known printer profile.",
                                 f"use one of: {', '.join(sorted(printers))}.", "unknown-printer"))
    profile = printers[name]
    summary["printer"] = name
    pcfg = config.get("print", {})
    order = {"height_mm": cust.order.get("height_mm"), "scale": cust.order.get("scale"),
             "base": cust.order.get("base", pcfg.get("base", "flat")), "relief_depth_mm": cust.order.get("relief_depth_mm"),
             "hollow": bool(cust.order.get("hollow", pcfg.get("hollow", False))),
             "scan_units": cust.order.get("scan_units", "mm"), "reference": cust.order.get("reference")}
    if order["height_mm"] is None and order["scale"] is None:
        order["height_mm"] = float(pcfg.get("height_mm", 100.0))
    summary["order"] = order

    mesh = cust.mesh.copy()
    if cust.mm_per_unit != 1.0:
        mesh.vertices = np.asarray(mesh.vertices) * cust.mm_per_unit
    ctx["scan_mm"] = mesh

    with timer("align"):
        info = align_customer(customer_dir, out_dir, config=config, scan_mesh=mesh, scan_mm_per_unit=cust.mm_per_unit)
    al = json.loads((out_dir / "alignment.json").read_text())
    summary["alignment"] = {"method": al["method"], "reason": al.get("reason"), "rms_px": al["rms_px"],
                            "rms_pct_eye": al["rms_pct_eye"],
                            "worst": sorted(al["residuals_px"].items(), key=lambda kv: -kv[1])[:3]}
    summary["warnings"] += info.get("warnings", [])
    lm_mm = {k: np.asarray(v, float) * cust.mm_per_unit for k, v in cust.landmarks["scan"].items()}
    frame = head_frame(lm_mm, camera_up=al["up"])
    up, forward = frame if frame else (np.asarray(al["up"]), -np.asarray(al["view_dir"]))
    ctx["up"], ctx["forward"] = up, forward

    with timer("repair"):
        solid, rep = Budget("repair", budget_seconds("repair", len(mesh.faces), config), cid, cust.scan.name).run(
            repair_mesh, mesh, customer=cid, file=cust.scan.name, up=up, forward=forward,
            relief=order["base"] == "relief", relief_depth_mm=order["relief_depth_mm"], settings=repair_settings(config))
    ctx["solid"] = solid
    summary["repair"] = rep.to_json()

    with timer("carve"):
        wrinkles = load_strokes3d(out_dir / "strokes3d.json", config.get("wrinkle_defaults"), customer=cid)
        ccfg = config.get("carving", {})
        floor = carving_floor_mm(solid, up, order, profile, float(ccfg.get("floor_mm", 0.02)))
        kw = {"target": ccfg["target"]} if ccfg.get("target") else {}
        carved, cres = Budget("carve", budget_seconds("carve", len(solid.faces), config), cid, "strokes3d.json").run(
            carve_mesh, solid, wrinkles, k=float(ccfg.get("k", 8)), floor_mm=floor, **kw)
        meshio.save_ply(carved, out_dir / "carved.ply")
    ctx["carved"], ctx["carve"], ctx["wrinkles3d"] = carved, cres, wrinkles
    summary["carving"] = {k: v for k, v in cres.to_json().items() if k != "wrinkles"}

    with timer("layout"):
        try:
            printed, lay = layout_for_print(carved, height_mm=order["height_mm"], scale=order["scale"],
                                            base=order["base"], hollow=order["hollow"], profile=profile, up=up,
                                            forward=forward, settings=pcfg)
        except LayoutError as exc:
            raise InputError(Problem(cid, "order.yaml", f"the print layout is impossible: {exc}.",
                                     "correct height_mm, scale or base in order.yaml.", "layout")) from exc
        stl = out_dir / "figurine.stl"
        meshio.save_stl(printed, stl)
    ctx["printed"], ctx["layout"] = printed, lay
    M = lay.scan_to_print
    summary["scan_to_print"] = M
    summary["layout"] = lay.to_json()

    with timer("inspect"):
        k = lay.scale
        items = []
        for w, st in zip(wrinkles, cres.wrinkles):
            items.append({"id": w.id, "depth_mm": w.depth_mm * k, "width_mm": w.width_mm * k,
                          "points3d": apply_transform(w.points, M)})
        insp = Budget("inspect", budget_seconds("inspect", len(printed.faces), config), cid, "figurine.stl").run(
            inspect_mesh, printed, profile, printer=name, wrinkles=items, stl_path=stl)
        from wrinkleproc.fileio import atomic_path, write_json

        write_json(out_dir / "inspection.json", insp.to_json())
        with atomic_path(out_dir / "thickness.npy") as tmp:
            np.save(tmp, insp.thickness.astype(np.float32))
    ctx["inspection"] = insp
    summary["checks"] = insp.checks
    summary["verdict"] = insp.verdict
    by_id = {w.get("id"): w for w in insp.wrinkles}
    for w, st in zip(wrinkles, cres.wrinkles):
        iw = by_id.get(w.id, {})
        summary["wrinkles"].append({
            "id": w.id, "length_mm": st.length_mm, "depth_mm": w.depth_mm, "width_mm": w.width_mm,
            "alpha": w.alpha, "A": w.A, "B": w.B, "bulge": w.bulge, "profile": w.profile,
            "printed_depth_mm": w.depth_mm * k, "printed_width_mm": w.width_mm * k,
            "measured_depth_mm": iw.get("measured_depth_mm"), "measured_width_mm": iw.get("measured_width_mm"),
            "visible": bool(iw.get("visible", iw.get("status") in ("pass", "warn"))),
            "detail_status": iw.get("status"), "deepest_carved_mm": st.deepest_mm,
            "net_volume_mm3": st.net_volume_mm3, "triangles_added": st.triangles_added,
        })
    with timer("suggest"):
        _suggestions(cust, out_dir, config, summary)
    summary["mesh"] = {"triangles": int(len(printed.faces)), "watertight": insp.check("watertight")["status"] == "pass",
                       "volume_mm3": float(lay.volume_mm3), "bbox_mm": [float(x) for x in lay.extents_mm],
                       "stl_bytes": stl.stat().st_size}
    failed = [c for c in insp.checks if c["status"] == "fail"]
    warned = [c for c in insp.checks if c["status"] == "warn"]
    if failed:
        summary["status"] = "unprintable"
        summary["reasons"] = [f"{c['name']}: {c['message']} (value {_fmt(c['value'])}, limit {_fmt(c['limit'])})"
                              for c in failed]
    else:
        summary["status"] = "warn" if (warned or summary["warnings"]) else "ok"
        # per-wrinkle detail warnings are summed up in one line below (the table has each)
        summary["reasons"] = [f"{c['name']}: {c['message']}" for c in warned
                              if not c["name"].startswith("wrinkle_detail:")]
    if order["base"] == "relief":
        summary["printed_as"] = "relief"
        depth = (summary.get("repair") or {}).get("relief", {}).get("depth_mm", 0.0)
        summary["reasons"].append(f"printed as a relief: a flat back {depth:.0f} mm (on the face) behind the "
                                  "frontmost point closes the scan; the back is the mounting face.")
    invisible = [w["id"] for w in summary["wrinkles"] if not w["visible"]]
    if invisible and summary["status"] == "ok":
        summary["status"] = "warn"
    if invisible:
        summary["reasons"].append(f"{len(invisible)} wrinkle(s) will not show at this print size on {name}: "
                                  f"{', '.join(invisible)}; print larger or choose a finer printer.")


def _suggestions(cust, out_dir: Path, config: dict, summary: dict) -> None:
    """Suggested strokes for the report (issue 8): detected on the photo, drawn into
    previews/suggestions.png, listed in summary["suggestions"]; never written to the
    customer folder (that is `wrinkleproc suggest --write`, on the operator's request)."""
    if not (config.get("suggest") or {}).get("in_report", True):
        return
    try:
        from wrinkleproc.alignment import load_photo
        from wrinkleproc.landmarks import eye_distance
        from wrinkleproc.suggest import suggest_strokes, suggestions_png

        eye_mm = eye_distance(cust.landmarks["scan"])
        res = suggest_strokes(load_photo(cust.photo), cust.landmarks["photo"], config=config,
                              eye_distance_mm=eye_mm * cust.mm_per_unit if eye_mm else None)
        (out_dir / "previews").mkdir(exist_ok=True)
        suggestions_png(cust.photo, res.strokes_json(), out_dir / "previews" / "suggestions.png",
                        regions=res.regions, existing={"wrinkles": cust.wrinkles})
        summary["suggestions"] = [{"id": w["id"], "region": w.get("region"), "confidence": w.get("confidence"),
                                   "depth_mm": w.get("depth_mm"), "width_mm": w.get("width_mm"), "A": w.get("A"),
                                   "B": w.get("B")} for w in res.wrinkles]
    except Exception as exc:  # suggestions are advice: never fail a customer for them
        summary["warnings"].append(f"no stroke suggestions ({type(exc).__name__}: {exc}).")


def carving_floor_mm(solid, up, order: dict, profile: dict, floor_cfg: float) -> float:
    """Finest edge worth refining to on the face (method.md §4): the configured floor, or half
    the printer's layer height brought back to face scale, whichever is coarser."""
    if order.get("scale"):
        scale = float(order["scale"])
    else:
        h = float(np.ptp(np.asarray(solid.vertices) @ np.asarray(up, float)))
        scale = float(order.get("height_mm") or 100.0) / max(h, 1e-9)
    layer = float(profile.get("layer_mm") or 0.0)
    return max(floor_cfg, 0.5 * layer / max(scale, 1e-9))


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("customer_dir", metavar="CUSTOMER_DIR")
    parser.add_argument("--out", required=True, metavar="OUT_DIR", help="result folder for this customer")
    parser.add_argument("--printer", help="printer profile (default: order.yaml, then config)")
    parser.add_argument("--config", help="configuration file (default: config/config.yaml)")
    parser.add_argument("--no-report", action="store_true", help="skip previews and reports (faster)")


def run(args: argparse.Namespace) -> int:
    from wrinkleproc.config import load_config

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s", stream=sys.stderr)
    try:
        config = load_config(args.config)
    except Exception as exc:
        print(f"configuration error: {exc}", file=sys.stderr)
        return 1
    s = process_customer(args.customer_dir, args.out, config=config, printer=args.printer,
                         render_previews=not args.no_report)
    print(f"{s['customer']}: {s['status'].upper()}")
    for r in s["reasons"]:
        print(f"  - {r}")
    for w in s["warnings"]:
        print(f"  ! {w}")
    print(f"  results in {args.out} ({', '.join(f'{k} {v:.1f}s' for k, v in s['timings_s'].items())})")
    return EXIT_CODES.get(s["status"], 1)
