"""Every stage for one customer (``wrinkleproc process``; the Snakemake build job calls it too).

    validate -> align + project -> repair -> thicken -> relief -> carve -> layout -> decimate
             -> export STL -> inspect -> colour -> suggest -> previews -> report.html / report.pdf
             -> summary.json (written last)

Repair, carving and inspection run in a child process under their time budget
(:mod:`wrinkleproc.budget`); while the repair's child works this process finds the stroke
suggestions (photo and alignment only), while the inspection's it colours the figurine (unless
the order shades wrinkles, which needs the inspection) and casts the previews' rays
(:class:`wrinkleproc.previews.Previews`), so the two cores work at once; their outputs are
written at their own place in the order above, and not at all when the run stops before it.

Each stage is a small function that takes the :class:`CustomerRun` so far, calls its
module and stores that module's typed result on the run (``AlignmentResult``,
``RepairReport``, ``CarveResult``, ``LayoutResult``, ``InspectionReport``, ...).  Files
are written for people and for Snakemake, never read back within the run.  One function,
:func:`wrinkleproc.summary.build_summary`, turns the run into the ``summary.json``
document; the report reads the run and that document and writes only its own files.

Repair comes before carving: the wrinkles are carved into a closed solid (carving keeps a
closed mesh closed), so no later repair can smooth a groove away.  ``summary.json`` is the
job's completion marker: it is written last, atomically, whatever the outcome; every
other file is written atomically too, so a killed run leaves no truncated output under a
final name.  Statuses and exit codes: ok / warn -> 0, rejected -> 2, unprintable -> 3,
error -> 1 (:data:`wrinkleproc.errors.EXIT_CODES`).
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import gc
import logging
import shutil
import sys
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from wrinkleproc import colour, decimate, folder, meshio, relief, thicken
from wrinkleproc.alignment import AlignmentResult, align_and_project
from wrinkleproc.budget import Budget, budget_seconds
from wrinkleproc.carving import CarveResult, Wrinkle3D, carve_mesh, load_strokes3d
from wrinkleproc.config import ConfigError, load_config, load_printers, section
from wrinkleproc.embree import intersector
from wrinkleproc.errors import EXIT_CODES, EXIT_INTERNAL, InputError, Problem, WrinkleprocError, exit_code
from wrinkleproc.fileio import atomic_path, write_json
from wrinkleproc.inspect import InspectionReport, inspect_mesh
from wrinkleproc.landmarks import eye_distance
from wrinkleproc.layout import LayoutError, LayoutResult, apply_transform, head_frame, layout_for_print, mesh_in_print
from wrinkleproc.previews import Previews, ReportImages
from wrinkleproc.projection import ProjectionResult
from wrinkleproc.repair import RepairReport, repair_mesh, repair_settings
from wrinkleproc.report import write_documents
from wrinkleproc.suggest import SuggestResult, outline_from_points, suggest_strokes, suggestions_png
from wrinkleproc.summary import build_summary
from wrinkleproc.validate import Customer, load_customer

__all__ = ["CustomerRun", "EXIT_CODES", "OUTPUTS", "carving_floor_mm", "head_frame", "process_customer"]

#: files a build writes into the customer's result folder (cleaned before a rebuild)
OUTPUTS = ("figurine.stl", "report.html", "report.pdf", "summary.json", "alignment.json", "strokes3d.json",
           "carved.ply", "overlay.png", "inspection.json", "thickness.npy", "previews", "landmarks.auto.json",
           "figurine.3mf", "figurine_colour.ply")

log = logging.getLogger("wrinkleproc")

try:  # glibc's malloc_trim (Linux); other C libraries: None, nothing trimmed
    _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    _LIBC.malloc_trim.argtypes = [ctypes.c_size_t]
except (OSError, AttributeError):
    _LIBC = None


@dataclass
class Timer:
    """Seconds per stage; ``current`` names the stage running (for error reports).

    Work done while a stage's child process runs (:meth:`overlapped`) is timed under its own
    name and the stage gets its child's own time (``own``), so a stage's figure is what it
    costs, and the stages' sum can exceed the run's wall time."""

    timings: dict = field(default_factory=dict)
    current: str = ""
    own: dict = field(default_factory=dict)  # stage -> its child's seconds (instead of this process's wall)

    @contextmanager
    def __call__(self, name: str):
        self.current = name
        t0 = time.perf_counter()
        try:
            yield
        finally:
            dt = self.own.pop(name, None)
            self._add(name, time.perf_counter() - t0 if dt is None else dt)

    @contextmanager
    def overlapped(self, name: str):
        """Time ``name``, done while the current stage's child runs (``current`` is ``name``
        meanwhile, so that an error there is reported as its own, then the stage's again)."""
        outer, self.current = self.current, name
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._add(name, time.perf_counter() - t0)
        self.current = outer

    def _add(self, name: str, seconds: float) -> None:
        self.timings[name] = round(self.timings.get(name, 0.0) + seconds, 3)


@dataclass
class Order:
    """The order as it will be printed: ``order.yaml`` over the configuration's defaults."""

    printer: str
    height_mm: float | None
    scale: float | None
    base: str
    hollow: bool
    scan_units: str
    reference: str | None
    relief: Any = None    # order.yaml relief: auto / off / a wrinkle gain (None: the configuration's)
    thicken: Any = None   # order.yaml thicken: auto / off (None: the configuration's)
    relief_depth_mm: float | None = None  # base: relief (a relief back), order.yaml (None: the configuration's rule)
    shade_wrinkles: bool = False  # order.yaml: shade wrinkles too fine to print into the colour (issue 19)

    def to_json(self) -> dict:  # summary.json "order" (the printer has its own key)
        return {"height_mm": self.height_mm, "scale": self.scale, "base": self.base, "hollow": self.hollow,
                "scan_units": self.scan_units, "reference": self.reference, "relief": self.relief,
                "thicken": self.thicken, "relief_depth_mm": self.relief_depth_mm,
                "shade_wrinkles": self.shade_wrinkles}

    def get(self, key, default=None):  # the print-preparation stages read an order like a mapping
        return getattr(self, key, default)


@dataclass
class CustomerRun:
    """Everything one customer's run produced, stage by stage (None = not reached)."""

    customer_id: str
    out_dir: Path
    config: dict
    timer: Timer = field(default_factory=Timer)
    status: str = "error"
    reasons: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    failed_stage: str | None = None
    started: str = field(default_factory=lambda: time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    # inputs
    customer: Customer | None = None
    photo: np.ndarray | None = None          # RGB as displayed (EXIF orientation applied)
    order: Order | None = None
    profile: dict | None = None
    scan_mm: trimesh.Trimesh | None = None
    # stages
    alignment: AlignmentResult | None = None
    projection: ProjectionResult | None = None
    up: np.ndarray | None = None
    forward: np.ndarray | None = None
    solid: trimesh.Trimesh | None = None           # the solid carved (after thickening)
    repair: RepairReport | None = None
    solid_repaired: trimesh.Trimesh | None = None
    thicken: thicken.ThickenResult | None = None
    relief: relief.ReliefResult | None = None
    wrinkles_face: list[Wrinkle3D] = field(default_factory=list)  # as measured on the face
    wrinkles3d: list[Wrinkle3D] = field(default_factory=list)     # as carved (after the relief gain)
    decimate: decimate.DecimateResult | None = None
    carved: trimesh.Trimesh | None = None         # the carved solid, until the layout has used it
    carve: CarveResult | None = None
    printed: trimesh.Trimesh | None = None
    layout: LayoutResult | None = None
    stl_path: Path | None = None
    inspection: InspectionReport | None = None
    colour: colour.ColourResult | None = None      # colour profiles only (printers.yaml colour_format)
    suggestions: SuggestResult | None = None
    images: ReportImages | None = None
    render_previews: bool = True                   # process_customer(render_previews=...)
    previews: Previews | None = None               # started during the inspection (previews.Previews)
    _reference_print: trimesh.Trimesh | None = None

    @property
    def printer(self) -> str | None:
        return self.order.printer if self.order else None

    def reference_print(self) -> trimesh.Trimesh | None:
        """The solid as it was before carving, in print coordinates (once per run): the
        inspection measures the grooves from it and the report's "before" views and
        cross-sections show it."""
        if self._reference_print is None and self.solid is not None and self.layout is not None:
            self._reference_print = mesh_in_print(self.solid, self.layout.scan_to_print)
        return self._reference_print


# --------------------------------------------------------------------------- stages


def stage_validate(run: CustomerRun, customer_dir: Path, printer: str | None) -> None:
    cust = load_customer(customer_dir, run.config, keep_mesh=True)
    run.customer = cust
    run.warnings += [p.line() for p in cust.warnings if p.code != "waiting"]
    printers = load_printers()
    name = printer or cust.order.get("printer") or run.config.get("printer")
    if name not in printers:
        raise InputError(Problem(run.customer_id, folder.ORDER, f"printer '{name}' is not a known printer profile.",
                                 f"use one of: {', '.join(sorted(printers))}.", "unknown-printer"))
    pcfg = section(run.config, "print")
    o = cust.order
    height, scale = o.get("height_mm"), o.get("scale")
    if height is None and scale is None:
        height = float(pcfg["height_mm"])
    run.order = Order(printer=name, height_mm=height, scale=scale, base=o.get("base", pcfg["base"]),
                      hollow=bool(o.get("hollow", pcfg["hollow"])), scan_units=o.get("scan_units", "mm"),
                      reference=o.get("reference"), relief=o.get("relief"), thicken=o.get("thicken"),
                      relief_depth_mm=o.get("relief_depth_mm"),
                      shade_wrinkles=bool(o.get("shade_wrinkles", section(run.config, "colour")["shade_wrinkles"])))
    run.profile = printers[name]
    run.photo = folder.load_photo(cust.photo)
    mesh = cust.mesh  # validation's mesh, no copy held beside it (issue 14: memory)
    if cust.mm_per_unit != 1.0:
        mesh = mesh.copy()
        mesh.vertices = np.asarray(mesh.vertices) * cust.mm_per_unit
    run.scan_mm = mesh


def stage_align(run: CustomerRun) -> None:
    cust = run.customer
    run.alignment, run.projection = align_and_project(
        run.photo, cust.photo, run.scan_mm, cust.landmarks, cust.wrinkles, mm_per_unit=cust.mm_per_unit,
        config=run.config, customer=run.customer_id, out_dir=run.out_dir)
    run.warnings += [p.line() for p in run.alignment.warnings + run.projection.warnings]
    # the landmarks the alignment used (the operator's or automatic, issue 13), scan in mm
    lm_mm = dict(zip(run.alignment.names, run.alignment.scan_points))
    frame = head_frame(lm_mm, camera_up=run.alignment.up)
    run.up, run.forward = frame if frame else (run.alignment.up, -run.alignment.view_dir)


def _budget(run: CustomerRun, stage: str, triangles: int, file: str) -> Budget:
    """The stage's time budget (a child process killed at the deadline: wrinkleproc.budget)."""
    return Budget(stage, budget_seconds(stage, triangles, run.config), run.customer_id, file)


def stage_repair(run: CustomerRun) -> None:
    """In a child process (its time budget); this process finds the stroke suggestions
    meanwhile (they need the photo and the alignment only)."""
    o, name = run.order, run.customer.scan.name
    with _budget(run, "repair", len(run.scan_mm.faces), name).start(
            repair_mesh, run.scan_mm, customer=run.customer_id, file=name, up=run.up, forward=run.forward,
            relief_back=o.base == "relief", relief_depth_mm=o.relief_depth_mm,
            settings=repair_settings(run.config)) as job:
        with run.timer.overlapped("suggest"):
            find_suggestions(run)
        run.solid, run.repair = job.result()
    run.timer.own["repair"] = job.seconds
    meshio.drop_caches(run.scan_mm)  # the alignment's and projection's rays are done


def stage_thicken(run: CustomerRun) -> None:
    """Before carving: nothing may change a groove afterwards (docs/printing.md)."""
    run.solid_repaired = run.solid
    run.solid, run.thicken = thicken.for_order(run.solid, run.order, run.profile, run.config, run.up)


def stage_relief(run: CustomerRun) -> None:
    """Before carving: the gain scales each wrinkle's d0 and w0 (the paper's profile stays)."""
    run.wrinkles_face = load_strokes3d(run.projection.strokes3d, section(run.config, "wrinkle_defaults"),
                                       customer=run.customer_id)
    run.relief = relief.for_order(run.solid, run.wrinkles_face, run.order, run.profile, run.config, run.up)
    run.wrinkles3d = run.relief.apply(run.wrinkles_face)


def stage_carve(run: CustomerRun) -> None:
    """The gained wrinkles carved; where a gain folds the surface over, that wrinkle's gain is
    given back (:func:`relief.unfold`) and the solid carved again, with a warning."""
    ccfg = section(run.config, "carving")
    floor = carving_floor_mm(run.solid, run.up, run.order, run.profile, float(ccfg["floor_mm"]))

    def carve(wrinkles):
        return _budget(run, "carve", len(run.solid.faces), "strokes3d.json").run(
            carve_mesh, run.solid, wrinkles, k=float(ccfg["k"]), floor_mm=floor, target=ccfg["target"])

    run.relief, run.carved, run.carve, given_back = relief.unfold(run.relief, run.wrinkles_face, carve)
    run.wrinkles3d = run.relief.apply(run.wrinkles_face)
    now = {g.id: g for g in run.relief.wrinkles}
    for wid, g, gw, folds in given_back:
        run.warnings.append(
            f"wrinkle {wid}: carved at depth x{now[wid].gain:.2f}, width x{now[wid].width_gain:.2f} instead of "
            f"x{g:.2f}, x{gw:.2f}: the deeper, wider groove folded the surface over ({folds} triangles turned "
            "over, the print would cross itself)")
    meshio.save_ply(run.carved, run.out_dir / "carved.ply")
    meshio.drop_caches(run.solid)  # the relief's wall rays are done (the previews cast at it in print coordinates)


def stage_layout(run: CustomerRun) -> None:
    o = run.order
    try:
        run.printed, run.layout = layout_for_print(run.carved, height_mm=o.height_mm, scale=o.scale, base=o.base,
                                                   hollow=o.hollow, profile=run.profile, up=run.up,
                                                   forward=run.forward, settings=section(run.config, "print"))
    except LayoutError as exc:
        raise InputError(Problem(run.customer_id, folder.ORDER, f"the print layout is impossible: {exc}.",
                                 "correct height_mm, scale or base in order.yaml.", "layout")) from exc
    run.carved = None  # nothing after the layout reads it (carved.ply has it): 50 MB at 1.4M faces


def stage_decimate(run: CustomerRun) -> None:
    """On the final mesh (plinth, hollowing counted), the wrinkle regions locked; then the STL."""
    run.printed, run.decimate = decimate.for_print(run.printed, run.wrinkles3d, run.layout, run.profile, run.config)
    run.stl_path = meshio.save_stl(run.printed, run.out_dir / "figurine.stl")


def stage_inspect(run: CustomerRun) -> None:
    k, M = run.layout.scale, run.layout.scan_to_print
    items = [{"id": w.id, "depth_mm": w.depth_mm * k, "width_mm": w.width_mm * k, "A": w.A, "B": w.B,
              "points3d": apply_transform(w.points, M),
              "radius_mm": w.reach_mm(k), "folded_faces": st.folded_faces}
             for w, st in zip(run.wrinkles3d, run.carve.wrinkles)]
    # the repaired solid was proven free of self-intersections: only what changed since is tested,
    # less a decimation's new faces (its last check proved they cross nothing)
    solid = run.solid_repaired if run.solid_repaired is not None else run.solid
    proven = ((apply_transform(solid.vertices, M), np.asarray(solid.faces))
              if solid is not None and (run.repair.after or {}).get("self_intersecting_faces") == 0 else None)
    verified, edges = (run.decimate.verified, run.decimate.edges) if run.decimate is not None else (None, None)
    # the final mesh's and the solid-before-carving's Embree scenes, built here before the budget
    # forks the inspection: the child inherits them (inspection's rays, the grooves measured from
    # the surface before carving) and this process keeps them (the report's previews)
    reference = run.reference_print()
    for mesh in (run.printed, reference):
        intersector(mesh).intersects_first(np.zeros((1, 3)), np.ones((1, 3)))
    with _budget(run, "inspect", len(run.printed.faces), run.stl_path.name).start(
            inspect_mesh, run.printed, run.profile, printer=run.printer, wrinkles=items, stl_path=run.stl_path,
            proven=proven, verified=verified, reference=reference, edges=edges,
            ignore_area_mm2=float(section(run.config, "print")["thin_ignore_area_mm2"])) as job:
        if not run.order.shade_wrinkles:  # the colour needs the inspection only to shade invisible wrinkles
            with run.timer.overlapped("colour"):
                colour_figurine(run)
        if run.render_previews and (run.colour is not None or not run.profile.get("colour_format")):
            with run.timer.overlapped("report"):  # the previews' rays (written by the report, if it comes)
                try:
                    run.previews = Previews(run.out_dir, run)
                except Exception:  # noqa: BLE001 - the report's to handle: it starts them again, and says so
                    log.warning("%s: previews not started during the inspection\n%s", run.customer_id,
                                traceback.format_exc())
        run.inspection = job.result()
    run.timer.own["inspect"] = job.seconds
    write_json(run.out_dir / "inspection.json", run.inspection.to_json())
    with atomic_path(run.out_dir / "thickness.npy") as tmp:
        np.save(tmp, run.inspection.thickness.astype(np.float32))


def stage_colour(run: CustomerRun) -> None:
    """Colour profiles only (``colour_format`` in printers.yaml): ``figurine.3mf`` beside the
    STL, coloured by :func:`colour_figurine` (during the inspection unless the order shades
    wrinkles, which needs the inspection's verdict on each)."""
    fmt = run.profile.get("colour_format")
    if not fmt:
        return
    if run.colour is None:
        colour_figurine(run)
    run.colour.format = fmt
    run.colour.path = colour.write_colour(run.printed, run.colour.colors, run.out_dir, fmt)


def colour_figurine(run: CustomerRun) -> None:
    """A colour per vertex of the final mesh (scan colour, else the photo, else a skin tone;
    wrinkles the printer cannot carve shaded in when the order asks): ``run.colour``."""
    if not run.profile.get("colour_format"):
        return
    cust, k = run.customer, run.layout.scale
    invisible = ([w for w in run.inspection.wrinkles if not w.get("visible", True)]
                 if run.order.shade_wrinkles else [])
    by_id = {w.id: w for w in run.wrinkles3d}
    shade = [{"id": w["id"], "width_mm": by_id[w["id"]].width_mm * k,
              "points3d": apply_transform(by_id[w["id"]].points, run.layout.scan_to_print)}
             for w in invisible if w.get("id") in by_id]
    run.colour = colour.colour_mesh(
        run.printed, run.layout.scan_to_print, scan_colour=colour.customer_scan_colour(cust),
        photo=run.photo, alignment=run.alignment, occluder=run.solid_repaired if run.solid_repaired is not None else run.solid,
        settings=section(run.config, "colour"), wrinkles=shade,
        rays_on_final=True)  # the final mesh's Embree scene is built (inspection): the scan's would cost ~1 s at 1M


def stage_suggest(run: CustomerRun) -> None:
    """Suggested strokes for the report (issue 8), found during the repair
    (:func:`find_suggestions`), drawn into previews/suggestions.png once every stage has
    run; never written to the customer folder (that is ``wrinkleproc suggest --write``, on
    the operator's request).  Advice only: a failure is a warning, never the customer's
    status."""
    if run.suggestions is None:
        return
    try:
        (run.out_dir / "previews").mkdir(exist_ok=True)
        suggestions_png(run.customer.photo, run.suggestions.strokes_json(),
                        run.out_dir / "previews" / "suggestions.png",
                        regions=run.suggestions.regions, existing={"wrinkles": run.customer.wrinkles})
    except Exception as exc:  # noqa: BLE001 - suggestions are advice: never fail a customer for them
        _no_suggestions(run, exc)


def _no_suggestions(run: CustomerRun, exc: Exception) -> None:
    run.suggestions = None
    run.warnings.append(f"no stroke suggestions ({type(exc).__name__}: {exc}).")


def find_suggestions(run: CustomerRun) -> None:
    """Detect suggested strokes on the photo (``run.suggestions``; a failure a warning)."""
    if not section(run.config, "suggest")["in_report"]:
        return
    try:
        al = run.alignment  # the landmarks used (operator or automatic), scan in mm
        eye_mm = eye_distance(dict(zip(al.names, al.scan_points)))
        # regions bounded by the named points and, when it ran, the face mesh's brows (issue 20)
        outline = outline_from_points({n: p.tolist() for n, p in zip(al.names, al.photo_points)},
                                      al.photo_face_mesh)
        run.suggestions = suggest_strokes(run.photo, outline, config=run.config, eye_distance_mm=eye_mm)
    except Exception as exc:  # noqa: BLE001 - suggestions are advice: never fail a customer for them
        _no_suggestions(run, exc)


def decide(run: CustomerRun) -> None:
    """The customer's status from the checks and the wrinkles' visibility."""
    checks = run.inspection.checks
    failed = [c for c in checks if c.failed]
    warned = [c for c in checks if c.warned]
    if failed:
        run.status = "unprintable"
        run.reasons = [f"{c.name}: {c.message} (value {_fmt(c.value)}, limit {_fmt(c.limit)})" for c in failed]
    else:
        run.status = "warn" if (warned or run.warnings) else "ok"
        # per-wrinkle detail warnings are summed up in one line below (the table has each)
        run.reasons = [f"{c.name}: {c.message}" for c in warned if not c.name.startswith("wrinkle_detail:")]
    if run.order.base == "relief" and run.repair is not None and run.repair.relief_back:
        run.reasons.append(f"printed as a relief: a flat back {run.repair.relief_back['depth_mm']:.0f} mm (on the face) "
                           "behind the frontmost point closes the scan; the back is the mounting face.")
    visible = {w["id"]: w.get("visible", True) for w in run.inspection.wrinkles}
    invisible = [w.id for w in run.wrinkles3d if not visible.get(w.id, True)]
    if invisible and run.status == "ok":
        run.status = "warn"
    if invisible:
        gains = {g.id: g for g in run.relief.wrinkles} if run.relief else {}
        at = [gains[i].shows_at_height_mm for i in invisible if i in gains and gains[i].shows_at_height_mm]
        larger = f"they would show at {max(at):.0f} mm tall" if at and len(at) == len(invisible) else "print larger"
        run.reasons.append(f"{len(invisible)} wrinkle(s) will not show at this print size on {run.printer}: "
                           f"{', '.join(invisible)}; {larger} or choose a finer printer.")


STAGES = (("align", stage_align), ("repair", stage_repair), ("thicken", stage_thicken), ("relief", stage_relief),
          ("carve", stage_carve), ("layout", stage_layout), ("decimate", stage_decimate), ("inspect", stage_inspect),
          ("colour", stage_colour), ("suggest", stage_suggest))


def carving_floor_mm(solid, up, order: Order | dict, profile: dict, floor_cfg: float) -> float:
    """Finest edge worth refining to on the face (method.md §4): the configured floor, or half
    the printer's layer height brought back to face scale, whichever is coarser."""
    get = order.get if isinstance(order, dict) else lambda k: getattr(order, k)
    if get("scale"):
        scale = float(get("scale"))
    else:
        h = float(np.ptp(np.asarray(solid.vertices) @ np.asarray(up, float)))
        scale = float(get("height_mm") or 100.0) / max(h, 1e-9)
    layer = float(profile.get("layer_mm") or 0.0)
    return max(floor_cfg, 0.5 * layer / max(scale, 1e-9))


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


# --------------------------------------------------------------------------- driver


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


def _return_free_memory() -> None:
    """Between stages: collect the stage's reference cycles (arrays and Embree scenes held by
    objects that point at each other wait for Python's cyclic collector, which counts objects,
    not bytes: ~170 MB at 1M triangles by the inspection), then give the heap's free pages back
    to the system (glibc's ``malloc_trim``; skipped elsewhere: a stage's temporaries freed in
    the heap stay resident otherwise, 30-130 MB a stage at 1M).  Issue 14: peak memory."""
    gc.collect()  # the objects made since process_customer began (gc.freeze): milliseconds
    if _LIBC is not None:
        _LIBC.malloc_trim(0)


def _unreached(run: CustomerRun, done: set[str]) -> None:
    """Work done ahead, during an earlier stage's child (suggestions, colour), is dropped
    when the run stopped before its own stage: the outputs are those of the stages reached."""
    if "suggest" not in done:
        run.suggestions = None
    if "colour" not in done:
        run.colour = None


def process_customer(customer_dir: str | Path, out_dir: str | Path, *, config: dict | None = None,
                     printer: str | None = None, render_previews: bool = True) -> dict[str, Any]:
    """Run every stage for one customer folder; write the outputs into ``out_dir``.

    Never raises for bad input: the returned (and written) summary says ``rejected`` with
    operator-facing reasons.  Internal errors give status ``error`` with the traceback in
    the log.  Returns the summary document (README, "Outputs").
    """
    config = config if config is not None else load_config()
    customer_dir, out_dir = Path(customer_dir), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _clean(out_dir)
    run = CustomerRun(folder.customer_id(customer_dir), out_dir, config, render_previews=render_previews)
    gc.freeze()  # what exists now (modules, the caller's objects) is not scanned by the stages' collections
    try:
        return _process(run, customer_dir, out_dir, printer, render_previews)
    finally:
        gc.unfreeze()


def _process(run: CustomerRun, customer_dir: Path, out_dir: Path, printer: str | None,
             render_previews: bool) -> dict[str, Any]:
    timer, done = run.timer, set()
    try:
        with timer("validate"):
            stage_validate(run, customer_dir, printer)
        _return_free_memory()
        for name, stage in STAGES:
            with timer(name):
                stage(run)
            done.add(name)
            _return_free_memory()
        decide(run)
    except WrinkleprocError as exc:
        run.status, run.reasons, run.failed_stage = exc.status, exc.reasons, timer.current
        log.info("%s: %s at %s: %s", run.customer_id, exc.status, timer.current, "; ".join(exc.reasons))
        _unreached(run, done)
    except Exception as exc:  # a bug, not bad input: keep the batch going, keep the traceback
        _unreached(run, done)
        run.status, run.failed_stage = "error", timer.current
        run.reasons = [f"internal error in the {timer.current} stage ({type(exc).__name__}: {exc}); "
                       "the log has the details: report it to the developers."]
        log.error("%s: internal error in %s\n%s", run.customer_id, timer.current, traceback.format_exc())
    summary = None
    if render_previews:
        try:
            with timer("report"):
                if run.status in ("ok", "warn", "unprintable"):
                    previews, run.previews = run.previews or Previews(out_dir, run), None
                    run.images = previews.finish(run)
                summary = build_summary(run)
                write_documents(out_dir, summary)
        except Exception as exc:  # noqa: BLE001 - the summary must still be written
            log.error("%s: report failed\n%s", run.customer_id, traceback.format_exc())
            run.warnings.append(f"the report could not be completed ({type(exc).__name__}: {exc}).")
            if run.status in ("ok", "warn"):
                run.status = "error"
                run.reasons.append("internal error while writing the report; see the log.")
    if run.previews is not None:  # started, but the run stopped before its report: nothing written
        run.previews.cancel()
        run.previews = None
    summary = build_summary(run, finished=True)
    write_json(out_dir / "summary.json", summary)
    return summary


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("customer_dir", metavar="CUSTOMER_DIR")
    parser.add_argument("--out", required=True, metavar="OUT_DIR", help="result folder for this customer")
    parser.add_argument("--printer", help="printer profile (default: order.yaml, then config)")
    parser.add_argument("--config", help="configuration file (default: config/config.yaml)")
    parser.add_argument("--no-report", action="store_true", help="skip previews and reports (faster)")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s", stream=sys.stderr)
    try:
        config = load_config(args.config)
    except (ConfigError, OSError) as exc:
        print(f"configuration error: {exc}", file=sys.stderr)
        return EXIT_INTERNAL
    s = process_customer(args.customer_dir, args.out, config=config, printer=args.printer,
                         render_previews=not args.no_report)
    print(f"{s['customer']}: {s['status'].upper()}")
    for r in s["reasons"]:
        print(f"  - {r}")
    for w in s["warnings"]:
        print(f"  ! {w}")
    print(f"  results in {args.out} ({', '.join(f'{k} {v:.1f}s' for k, v in s['timings_s'].items())})")
    return exit_code(s["status"])
